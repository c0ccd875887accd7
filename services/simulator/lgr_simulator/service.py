"""The simulator service: Zenoh queryables `lgr/{r}/sim/{reset,capture,move,episodes,judge}` for
every robot id, one `Simulator` per robot; publishes `lgr/{r}/views` on capture and
`lgr/{r}/pose` on reset and move (before answering, so a caller that gets the answer can rely
on the message being out).

Each robot's Simulator lives on its own worker thread (pybullet and its EGL context stay on the
thread that made them; rendering and motion never block the event loop or other robots).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

from lgr_common import keys
from lgr_common.errors import ContractError
from lgr_common.logs import log_context
from lgr_common.messages import (
    CaptureCommand,
    EpisodesQuery,
    JudgeQuery,
    Message,
    MoveCommand,
    ResetCommand,
)
from lgr_common.service import ServiceContext

from lgr_simulator import meshes
from lgr_simulator.config import SimulatorConfig
from lgr_simulator.settings import SimulatorSettings
from lgr_simulator.simulator import Simulator

log = logging.getLogger(__name__)
T = TypeVar("T")


class Robot:
    """One robot's Simulator and the single thread it runs on."""

    def __init__(self, robot_id: str, config: SimulatorConfig) -> None:
        self.robot_id = robot_id
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"sim-{robot_id}")
        self._simulator: Simulator | None = None
        self._config = config

    @property
    def simulator(self) -> Simulator | None:
        """The robot's Simulator once its first command made it (read it between commands only)."""
        return self._simulator

    async def call(self, fn: Callable[[Simulator], T]) -> T:
        def run() -> T:
            if self._simulator is None:
                self._simulator = Simulator(self.robot_id, self._config)
            return fn(self._simulator)

        return await asyncio.get_running_loop().run_in_executor(self._executor, run)

    async def close(self) -> None:
        def shut() -> None:
            if self._simulator is not None:
                self._simulator.close()

        await asyncio.get_running_loop().run_in_executor(self._executor, shut)
        self._executor.shutdown(wait=True)


class SimulatorService:
    def __init__(self, ctx: ServiceContext, settings: SimulatorSettings) -> None:
        self.ctx = ctx
        self.config = settings.config()
        self.max_robots = settings.sim_max_robots
        self.robots: dict[str, Robot] = {}

    def robot(self, key: str) -> Robot:
        robot_id = keys.robot_of(key)
        robot = self.robots.get(robot_id)
        if robot is None:
            if len(self.robots) >= self.max_robots:
                raise ContractError(f"this simulator already serves {self.max_robots} robots "
                                    f"(LGR_SIM_MAX_ROBOTS); {robot_id!r} is one too many")
            robot = self.robots[robot_id] = Robot(robot_id, self.config)
            log.info("serving robot %s", robot_id)
        return robot

    async def _timed(self, command: str, key: str, fn: Callable[[Simulator], Any]) -> Any:
        robot = self.robot(key)
        start = time.perf_counter()
        with log_context(robot=robot.robot_id):
            out = await robot.call(fn)
        self.ctx.counters.observe("sim_command_seconds", time.perf_counter() - start, command=command)
        self.ctx.counters.inc("sim_commands", command=command)
        result = out[0] if isinstance(out, tuple) else out
        if result.error is not None:
            self.ctx.counters.inc("sim_command_errors", command=command, code=result.error.code.value)
        return out

    async def reset(self, cmd: ResetCommand, key: str) -> Message:
        def reset(simulator: Simulator):
            result = simulator.reset(cmd)
            return result, simulator.pose_message() if result.ok else None

        result, pose = await self._timed("reset", key, reset)
        if self.config.render.meshes:
            self.ctx.counters.set("sim_mesh_failures", meshes.library(self.config.render.mesh_cache_dir).failures)
        if pose is not None:
            self.ctx.bus.publish(keys.pose(pose.robot_id), pose)
        return result

    async def capture(self, cmd: CaptureCommand, key: str) -> Message:
        result, views = await self._timed("capture", key, lambda s: s.capture(cmd))
        if views is not None:
            self.ctx.bus.publish(keys.views(views.robot_id), views)
            self.ctx.counters.inc("sim_views", len(views.views))
        return result

    async def move(self, cmd: MoveCommand, key: str) -> Message:
        result, pose = await self._timed("move", key, lambda s: s.move(cmd))
        if pose is not None:
            self.ctx.bus.publish(keys.pose(pose.robot_id), pose)
            if pose.bumped:
                self.ctx.counters.inc("sim_bumps")
        return result

    async def episodes(self, query: EpisodesQuery, key: str) -> Message:
        return await self._timed("episodes", key, lambda s: s.episodes(query))

    async def judge(self, query: JudgeQuery, key: str) -> Message:
        return await self._timed("judge", key, lambda s: s.judge(query))

    async def close(self) -> None:
        for robot in self.robots.values():
            try:
                await robot.close()
            except Exception:  # stopping must go on for the other robots
                log.exception("closing robot %s failed", robot.robot_id)


async def main(ctx: ServiceContext[SimulatorSettings]) -> None:
    start(ctx, ctx.settings if isinstance(ctx.settings, SimulatorSettings) else SimulatorSettings())


def start(ctx: ServiceContext, settings: SimulatorSettings) -> SimulatorService:
    """Declare the simulator's queryables on `ctx.bus`; returns the service (whose robots an
    in-process evaluation reads the ground truth of)."""
    service = SimulatorService(ctx, settings)
    bus = ctx.bus
    handlers = {"reset": (ResetCommand, service.reset), "capture": (CaptureCommand, service.capture),
                "move": (MoveCommand, service.move), "episodes": (EpisodesQuery, service.episodes),
                "judge": (JudgeQuery, service.judge)}
    for robot in settings.sim_robots or [keys.ANY_ROBOT]:
        for command, (model, handler) in handlers.items():
            bus.queryable(keys.sim(command, robot), model, handler)
    ctx.on_stop(service.close)
    ctx.status = "ok"
    log.info("simulator ready for %s (renderer %s, %dx%d, HFOV %g)", ", ".join(settings.sim_robots) or "every robot",
             settings.sim_renderer, settings.sim_width, settings.sim_height, settings.sim_hfov_deg)
    return service
