"""A core's whole state as bytes, for Redis: a restarted mapper resumes the episode exactly.

The arrays travel raw-bit-exact (float32 log-odds and scores, zlib-compressed) inside an LGR
frame (`lgr_common.wire`), so a resumed core continues as if it had never stopped.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lgr_common import wire
from lgr_common.geometry import GridFrame
from lgr_common.messages import EncodedArray, GridInfo, Message, Model, ObjectInstance, RobotPose, ViewpointRanking

from lgr_mapper.config import MapperConfig
from lgr_mapper.core import MapperCore
from lgr_mapper.frontier_list import FrontierList, SuppressReason, Suppressed, TrackedFrontier
from lgr_mapper.objects import ObjectMemory
from lgr_mapper.occupancy import OccupancyGrid
from lgr_mapper.score_map import ScoreMap


class FrontierRecord(Model):
    id: int
    cells: EncodedArray
    centroid_xz: tuple[float, float]
    representative: tuple[int, int]
    list_score: float
    entered: int
    list_count: float = 0.0


class SuppressedRecord(Model):
    frontier_id: int
    x: float
    z: float
    reason: SuppressReason


class CoreSnapshot(Message):
    config: dict[str, Any]
    robot_id: str
    episode_id: str
    target: str | None
    site: str | None = None
    viewpoints: int
    last_viewpoint: int | None
    pose: RobotPose
    grid_info: GridInfo | None
    logodds: EncodedArray
    contact: EncodedArray
    observed: EncodedArray | None = None
    """The cells this episode's views updated (absent in older snapshots: the non-zero cells)."""
    seeded_cells: int = 0
    score_map: EncodedArray
    score_weights: EncodedArray | None = None
    """The score map's ranking counts (absent in snapshots of older versions: zeros)."""
    frontiers: list[FrontierRecord]
    next_frontier_id: int
    suppressed: list[SuppressedRecord]
    unreachable: list[int]
    objects: list[ObjectInstance]
    ranking: ViewpointRanking | None
    ranker_calls: int
    ranker_failures: int


def dump(core: MapperCore) -> bytes:
    frame = core.occupancy.frame
    snapshot = CoreSnapshot(
        config=core.config.to_dict(), robot_id=core.robot_id, episode_id=core.episode_id, target=core.target, site=core.site,
        viewpoints=core.viewpoints, last_viewpoint=core.last_viewpoint, pose=core.pose,
        grid_info=frame.info() if frame is not None else None,
        logodds=EncodedArray.from_numpy(core.occupancy.logodds),
        contact=EncodedArray.from_numpy(core.occupancy.contact.astype(np.uint8)),
        observed=EncodedArray.from_numpy(core.occupancy.observed.astype(np.uint8)), seeded_cells=core.seeded_cells,
        score_map=EncodedArray.from_numpy(core.score_map.values),
        score_weights=EncodedArray.from_numpy(core.score_map.weights),
        frontiers=[FrontierRecord(id=f.id, cells=EncodedArray.from_numpy(f.cells), centroid_xz=f.centroid_xz,
                                  representative=f.representative, list_score=f.list_score, entered=f.entered,
                                  list_count=f.list_count)
                   for f in core.frontiers],
        next_frontier_id=core.frontiers.next_id,
        suppressed=[SuppressedRecord(frontier_id=s.frontier_id, x=s.x, z=s.z, reason=s.reason)
                    for s in core.frontiers.suppressed],
        unreachable=list(core.frontiers.unreachable), objects=core.objects.instances(), ranking=core.ranking,
        ranker_calls=core.ranker_calls, ranker_failures=core.ranker_failures,
    )
    return wire.encode(snapshot)


def load(data: bytes) -> MapperCore:
    """The core `dump` saved. Raises ContractError for bytes that are not a valid snapshot."""
    s = wire.decode(CoreSnapshot, data)
    config = MapperConfig.from_dict(s.config)
    core = MapperCore(config, s.robot_id, s.episode_id, target=s.target)
    core.site = s.site
    frame = GridFrame.from_info(s.grid_info) if s.grid_info is not None else None
    observed = s.observed.to_numpy().astype(bool) if s.observed is not None else None
    core.occupancy = OccupancyGrid(config, frame, s.logodds.to_numpy().copy(), s.contact.to_numpy().astype(bool),
                                   observed)
    core.seeded_cells = s.seeded_cells
    values = s.score_map.to_numpy().copy()
    weights = s.score_weights.to_numpy().copy() if s.score_weights is not None else np.zeros_like(values)
    core.score_map = ScoreMap(values, weights, fusion=config.score_fusion)
    core.frontiers = FrontierList(
        config,
        [TrackedFrontier(f.id, f.cells.to_numpy().copy(), f.centroid_xz, f.representative, f.list_score, f.entered,
                         f.list_count)
         for f in s.frontiers],
        [Suppressed(r.frontier_id, r.x, r.z, r.reason) for r in s.suppressed],
        s.unreachable, s.next_frontier_id,
    )
    core.objects = ObjectMemory(config.object_merge_m, config.min_detection_score, s.objects)
    core.pose, core.viewpoints, core.last_viewpoint = s.pose, s.viewpoints, s.last_viewpoint
    core.ranking, core.ranker_calls, core.ranker_failures = s.ranking, s.ranker_calls, s.ranker_failures
    return core
