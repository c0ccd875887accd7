"""`--mode inprocess`: the services themselves, in this process, on a `LoopbackBus`.

    simulator --views--> perception --detections--> mapper --map--> navigator
        ^                                             | HTTP (httpx ASGITransport, no socket)
        |                                             v
        '----------- capture / move --------    ranker app (`create_app`)

`InProcessStack` starts the services' own entry points in the running event loop, each on a
`LoopbackBus` of one in-memory `Loopback` network: the navigator's `main`, the simulator's `start`
(its `main`'s body, which returns the service), perception's serve core (`start`, given the
evaluation's detector), the mapper's `main` with an `httpx.ASGITransport` to the ranker's
`create_app` (the mapper's own HTTP client, no socket). The evaluator drives them exactly as
`--mode services` drives the running services: through a `ServicesRobot` on a bus of its own
(`StackRobot`, one per robot id). The two modes differ only in the transport under the bus,
so they give the same episodes by construction (`tests/eval/backends/test_eval_inprocess.py`). Every
service reads the same `LGR_*` settings classes it reads as a process.

`--jobs J` runs J worker processes, one stack each (`lgr_eval.executors.pool`); an episode's
result does not depend on which worker ran it (every seed comes from the episode, never from the
worker or the order).

What only an evaluation has plugs in where a service takes a part, never inside a service (no
service package imports `lgr_eval`):

- a task's variant (`lgr_eval.bounds.variants`) picks the ranker behind the ranker app
  (`EvaluationRanker`: the real `Ranker`, or an evaluation bound of `lgr_eval.bounds.rankers`,
  which reads the simulator's ground truth and the mapper's frontiers) and the perception noise
  (`VariantDetector`, the detector perception serves);
- the run's profile (`LGR_EVAL_PROFILE`) overrides core settings of the mapper and the navigator;
- the near-target measure (measures/near_target.py), the pictures' viewpoints and `--rerun`/`--record`
  watch the robot's views, detections, poses and maps on the evaluator's bus (`Bus.watch`: each
  is seen as it is delivered, before the answer that follows it).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
from collections.abc import Callable

from lgr_common import keys, wire
from lgr_common.bus import Bus, Loopback, LoopbackBus, Received
from lgr_common.errors import ContractError
from lgr_common.messages import (
    DetectionsMessage,
    HouseRef,
    EpisodesQuery,
    EpisodesResult,
    JudgeQuery,
    JudgeResult,
    MapState,
    MoveCommand,
    NavigateCommand,
    NavigateResult,
    PoseMessage,
    ResetCommand,
    ResetResult,
    ViewsMessage,
)
from lgr_common.messages.base import Message
from lgr_common.messages.ranking import RankRequest, RankResponse
from lgr_common.metrics import Counters
from lgr_common.vocabulary import label_of
from lgr_perception.config import NoiseModel

from lgr_eval.backends.services import ServicesRobot
from lgr_eval.bounds import rankers as bounds
from lgr_eval.bounds.variants import PROFILE_ENV, PROFILES, Variant, parse_variant
from lgr_eval.episodes.plan import Episodes, collect, episodes_query
from lgr_eval.episodes.tasks import EpisodeTask
from lgr_eval.measures.near_target import NearTracker, explain

log = logging.getLogger(__name__)
MIN_PIXELS = NoiseModel().min_pixel_area
"""What `not_visible` asks of a target instance when the detector has no noise model of its own
(the semantic detector's default `min_pixel_area`)."""
Tap = Callable[[str, Message], None]


def profile_settings(core, overrides: dict[str, object]) -> dict[str, object]:
    """A profile's overrides of a core's config fields as that service's settings (`core`: its
    `CoreFields`), so the service builds the profile's config from its own settings."""
    names = core.names()
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ValueError(f"profile fields {unknown} are not settings of {core.config.__name__}")
    return {names[field]: value for field, value in overrides.items()}


class VariantDetector:
    """The detector perception serves in process: the one of the current variant's noise (each
    built once, on the loop, when a variant first names it)."""

    def __init__(self) -> None:
        from lgr_perception.detector import build_detector
        from lgr_perception.settings import PerceptionSettings

        self._build = lambda noise: build_detector(PerceptionSettings.load(**(
            {"perception_noise": noise} if noise is not None else {})).config())
        self._detectors = {None: self._build(None)}
        self.current = self._detectors[None]
        self.name = self.current.name

    def choose(self, noise: str | None) -> None:
        if noise not in self._detectors:
            self._detectors[noise] = self._build(noise)
        self.current = self._detectors[noise]

    def detect(self, views: ViewsMessage) -> DetectionsMessage:
        return self.current.detect(views)


class EvaluationRanker:
    """The ranker the ranker app serves in process: the real `Ranker` for the `service` ranker,
    else the variant's bound (bounds/rankers.py), which reads what only the evaluation knows."""

    def __init__(self, stack: InProcessStack, real) -> None:
        self.stack, self.real = stack, real
        self._room_ranker = None  # built on the first room-in-view request
        self._ceiling_houses: dict[str, tuple] = {}  # house digest -> (labeller, room types, floors)
        self._room_lock = asyncio.Lock()

    @property
    def backend(self):
        return self.real.backend

    async def warm_up(self) -> None:
        await self.real.warm_up()

    async def cached(self, request: RankRequest) -> RankResponse | None:
        return None

    async def close(self) -> None:
        await self.real.close()
        if self._room_ranker is not None:
            await self._room_ranker.close()

    async def rank(self, request: RankRequest) -> RankResponse:
        stack = self.stack
        ranker = stack.variant.ranker
        response = await self._rank(request, ranker)
        if stack.on_rank is not None:
            stack.on_rank(request, response)
        return response

    async def _rank(self, request: RankRequest, ranker: str) -> RankResponse:
        if ranker == "service":
            return await self.real.rank(request)
        task, views = self.stack.task, self.stack.views
        assert task is not None and views is not None
        if ranker == "room-in-view":
            return await self._room_oracle_rank(request)
        if ranker in ("room-ceiling", "room-searched"):
            return self.room_ceiling_response(request, task, (views.pose.x, views.pose.z), prior=ranker == "room-ceiling")
        if ranker == "shuffled":
            order = bounds.shuffled_order(request, task.seed, task.episode_id, views.viewpoint)
            return bounds.respond(request, order, ranker, bounds.uniform(request))
        if ranker == "frontier":
            return bounds.respond(request, bounds.frontier_order(request), ranker, bounds.uniform(request))
        return bounds.respond(request, self.oracle_order(request, task, (views.pose.x, views.pose.z)), ranker)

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
                raise ValueError(f"room-in-view wraps the embedding backend, not {config.backend!r}")
            backend = bounds.room_in_view_backend(EmbeddingBackend).from_config(config)
            self._room_ranker = Ranker(backend, cache=None, prompt_style=config.prompt_style)
        stack = self.stack
        assert stack.views is not None
        rooms = [(room.room_type, room.polygon) for room in stack.simulator.house.rooms]
        given = {}
        for view in stack.views.views:
            scan = scan_view(view, stack.mapper_config)
            room = bounds.view_room(scan.obstacles, (float(scan.origin[0]), float(scan.origin[2])), rooms,
                                    planar.points_in_polygon)
            if room is not None:
                given[f"{bounds.VIEW_PREFIX}{view.index}"] = room
        async with self._room_lock:
            self._room_ranker.backend.given = given
            return await self._room_ranker.rank(request)

    def room_ceiling_response(self, request: RankRequest, task: EpisodeTask, xz: tuple[float, float],
                              prior: bool = True) -> RankResponse:
        """The room-knowledge ceiling (bounds/room_ceiling.py): the frontiers of the mapper's map
        labelled with the true rooms they open onto, valued with the tuning houses' room prior;
        `prior=False`: `room-searched`, every room worth 1 but the searched ones without the target."""
        from lgr_simulator import planar

        from lgr_eval.bounds import room_ceiling as ceiling

        truth = self.stack.simulator.ground_truth
        house = truth.house
        cached = self._ceiling_houses.get(house.digest)
        if cached is None:
            label = ceiling.room_labeller([(r.id, r.polygon) for r in house.rooms], planar.points_in_polygon)
            cached = (label, {r.id: r.room_type for r in house.rooms},
                      ceiling.room_floors(truth.reachable(), truth.frame, label))
            self._ceiling_houses = {house.digest: cached}  # one house at a time
        label, room_types, floors = cached
        core = self.stack.core
        frontiers: list[ceiling.FrontierRooms] = []
        searched: set[str] = set()
        if core is not None and core.occupancy.frame is not None:
            frame, states = core.occupancy.frame, core.occupancy.states()
            for f in core.frontiers:
                frontiers.append(ceiling.FrontierRooms(
                    f"{bounds.FRONTIER_PREFIX}{f.id}", frame.to_world(*f.representative), len(f.cells),
                    ceiling.leads_into(f.cells, states, frame, label)))
            searched = ceiling.searched(floors, states, frame)
        holding = {i.room_id for i in truth.instances_of(task.spec.target_type)}
        values = ceiling.room_values(ceiling.tuning_prior() if prior else None, task.spec.target_type, room_types,
                                     searched, holding)
        rooms_of = ceiling.candidate_rooms(request, xz, frontiers, self.stack.mapper_config.sector_deg)
        response = bounds.respond(request, ceiling.ceiling_order(request, rooms_of, values),
                                  "room-ceiling" if prior else "room-searched",
                                  bounds.proportional(ceiling.candidate_values(request, rooms_of, values)))
        return response.model_copy(update={"rooms": {**response.rooms, **ceiling.view_labels(rooms_of, room_types)}})

    def oracle_order(self, request: RankRequest, task: EpisodeTask, xz: tuple[float, float]) -> list[int]:
        targets, frontier_distance = self.oracle_truth(task)
        return bounds.oracle_order(request, xz, targets, self.stack.mapper_config.sector_deg, frontier_distance)

    def oracle_truth(self, task: EpisodeTask) -> tuple[list[bounds.Target], Callable[[str], float]]:
        """What the oracle reads: the target's instances and a frontier's distance to the target."""
        truth = self.stack.simulator.ground_truth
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
        core = self.stack.core
        frontiers = {f"{bounds.FRONTIER_PREFIX}{f.id}": f for f in core.frontiers} if core else {}
        occupancy = core.occupancy.frame if core else None

        def frontier_distance(candidate_id: str) -> float:
            frontier = frontiers.get(candidate_id)
            if frontier is None or occupancy is None:
                return math.inf
            return to_target(*occupancy.to_world(*frontier.representative))

        return targets, frontier_distance


RankSeen = Callable[[RankRequest, RankResponse], None]
OpenBus = Callable[[str | None, Counters], Bus]


class InProcessStack:
    """The five services on a loopback network, and the evaluator's bus over them; `robot(id)`
    is one robot's Backend. One episode runs at a time (robots of a stack take turns: the
    variant, the views watched and the measure are those of the episode now running)."""

    def __init__(self, tap: Tap | None = None, renderer: str | None = None, on_rank: RankSeen | None = None,
                 open_bus: OpenBus | None = None) -> None:
        """`renderer` overrides LGR_SIM_RENDERER (`tiny` for a house whose EGL workers crash);
        `tap` is told `(key, message)` for every view, detection, pose and map the services
        publish (`lgr eval --rerun/--record`); `on_rank(request, response)` for every ranking
        the ranker app answers (ranking_quality.py). `open_bus(service, counters)` opens each
        service's bus and (service None) the evaluator's, inside the loop; default: LoopbackBuses
        of one Loopback network (a test runs the stack on Zenoh buses to compare)."""
        self.tap, self.renderer_choice, self.on_rank = tap, renderer, on_rank
        self._open_bus = open_bus
        self._exit = contextlib.AsyncExitStack()
        self._contexts: list = []
        self._started = False
        self.robot_id: str | None = None
        """The robot whose episode runs now."""
        self.task: EpisodeTask | None = None
        self.variant = Variant("random")
        self.views: ViewsMessage | None = None
        """The current episode's last views (what the bounds rank and the near measure reads)."""
        self.detections: DetectionsMessage | None = None
        """The current episode's last detections."""
        self.viewpoint_positions: list[tuple[float, float]] = []
        """Where the current episode's viewpoints were captured (for its picture)."""
        self.near: NearTracker | None = None
        """The current episode's "stood within success distance" measure (near_target.py)."""
        self._episode_id: str | None = None
        self._path_m = 0.0
        self._target_type: str | None = None

    def robot(self, robot_id: str) -> StackRobot:
        return StackRobot(self, robot_id)

    # -- the services ----------------------------------------------------------------------------
    async def start(self) -> None:
        """Start the services in the running loop (a robot's first Backend call does it)."""
        if self._started:
            return
        self._started = True
        # Imported here: a service package is only needed when this mode runs.
        import httpx
        from lgr_common.service import ServiceContext
        from lgr_mapper import service as mapper_service
        from lgr_mapper.settings import CORE as MAPPER_CORE
        from lgr_mapper.settings import MapperSettings
        from lgr_navigator import service as navigator_service
        from lgr_navigator.settings import CORE as NAVIGATOR_CORE
        from lgr_navigator.settings import NavigatorSettings
        from lgr_perception import service as perception_service
        from lgr_perception.settings import PerceptionSettings
        from lgr_ranker.api import create_app
        from lgr_ranker.core import Ranker
        from lgr_ranker.settings import RankerSettings
        from lgr_simulator import service as simulator_service
        from lgr_simulator.settings import SimulatorSettings

        profile = PROFILES[os.environ.get(PROFILE_ENV) or "default"]
        simulator_settings = SimulatorSettings.load(**({"sim_renderer": self.renderer_choice}
                                                       if self.renderer_choice is not None else {}))
        # No Redis and no MRID HTTP port for an evaluation's mapper: its maps live in this process.
        mapper_settings = MapperSettings.load(redis_url=None, mapper_http_port=None,
                                              **profile_settings(MAPPER_CORE, profile.get("mapper", {})))
        navigator_settings = NavigatorSettings.load(**profile_settings(NAVIGATOR_CORE, profile.get("navigator", {})))
        ranker_settings = RankerSettings.load()
        self.mapper_config = mapper_settings.mapper_config()
        self.navigator_config = navigator_settings.config()
        self.success_distance_m = simulator_settings.config().success_distance_m

        if self._open_bus is None:
            network = Loopback()
            open_bus: OpenBus = lambda service, counters: LoopbackBus(network, counters)  # noqa: E731
            if self.tap is not None:
                network.watch_queries(self._on_query)
        else:
            open_bus = self._open_bus
        self.bus = open_bus(None, Counters())  # the evaluator's, first: it watches before any service publishes
        for key, model, seen in ((keys.views(), ViewsMessage, self._on_views),
                                 (keys.detections(), DetectionsMessage, self._on_detections),
                                 (keys.pose(), PoseMessage, self._on_pose),
                                 (keys.map_state(), MapState, self._on_map)):
            self.bus.watch(key, model, seen)

        def context(name: str, settings) -> ServiceContext:
            counters = Counters()
            ctx = ServiceContext(name=name, settings=settings, bus=open_bus(name, counters), counters=counters,
                                 stop=asyncio.Event())
            self._contexts.append(ctx)
            return ctx

        self.simulator_service = simulator_service.start(context("simulator", simulator_settings), simulator_settings)
        self.detector = VariantDetector()
        perception_service.start(context("perception", PerceptionSettings.load()), self.detector)
        self.ranker = EvaluationRanker(self, Ranker.from_settings(ranker_settings))
        # The app ranks inline (no job queue); the ranker it is given keeps its own cache settings.
        app = create_app(ranker_settings.model_copy(update={"redis_url": None}), ranker=self.ranker)
        await self._exit.enter_async_context(app.router.lifespan_context(app))
        self.mapper = await mapper_service.main(context("mapper", mapper_settings),
                                                ranker_transport=httpx.ASGITransport(app=app))
        await navigator_service.main(context("navigator", navigator_settings))

    async def aclose(self) -> None:
        """Stop the services (in reverse order) and close the buses."""
        if not self._started:
            return
        for ctx in reversed(self._contexts):
            ctx.stop.set()
            await ctx._close()
            ctx.bus.close()
        await self._exit.aclose()
        await self.ranker.close()
        self.bus.close()
        self._contexts.clear()
        self._started = False

    @property
    def simulator(self):
        """The current robot's Simulator (its ground truth, its house), read between its commands."""
        return self.simulator_service.robots[self.robot_id].simulator

    def core_of(self, robot_id: str | None):
        """The mapper's current MapperCore of a robot (None before its first episode)."""
        mapper = self.mapper.robots.get(robot_id) if self._started else None
        return mapper.core if mapper is not None else None

    @property
    def core(self):
        return self.core_of(self.robot_id)

    # -- what the evaluation watches -------------------------------------------------------------
    def _current(self, message) -> bool:
        return (message.robot_id, message.episode_id) == (self.robot_id, self._episode_id)

    def _on_views(self, received: Received[ViewsMessage]) -> None:
        views = received.message
        if self.tap is not None:
            self.tap(received.key, views)
        if self._current(views):
            self.views = views
            self.viewpoint_positions.append((views.pose.x, views.pose.z))

    def _on_detections(self, received: Received[DetectionsMessage]) -> None:
        if self.tap is not None:
            self.tap(received.key, received.message)
        if self._current(received.message):
            self.detections = received.message

    def _on_query(self, key: str, payload: bytes) -> None:
        """The navigator's move commands, for the recording (the planned path)."""
        if key.endswith("/sim/move"):
            try:
                self.tap(key, wire.decode(MoveCommand, payload))
            except ContractError:
                pass  # the simulator answers it with an error, and counts it

    def _on_pose(self, received: Received[PoseMessage]) -> None:
        pose = received.message
        if self.tap is not None:
            self.tap(received.key, pose)
        if not self._current(pose):
            return
        self._path_m = pose.path_length_m
        if self.near is not None:
            self.near.moved(self._target_distance(pose.pose.x, pose.pose.z))

    def _on_map(self, received: Received[MapState]) -> None:
        state = received.message
        if self.tap is not None:
            self.tap(received.key, state)
        views = self.views
        if not self._current(state) or views is None or views.viewpoint != state.viewpoint:
            return
        detections = self.detections
        if detections is not None and detections.viewpoint != views.viewpoint:
            detections = None
        self._measure_near(views, detections, state)

    # -- the "stood within success distance" measure (near_target.py) ------------------------
    def _target_distance(self, x: float, z: float) -> float:
        return self.simulator.ground_truth.footprint_distance(x, z, self._target_type)

    def _measure_near(self, views: ViewsMessage, detections, state: MapState) -> None:
        near, target_type = self.near, self._target_type
        if near is None or target_type is None:
            return
        min_pixels = getattr(getattr(self.detector.current, "noise", None), "min_pixel_area", MIN_PIXELS)
        truth = self.simulator.ground_truth
        near.viewpoint(views.viewpoint, self._target_distance(views.pose.x, views.pose.z), self._path_m,
                       lambda: explain(views, detections, state.objects, truth.instances_of(target_type),
                                       label_of(target_type), near.success_distance_m, min_pixels,
                                       self.navigator_config.target_min_detections))

    def episode_notes(self) -> dict:
        return self.near.measures(self._path_m) if self.near is not None else {}

    async def begin(self, robot_id: str, command: ResetCommand) -> None:
        """A robot's episode starts (before its reset: its pose is published before the answer)."""
        from lgr_simulator.groundtruth import resolve_type

        await self.start()
        self.robot_id, self._episode_id = robot_id, command.episode_id
        self.detector.choose(self.variant.noise)
        self.views, self.detections, self.viewpoint_positions, self._path_m = None, None, [], 0.0
        self._target_type = resolve_type(command.target) if command.target else None
        self.near = NearTracker(self.success_distance_m) if self._target_type is not None else None


async def sample_inprocess(houses: list[HouseRef], count: int, seed: int, targets: tuple[str, ...] | None = None,
                           min_geodesic_m: float = 3.0) -> Episodes:
    """The episodes of each house, with their strata, from a simulator of this process (the
    service's own sampler)."""
    from lgr_simulator.settings import SimulatorSettings
    from lgr_simulator.simulator import Simulator

    simulator = Simulator("sampler", SimulatorSettings.load().config())
    try:
        return collect(houses, [simulator.episodes(episodes_query(h, count, seed, targets, min_geodesic_m))
                                for h in houses])
    finally:
        simulator.close()


class StackRobot:
    """One robot's Backend on an InProcessStack: the evaluator's `ServicesRobot` on the stack's
    bus (what `--mode services` drives), plus what only the evaluation knows."""

    def __init__(self, stack: InProcessStack, robot_id: str) -> None:
        self.stack, self.robot_id = stack, robot_id
        self.last_memory_tries: int | None = None
        """The last episode's `NavigateResult.memory_tries` (for sequence records)."""

    @property
    def _robot(self) -> ServicesRobot:
        return ServicesRobot(self.stack.bus, self.robot_id)

    @property
    def renderer_choice(self) -> str | None:
        return self.stack.renderer_choice

    @property
    def viewpoint_positions(self) -> list[tuple[float, float]]:
        return self.stack.viewpoint_positions if self.stack.robot_id == self.robot_id else []

    @property
    def core(self):
        return self.stack.core_of(self.robot_id)

    def select(self, task: EpisodeTask) -> None:
        """The next episode's variant (called before its reset): its ranker and its noise."""
        self.stack.task, self.stack.variant = task, parse_variant(task.policy)

    def episode_notes(self) -> dict:
        """What the episode just run showed beyond its results (ground truth): the near_target
        measures' fields (none when not measured)."""
        return self.stack.episode_notes() if self.stack.robot_id == self.robot_id else {}

    async def episodes(self, query: EpisodesQuery) -> EpisodesResult:
        await self.stack.start()
        return await self._robot.episodes(query)

    async def reset(self, command: ResetCommand) -> ResetResult:
        await self.stack.begin(self.robot_id, command)
        core = self.core
        if core is not None and core.episode_id == command.episode_id:
            # Every random draw of the services (policy, detector noise) is keyed by the id: a
            # second run under it would repeat the first one's draws, not be a run of its own.
            raise ValueError(f"episode {command.episode_id!r} already ran on robot {self.robot_id}: "
                             "each run of an episode needs an id of its own (EpisodeTask.run)")
        result = await self._robot.reset(command)
        if result.error is not None:
            self.stack.near = None
        return result

    async def navigate(self, command: NavigateCommand) -> NavigateResult:
        result = await self._robot.navigate(command)
        self.last_memory_tries = result.memory_tries
        return result

    async def judge(self, query: JudgeQuery) -> JudgeResult:
        return await self._robot.judge(query)

    async def final_map(self, episode_id: str) -> MapState | None:
        return await self._robot.final_map(episode_id)

    async def aclose(self) -> None:
        await self.stack.aclose()
