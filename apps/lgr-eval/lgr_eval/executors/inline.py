"""Episodes in this process's event loop, on one or more robots (`Backend`s) that each take the
next task when they are free: `--mode inprocess --jobs 1` (one robot of an in-process stack) and
`--mode services` (`--jobs J` robots of the running services, `eval0` … `eval{J-1}`)."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable

from lgr_common.errors import LgrError
from lgr_common.messages import HouseRef

from lgr_eval.backends.recording import EvalRecording
from lgr_eval.episodes.plan import Episodes, Plan, collect, episodes_query
from lgr_eval.episodes.progress import Progress
from lgr_eval.episodes.runner import Backend, run_guarded
from lgr_eval.episodes.tasks import EpisodeTask
from lgr_eval.executors.base import Sampled, Sampler, sample_here
from lgr_eval.results.pictures import draw_episode

log = logging.getLogger(__name__)


class Inline:
    """`robots` drive the tasks of one queue; `retry`: an episode that lost a service runs again
    (services mode: `lgr up` restarts what died)."""

    def __init__(self, robots: list[Backend], sampler: Sampler, inline_houses: bool, retry: bool,
                 close: Callable[[], Awaitable[None]]) -> None:
        self.robots, self.sampler = robots, sampler
        self.inline_houses, self.retry, self._close = inline_houses, retry, close

    async def sample(self, plan: Plan) -> Sampled:
        return await sample_here(plan, self.sampler, self.inline_houses)

    async def run(self, plan: Plan, tasks: list[EpisodeTask], progress: Progress) -> dict:
        queue: asyncio.Queue[EpisodeTask] = asyncio.Queue()
        for task in tasks:
            queue.put_nowait(task)

        async def drive(robot: Backend) -> None:
            while not queue.empty():
                progress.update(await run_guarded(robot, queue.get_nowait(), retry=self.retry, draw=draw_episode))

        await asyncio.gather(*(drive(robot) for robot in self.robots))
        return {}

    async def aclose(self) -> None:
        await self._close()


def in_process(recording: EvalRecording | None) -> Inline:
    """`--mode inprocess --jobs 1`: one robot of an in-process stack, recorded where asked."""
    from lgr_eval.backends.inprocess import InProcessStack, sample_inprocess

    robot = InProcessStack(tap=recording.tap if recording else None).robot("eval0")
    backend = recording.backend(robot) if recording else robot
    return Inline([backend], sample_inprocess, inline_houses=False, retry=False, close=robot.aclose)


def services(jobs: int, recording: EvalRecording | None, ready_timeout_s: float = 60.0) -> Inline:
    """`--mode services`: `jobs` robots of the running services, over the bus (opened here, in the
    running loop)."""
    from lgr_common.bus import Bus
    from lgr_common.settings import LgrSettings

    from lgr_eval.backends.services import ServicesRobot

    bus = Bus.open(LgrSettings.load())
    robot0 = ServicesRobot(bus, "eval0")  # samples (unrecorded: the recording sees episodes, not sampling)
    robots: list[Backend] = [ServicesRobot(bus, f"eval{i}") for i in range(jobs)]
    if recording is not None:
        recording.watch(bus)
        robots = [recording.backend(robot) for robot in robots]

    async def sample(houses: list[HouseRef], count: int, seed: int, targets: tuple[str, ...] | None = None,
                     min_geodesic_m: float = 3.0) -> Episodes:
        results = []
        for house in houses:
            results.append(await _retry(lambda h=house: robot0.episodes(
                episodes_query(h, count, seed, targets, min_geodesic_m)), ready_timeout_s))
        return collect(houses, results)

    async def close() -> None:
        bus.close()

    return Inline(robots, sample, inline_houses=True, retry=True, close=close)


async def _retry(call, timeout_s: float):
    """The services may still be starting: retry a first query until it is answered."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return await call()
        except LgrError as exc:
            if time.monotonic() > deadline:
                raise
            log.info("waiting for the simulator: %s", exc.message)
            await asyncio.sleep(1.0)
