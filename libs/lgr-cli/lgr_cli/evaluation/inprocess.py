"""`--mode inprocess`: the five cores wired directly in one process, no transport.

    Simulator --views--> Detector --detections--> MapperCore (+ Ranker) --map--> navigator core
        ^------------------------------ capture / move ------------------------------'

`InProcessRobot` is one robot: it implements the navigator's two ports (`SimulatorPort`,
`MapperPort`) over the cores, exactly as the services do over Zenoh (views then detections into
`process_viewpoint`, poses into `MapperCore.on_pose`, a feedback with the target starting the
episode's map), and the evaluator's `Backend` on top. Every core is configured from the same
`LGR_*` settings classes the services read, so both modes run the same configuration.

`--jobs J` runs J worker processes, one robot each (`lgr_cli.evaluation.workers`); an episode's
result does not depend on which worker ran it (every seed comes from the episode, never from the
worker or the order).

A task's variant (`lgr_cli.evaluation.variants`) picks the ranker behind the mapper (the real
one, or an evaluation bound of `lgr_cli.evaluation.bounds`) and the perception noise; the run's
profile (`LGR_EVAL_PROFILE`) overrides core settings for every episode.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import os
from collections.abc import Callable

from lgr_common import keys
from lgr_common.errors import ContractError, EpisodeError
from lgr_common.messages import (
    AbsenceReport,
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
    RecallQuery,
    RecallResult,
    ResetCommand,
    ResetResult,
    ViewsMessage,
)
from lgr_common.messages.base import Message
from lgr_common.messages.ranking import RankRequest, RankResponse
from lgr_common.vocabulary import label_of
from lgr_perception.config import NoiseModel

from lgr_cli.evaluation import bounds
from lgr_cli.evaluation.near_target import NearTracker, explain
from lgr_cli.evaluation.runner import EpisodeTask
from lgr_cli.evaluation.variants import PROFILE_ENV, PROFILES, Variant, parse_variant

log = logging.getLogger(__name__)
MIN_PIXELS = NoiseModel().min_pixel_area
"""What `not_visible` asks of a target instance when the detector has no noise model of its own
(the semantic detector's default `min_pixel_area`)."""
Tap = Callable[[str, Message], None]


class InProcessRobot:
    """One robot's simulator, detector, mapper and ranker, and the navigator driving them."""

    def __init__(self, robot_id: str = "robot0", tap: Tap | None = None, renderer: str | None = None,
                 mrid=None) -> None:
        """`renderer` overrides LGR_SIM_RENDERER (`tiny` for a house whose EGL workers crash);
        `mrid` (an `lgr_mapper.mrid.Mrid`, shared by robots of a site) is the memory episodes
        with a site feed and ask (`lgr eval --sequence`, `sequences.py`)."""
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
        self._detectors = {None: build_detector(PerceptionSettings.load().config())}
        self._build_detector = lambda noise: build_detector(PerceptionSettings(perception_noise=noise).config())
        self.ranker = Ranker.from_settings(RankerSettings.load())
        profile = PROFILES[os.environ.get(PROFILE_ENV) or "default"]
        self.mapper_config = dataclasses.replace(MapperSettings.load().mapper_config(), **profile.get("mapper", {}))
        self.navigator_config = dataclasses.replace(NavigatorSettings.load().config(), **profile.get("navigator", {}))
        self.core = None  # the MapperCore of the current episode
        self.viewpoint_positions: list[tuple[float, float]] = []
        """Where the current episode's viewpoints were captured (for its picture)."""
        self._views: ViewsMessage | None = None
        self._task: EpisodeTask | None = None
        self._variant = Variant("random")
        self._room_ranker = None  # built on the first room-oracle request
        self._room_lock = asyncio.Lock()
        self.mrid = mrid
        self.last_memory_tries: int | None = None
        """The last episode's `NavigateResult.memory_tries` (for sequence records)."""
        self.memory_time_s = 0.0
        """Added to each viewpoint's simulated time for MRID's clock (set per query by sequences.py)."""
        self.near: NearTracker | None = None
        """The current episode's "stood within success distance" measure (near_target.py)."""
        self._path_m = 0.0
        self._target_type: str | None = None

    @property
    def detector(self):
        """The detector of the current variant's noise (built once per noise)."""
        noise = self._variant.noise
        if noise not in self._detectors:
            self._detectors[noise] = self._build_detector(noise)
        return self._detectors[noise]

    def select(self, task: EpisodeTask) -> None:
        """The next episode's variant (called before its reset)."""
        self._task = task
        self._variant = parse_variant(task.policy)

    async def rank(self, request: RankRequest) -> RankResponse:
        """The mapper's ranker for the current variant."""
        ranker = self._variant.ranker
        if ranker == "service":
            return await self.ranker.rank(request)
        task, views = self._task, self._views
        assert task is not None and views is not None
        if ranker == "room-oracle":
            return await self._room_oracle_rank(request)
        if ranker == "shuffled":
            order = bounds.shuffled_order(request, task.seed, task.episode_id, views.viewpoint)
        elif ranker == "frontier":
            order = bounds.frontier_order(request)
        else:
            order = self._oracle_order(request, task, (views.pose.x, views.pose.z))
        return bounds.respond(request, order, ranker)

    async def _room_oracle_rank(self, request: RankRequest) -> RankResponse:
        """The real ranker, told each view's true room (bounds.room_oracle_backend)."""
        from lgr_mapper.occupancy import scan_view
        from lgr_ranker.backends.embedding import EmbeddingBackend
        from lgr_ranker.core import Ranker
        from lgr_ranker.settings import RankerConfig, RankerSettings
        from lgr_simulator import planar

        if self._room_ranker is None:
            config = RankerConfig.from_settings(RankerSettings())
            if config.backend != "embedding":
                raise ValueError(f"room-oracle wraps the embedding backend, not {config.backend!r}")
            backend = bounds.room_oracle_backend(EmbeddingBackend).from_config(config)
            self._room_ranker = Ranker(backend, cache=None, prompt_style=config.prompt_style)
        assert self._views is not None
        rooms = [(room.room_type, room.polygon) for room in self.simulator.house.rooms]
        given = {}
        for view in self._views.views:
            scan = scan_view(view, self.mapper_config)
            room = bounds.view_room(scan.obstacles, (float(scan.origin[0]), float(scan.origin[2])), rooms,
                                    planar.points_in_polygon)
            if room is not None:
                given[f"{bounds.VIEW_PREFIX}{view.index}"] = room
        async with self._room_lock:
            self._room_ranker.backend.given = given
            return await self._room_ranker.rank(request)

    def _oracle_order(self, request: RankRequest, task: EpisodeTask, xz: tuple[float, float]) -> list[int]:
        targets, frontier_distance = self._oracle_truth(task)
        return bounds.oracle_order(request, xz, targets, self.mapper_config.sector_deg, frontier_distance)

    def _oracle_truth(self, task: EpisodeTask) -> tuple[list[bounds.Target], Callable[[str], float]]:
        """What the oracle reads: the target's instances and a frontier's distance to the target."""
        truth = self.simulator.ground_truth
        frame = truth.frame

        def lookup(field) -> callable:
            def distance(x: float, z: float) -> float:
                row, col = (int(v) for v in frame.to_cell(x, z))
                best = math.inf  # the nearest navigable cell around the point (a pose between cells)
                for r in range(row - 2, row + 3):
                    for c in range(col - 2, col + 3):
                        if frame.contains(r, c):
                            best = min(best, float(field[r, c]) + math.dist((x, z), frame.to_world(r, c)))
                return best
            return distance

        targets = [bounds.Target((i.position[0], i.position[2]), lookup(truth.instance_field(i)))
                   for i in truth.instances_of(task.spec.target_type)]
        to_target = lookup(truth.distance_field(task.spec.target_type))
        frontiers = {f"{bounds.FRONTIER_PREFIX}{f.id}": f for f in self.core.frontiers} if self.core else {}
        occupancy = self.core.occupancy.frame if self.core else None

        def frontier_distance(candidate_id: str) -> float:
            frontier = frontiers.get(candidate_id)
            if frontier is None or occupancy is None:
                return math.inf
            return to_target(*occupancy.to_world(*frontier.representative))

        return targets, frontier_distance

    # -- the "stood within success distance" measure (near_target.py) ------------------------
    def _target_distance(self, x: float, z: float) -> float:
        return self.simulator.ground_truth.footprint_distance(x, z, self._target_type)

    def _measure_near(self, views: ViewsMessage, detections, state: MapState) -> None:
        near, target_type = self.near, self._target_type
        if near is None or target_type is None:
            return
        min_pixels = getattr(getattr(self.detector, "noise", None), "min_pixel_area", MIN_PIXELS)
        truth = self.simulator.ground_truth
        near.viewpoint(views.viewpoint, self._target_distance(views.pose.x, views.pose.z), self._path_m,
                       lambda: explain(views, detections, state.objects, truth.instances_of(target_type),
                                       label_of(target_type), near.success_distance_m, min_pixels,
                                       self.navigator_config.target_min_detections))

    def episode_notes(self) -> dict:
        """What the episode just run showed beyond its results (ground truth): the near_target
        measures' fields (none when not measured)."""
        return self.near.measures(self._path_m) if self.near is not None else {}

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
        if result.error is None and result.pose is not None:
            self._path_m = result.path_length_m
            if self.near is not None:
                self.near.moved(self._target_distance(result.pose.x, result.pose.z))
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
        state = await process_viewpoint(self.core, views, detections, self.rank)
        self._measure_near(views, detections, state)
        if self.mrid is not None:
            await self.mrid.observe_viewpoint(self.core, views, detections, self.memory_time_s + views.time_s)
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
        state = self.core.feedback(feedback)
        if self.mrid is not None and feedback.site is not None and self.core.viewpoints == 0:
            await self.mrid.seed(self.core)  # the site's map (memory on), as the mapper service does
            state = self.core.state()
        return state

    # -- MemoryPort (MRID) ------------------------------------------------------------------------
    async def recall(self, query: RecallQuery) -> RecallResult:
        return await self.mrid.recall(query)

    async def absent(self, report: AbsenceReport) -> RecallResult:
        return await self.mrid.absent(report)

    # -- Backend --------------------------------------------------------------------------------
    async def episodes(self, query: EpisodesQuery) -> EpisodesResult:
        return self.simulator.episodes(query)

    async def reset(self, command: ResetCommand) -> ResetResult:
        self.core, self._views = None, None
        self.viewpoint_positions = []
        self._path_m = 0.0
        result = self.simulator.reset(command)
        from lgr_simulator.groundtruth import resolve_type

        self._target_type = resolve_type(command.target) if command.target else None
        self.near = NearTracker(self.simulator.config.success_distance_m) \
            if result.error is None and self._target_type is not None else None
        return result

    async def navigate(self, command: NavigateCommand) -> NavigateResult:
        from lgr_navigator.episode import run_episode

        result = await run_episode(command, self, self, self.navigator_config,
                                   memory=self if self.mrid is not None else None)
        self.last_memory_tries = result.memory_tries
        return result

    async def judge(self, query: JudgeQuery) -> JudgeResult:
        return self.simulator.judge(query)

    async def final_map(self, episode_id: str) -> MapState | None:
        return self.core.state() if self.core is not None and self.core.episode_id == episode_id else None

    def close(self) -> None:
        self.simulator.close()
