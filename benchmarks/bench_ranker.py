"""Ranker benchmarks (DESIGN §8), run from the repo root: `python benchmarks/bench_ranker.py`.

- `ranker_inprocess_ms`: warm per-request time of the embedding backend in one process, on
  evaluation-like requests (8 views drawn from a fixed vocabulary), as `lgr eval --mode
  inprocess` calls it.
- `ranker_workers_2_rps` vs `ranker_workers_1_rps`: requests/s through `lgr ranker api` and
  a real redis-server with 1 and 2 `lgr ranker worker` processes, each pinned to one torch
  thread, on requests with new wording (each worker must encode ~32 texts per job, so the work
  is the model's, not HTTP's); p50/p99 latency ride along. Target: ratio >= 1.5.
- `ranker_cache_hit_ms` vs a bare uvicorn echo endpoint: median latency of a cached answer over
  HTTP (inline API, in-memory cache). Target: ratio < 2.
- `ranker_room_accuracy` and `ranker_target_hit_rate`: top-1 room accuracy on the hand-written
  classification set (tests/ranker/data), beside the one-sentence-per-view text design; and how
  often the top-ranked of 8 views (one per room) shows a room where the target belongs, beside
  the expected rate of a random ranking.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import httpx  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import emit, log, median_ms  # noqa: E402
from tests.conftest import free_port  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "ranker" / "data"
PYTHON = sys.executable
VOCABULARY = ("bed", "pillow", "lamp", "sofa", "television", "toilet", "sink", "mirror", "stove", "refrigerator",
              "microwave", "desk", "laptop", "chair", "table", "bookshelf", "washing machine", "towel", "plant",
              "painting", "window", "door", "rug", "armchair", "dining table", "cabinet", "vase", "book")
TARGETS = ("toilet", "bed", "sofa", "television", "refrigerator", "laptop", "plant", "sink")
ECHO = '''
async def app(scope, receive, send):
    if scope["type"] != "http":
        return
    body, more = b"", True
    while more:
        message = await receive()
        body += message.get("body", b"")
        more = message.get("more_body", False)
    await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]})
    await send({"type": "http.response.body", "body": body})
'''


def eval_like(rng: random.Random, i: int) -> dict:
    return {"target": TARGETS[i % len(TARGETS)], "candidates": [
        {"id": f"v{k}", "heading_deg": 45.0 * k, "objects": rng.sample(VOCABULARY, rng.randint(0, 4))}
        for k in range(8)]}


def novel(run: str, i: int) -> dict:
    """A request whose object texts no worker has encoded yet."""
    return {"target": TARGETS[i % len(TARGETS)], "request_id": f"{run}-{i}", "candidates": [
        {"id": f"v{k}", "objects": [f"{VOCABULARY[(i + k + j) % len(VOCABULARY)]} {run} {i} {k} {j}" for j in range(4)]}
        for k in range(8)]}


def isolated_env(**extra: str) -> dict[str, str]:
    """Processes of this benchmark talk to no Zenoh peer outside it (an `lgr up` may be running)."""
    env = {**os.environ, "LGR_ROBOT_ID": "bench", "LGR_ZENOH_LISTEN": "tcp/127.0.0.1:0",
           "LGR_ZENOH_CONNECT": f"tcp/127.0.0.1:{free_port()}", "LGR_LOG_LEVEL": "WARNING",
           "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "LGR_RANKER_TORCH_THREADS": "1"}
    env.pop("LGR_REDIS_URL", None)
    env.update(extra)
    return env


def spawn(args: list[str], env: dict[str, str]) -> subprocess.Popen:
    return subprocess.Popen(args, env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def wait_http(url: str, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"{url} did not become ready")


def inprocess() -> None:
    from lgr_common.messages import RankRequest

    from lgr_ranker import Ranker, RankerConfig

    async def run() -> float:
        ranker = Ranker.from_config(RankerConfig(cache_items=1))  # a 1-item cache: every request is computed
        await ranker.warm_up()
        rng = random.Random(0)
        requests = [RankRequest.model_validate(eval_like(rng, i)) for i in range(400)]
        for request in requests:  # warm-up: every object text encoded once
            await ranker.rank(request)
        rng = random.Random(1)
        fresh = [RankRequest.model_validate(eval_like(rng, i)) for i in range(400)]
        started = time.perf_counter()
        for request in fresh:
            await ranker.rank(request)
        elapsed = (time.perf_counter() - started) * 1000.0 / len(fresh)
        await ranker.close()
        return elapsed

    emit("ranker_inprocess_ms", asyncio.run(run()), "ms/request", requests=400, views=8)


async def burst(url: str, run: str, n: int, concurrency: int) -> tuple[float, list[float]]:
    latencies: list[float] = []
    gate = asyncio.Semaphore(concurrency)
    async with httpx.AsyncClient(base_url=url, timeout=120) as client:
        async def one(i: int) -> None:
            async with gate:
                started = time.perf_counter()
                reply = await client.post("/v1/rank", json=novel(run, i))
                reply.raise_for_status()
                latencies.append((time.perf_counter() - started) * 1000.0)

        started = time.perf_counter()
        await asyncio.gather(*(one(i) for i in range(n)))
        return n / (time.perf_counter() - started), latencies


def workers(redis_url: str, rounds: int = 3) -> None:
    """Rounds alternate 1 and 2 workers and report medians, which keeps the background load of
    a shared machine from favouring either side. The second worker is stopped (SIGTERM: it
    leaves the group) for the one-worker runs and started again for the two-worker runs; a
    merely paused worker would still be handed jobs by Redis while blocked in XREADGROUP."""
    import redis

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = isolated_env(LGR_REDIS_URL=redis_url, LGR_RANKER_JOB_TIMEOUT_S="120")
    api = spawn([PYTHON, "-m", "lgr_cli", "ranker", "api", "--host", "127.0.0.1", "--port", str(port)], env)
    procs = [spawn([PYTHON, "-m", "lgr_cli", "ranker", "worker"], env)]
    client = redis.Redis.from_url(redis_url)
    results: dict[int, list[tuple[float, list[float]]]] = {1: [], 2: []}

    def joined(count: int) -> None:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:
            try:
                if len(client.xinfo_consumers("lgr:ranker:jobs", "workers")) >= count:
                    return
            except redis.ResponseError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"{count} workers did not join")

    try:
        wait_http(f"{url}/readyz")
        joined(1)
        asyncio.run(burst(url, "warm", 8, 4))  # connections and first jobs
        for round_ in range(rounds):
            results[1].append(asyncio.run(burst(url, f"r{round_}w1", 32, 8)))
            procs.append(spawn([PYTHON, "-m", "lgr_cli", "ranker", "worker"], env))
            joined(2)
            results[2].append(asyncio.run(burst(url, f"r{round_}w2", 32, 8)))
            stop(procs.pop())
            log(f"round {round_}: {results[1][-1][0]:.2f} vs {results[2][-1][0]:.2f} requests/s")
        rates = {count: statistics.median(r for r, _ in runs) for count, runs in results.items()}
        for count in (1, 2):
            latencies = [ms for _, lat in results[count] for ms in lat]
            emit(f"ranker_workers_{count}_rps", rates[count], "requests/s",
                 peer="ranker_workers_1_rps" if count == 2 else None, peer_value=rates[1] if count == 2 else None,
                 p50_ms=round(statistics.median(latencies), 1), p99_ms=round(float(np.percentile(latencies, 99)), 1),
                 requests=32 * rounds, concurrency=8, torch_threads=1)
    finally:
        for proc in procs:
            stop(proc)
        client.close()
        stop(api)


def cache_hit() -> None:
    port, echo_port = free_port(), free_port()
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "echo_app.py").write_text(ECHO)
        echo = spawn([PYTHON, "-m", "uvicorn", "echo_app:app", "--host", "127.0.0.1", "--port", str(echo_port),
                      "--log-level", "warning", "--no-access-log", "--app-dir", folder], isolated_env())
        api = spawn([PYTHON, "-m", "lgr_cli", "ranker", "api", "--host", "127.0.0.1", "--port", str(port)],
                    isolated_env())
        try:
            wait_http(f"http://127.0.0.1:{port}/readyz")
            wait_http(f"http://127.0.0.1:{echo_port}/")
            body = eval_like(random.Random(5), 0)
            with httpx.Client(timeout=30) as client:
                client.post(f"http://127.0.0.1:{port}/v1/rank", json=body).raise_for_status()  # now cached
                assert client.post(f"http://127.0.0.1:{port}/v1/rank", json=body).json()["cached"]
                hit = median_ms(lambda: client.post(f"http://127.0.0.1:{port}/v1/rank", json=body), repeat=300, warmup=20)
                peer = median_ms(lambda: client.post(f"http://127.0.0.1:{echo_port}/", json=body), repeat=300, warmup=20)
            emit("ranker_cache_hit_ms", hit, "ms", peer="uvicorn_echo_ms", peer_value=peer)
        finally:
            stop(api)
            stop(echo)


def accuracy() -> None:
    from lgr_common.messages import RankRequest

    from lgr_ranker.backends.embedding import EmbeddingBackend
    from lgr_ranker.query import normalise
    from lgr_ranker.settings import RankerConfig

    backend = EmbeddingBackend.from_config(RankerConfig())
    data = json.loads((DATA / "room_classification.json").read_text())
    rooms = tuple(data["room_categories"])
    matrix = backend.room_matrix(rooms)

    def objects_of(case: dict) -> tuple[str, ...]:
        request = RankRequest.model_validate({"target": "x", "candidates": [{"id": "c", "objects": case["objects"]}]})
        return normalise(request, "paper").candidates[0].objects

    def sentence(objects: tuple[str, ...]) -> np.ndarray:
        if not objects:
            return backend.vector(backend.texts.nothing) @ matrix.T
        listed = ", ".join(objects[:-1]) + (" and " if len(objects) > 1 else "") + objects[-1]
        return backend.vector(f"a room with {listed}") @ matrix.T

    cases = data["cases"]
    ours = sum(rooms[int(backend.room_scores(objects_of(c), matrix).argmax())] == c["room"] for c in cases) / len(cases)
    peer = sum(rooms[int(sentence(objects_of(c)).argmax())] == c["room"] for c in cases) / len(cases)
    emit("ranker_room_accuracy", ours, "top-1", peer="one_sentence_per_view", peer_value=peer, cases=len(cases))

    targets = json.loads((DATA / "target_rooms.json").read_text())["targets"]
    by_room = {room: [c for c in cases if c["room"] == room] for room in rooms}
    hits = trials = 0
    expected_random = 0.0
    for t, (target, good) in enumerate(targets.items()):
        for trial in range(10):
            views = [by_room[room][(trial * 7 + j) % len(by_room[room])] for j, room in enumerate(rooms)]
            random.Random(t * 100 + trial).shuffle(views)
            query = normalise(RankRequest.model_validate({"target": target, "room_categories": list(rooms),
                                                          "candidates": [{"id": str(k), "objects": v["objects"]}
                                                                         for k, v in enumerate(views)]}), "paper")
            best = views[backend.rank_sync(query).order[0]]
            hits += best["room"] in good
            expected_random += sum(v["room"] in good for v in views) / len(views)
            trials += 1
    emit("ranker_target_hit_rate", hits / trials, "top-1", peer="random_ranking", peer_value=expected_random / trials,
         rankings=trials)


def main(parts: list[str]) -> None:
    """All parts, or only those named: accuracy, inprocess, cache, workers."""
    chosen = set(parts) or {"accuracy", "inprocess", "cache", "workers"}
    if "accuracy" in chosen:
        accuracy()
    if "inprocess" in chosen:
        inprocess()
    if "cache" in chosen:
        cache_hit()
    if "workers" not in chosen:
        return
    from lgr_common.redis_server import LocalRedis, RedisUnavailable

    try:
        server = LocalRedis()
    except RedisUnavailable as exc:
        log(f"bench_ranker: worker benchmark not run: {exc}")
        sys.exit(2)  # the other parts ran; `make bench` still says this one failed
    with server:
        workers(server.url)


if __name__ == "__main__":
    main(sys.argv[1:])
