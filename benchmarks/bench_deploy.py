"""Scaling the ranker: ranking throughput of an evaluation through the services (`lgr eval
--mode services --jobs 4`, four robots at once) with 1, 2 and 4 local ranker workers behind the
API (`lgr up --ranker-workers N`, a real redis-server, each worker pinned to one torch thread),
as ratios to 1 worker.

Throughput is ranking requests answered per second of evaluation: the mapper's
`ranker_requests` counter over the run's wall time. Every run starts from an empty Redis (no
cache carried over) and drives the same episodes.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import emit, log  # noqa: E402
from lgr_cli.stack import LocalStack, private_env  # noqa: E402
from lgr_common import keys  # noqa: E402
from lgr_common.bus import Bus  # noqa: E402
from lgr_common.messages import Health  # noqa: E402
from lgr_common.redis_server import LocalRedis, RedisUnavailable  # noqa: E402
from lgr_common.settings import LgrSettings  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
HOUSE = REPO / "data" / "houses" / "procthor_kitchen_living_mq8.json"
EPISODES, JOBS, WORKERS = 4, 4, (1, 2, 4)


async def ranker_requests(env: dict[str, str]) -> float:
    """The mapper's `ranker_requests` counter, from its next heartbeat."""
    bus = Bus.open(LgrSettings(zenoh_base_port=int(env["LGR_ZENOH_BASE_PORT"])))
    try:
        subscription = bus.subscribe(keys.health("mapper"), Health)
        beat = (await asyncio.wait_for(subscription.get(), 10)).message
        return beat.counters.get("ranker_requests", 0.0)
    finally:
        bus.close()


def run(workers: int, redis_url: str, tmp: Path) -> tuple[float, float]:
    env = {**private_env(), "LGR_REDIS_URL": redis_url}
    import redis

    redis.Redis.from_url(redis_url).flushall()
    out = tmp / f"workers{workers}"
    with LocalStack(env, log_path=tmp / f"stack{workers}.log", args=["--ranker-workers", str(workers)]):
        before = asyncio.run(ranker_requests(env))
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "lgr_cli", "eval", "--mode", "services", "--house", str(HOUSE),
                        "--episodes", str(EPISODES), "--policies", "lgr-fused", "--seed", "2", "--jobs", str(JOBS),
                        "--out", str(out), "--pictures", "0"], env=env, check=True, capture_output=True)
        wall = time.perf_counter() - started
        requests = asyncio.run(ranker_requests(env)) - before
    episodes = json.loads((out / "results.json").read_text())["episodes"]
    assert not any(e.get("error") for e in episodes), "an episode failed"
    return requests / wall, wall


def main() -> int:
    try:
        server = LocalRedis()
    except RedisUnavailable as exc:
        log(f"bench_deploy: not run: {exc}")
        return 2
    with server, tempfile.TemporaryDirectory() as tmp:
        rates = {}
        for workers in WORKERS:
            rates[workers], wall = run(workers, server.url, Path(tmp))
            log(f"bench_deploy: {workers} worker(s): {rates[workers]:.2f} rankings/s over {wall:.1f} s")
        for workers in WORKERS:
            emit(f"deploy_ranking_throughput_{workers}_workers", rates[workers], "rankings/s",
                 "1 worker", rates[1], jobs=JOBS, episodes=EPISODES)
    return 0


if __name__ == "__main__":
    sys.exit(main())
