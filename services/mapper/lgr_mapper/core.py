"""The mapper core: one episode's map, pure (contract models and arrays in, values out).

    core = MapperCore(config, robot_id, episode_id, target="toilet")
    state = await process_viewpoint(core, views, detections, rank)   # rank: RankRequest -> RankResponse

`process_viewpoint` is what both the service and the in-process evaluation run; the steps it
wraps (`integrate`, then `fuse` of every request in request order) are public for callers that
drive the ranker themselves. Everything is deterministic: the same messages in the same order
give the same map, whatever order the ranker's answers arrive in.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
from collections.abc import Awaitable, Callable
from dataclasses import dataclass

import numpy as np

from lgr_common.errors import ContractError, EpisodeError
from lgr_common.geometry import GridFrame
from lgr_common.messages import (
    DetectionsMessage,
    EncodedArray,
    Frontier,
    FrontierFeedback,
    GridInfo,
    MapState,
    PoseMessage,
    RankCandidate,
    RankRequest,
    RankResponse,
    RobotPose,
    ViewpointRanking,
    ViewsMessage,
    rank_distribution,
    reciprocal_scores,
)
from lgr_common.robot import bumper_contact

from lgr_mapper.config import MapperConfig
from lgr_mapper.frontier_list import FrontierList, ListUpdate, TrackedFrontier, wants_list_query
from lgr_mapper.frontiers import extract_frontiers
from lgr_mapper.grid import regrid
from lgr_mapper.objects import ObjectMemory
from lgr_mapper.occupancy import OccupancyGrid, scan_view
from lgr_mapper.score_map import ScoreMap, is_permutation, ranking_order

log = logging.getLogger(__name__)

Rank = Callable[[RankRequest], Awaitable[RankResponse]]

VIEW_PREFIX, FRONTIER_PREFIX = "v", "f"
"""Candidate ids: `v{view index}` in a viewpoint's request, `f{frontier id}` in a list query."""


@dataclass(frozen=True)
class _Pending:
    """What a request sent in `integrate` was about, for `fuse`."""

    kind: str  # "views" or "frontiers"
    viewpoint: int
    position: tuple[float, float]
    headings_deg: list[float]
    frontier_ids: list[int]


class MapperCore:
    """One robot's map of one episode: occupancy grid, frontier list, score map, object memory."""

    def __init__(self, config: MapperConfig, robot_id: str, episode_id: str, target: str | None = None) -> None:
        self.config = config
        self.robot_id = robot_id
        self.episode_id = episode_id
        self.target = target
        """The episode's target; without one no ranking is asked (the map is still built)."""
        self.site: str | None = None
        """The site (house world frame) whose MRID memory this episode feeds; None: none."""
        self.occupancy = OccupancyGrid(config)
        self.score_map = ScoreMap(fusion=config.score_fusion)
        self.frontiers = FrontierList(config)
        self.objects = ObjectMemory(config.object_merge_m, config.min_detection_score)
        self.pose = RobotPose(x=0.0, z=0.0)
        self.viewpoints = 0
        """Viewpoints integrated so far."""
        self.last_viewpoint: int | None = None
        self.ranking: ViewpointRanking | None = None
        self.ranker_calls = 0
        self.ranker_failures = 0
        self._pending: dict[str, _Pending] = {}
        self._state: MapState | None = None
        self.seeded_cells = 0
        """Known cells of the site map this episode started from (0: an empty grid)."""

    @property
    def blank(self) -> bool:
        """Nothing observed yet: no viewpoint, bumper contact or site map (the grid has no frame)."""
        return self.occupancy.frame is None

    # -- the site map ------------------------------------------------------------------------------
    def seed_map(self, frame: GridFrame, logodds: np.ndarray) -> None:
        """Start from a prior occupancy (MRID's site map: `frame` at this map's resolution, its
        log-odds): the grid grows to hold it and every cell this episode has not observed takes
        the prior (`OccupancyGrid.seed`; the first live observation of a cell replaces it).
        Raises ContractError for a prior of another resolution or shape (nothing changes)."""
        res = self.config.resolution_m
        if not math.isclose(frame.resolution, res, rel_tol=1e-6):
            raise ContractError(f"site map at {frame.resolution} m, this map at {res} m")
        if logodds.shape != (frame.rows, frame.cols):
            raise ContractError(f"site map of {logodds.shape} cells on a grid of {(frame.rows, frame.cols)}")
        if frame.rows == 0 or frame.cols == 0:
            return
        self._grow((frame.origin_x, frame.origin_z, frame.origin_x + frame.cols * res,
                    frame.origin_z + frame.rows * res))
        own: GridFrame = self.occupancy.frame  # type: ignore[assignment]
        prior = np.zeros(self.occupancy.shape, dtype=np.float32)
        r = round((frame.origin_z - own.origin_z) / res)
        c = round((frame.origin_x - own.origin_x) / res)
        prior[r:r + frame.rows, c:c + frame.cols] = logodds
        self.occupancy.seed(prior)
        self.seeded_cells = int(np.count_nonzero(logodds))
        if self.viewpoints:
            self._update_frontiers()
        self._state = None

    # -- viewpoints --------------------------------------------------------------------------------
    def integrate(self, views: ViewsMessage, detections: DetectionsMessage | None) -> list[RankRequest]:
        """Add one viewpoint to the map; returns the ranking requests to send for it (the views,
        then the frontier list when it is short), none without a target.

        Raises ContractError (and changes nothing) for views of another robot or episode, for
        detections of another viewpoint, or for a view whose depth cannot be read."""
        self._check(views.robot_id, views.episode_id, "views")
        if detections is not None and (detections.robot_id, detections.episode_id, detections.viewpoint) != (
                views.robot_id, views.episode_id, views.viewpoint):
            raise ContractError(f"detections of {detections.episode_id}/{detections.viewpoint} "
                                f"do not belong to views of {views.episode_id}/{views.viewpoint}")
        scans = [scan_view(view, self.config) for view in views.views]  # all decoded before any change
        robot = (views.pose.x, views.pose.z)
        reach = self.config.robot_radius_m
        boxes = np.array([scan.bounds() for scan in scans] + [(robot[0] - reach, robot[1] - reach,
                                                               robot[0] + reach, robot[1] + reach)])
        self._grow((boxes[:, 0].min(), boxes[:, 1].min(), boxes[:, 2].max(), boxes[:, 3].max()))
        self.occupancy.integrate(scans, footprint_xz=robot)
        if detections is not None:
            self.objects.add(detections)
        self.pose = views.pose
        self.viewpoints += 1
        self.last_viewpoint = views.viewpoint
        self._update_frontiers()
        self.score_map.decay(self.config.score_decay)
        self.frontiers.decay(self.config.score_decay)
        self._state = None
        self._pending.clear()
        return self._requests(views, detections)

    def _update_frontiers(self) -> ListUpdate:
        assert self.occupancy.frame is not None
        clearance = math.ceil(self.config.robot_radius_m / self.config.resolution_m)
        clusters = extract_frontiers(self.occupancy.states(), clearance)
        update = self.frontiers.update(clusters, self.occupancy.frame, (self.pose.x, self.pose.z), self.viewpoints)
        log.debug("frontiers: +%s ~%s -%s", update.added, update.continued, update.removed)
        return update

    def _requests(self, views: ViewsMessage, detections: DetectionsMessage | None) -> list[RankRequest]:
        if self.target is None:
            return []
        position = (views.pose.x, views.pose.z)
        ordered = sorted(views.views, key=lambda v: v.index)
        candidates = [RankCandidate(id=f"{VIEW_PREFIX}{v.index}", heading_deg=v.heading_deg,
                                    objects=self._view_objects(detections, v.index),
                                    frontier_cells=self.frontier_cells_towards(position, v.heading_deg))
                      for v in ordered]
        requests = [(self._request(candidates),
                     _Pending("views", views.viewpoint, position, [v.heading_deg for v in ordered], []))]
        if wants_list_query(len(self.frontiers), self.config.list_query_max_frontiers):
            frame = self.occupancy.frame
            assert frame is not None
            frontier_candidates = []
            for frontier in self.frontiers:
                x, z = frame.to_world(*frontier.representative)
                frontier_candidates.append(RankCandidate(
                    id=f"{FRONTIER_PREFIX}{frontier.id}",
                    heading_deg=math.degrees(math.atan2(x - position[0], z - position[1])) % 360.0,
                    objects=self.objects.labels_near(x, z, self.config.list_objects_k,
                                                     self.config.list_objects_radius_m)))
            requests.append((self._request(frontier_candidates),
                             _Pending("frontiers", views.viewpoint, position, [], self.frontiers.ids())))
        for request, pending in requests:
            self._pending[request.request_id] = pending  # type: ignore[index]
        return [request for request, _ in requests]

    def frontier_cells_towards(self, position: tuple[float, float], heading_deg: float) -> int:
        """How many cells of the current frontiers lie in a view's sector: the cells of every
        frontier whose representative's bearing from `position` is within half a sector of the
        view's heading (what the ranker's exploration term reads)."""
        frame = self.occupancy.frame
        if frame is None:
            return 0
        cells = 0
        for frontier in self.frontiers:
            x, z = frame.to_world(*frontier.representative)
            bearing = math.degrees(math.atan2(x - position[0], z - position[1])) % 360.0
            if abs((bearing - heading_deg + 180.0) % 360.0 - 180.0) <= self.config.sector_deg / 2:
                cells += len(frontier.cells)
        return cells

    def _view_objects(self, detections: DetectionsMessage | None, index: int) -> list[str]:
        if detections is None:
            return []
        labels: list[str] = []
        for view in detections.views:
            if view.index == index:
                reach = self.config.view_objects_range_m
                for detection in view.detections:
                    if reach is not None and detection.range_m is not None and detection.range_m > reach:
                        continue
                    if detection.score >= self.config.min_detection_score and detection.label not in labels:
                        labels.append(detection.label)
        return labels

    def _request(self, candidates: list[RankCandidate]) -> RankRequest:
        request = RankRequest(target=self.target, candidates=candidates, room_categories=list(self.config.room_categories),
                              rrf_k=self.config.rrf_k, prompt_style=self.config.prompt_style)
        # The id names the content (not the episode and viewpoint): the same episode id is run
        # once per policy, and an idempotency key must never return another request's answer.
        digest = hashlib.blake2s(request.model_dump_json().encode(), digest_size=16).hexdigest()
        return request.model_copy(update={"request_id": f"lgr-mapper-{digest}"})

    # -- rankings ----------------------------------------------------------------------------------
    def fuse(self, request: RankRequest, response: RankResponse | None) -> None:
        """Fuse the ranker's answer to a request from the last `integrate`; None means the ranker
        failed (timeout, error): the request is scored neutrally (adds nothing, so the
        navigator's distance weighting alone decides) and counted as a failure."""
        pending = self._pending.pop(request.request_id or "", None)
        if pending is None:
            raise ContractError(f"request {request.request_id!r} was not asked by the last integrate")
        self.ranker_calls += 1
        order = ranking_order(request, response) if response is not None else None
        if order is None:
            self.ranker_failures += 1
        scores = self.view_scores(request, response, order)
        if pending.kind == "views":
            self._fuse_views(pending, request, response, order, scores)
        elif order is not None:
            for frontier_id, score in zip(pending.frontier_ids, scores):
                self.frontiers.add_list_score(frontier_id, score)
        self._state = None

    def view_scores(self, request: RankRequest, response: RankResponse | None, order: list[int] | None) -> list[float]:
        """What each candidate adds to the map (`MapperConfig.score_source`), in candidate order;
        zeros for a failed ranking."""
        if order is None or response is None:
            return [0.0] * len(request.candidates)
        if self.config.score_source == "rank":
            return reciprocal_scores(order, self.config.rrf_k)
        if response.knowledge is None:
            return rank_distribution(len(order), order, self.config.rrf_k)
        return [max(0.0, float(response.knowledge.get(c.id, 0.0))) for c in request.candidates]

    def _fuse_views(self, pending: _Pending, request: RankRequest, response: RankResponse | None,
                    order: list[int] | None, scores: list[float]) -> None:
        indices = [int(c.id[len(VIEW_PREFIX):]) for c in request.candidates]
        if order is None or response is None:
            status, rooms, ranking, llm_calls = "neutral", [], indices, 0
        else:
            status = response.parse.status if is_permutation(request, response) else "repaired"
            rooms = [response.rooms.get(c.id, "") for c in request.candidates]
            ranking, llm_calls = [indices[i] for i in order], response.llm_calls
            assert self.occupancy.frame is not None
            self.score_map.add_viewpoint(self.occupancy.frame, pending.position, pending.headings_deg, scores,
                                         self.config.sector_deg, self.config.score_range_m)
        self.ranking = ViewpointRanking(
            viewpoint=pending.viewpoint, position=pending.position, headings_deg=pending.headings_deg,
            ranking=ranking, scores=scores, rooms=rooms, status=status, llm_calls=llm_calls,
            sector_deg=self.config.sector_deg, range_m=self.config.score_range_m,
        )

    # -- between viewpoints ------------------------------------------------------------------------
    def on_pose(self, pose: PoseMessage) -> None:
        """The robot moved: remember the pose, mark a bumper contact occupied, drop the frontiers
        it reached."""
        self._check(pose.robot_id, pose.episode_id, "pose")
        self.pose = pose.pose
        if pose.bumped:
            contact = pose.contact_xz or bumper_contact(pose.pose, self.config.robot_radius_m)
            reach = self.config.bump_radius_m
            self._grow((contact[0] - reach, contact[1] - reach, contact[0] + reach, contact[1] + reach))
            self.occupancy.mark_contact(*contact)
        if self.occupancy.frame is not None:
            self.frontiers.remove_reached(self.occupancy.frame, (pose.pose.x, pose.pose.z))
        self._state = None

    def mark_unreachable(self, frontier_ids: list[int]) -> None:
        self.frontiers.mark_unreachable(frontier_ids)
        self._state = None

    def feedback(self, feedback: FrontierFeedback) -> MapState:
        """The navigator's feedback: the target (if given), unreachable frontiers, the pose."""
        if feedback.episode_id != self.episode_id:
            raise EpisodeError(f"feedback for episode {feedback.episode_id!r}; the map is of {self.episode_id!r}")
        if feedback.target is not None:
            self.target = feedback.target
        if feedback.site is not None:
            self.site = feedback.site
        if feedback.pose is not None:
            self.pose = feedback.pose
        self.mark_unreachable(feedback.unreachable)
        return self.state()

    # -- output ------------------------------------------------------------------------------------
    def frontier_score(self, frontier: TrackedFrontier) -> float:
        """The fused score of a frontier: the score map aggregated over its cells, with what the
        list queries gave its id. `sum` adds them (the paper); `mean` averages every reciprocal
        rank the frontier received, from view sectors (the cells' mean count of rankings) and
        list queries alike."""
        mapped = self.score_map.aggregate(frontier.cells, self.config.score_aggregation)
        if self.config.score_fusion == "sum":
            return mapped + frontier.list_score
        rankings = self.score_map.rankings_at(frontier.cells)
        total = rankings + frontier.list_count
        return (mapped * rankings + frontier.list_score) / total if total > 0 else 0.0

    def state(self) -> MapState:
        """The map as published on `lgr/{r}/map` (cached until the next change)."""
        if self._state is not None:
            return self._state
        frame = self.occupancy.frame
        frontiers = []
        if frame is not None:
            for f in self.frontiers:
                score = self.frontier_score(f)
                frontiers.append(Frontier(
                    id=f.id, cells=EncodedArray.from_numpy(f.cells.astype(np.int32)), size=len(f.cells),
                    representative=f.representative, representative_xz=frame.to_world(*f.representative),
                    score=score, age=self.viewpoints - f.entered))
        info = frame.info() if frame is not None else GridInfo(origin_x=0.0, origin_z=0.0,
                                                               resolution_m=self.config.resolution_m, rows=0, cols=0)
        self._state = MapState(
            robot_id=self.robot_id, episode_id=self.episode_id, viewpoint=self.last_viewpoint or 0,
            viewpoints=self.viewpoints, pose=self.pose,
            grid_info=info, grid=EncodedArray.from_numpy(self.occupancy.states()),
            score_map=EncodedArray.from_numpy(self.score_map.fused()), frontiers=frontiers,
            objects=self.objects.instances(), ranking=self.ranking, unreachable=list(self.frontiers.unreachable),
            ranker_calls=self.ranker_calls, ranker_failures=self.ranker_failures,
        )
        return self._state

    # -- helpers -----------------------------------------------------------------------------------
    def _check(self, robot_id: str, episode_id: str, what: str) -> None:
        if (robot_id, episode_id) != (self.robot_id, self.episode_id):
            raise ContractError(f"{what} of {robot_id}/{episode_id} sent to the map of "
                                f"{self.robot_id}/{self.episode_id}")

    def _grow(self, bounds: tuple[float, float, float, float]) -> None:
        offset = self.occupancy.ensure(bounds)
        if offset is None:
            return
        frame: GridFrame = self.occupancy.frame  # type: ignore[assignment]
        self.score_map.values = regrid(self.score_map.values, offset, (frame.rows, frame.cols), 0.0)
        self.score_map.weights = regrid(self.score_map.weights, offset, (frame.rows, frame.cols), 0.0)
        self.frontiers.shift(offset)


async def process_viewpoint(core: MapperCore, views: ViewsMessage, detections: DetectionsMessage | None,
                            rank: Rank) -> MapState:
    """Integrate a viewpoint, ask every ranking it needs (concurrently), fuse the answers in
    request order, and return the new map. A `rank` that raises or times out counts as a
    ranker failure: that request is scored neutrally and the episode goes on."""
    requests = core.integrate(views, detections)
    responses = await asyncio.gather(*(_rank_or_none(rank, request) for request in requests))
    for request, response in zip(requests, responses):
        core.fuse(request, response)
    return core.state()


async def _rank_or_none(rank: Rank, request: RankRequest) -> RankResponse | None:
    try:
        return await rank(request)
    except asyncio.CancelledError:
        raise
    except Exception as exc:  # any failure of the ranker degrades to a neutral score
        log.warning("ranking failed, scoring neutrally: %s: %s", type(exc).__name__, exc)
        return None
