"""`--mode services`: drive the running services (`lgr up`) over Zenoh.

The evaluator only resets and judges (simulator queryables), asks the navigator service to run
each episode (`lgr/{r}/navigator/run`), and fetches the final map for pictures (mapper
snapshot). Views, detections, rankings (over HTTP, by the mapper) and maps flow between the
services themselves. `--jobs J` drives J robots at once (`eval0` … `eval{J-1}`).
"""

from __future__ import annotations

from lgr_common import keys
from lgr_common.bus import Bus
from lgr_common.errors import LgrError
from lgr_common.messages import (
    EpisodesQuery,
    EpisodesResult,
    JudgeQuery,
    JudgeResult,
    MapState,
    NavigateCommand,
    NavigateResult,
    ResetCommand,
    ResetResult,
    SnapshotQuery,
)


class ServicesRobot:
    """The evaluator's Backend for one robot id, over the bus."""

    def __init__(self, bus: Bus, robot_id: str, command_timeout_s: float = 120.0,
                 episode_timeout_s: float = 1800.0) -> None:
        self.bus, self.robot_id = bus, robot_id
        self.command_timeout_s, self.episode_timeout_s = command_timeout_s, episode_timeout_s

    async def episodes(self, query: EpisodesQuery) -> EpisodesResult:
        return await self.bus.query(keys.sim("episodes", self.robot_id), query, EpisodesResult, self.command_timeout_s)

    async def reset(self, command: ResetCommand) -> ResetResult:
        try:
            return await self.bus.query(keys.sim("reset", self.robot_id), command, ResetResult, self.command_timeout_s)
        except LgrError as exc:
            return ResetResult(episode_id=command.episode_id, error=exc.info())

    async def navigate(self, command: NavigateCommand) -> NavigateResult:
        try:
            return await self.bus.query(keys.navigator("run", self.robot_id), command, NavigateResult,
                                        self.episode_timeout_s)
        except LgrError as exc:
            return NavigateResult(episode_id=command.episode_id, policy=command.policy, error=exc.info())

    async def judge(self, query: JudgeQuery) -> JudgeResult:
        try:
            return await self.bus.query(keys.sim("judge", self.robot_id), query, JudgeResult, self.command_timeout_s)
        except LgrError as exc:
            return JudgeResult(episode_id=query.episode_id, error=exc.info())

    async def final_map(self, episode_id: str) -> MapState | None:
        try:
            state = await self.bus.query(keys.mapper("snapshot", self.robot_id), SnapshotQuery(episode_id=episode_id),
                                         MapState, self.command_timeout_s)
        except LgrError:
            return None
        return state if state.episode_id == episode_id else None
