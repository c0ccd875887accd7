"""`--jobs J` in `--mode inprocess`: J worker processes, one robot each, that lose no episode
(`Pool`, the executor; `run_parallel`, the pool itself).

The parent hands each worker one episode at a time over a pipe, so it always knows which episode
a worker was running when it died. A worker that dies (a native crash, the OOM killer, a
`kill -9`) is replaced and only its episode is run again; the episodes of the other workers and
those queued go on undisturbed. An episode is given up only when it has killed
`max_deaths_per_episode` workers: that one episode is recorded as an error with the crash's
description (the signal and the frame `faulthandler` names), never the ones behind it. A
worker still on one episode after `episode_timeout_s` is killed and counted as such a death (a
hang: pybullet's tiny renderer once spent over 6 minutes in one `getCameraImage`, and again on
each retry of that episode, on report-branching). Restarts have no budget of their own; the run stops early only when workers keep dying while no episode
completes (a broken installation: every worker dies however often it is restarted).

Each worker writes `faulthandler`'s traceback (every thread) to a file of its own; the parent
logs it when the worker dies. A house whose workers die of a native crash
(`NATIVE_CRASHES`) `tiny_after_crashes` times runs its remaining episodes with the tiny renderer,
and the log says so. `recycle_every` N replaces each worker after N episodes (0: never).

An episode's result does not depend on which worker ran it nor how often it was restarted:
every seed comes from the episode, never from the worker or the order.
"""

from __future__ import annotations

import asyncio
import faulthandler
import logging
import math
import multiprocessing
import os
import re
import signal
import tempfile
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path

from lgr_eval.episodes.plan import Plan
from lgr_eval.episodes.progress import Progress
from lgr_eval.episodes.runner import run_task
from lgr_eval.episodes.tasks import EpisodeRecord, EpisodeTask
from lgr_eval.executors.base import Sampled, sample_here

log = logging.getLogger(__name__)

MAX_DEATHS_PER_EPISODE = 3
TINY_AFTER_CRASHES = 2
NATIVE_CRASHES = frozenset({signal.SIGSEGV, signal.SIGBUS, signal.SIGABRT, signal.SIGILL, signal.SIGFPE})
"""Deaths that say the worker's own code crashed (a SIGKILL comes from outside)."""


@dataclass
class PoolReport:
    """What happened to the workers of one `run_parallel` (for results.json's meta)."""

    worker_deaths: int = 0
    native_crashes: int = 0
    episodes_retried: int = 0
    episodes_given_up: int = 0
    episodes_timed_out: int = 0
    workers_recycled: int = 0
    tiny_renderer_houses: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return dict(self.__dict__)


class Pool:
    """The executor of `--mode inprocess --jobs J` (J > 1): episodes sampled here, run by
    `run_parallel`."""

    async def sample(self, plan: Plan) -> Sampled:
        from lgr_eval.backends.inprocess import sample_inprocess

        return await sample_here(plan, sample_inprocess, inline=False)

    async def run(self, plan: Plan, tasks: list[EpisodeTask], progress: Progress) -> dict:
        report = PoolReport()
        for record in run_parallel(tasks, plan.jobs, recycle_every=plan.recycle_every, report=report,
                                   episode_timeout_s=plan.episode_timeout_s):
            progress.update(record)
        return {"workers": report.to_json()}

    async def aclose(self) -> None:
        pass


# -- the worker process -------------------------------------------------------------------------
def _exit_with_parent(parent: int, every_s: float = 1.0) -> None:
    """End this worker as soon as the process that spawned it is gone (a killed `lgr eval`): a
    worker in the middle of an episode would otherwise run it to its end (or forever, on a
    hang) with nobody to read the result."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(every_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _worker_main(conn: Connection, robot_id: str, crash_path: str, parent: int) -> None:
    """Run the episodes the parent sends, `(task, renderer)` at a time, until it sends None."""
    _exit_with_parent(parent)
    with open(crash_path, "w") as crash:
        faulthandler.enable(crash, all_threads=True)
        from lgr_common.logs import setup_logging

        from lgr_eval.backends.inprocess import InProcessStack, StackRobot
        from lgr_eval.results.pictures import draw_episode

        setup_logging("eval", "WARNING")
        robot: StackRobot | None = None
        loop = asyncio.new_event_loop()
        while (message := conn.recv()) is not None:
            task, renderer = message
            if robot is None or robot.renderer_choice != renderer:
                if robot is not None:
                    loop.run_until_complete(robot.aclose())
                robot = InProcessStack(renderer=renderer).robot(robot_id)
            try:
                record = loop.run_until_complete(run_task(robot, task, draw_episode))
            except Exception as exc:  # a bug in one episode is that episode's error, not the worker's end
                log.exception("episode %s failed", task.episode_id)
                record = EpisodeRecord.failed(task, f"{type(exc).__name__}: {exc}")
            conn.send(record)
        if robot is not None:
            loop.run_until_complete(robot.aclose())


class _Worker:
    def __init__(self, context, robot_id: str, crash_path: Path) -> None:
        self.robot_id, self.crash_path = robot_id, crash_path
        self.conn, child = context.Pipe()
        self.process = context.Process(target=_worker_main, args=(child, robot_id, str(crash_path), os.getpid()),
                                       daemon=True,
                                       name=f"lgr-eval-{robot_id}")
        self.process.start()
        child.close()
        self.task: int | None = None
        """Index of the episode it runs; None when idle."""
        self.done = 0
        self.started = 0.0
        """When it was sent its episode (time.monotonic)."""
        self.timed_out = False

    def send(self, index: int, task: EpisodeTask, renderer: str | None) -> None:
        self.task, self.started = index, time.monotonic()
        self.conn.send((task, renderer))

    def kill_if_late(self, timeout_s: float, now: float) -> bool:
        """Kill it when its episode has run longer than `timeout_s`; True when it did."""
        if self.task is None or now - self.started < timeout_s or not self.process.is_alive():
            return False
        self.timed_out = True
        self.process.kill()
        self.process.join()
        return True

    def stop(self) -> None:
        """Ask an idle worker to finish, then make sure it has."""
        try:
            self.conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self.process.join(30)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()

    def death(self) -> str:
        """How it died: the signal or exit code, and the innermost frame of faulthandler's dump."""
        self.process.join()
        code = self.process.exitcode
        how = f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exited with code {code}"
        if self.timed_out:
            how = f"ran past the episode timeout and was {how}"
        frame = _crash_frame(self.crash_path)
        return f"worker {self.robot_id} (pid {self.process.pid}) {how}" + (f" in {frame}" if frame else "")

    @property
    def signal(self) -> int | None:
        code = self.process.exitcode
        return -code if code is not None and code < 0 else None


def _crash_frame(path: Path) -> str | None:
    """`File "…/world.py", line 211 in render` -> `world.py:211 render` for the current thread."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return None
    current = text.split("Current thread", 1)[-1] if "Current thread" in text else text
    match = re.search(r'File "([^"]+)", line (\d+) in (\S+)', current)
    return f"{Path(match[1]).name}:{match[2]} {match[3]}" if match else None


# -- the parent ---------------------------------------------------------------------------------
def run_parallel(tasks: list[EpisodeTask], jobs: int, robot_prefix: str = "eval", *,
                 max_deaths_per_episode: int = MAX_DEATHS_PER_EPISODE, tiny_after_crashes: int = TINY_AFTER_CRASHES,
                 recycle_every: int = 0, report: PoolReport | None = None, episode_timeout_s: float = math.inf,
                 on_dispatch: Callable[[EpisodeTask, int], None] | None = None) -> Iterator[EpisodeRecord]:
    """Run tasks on `jobs` spawned worker processes, yielding records as they finish (in
    completion order); every task yields exactly one record. `on_dispatch(task, pid)` is called
    when a task is handed to a worker (for progress or fault-injection tests); a worker on one
    task for longer than `episode_timeout_s` is killed (a death of that task's)."""
    report = report if report is not None else PoolReport()
    context = multiprocessing.get_context("spawn")
    queue = deque(range(len(tasks)))
    deaths: Counter[int] = Counter()
    crashes: Counter[str] = Counter()  # native crashes per house
    tiny: set[str] = set()
    barren = 0  # deaths since an episode last completed
    ids = iter(range(1 << 30))
    with tempfile.TemporaryDirectory(prefix="lgr-eval-crash-") as crash_dir:
        def spawn() -> _Worker:
            n = next(ids)
            return _Worker(context, f"{robot_prefix}{n}", Path(crash_dir) / f"worker{n}.txt")

        workers = [spawn() for _ in range(min(jobs, len(tasks)))]
        try:
            while queue or any(w.task is not None for w in workers):
                for i, worker in enumerate(workers):
                    if worker.task is None and queue:
                        if not worker.process.is_alive():  # died idle (between episodes): no blame
                            worker.stop()
                            worker = workers[i] = spawn()
                        index = queue.popleft()
                        task = tasks[index]
                        worker.send(index, task, "tiny" if task.spec.house_id in tiny else None)
                        if on_dispatch is not None:
                            on_dispatch(task, worker.process.pid)
                busy = [w for w in workers if w.task is not None]
                deadline = min((w.started for w in busy), default=math.inf) + episode_timeout_s
                timeout = None if math.isinf(deadline) else max(0.0, deadline - time.monotonic())
                ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
                now = time.monotonic()
                for worker in busy:
                    if worker.conn not in ready and worker.kill_if_late(episode_timeout_s, now):
                        report.episodes_timed_out += 1
                        ready.add(worker.process.sentinel)
                for i, worker in enumerate(workers):
                    if worker.task is None or not (worker.conn in ready or worker.process.sentinel in ready):
                        continue
                    record = _receive(worker)
                    if record is not None:
                        index, worker.task = worker.task, None
                        worker.done += 1
                        barren = 0
                        yield record
                        if recycle_every and worker.done >= recycle_every and queue:
                            worker.stop()
                            workers[i] = spawn()
                            report.workers_recycled += 1
                        continue
                    # The worker died running tasks[worker.task].
                    index, worker.task = worker.task, None
                    task = tasks[index]
                    description = worker.death()
                    report.worker_deaths += 1
                    barren += 1
                    deaths[index] += 1
                    dump = worker.crash_path.read_text(errors="replace").strip() if worker.crash_path.exists() else ""
                    log.warning("%s while running episode %s (%s), death %d of %d for this episode%s", description,
                                task.episode_id, task.spec.house_id, deaths[index], max_deaths_per_episode,
                                f"\n{dump}" if dump else "")
                    if worker.signal in NATIVE_CRASHES:
                        report.native_crashes += 1
                        crashes[task.spec.house_id] += 1
                        if crashes[task.spec.house_id] >= tiny_after_crashes and task.spec.house_id not in tiny:
                            tiny.add(task.spec.house_id)
                            report.tiny_renderer_houses.append(task.spec.house_id)
                            log.warning("house %s: workers crashed %d times in it; its remaining episodes render "
                                        "with the tiny renderer", task.spec.house_id, crashes[task.spec.house_id])
                    if deaths[index] >= max_deaths_per_episode:
                        report.episodes_given_up += 1
                        yield EpisodeRecord.failed(task, f"the worker running this episode died {deaths[index]} "
                                                         f"times; last: {description}")
                    else:
                        report.episodes_retried += 1
                        queue.appendleft(index)
                    worker.conn.close()
                    workers[i] = spawn()
                if barren > max_deaths_per_episode * max(jobs, 1):
                    log.error("%d worker deaths in a row without a completed episode: giving up the %d episodes "
                              "left", barren, len(queue) + sum(w.task is not None for w in workers))
                    break
        finally:
            for worker in workers:
                if worker.task is not None or not worker.process.is_alive():
                    worker.process.kill()
                worker.stop()
        left = list(queue) + [w.task for w in workers if w.task is not None]
        for index in left:
            report.episodes_given_up += 1
            yield EpisodeRecord.failed(tasks[index], f"worker processes died {barren} times in a row without "
                                                     f"completing an episode")


def _receive(worker: _Worker) -> EpisodeRecord | None:
    """The record the worker sent, or None when it died without sending one."""
    try:
        if worker.conn.poll():
            return worker.conn.recv()
    except (EOFError, OSError):
        return None
    return None
