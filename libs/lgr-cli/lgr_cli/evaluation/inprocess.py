"""`--mode inprocess`: the five cores wired directly in one process, no transport.

    Simulator --views--> Detector --detections--> MapperCore (+ Ranker) --map--> navigator core
        ^------------------------------ capture / move ------------------------------'

`InProcessRobot` is one robot: it implements the navigator's two ports (`SimulatorPort`,
`MapperPort`) over the cores, exactly as the services do over Zenoh (views then detections into
`process_viewpoint`, poses into `MapperCore.on_pose`, a feedback with the target starting the
episode's map), and the evaluator's `Backend` on top. Every core is configured from the same
`LGR_*` settings classes the services read, so both modes run the same configuration.

`--jobs J` runs J worker processes, one robot each (`lgr_cli.evaluation.workers`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable

from lgr_common import keys
from lgr_common.errors import ContractError, EpisodeError
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    EpisodesQuery,
    EpisodesResult,
    FrontierFeedback,
    JudgeQuery,
    JudgeResult,
    MapState,
    MoveCommand,
    MoveResult,
    NavigateCommand,
    NavigateResult,
    ResetCommand,
    ResetResult,
    ViewsMessage,
)
from lgr_common.messages.base import Message


log = logging.getLogger(__name__)
Tap = Callable[[str, Message], None]


class InProcessRobot:
    """One robot's simulator, detector, mapper and ranker, and the navigator driving them."""

    def __init__(self, robot_id: str = "robot0", tap: Tap | None = None, renderer: str | None = None) -> None:
        """`renderer` overrides LGR_SIM_RENDERER (`tiny` for a house whose EGL workers crash)."""
        # Imported here: a service package is only needed when this mode runs.
        from lgr_mapper.settings import MapperSettings
        from lgr_navigator.settings import NavigatorSettings
        from lgr_perception.detector import build_detector
        from lgr_perception.settings import PerceptionSettings
        from lgr_ranker.core import Ranker
        from lgr_ranker.settings import RankerSettings
        from lgr_simulator.settings import SimulatorSettings
        from lgr_simulator.simulator import Simulator

        self.robot_id = robot_id
        self.tap = tap
        """Told `(key, message)` where the services would publish (`lgr eval --rerun`)."""
        config = SimulatorSettings.load().config()
        if renderer is not None:
            config = dataclasses.replace(config, render=dataclasses.replace(config.render, renderer=renderer))
        self.renderer_choice = renderer
        self.simulator = Simulator(robot_id, config)
        self.detector = build_detector(PerceptionSettings.load().config())
        self.ranker = Ranker.from_settings(RankerSettings.load())
        self.mapper_config = MapperSettings.load().mapper_config()
        self.navigator_config = NavigatorSettings.load().config()
        self.core = None  # the MapperCore of the current episode
        self.viewpoint_positions: list[tuple[float, float]] = []
        """Where the current episode's viewpoints were captured (for its picture)."""
        self._views: ViewsMessage | None = None

    # -- SimulatorPort --------------------------------------------------------------------------
    async def capture(self, command: CaptureCommand) -> CaptureResult:
        result, views = self.simulator.capture(command)
        self._views = views
        if views is not None:
            self.viewpoint_positions.append((views.pose.x, views.pose.z))
        if self.tap is not None and views is not None:
            self.tap(keys.views(self.robot_id), views)
        return result

    async def move(self, command: MoveCommand) -> MoveResult:
        if self.tap is not None:
            self.tap(keys.sim("move", self.robot_id), command)
        result, pose = self.simulator.move(command)
        if self.tap is not None and pose is not None:
            self.tap(keys.pose(self.robot_id), pose)
        if pose is not None and self.core is not None and pose.episode_id == self.core.episode_id:
            self.core.on_pose(pose)
        return result

    # -- MapperPort -----------------------------------------------------------------------------
    async def map_after(self, episode_id: str, viewpoint: int) -> MapState:
        from lgr_mapper.core import process_viewpoint

        views = self._views
        if views is None or (views.episode_id, views.viewpoint) != (episode_id, viewpoint):
            raise ContractError(f"no views captured for viewpoint {viewpoint} of {episode_id}")
        if self.core is None or self.core.episode_id != episode_id:
            raise EpisodeError(f"no map for episode {episode_id!r}: the target feedback starts it")
        detections = self.detector.detect(views)
        state = await process_viewpoint(self.core, views, detections, self.ranker.rank)
        if self.tap is not None:
            if detections is not None:
                self.tap(keys.detections(self.robot_id), detections)
            self.tap(keys.map_state(self.robot_id), state)
        return state

    async def feedback(self, feedback: FrontierFeedback) -> MapState:
        from lgr_mapper.core import MapperCore

        if self.core is None or self.core.episode_id != feedback.episode_id:
            if feedback.target is None:
                raise EpisodeError(f"feedback for episode {feedback.episode_id!r} before its target")
            self.core = MapperCore(self.mapper_config, self.robot_id, feedback.episode_id, target=feedback.target)
            self.core.on_pose(self.simulator.pose_message())
        return self.core.feedback(feedback)

    # -- Backend --------------------------------------------------------------------------------
    async def episodes(self, query: EpisodesQuery) -> EpisodesResult:
        return self.simulator.episodes(query)

    async def reset(self, command: ResetCommand) -> ResetResult:
        self.core, self._views = None, None
        self.viewpoint_positions = []
        return self.simulator.reset(command)

    async def navigate(self, command: NavigateCommand) -> NavigateResult:
        from lgr_navigator.episode import run_episode

        return await run_episode(command, self, self, self.navigator_config)

    async def judge(self, query: JudgeQuery) -> JudgeResult:
        return self.simulator.judge(query)

    async def final_map(self, episode_id: str) -> MapState | None:
        return self.core.state() if self.core is not None and self.core.episode_id == episode_id else None

    def close(self) -> None:
        self.simulator.close()
