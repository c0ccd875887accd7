"""`lgr eval --executor ray` against the local pool (`--jobs 2`), the same episodes in the same run:
Ray's overhead on this machine (goal <= 1.2x the local pool's time per episode).

2 houses x 3 episodes x 2 policies (`random,lgr-fused`, the default embedding ranker), the tiny
renderer without meshes; each executor runs them on 2 worker processes (Ray: a private instance
with 2 CPUs, started by this benchmark, one episode per task: its worst case). Two numbers per
executor:

- steady: seconds per episode between the completions of the first two episodes and of the last
  (worker start-up, which a 10,000-house run pays once per worker, left out);
- whole: the whole run, start-up included (Ray's own start, shipping the houses, sampling).

The episodes are sampled here once and given to both (Ray samples on its workers in `lgr eval`;
the bench measures the episode tasks). The metrics of both runs are compared: they must be equal.
"""

from __future__ import annotations

import asyncio
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("LGR_SIM_MESHES", "false")
os.environ.setdefault("LGR_SIM_RENDERER", "tiny")

from benchmarks.common import emit, log  # noqa: E402
from lgr_eval.backends.inprocess import sample_inprocess  # noqa: E402
from lgr_eval.commands.eval import parse_args, plan  # noqa: E402
from lgr_eval.episodes.plan import house_ref, make_tasks  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
HOUSES = [REPO / "data" / "houses" / f"{name}.json" for name in ("procthor_4room_mq1", "procthor_kitchen_living_mq8")]
EPISODES, POLICIES, JOBS = 3, "random,lgr-fused", 2


def timed(records) -> tuple[dict, list[float]]:
    """The records by (episode, policy) and the time of each completion."""
    out, times = {}, []
    for record in records:
        times.append(time.perf_counter())
        out[(record.episode, record.policy)] = {k: v for k, v in record.to_json().items() if k != "wall_s"}
    return out, times


def local(tasks) -> tuple[dict, list[float], float]:
    from lgr_eval.executors.pool import run_parallel

    started = time.perf_counter()
    records, times = timed(run_parallel(tasks, JOBS))
    return records, times, started


def on_ray(tasks) -> tuple[dict, list[float], float, dict]:
    import ray

    from lgr_eval.executors import ray_cluster as ray_executor

    started = time.perf_counter()
    report = ray_executor.connect(None, JOBS)
    try:
        refs = ray_executor.ship_houses(HOUSES, report)
        records, times = timed(ray_executor.run_tasks(ray_executor.batches(tasks, 1), ray_executor.submitter(refs),
                                                      report))
    finally:
        ray.shutdown()
    return records, times, started, report.to_json()


def steady_s(times: list[float]) -> float:
    return (times[-1] - times[JOBS - 1]) / (len(times) - JOBS)


def main() -> None:
    args = parse_args([*(a for h in HOUSES for a in ("--house", str(h))), "--episodes", str(EPISODES),
                       "--policies", POLICIES, "--seed", "1", "--pictures", "0", "--out", "/tmp/lgr-bench-ray"])
    episodes = asyncio.run(sample_inprocess([house_ref(h, inline=False) for h in HOUSES], EPISODES, 1))
    tasks = make_tasks(plan(args), episodes)
    log(f"local pool, --jobs {JOBS}: {len(tasks)} episodes ...")
    local_records, local_times, local_start = local(tasks)
    log(f"ray, {JOBS} CPUs: {len(tasks)} episodes ...")
    ray_records, ray_times, ray_start, report = on_ray(tasks)
    if ray_records != local_records:
        raise RuntimeError("the Ray run's metrics differ from the local pool's")
    local_steady, ray_steady = steady_s(local_times), steady_s(ray_times)
    local_whole, ray_whole = local_times[-1] - local_start, ray_times[-1] - ray_start
    emit("eval_ray_steady_s_per_episode", ray_steady, "s", f"local pool --jobs {JOBS}", local_steady,
         episodes=len(tasks), ray_episodes_per_minute=round(60 / ray_steady, 2),
         local_episodes_per_minute=round(60 / local_steady, 2), goal_ratio_max=1.2)
    emit("eval_ray_whole_run_s", ray_whole, "s", f"local pool --jobs {JOBS}", local_whole, episodes=len(tasks),
         ray_episodes_per_minute=round(len(tasks) / ray_whole * 60, 2),
         local_episodes_per_minute=round(len(tasks) / local_whole * 60, 2), nodes=report["nodes"])


if __name__ == "__main__":
    main()
