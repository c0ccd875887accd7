"""`lgr eval --executor ray [--ray-address ADDR]`: the episodes of `--mode inprocess` as Ray tasks,
for runs of thousands of houses on a cluster (`pip install 'lgr-eval[ray]'`; imported only then).

- **A batch of episodes of one house per task** (`--ray-batch N`; auto: one episode per task in
  a small run, whole houses when there are many, so a worker loads a house once for all its
  episodes), running the same in-process stack as `--executor local` (`InProcessStack` and
  `run_task`, one robot per Ray worker process, kept for the next task), so the metrics are
  those of a local run for the same seed: every seed comes from the episode, never from the
  worker, the node, the batch or the order.
- **Houses go through the object store**: the driver reads each house JSON once and `ray.put`s
  it; a task carries the reference, so a node fetches a house once (then every worker on it
  maps the node's copy) and a worker keeps the last houses it parsed. Nodes need no shared disk.
- **Episode sampling and `--houses-from` checks run on the cluster too** (one task per house),
  with the driver gathering the episode specs in house order (the same specs as the local
  sampler: it is seeded by the house and `--seed`).
- **The driver writes the journal** (`episodes.jsonl`) as results arrive, so `--resume` works as
  with the local pool, and draws the progress bar with the running SPL. Pictures are drawn by
  the worker and sent back as PNG bytes, written by the driver.
- **Failures**: a task whose worker process or node dies is retried by Ray
  (`--ray-retries`, default 3). A batch that keeps dying is split: its episodes run again one
  per task, so only an episode that keeps dying alone is recorded as an error (`stop_reason:
  error`, Ray's message), never its batch mates, and the run goes on. A task with no result
  `--ray-task-timeout` seconds per episode after it was submitted is cancelled (its worker
  killed) and split or recorded the same way, so a wedged task or a cluster that lost every node
  never hangs the run. An exception inside an episode is its error, as in the local pool (not
  retried).
- **Backpressure**: at most twice the cluster's CPUs tasks are in flight (re-read every 30 s, so
  nodes that join are used), so 10,000 houses × N episodes never sit in the driver as futures.
- **Settings**: the driver's `LGR_*` variables (and the Hugging Face offline switches) are sent
  to every worker through the job's `runtime_env`, so a node's own environment cannot change a
  result. Every node needs the same installation (`make venv`, or the service images).

Without `--ray-address` (and no `RAY_ADDRESS`), a private Ray instance is started on this
machine with `--jobs` CPUs and stopped at the end.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import os
import socket
import tempfile
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import ray
from ray.exceptions import RayError

from lgr_common.errors import LgrError
from lgr_common.messages import EpisodeSpec, HouseRef

from lgr_eval.episodes.plan import Plan, RayOptions, episodes_query, house_ref
from lgr_eval.episodes.progress import Progress
from lgr_eval.episodes.runner import run_task
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask
from lgr_eval.executors.base import Sampled

log = logging.getLogger(__name__)

RETRIES = 3
TASK_TIMEOUT_S = 1800.0
IN_FLIGHT_PER_CPU = 2
RESOURCES_EVERY_S = 30.0
WORKER_HOUSES = 8
"""Houses a worker process keeps deserialised (the simulator keeps their parse besides)."""
SHIPPED_ENV = ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE", "HF_HOME")


@dataclass
class RayReport:
    """What the cluster did (for results.json's meta)."""

    address: str | None = None
    nodes: int = 0
    cpus: float = 0.0
    houses_shipped: int = 0
    batch: int = 1
    """Episodes per Ray task (`--ray-batch`)."""
    batches_split: int = 0
    episodes_given_up: int = 0
    episodes_timed_out: int = 0

    def to_json(self) -> dict:
        return dict(self.__dict__)


def worker_env() -> dict[str, str]:
    """The driver's variables every worker gets: all `LGR_*` (the cores' settings, the profile)."""
    return {k: v for k, v in os.environ.items() if k.startswith("LGR_") or k in SHIPPED_ENV}


def connect(address: str | None, cpus: int) -> RayReport:
    """Join the cluster at `address` (or RAY_ADDRESS), else start a private one with `cpus` CPUs."""
    options = dict(runtime_env={"env_vars": worker_env()}, logging_level=logging.WARNING,
                   log_to_driver=True, configure_logging=True)
    where = address or os.environ.get("RAY_ADDRESS")
    if where is not None:
        _listening(where)
    try:
        if where is None:
            # "local": a new instance, even where `ray start` left a cluster (or its address file) here.
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, **options)
        else:
            ray.init(address=where, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise LgrError(f"cannot {'join the Ray cluster at ' + where if where else 'start Ray'}: "
                       f"{_brief(exc)}") from exc
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return RayReport(address=where, nodes=len(nodes),
                     cpus=float(ray.cluster_resources().get("CPU", 0.0)))


def _listening(address: str, timeout_s: float = 10.0) -> None:
    """Ray waits for a GCS that is not there without end: refuse at once an address HOST:PORT
    where nothing listens (other forms, `auto` or `ray://…`, go to Ray as they are)."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "/" in host:
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise LgrError(f"no Ray cluster at {address}: {exc.strerror or exc} (start one with "
                       f"`ray start --head --port {port}`)") from None


# -- on the workers -----------------------------------------------------------------------------
class _Worker:
    """What one Ray worker process keeps between tasks: its robot, a sampler, recent houses."""

    robot = None
    sampler = None
    loop: asyncio.AbstractEventLoop | None = None
    houses: OrderedDict[str, dict] = OrderedDict()

    @classmethod
    def house(cls, box: list) -> dict:
        """The house JSON behind `box[0]` (an ObjectRef, not resolved by Ray so that a worker
        that has it already skips the fetch)."""
        key = box[0].hex()
        if key not in cls.houses:
            cls.houses[key] = ray.get(box[0])
            while len(cls.houses) > WORKER_HOUSES:
                cls.houses.popitem(last=False)
        cls.houses.move_to_end(key)
        return cls.houses[key]

    @classmethod
    def start(cls) -> None:
        if cls.loop is None:
            from lgr_common.logs import setup_logging

            setup_logging("eval", "WARNING")
            cls.loop = asyncio.new_event_loop()


@ray.remote(num_cpus=1)
def _prepare(house_id: str, file: str, box: list, count: int, seed: int, check: bool,
             targets: tuple[str, ...] | None = None, min_geodesic_m: float = 3.0) -> tuple:
    """`(episodes, None)`, or `(None, problem)` for a house that fails the check, or
    `(None, ErrorInfo)` when sampling fails."""
    _Worker.start()
    data = _Worker.house(box)
    if check:
        from lgr_eval.episodes.houses import house_problem

        problem = house_problem(data, house_id, file)
        if problem is not None:
            return None, problem
    if _Worker.sampler is None:
        from lgr_simulator.settings import SimulatorSettings
        from lgr_simulator.simulator import Simulator

        _Worker.sampler = Simulator("sampler", SimulatorSettings.load().config())
    result = _Worker.sampler.episodes(episodes_query(HouseRef(house_id=house_id, house=data), count, seed, targets,
                                                     min_geodesic_m))
    if result.error is not None:
        return None, result.error
    return result.episodes, None


@ray.remote(num_cpus=1)
def _episodes(batch: list[EpisodeTask], box: list) -> list[tuple[EpisodeRecord, bytes | None]]:
    """Episodes of one house, one after the other on this worker's robot: per episode the record
    and the picture's PNG bytes (if drawn)."""
    from lgr_eval.backends.inprocess import InProcessStack

    _Worker.start()
    if _Worker.robot is None:
        _Worker.robot = InProcessStack().robot(f"ray{os.getpid()}")
    house = _Worker.house(box)
    return [_episode(dataclasses.replace(task, house=HouseRef(house_id=task.house.house_id, house=house)))
            for task in batch]


def _episode(task: EpisodeTask) -> tuple[EpisodeRecord, bytes | None]:
    """One episode as the local pool's worker runs it; its picture drawn into a file of its own."""
    from lgr_eval.results.pictures import draw_episode

    with tempfile.TemporaryDirectory(prefix="lgr-eval-ray-") as tmp:
        picture = Path(tmp) / "picture.png"
        if task.picture is not None:
            task = dataclasses.replace(task, picture=str(picture))
        try:
            record = _Worker.loop.run_until_complete(run_task(_Worker.robot, task, draw_episode))
        except Exception as exc:  # a bug in one episode is that episode's error, as in the local pool
            log.exception("episode %s failed", task.episode_id)
            record = EpisodeRecord.failed(task, f"{type(exc).__name__}: {exc}")
        return record, picture.read_bytes() if picture.is_file() else None


# -- the driver ---------------------------------------------------------------------------------
def ship_houses(paths: list[Path], report: RayReport) -> dict[str, ray.ObjectRef]:
    """Each house JSON read once here and put in the object store: house id -> reference."""
    from lgr_simulator.house import read_house_json

    refs = {}
    for path in paths:
        refs[path.stem] = ray.put(read_house_json(path))
        report.houses_shipped += 1
    return refs


def sample(paths: list[Path], refs: dict[str, ray.ObjectRef], count: int, seed: int, checked: set[Path],
           retries: int = RETRIES, targets: tuple[str, ...] | None = None,
           min_geodesic_m: float = 3.0) -> tuple[dict[str, list[EpisodeSpec]], list[dict]]:
    """The episodes of every house (in `paths` order) and the houses skipped: those of `checked`
    that fail `lgr house check` or cannot be sampled. A house not in `checked` whose sampling
    fails stops the run, as with the local sampler."""
    futures = [_prepare.options(max_retries=retries, name=f"lgr-sample {p.stem}").remote(
        p.stem, str(p), [refs[p.stem]], count, seed, p in checked, targets, min_geodesic_m) for p in paths]
    episodes, skipped = {}, []
    for path, future in zip(paths, futures):
        try:
            specs, problem = ray.get(future)
        except RayError as exc:
            specs, problem = None, f"sampling on the cluster failed: {_brief(exc)}"
        if specs is not None:
            episodes[path.stem] = specs
            continue
        if path not in checked:
            raise LgrError(f"house {path}: {problem if isinstance(problem, str) else problem.message}")
        why = problem if isinstance(problem, str) else f"episode sampling: {problem.message}"
        log.warning("skipping house %s: %s", path, why)
        skipped.append({"house": str(path), "problem": why})
    return episodes, skipped


Batch = list[EpisodeTask]
"""Episodes of one house run by one Ray task, one after the other (one house load for all)."""


def batches(tasks: list[EpisodeTask], size: int) -> list[Batch]:
    """The tasks in batches of at most `size`, each of one house, in the order of their first
    task (so an episode-major task list stays episode-major, batch by batch)."""
    out: list[Batch] = []
    open_: dict[str, Batch] = {}
    for task in tasks:
        batch = open_.get(task.spec.house_id)
        if batch is None or len(batch) >= size:
            batch = open_[task.spec.house_id] = []
            out.append(batch)
        batch.append(task)
    return out


def batch_size(tasks: list[EpisodeTask], cpus: float) -> int:
    """`--ray-batch 0` (auto): as many episodes of a house per task as leaves at least 4 tasks per
    CPU, at most all of a house's (1 for a small run; whole houses for 10,000 of them)."""
    per_house = max(Counter(t.spec.house_id for t in tasks).values(), default=1)
    return max(1, min(per_house, len(tasks) // max(1, 4 * int(cpus))))


def run_tasks(units: list[Batch], submit: Callable[[Batch], ray.ObjectRef], report: RayReport,
              task_timeout_s: float = TASK_TIMEOUT_S, poll_s: float = 1.0) -> Iterator[EpisodeRecord]:
    """Submit the batches (at most twice the cluster's CPUs in flight) and yield one record per
    episode, in completion order; `submit(batch)` returns the reference of its list of
    `(record, picture bytes)`. A batch of several episodes that Ray gives up on, or that times
    out, is split: each of its episodes runs again alone, so only the one that keeps killing its
    worker is recorded as an error."""
    queue = deque(units)
    flight: dict[ray.ObjectRef, tuple[Batch, float]] = {}
    window, checked = _window(), time.monotonic()
    while queue or flight:
        if time.monotonic() - checked > RESOURCES_EVERY_S:
            window, checked = _window(), time.monotonic()
        while queue and len(flight) < window:
            batch = queue.popleft()
            flight[submit(batch)] = (batch, time.monotonic())
        ready, _ = ray.wait(list(flight), num_returns=1, timeout=poll_s)
        if ready and len(flight) > 1:  # and every other one already done
            ready, _ = ray.wait(list(flight), num_returns=len(flight), timeout=0)
        for ref in ready:
            batch, _ = flight.pop(ref)
            try:
                results = ray.get(ref)
            except RayError as exc:
                if len(batch) > 1:
                    report.batches_split += 1
                    log.warning("batch %s given up by Ray (%s): its %d episodes run again one by one",
                                task_name(batch), _brief(exc), len(batch))
                    queue.extendleft([task] for task in reversed(batch))
                    continue
                report.episodes_given_up += 1
                log.warning("episode %s given up by Ray: %s", batch[0].episode_id, _brief(exc))
                results = [(EpisodeRecord.failed(batch[0], f"Ray gave up on this episode: {_brief(exc)}"), None)]
            for task, (record, picture) in zip(batch, results):
                if picture is not None and task.picture is not None:
                    Path(task.picture).parent.mkdir(parents=True, exist_ok=True)
                    Path(task.picture).write_bytes(picture)
                yield record
        now = time.monotonic()
        for ref, (batch, submitted) in list(flight.items()):
            limit = task_timeout_s * len(batch)
            if now - submitted <= limit:
                continue
            del flight[ref]
            ray.cancel(ref, force=True)
            log.warning("%s: no result %.0f s after it was submitted; cancelled", task_name(batch), now - submitted)
            if len(batch) > 1:
                report.batches_split += 1
                queue.extendleft([task] for task in reversed(batch))
                continue
            report.episodes_timed_out += 1
            yield EpisodeRecord.failed(batch[0], f"no result from the cluster within {limit:g} s (cancelled)")


def submitter(refs: dict[str, ray.ObjectRef], retries: int = RETRIES) -> Callable[[Batch], ray.ObjectRef]:
    """`submit(batch)` for `run_tasks`: the batch as a named task with its house's reference."""
    def submit(batch: Batch) -> ray.ObjectRef:
        return _episodes.options(max_retries=retries, name=task_name(batch)).remote(
            batch, [refs[batch[0].spec.house_id]])
    return submit


def task_name(batch: Batch) -> str:
    """The Ray task's name, which is its worker's process title while it runs (`ray::lgr-episode
    ID [+N]` in `ps`, `top`, Ray's state API): the first episode and how many more follow."""
    more = f" +{len(batch) - 1}" if len(batch) > 1 else ""
    return f"lgr-episode {batch[0].episode_id}{more}"


def _window() -> int:
    return max(1, int(IN_FLIGHT_PER_CPU * ray.cluster_resources().get("CPU", 1.0)))


def _brief(exc: BaseException) -> str:
    """Ray's error, first line only (its messages carry pages of advice)."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".strip()


class RayCluster:
    """The executor of `--executor ray`: joins (or starts) the cluster when it samples, leaves it
    on `aclose`."""

    def __init__(self, options: RayOptions) -> None:
        self.options = options
        self.report: RayReport | None = None
        self.refs: dict[str, ray.ObjectRef] = {}

    async def sample(self, plan: Plan) -> Sampled:
        """Ship the houses, then sample every house's episodes on the cluster."""
        self.report = connect(self.options.address, plan.jobs)
        self.refs = ship_houses(list(plan.houses), self.report)
        specs, skipped = sample(list(plan.houses), self.refs, plan.episodes, plan.seed, set(plan.checked_houses),
                                self.options.retries, plan.targets, plan.min_geodesic_m)
        houses = [p for p in plan.houses if p.stem in specs]
        return Sampled(houses, {p.stem: (house_ref(p, inline=False), specs[p.stem]) for p in houses}, skipped)

    async def run(self, plan: Plan, tasks: list[EpisodeTask], progress: Progress) -> dict:
        report = self.report
        assert report is not None, "sample first"
        report.batch = self.options.batch or batch_size(tasks, report.cpus)
        for record in run_tasks(batches(tasks, report.batch), submitter(self.refs, self.options.retries), report,
                                self.options.task_timeout_s):
            progress.update(record)
        return {"ray": report.to_json()}

    async def aclose(self) -> None:
        if self.report is not None:
            ray.shutdown()
