"""The mapper service: the core behind Zenoh (views, pose, detections in; map out), the ranker
over HTTP, snapshots in Redis.

- Every robot gets its own worker that applies that robot's views, poses and feedback in
  arrival order, so one robot waiting for its detections or its ranking never holds up another
  (the in-process evaluation runs this very service, on a LoopbackBus).
- Views wait for the detections of the same (episode, viewpoint), which may arrive before or
  after them; after `mapper_detections_timeout_s` they are integrated without (counted).
- A new episode id (on views, pose, or a feedback that carries the target) starts a new map, and
  so does a target feedback for the episode when the map is not blank (`MapperCore.blank`): the
  navigator sends it once, at the start of every run, so an episode run again under the same id
  (`lgr eval --mode services` after a lost service) starts from an empty map, never from the
  lost attempt's; detections of that id still waiting for their views are dropped too.
- With `LGR_REDIS_URL`, the robot's whole core is saved after its worker has drained its queue
  (so after every viewpoint at the latest) and loaded again the first time a restarted mapper
  hears of the robot: the episode resumes with the same grid and scores.
- MRID (`lgr_mapper.mrid`): every viewpoint of an episode whose target feedback named a site is
  fed into that site's memory (after the map, so a slow memory never delays the map); the
  queryables `lgr/{r}/mapper/{recall,absent,qom}` and, with a port, the HTTP API answer from it.
  The target feedback of such an episode starts its grid from the site's map (`Mrid.seed`), and
  every viewpoint merges the episode's map back into it. `MapperService.clock` is MRID's time of a
  viewpoint (the wall clock; an evaluation's sequence gives simulated time).
  The memory lives in Redis under `lgr:mrid:` with `LGR_REDIS_URL`, in this process without.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import httpx

from lgr_common import keys
from lgr_common.bus import Bus, Received
from lgr_common.errors import ContractError, EpisodeError, LgrError
from lgr_common.logs import log_context
from lgr_common.messages import (
    AbsenceReport,
    DetectionsMessage,
    FrontierFeedback,
    MapState,
    PoseMessage,
    Qom,
    QomQuery,
    RankRequest,
    RankResponse,
    RecallQuery,
    RecallResult,
    SnapshotQuery,
    ViewsMessage,
)
from lgr_common.metrics import Counters
from lgr_common.service import ServiceContext
from lgr_common.store import Store, StoreUnavailable, open_store

from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore, Rank, process_viewpoint
from lgr_mapper.mrid import Mrid
from lgr_mapper.ranker_client import RankerClient
from lgr_mapper.settings import MapperSettings
from lgr_mapper import snapshot

log = logging.getLogger(__name__)

EARLY_DETECTIONS = 32
"""Detections kept per robot while their views have not arrived (the oldest go first)."""


@dataclass
class _Feedback:
    feedback: FrontierFeedback
    answer: asyncio.Future = field(repr=False)


class RobotMapper:
    """One robot's maps: its worker, the detections waiting to be paired, the last map sent."""

    def __init__(self, robot_id: str, service: MapperService) -> None:
        self.robot_id = robot_id
        self.service = service
        self.core: MapperCore | None = None
        self._settled: MapState | None = None
        """The map before the viewpoint being processed, while `_in_viewpoint`."""
        self._in_viewpoint = False
        self.queue: asyncio.Queue[ViewsMessage | PoseMessage | _Feedback] = asyncio.Queue()
        self.loaded = asyncio.Event()
        self._early: OrderedDict[tuple[str, int], DetectionsMessage] = OrderedDict()
        self._waiting: dict[tuple[str, int], asyncio.Future] = {}
        self._dirty = False

    # -- the worker --------------------------------------------------------------------------------
    async def work(self) -> None:
        await self._load()
        while True:
            item = await self.queue.get()
            try:
                await self._handle(item)
            except asyncio.CancelledError:
                raise
            except LgrError as exc:
                self.service.counters.inc("input_rejected", kind=type(item).__name__)
                log.warning("rejected %s for %s: %s", type(item).__name__, self.robot_id, exc)
                if isinstance(item, _Feedback) and not item.answer.done():
                    item.answer.set_exception(exc)
            except Exception as exc:
                self.service.counters.inc("handler_errors", kind=type(item).__name__)
                log.exception("failed on %s for %s", type(item).__name__, self.robot_id)
                if isinstance(item, _Feedback) and not item.answer.done():
                    item.answer.set_exception(exc)
            if self.queue.empty() and self._dirty:
                await self._persist()

    async def _handle(self, item: ViewsMessage | PoseMessage | _Feedback) -> None:
        counters = self.service.counters
        if isinstance(item, ViewsMessage):
            core = self._core_for(item.episode_id)
            if core.last_viewpoint is not None and item.viewpoint <= core.last_viewpoint:
                counters.inc("views_duplicate")
                return
            detections = await self._detections_for(item)
            with log_context(robot=self.robot_id, episode=item.episode_id, viewpoint=item.viewpoint):
                started = time.perf_counter()
                self._settled, self._in_viewpoint = core.state(), True
                try:
                    state = await process_viewpoint(core, item, detections, self.service.rank)
                finally:
                    self._in_viewpoint = False
                counters.observe("viewpoint_seconds", time.perf_counter() - started)
                counters.inc("viewpoints")
                log.info("viewpoint %d: %d frontiers, %d objects, ranker %d calls / %d failures", item.viewpoint,
                         len(state.frontiers), len(state.objects), state.ranker_calls, state.ranker_failures)
            self.service.bus.publish(keys.map_state(self.robot_id), state)
            await self.service.observe(core, item, detections)
        elif isinstance(item, PoseMessage):
            self._core_for(item.episode_id).on_pose(item)
            if item.bumped:
                counters.inc("bumps")
        else:
            feedback = item.feedback
            run_starts = feedback.target is not None
            if (self.core is None or self.core.episode_id != feedback.episode_id) and not run_starts:
                raise EpisodeError(f"no map of episode {feedback.episode_id!r} for robot {self.robot_id!r}")
            if run_starts:  # nothing of an earlier run of this id
                for key in [key for key in self._early if key[0] == feedback.episode_id]:
                    del self._early[key]
            core = self._core_for(feedback.episode_id, run_starts)
            state = core.feedback(feedback)
            if feedback.site is not None and core.viewpoints == 0:
                state = await self.service.seed(core)
            item.answer.set_result(state)
        self._dirty = True

    def _core_for(self, episode_id: str, run_starts: bool = False) -> MapperCore:
        """The map of `episode_id`: a new one for a new id, or when a run of the episode starts
        (`run_starts`: its target feedback) and the map is not blank (an earlier run's)."""
        core = self.core
        if core is not None and core.episode_id == episode_id and (core.blank or not run_starts):
            return core
        self.core = MapperCore(self.service.config, self.robot_id, episode_id)
        self.service.counters.inc("episodes")
        log.info("new map for robot %s, episode %s", self.robot_id, episode_id)
        return self.core

    # -- pairing views with detections ----------------------------------------------------------
    async def _detections_for(self, views: ViewsMessage) -> DetectionsMessage | None:
        key = (views.episode_id, views.viewpoint)
        if key in self._early:
            return self._early.pop(key)
        future = asyncio.get_running_loop().create_future()
        self._waiting[key] = future
        try:
            return await asyncio.wait_for(future, self.service.settings.mapper_detections_timeout_s)
        except asyncio.TimeoutError:
            self.service.counters.inc("detections_missing")
            log.warning("no detections for %s/%d in time: integrating without", *key)
            return None
        finally:
            self._waiting.pop(key, None)

    def on_detections(self, detections: DetectionsMessage) -> None:
        key = (detections.episode_id, detections.viewpoint)
        future = self._waiting.get(key)
        if future is not None and not future.done():
            future.set_result(detections)
            return
        core = self.core
        if (core is not None and core.episode_id == detections.episode_id and core.last_viewpoint is not None
                and detections.viewpoint <= core.last_viewpoint):
            self.service.counters.inc("detections_late")
            return
        self._early[key] = detections
        while len(self._early) > EARLY_DETECTIONS:
            self._early.popitem(last=False)
            self.service.counters.inc("detections_dropped")

    # -- snapshots -------------------------------------------------------------------------------
    @property
    def _store_key(self) -> str:
        return f"robot/{self.robot_id}"

    async def _load(self) -> None:
        store = self.service.store
        try:
            if store is not None:
                data = await store.get(self._store_key)
                if data is not None:
                    self.core = snapshot.load(data)
                    self.service.counters.inc("snapshots_resumed")
                    log.info("resumed robot %s, episode %s at viewpoint %s", self.robot_id, self.core.episode_id,
                             self.core.last_viewpoint)
        except (StoreUnavailable, ContractError) as exc:
            self.service.counters.inc("snapshot_load_failures")
            log.warning("could not resume robot %s: %s", self.robot_id, exc)
        finally:
            self.loaded.set()

    async def _persist(self) -> None:
        store, core = self.service.store, self.core
        self._dirty = False
        if store is None or core is None:
            return
        try:
            await store.set(self._store_key, snapshot.dump(core), ttl_s=self.service.settings.mapper_snapshot_ttl_s)
            self.service.counters.inc("snapshots_saved")
        except StoreUnavailable as exc:
            self.service.counters.inc("snapshot_save_failures")
            log.warning("could not save the map of robot %s: %s", self.robot_id, exc)

    def state(self) -> MapState | None:
        """The current map; while a viewpoint is half integrated (waiting for the ranker), the
        map as it was before it, so a snapshot is never half updated."""
        if self._in_viewpoint:
            return self._settled
        return self.core.state() if self.core is not None else None


class MapperService:
    """The adapters around the core; `start` declares everything on the bus."""

    def __init__(self, settings: MapperSettings, config: MapperConfig, bus: Bus, counters: Counters,
                 store: Store | None, rank: Rank,
                 set_status: Callable[[str, str], None] | None = None, mrid: Mrid | None = None) -> None:
        self.settings, self.config, self.bus, self.counters, self.store = settings, config, bus, counters, store
        self.mrid = mrid
        """The site memory the queryables answer from and viewpoints feed (swappable: an
        evaluation's sequence starts from a fresh one)."""
        self.clock: Callable[[ViewsMessage], float] = lambda views: time.time()
        """MRID's time of a viewpoint: the wall clock; an evaluation gives simulated time."""
        self._rank = rank
        self._set_status = set_status or (lambda status, detail: None)
        self.robots: dict[str, RobotMapper] = {}
        self._tasks: set[asyncio.Task] = set()

    def start(self) -> None:
        bus = self.bus
        # FIFO, not latest-only: every viewpoint and every bump must reach the map.
        for key, model, handler in ((keys.views(), ViewsMessage, self._on_views),
                                    (keys.pose(), PoseMessage, self._on_pose),
                                    (keys.detections(), DetectionsMessage, self._on_detections)):
            self._spawn(bus.subscribe(key, model, latest=False, capacity=256).serve(handler))
        bus.queryable(keys.mapper("snapshot"), SnapshotQuery, self._snapshot)
        bus.queryable(keys.mapper("feedback"), FrontierFeedback, self._feedback)
        if self.mrid is not None:
            bus.queryable(keys.mapper("recall"), RecallQuery, lambda query, key: self.mrid.recall(query))
            bus.queryable(keys.mapper("absent"), AbsenceReport, lambda report, key: self.mrid.absent(report))
            bus.queryable(keys.mapper("qom"), QomQuery, lambda query, key: self.mrid.qom(query))

    async def observe(self, core: MapperCore, views: ViewsMessage, detections: DetectionsMessage | None) -> None:
        """Feed MRID with a viewpoint just mapped (its episode's site, if any); a failure is
        counted and logged, never the viewpoint's."""
        if self.mrid is None or core.site is None:
            return
        try:
            await self.mrid.observe_viewpoint(core, views, detections, self.clock(views))
        except Exception:
            self.counters.inc("mrid_failures")
            log.exception("MRID could not take viewpoint %d of %s", views.viewpoint, views.episode_id)

    async def seed(self, core: MapperCore) -> MapState:
        """A site episode starts from the site's map (MRID, memory on); a failure is counted and
        the episode starts with an empty grid."""
        if self.mrid is not None:
            try:
                await self.mrid.seed(core)
            except Exception:
                self.counters.inc("mrid_failures")
                log.exception("MRID could not seed the map of %s", core.episode_id)
        return core.state()

    async def close(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def _spawn(self, coroutine) -> asyncio.Task:
        task = asyncio.ensure_future(coroutine)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    def robot(self, robot_id: str) -> RobotMapper:
        mapper = self.robots.get(robot_id)
        if mapper is None:
            mapper = self.robots[robot_id] = RobotMapper(robot_id, self)
            self._spawn(mapper.work())
        return mapper

    async def rank(self, request: RankRequest) -> RankResponse:
        """The ranker call, counted; a failure propagates to `process_viewpoint` (neutral score)."""
        self.counters.inc("ranker_requests")
        try:
            response = await self._rank(request)
        except Exception as exc:
            self.counters.inc("ranker_failures")
            self._set_status("degraded", f"ranker failing: {exc}")
            raise
        self._set_status("ok", "")
        return response

    # -- adapters ----------------------------------------------------------------------------------
    def _checked_robot(self, key: str, message_robot: str) -> RobotMapper | None:
        robot_id = keys.robot_of(key)
        if message_robot != robot_id:
            self.counters.inc("input_rejected", kind="robot_mismatch")
            log.warning("dropped a message of robot %s on %s", message_robot, key)
            return None
        return self.robot(robot_id)

    async def _on_views(self, received: Received[ViewsMessage]) -> None:
        mapper = self._checked_robot(received.key, received.message.robot_id)
        if mapper is not None:
            mapper.queue.put_nowait(received.message)

    async def _on_pose(self, received: Received[PoseMessage]) -> None:
        mapper = self._checked_robot(received.key, received.message.robot_id)
        if mapper is not None:
            mapper.queue.put_nowait(received.message)

    async def _on_detections(self, received: Received[DetectionsMessage]) -> None:
        mapper = self._checked_robot(received.key, received.message.robot_id)
        if mapper is not None:
            mapper.on_detections(received.message)

    async def _snapshot(self, query: SnapshotQuery, key: str) -> MapState:
        mapper = self.robot(keys.robot_of(key))
        await mapper.loaded.wait()
        state = mapper.state()
        if state is None or (query.episode_id is not None and state.episode_id != query.episode_id):
            raise EpisodeError(f"no map of episode {query.episode_id or '(any)'} for robot {mapper.robot_id!r}")
        return state

    async def _feedback(self, feedback: FrontierFeedback, key: str) -> MapState:
        mapper = self.robot(keys.robot_of(key))
        answer = asyncio.get_running_loop().create_future()
        mapper.queue.put_nowait(_Feedback(feedback, answer))
        return await answer


async def main(ctx: ServiceContext[MapperSettings], http_host: str | None = None, http_port: int | None = None,
               ranker_transport: httpx.AsyncBaseTransport | None = None) -> MapperService:
    """The mapper on `ctx.bus`; returns the service. `ranker_transport` carries the ranker
    client's requests instead of the network (the in-process evaluation gives an
    `httpx.ASGITransport` to the ranker's app: the same client, no socket)."""
    settings = ctx.settings
    config = settings.mapper_config()
    token = settings.ranker_auth_token.get_secret_value() if settings.ranker_auth_token else None
    client = RankerClient(settings.ranker_url, settings.mapper_ranker_timeout_s, token, transport=ranker_transport)
    store = open_store(settings.redis_url, "lgr:mapper") if settings.redis_url else None

    def set_status(status: str, detail: str) -> None:
        ctx.status, ctx.detail = status, detail  # type: ignore[assignment]

    mrid = Mrid(open_store(settings.redis_url, "lgr:mrid"), settings.mrid_config(), counters=ctx.counters,
                ttl_s=settings.mapper_mrid_ttl_s)
    service = MapperService(settings, config, ctx.bus, ctx.counters, store, client.rank, set_status, mrid=mrid)
    service.start()
    port = http_port if http_port is not None else settings.mapper_http_port
    if port is not None:
        from lgr_mapper.mrid.serve import serve_api

        http_token = settings.mapper_http_token.get_secret_value() if settings.mapper_http_token else None
        await serve_api(ctx, mrid, http_host or settings.mapper_http_host, port, http_token)
    ctx.on_stop(client.aclose)
    if store is not None:
        ctx.on_stop(store.close)
    ctx.on_stop(service.close)
    log.info("mapper ready: ranker at %s, snapshots %s", settings.ranker_url,
             "in Redis" if store is not None else "off (no LGR_REDIS_URL)")
    ctx.status = "ok"
    return service
