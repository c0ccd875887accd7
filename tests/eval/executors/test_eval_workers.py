"""`--jobs J` worker processes lose no episode: workers killed at random moments (SIGKILL from
outside, SIGSEGV) are replaced, their episodes run again, and every episode ends with the metrics
of an undisturbed run; an episode that kills every worker it runs on is recorded alone as an
error after `max_deaths_per_episode` deaths, never the episodes queued behind it."""

from __future__ import annotations

import os
import random
import signal
import threading

import pytest

from lgr_eval.backends.inprocess import sample_inprocess
from lgr_eval.commands.eval import parse_args, plan
from lgr_eval.episodes.plan import house_ref, make_tasks
from lgr_eval.backends.inprocess import InProcessStack
from lgr_eval.episodes.runner import run_task
from lgr_eval.episodes.tasks import EpisodeRecord
from lgr_eval.executors.pool import PoolReport, run_parallel

from tests.conftest import HOUSES, free_port

pytestmark = pytest.mark.slow
HOUSE = HOUSES / "procthor_kitchen_living_mq8.json"
EPISODES = 12  # x 2 policies: 24 episodes


@pytest.fixture(scope="module", autouse=True)
def fast_workers():
    """Small tiny-renderer views, and a ranker that is not there (an OpenAI-style backend on a
    closed port, no retries: every viewpoint scores neutrally, the documented fallback) so a
    worker starts without loading a language model: the workers and their deaths are what this
    tests. Spawned workers read the same settings from the environment."""
    values = {"LGR_SIM_RENDERER": "tiny", "LGR_SIM_WIDTH": "64", "LGR_SIM_HEIGHT": "48", "LGR_SIM_VIEWS": "4",
              "LGR_RANKER_BACKEND": "openai", "LGR_RANKER_BASE_URL": f"http://127.0.0.1:{free_port()}",
              "LGR_RANKER_API_KEY": "none", "LGR_RANKER_RETRIES": "0"}
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    yield
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


@pytest.fixture(scope="module")
def tasks(fast_workers, tmp_path_factory):
    import asyncio

    args = parse_args(["--house", str(HOUSE), "--episodes", str(EPISODES), "--policies", "nearest,random",
                       "--seed", "5", "--max-viewpoints", "4", "--pictures", "0",
                       "--out", str(tmp_path_factory.mktemp("eval"))])
    return make_tasks(plan(args), asyncio.run(sample_inprocess([house_ref(HOUSE, inline=False)], EPISODES, 5)))


def metrics(records: list[EpisodeRecord]) -> dict[tuple[str, str], dict]:
    out = {}
    for record in records:
        values = record.to_json()
        values.pop("wall_s")
        out[(record.episode, record.policy)] = values
    return out


@pytest.fixture(scope="module")
def undisturbed(tasks) -> dict[tuple[str, str], dict]:
    """The same episodes one after the other in this process (`lgr eval --jobs 1`)."""
    import asyncio

    async def run_all() -> list[EpisodeRecord]:
        robot = InProcessStack().robot("eval0")
        try:
            return [await run_task(robot, task) for task in tasks]
        finally:
            await robot.aclose()

    records = asyncio.run(run_all())
    assert not any(r.error for r in records)
    return metrics(records)


class Killer:
    """Kills the worker of a dispatched episode after a random delay, with SIGKILL or SIGSEGV."""

    def __init__(self, seed: int, chance: float, most: int) -> None:
        self.rng, self.chance, self.most = random.Random(seed), chance, most
        self.sent = 0
        self.timers: list[threading.Timer] = []

    def __call__(self, task, pid: int) -> None:
        if self.sent >= self.most or (self.sent > 0 and self.rng.random() > self.chance):
            return
        self.sent += 1
        sig = self.rng.choice([signal.SIGKILL, signal.SIGSEGV])
        timer = threading.Timer(self.rng.uniform(0.0, 2.0), self._kill, (pid, sig))
        timer.start()
        self.timers.append(timer)

    @staticmethod
    def _kill(pid: int, sig: signal.Signals) -> None:
        try:
            os.kill(pid, sig)
        except ProcessLookupError:  # it had finished and gone
            pass


def test_workers_killed_at_random_moments_lose_no_episode(tasks, undisturbed) -> None:
    """One disturbed run (worker start-up dominates the time): random SIGKILL/SIGSEGV, an episode
    that kills every worker it runs on, and workers recycled every 4 episodes (at most 5 deaths
    leave at most 7 worker lives for 23 completed episodes, so one life reaches 4 whatever the
    timing: the recycle is certain, not a matter of the machine's load)."""
    poison = tasks[5]
    killer, report = Killer(seed=22, chance=0.25, most=2), PoolReport()

    def dispatch(task, pid: int) -> None:
        if task == poison:
            os.kill(pid, signal.SIGSEGV)
        else:
            killer(task, pid)

    records = list(run_parallel(tasks, 2, report=report, on_dispatch=dispatch, max_deaths_per_episode=3,
                                recycle_every=4))
    for timer in killer.timers:
        timer.join()
    assert len(records) == len(tasks)
    failed = [r for r in records if r.error]
    key = (poison.spec.episode_id, poison.policy)
    assert [(r.episode, r.policy) for r in failed] == [key]
    assert "died 3 times" in failed[0].error and "SIGSEGV" in failed[0].error
    assert killer.sent >= 1 and 3 <= report.worker_deaths <= 3 + killer.sent
    assert report.native_crashes >= 3 and report.tiny_renderer_houses == [HOUSE.stem]  # already tiny here
    assert report.episodes_given_up == 1 and report.workers_recycled >= 1
    assert {k: v for k, v in metrics(records).items() if k != key} == {k: v for k, v in undisturbed.items() if k != key}


def test_a_hung_worker_is_killed_at_the_episode_timeout_and_its_episode_run_again(tasks, undisturbed) -> None:
    """A worker stopped on an episode (SIGSTOP: a hang, as pybullet's tiny renderer once hung in
    one `getCameraImage` for over 6 minutes) is killed once the episode outlives the timeout;
    the episode then runs again on a new worker with an undisturbed run's metrics."""
    few = tasks[:4]
    hung, stopped = few[1], []

    def dispatch(task, pid: int) -> None:
        if task == hung and not stopped:
            stopped.append(pid)
            os.kill(pid, signal.SIGSTOP)

    report = PoolReport()
    records = list(run_parallel(few, 2, report=report, on_dispatch=dispatch, episode_timeout_s=45.0))
    assert len(records) == len(few) and not any(r.error for r in records)
    assert report.episodes_timed_out == 1 and report.worker_deaths == 1 and report.episodes_retried == 1
    assert metrics(records) == {k: v for k, v in undisturbed.items() if k in metrics(records)}


def test_a_worker_ends_when_the_process_that_spawned_it_is_killed() -> None:
    """A killed `lgr eval` leaves no worker running its episode for nobody (`_exit_with_parent`)."""
    import subprocess
    import sys
    import time

    child = ("import os, time\nfrom lgr_eval.executors.pool import _exit_with_parent\n"
             "_exit_with_parent(os.getppid(), 0.1)\nprint('ready', flush=True)\ntime.sleep(120)\n")
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time\n"
                               f"p = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=subprocess.PIPE, text=True)\n"
                               "p.stdout.readline()\nprint(p.pid, flush=True)\ntime.sleep(120)\n"],
                              stdout=subprocess.PIPE, text=True)
    worker = int(parent.stdout.readline())

    def running(pid: int) -> bool:
        try:
            with open(f"/proc/{pid}/stat") as stat:
                return stat.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has ended
        except FileNotFoundError:
            return False

    assert running(worker)
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 20
    while running(worker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not running(worker)
