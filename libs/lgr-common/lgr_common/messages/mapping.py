"""`lgr/{r}/map`: the mapper's picture of the world, published after each viewpoint.

Grid convention (one place, see `lgr_common.geometry.GridFrame`): `grid[row, col]`, row along
world z and col along world x; cell (0, 0) has its corner at `origin` = (x, z); cell centres
are at origin + (index + 0.5) * resolution.
"""

from __future__ import annotations

from enum import IntEnum
from typing import Annotated, Literal

from pydantic import Field

from lgr_common.messages.base import EncodedArray, Message, Model
from lgr_common.messages.sensing import Finite, RobotPose


class CellState(IntEnum):
    UNKNOWN = 0
    FREE = 1
    OCCUPIED = 2


class GridInfo(Model):
    origin_x: Finite
    origin_z: Finite
    resolution_m: Annotated[float, Field(gt=0)]
    rows: Annotated[int, Field(ge=0)]
    cols: Annotated[int, Field(ge=0)]


class Frontier(Model):
    id: Annotated[int, Field(ge=0)]
    """Stable across updates: a frontier that moves a little keeps its id and its score."""
    cells: EncodedArray
    """(N, 2) int32 array of (row, col)."""
    size: Annotated[int, Field(ge=0)]
    representative: tuple[int, int]
    """A reachable free cell (row, col) of the frontier, the navigator's goal for it."""
    representative_xz: tuple[Finite, Finite]
    score: Finite
    """Fused reciprocal-rank score, aggregated over the frontier's cells."""
    age: Annotated[int, Field(ge=0)]
    """Viewpoints since the frontier entered the list."""


class ObjectInstance(Model):
    id: Annotated[int, Field(ge=0)]
    label: str
    position: tuple[Finite, Finite, Finite]
    count: Annotated[int, Field(ge=1)]
    """Detections fused into this instance."""
    score: Annotated[float, Field(ge=0, le=1)]
    first_viewpoint: Annotated[int, Field(ge=0)]
    last_viewpoint: Annotated[int, Field(ge=0)]


RankStatus = Literal["ok", "repaired", "fallback", "neutral"]
"""Parse status of the ranker's answer; `neutral` means the ranker failed (degraded mode)."""


class ViewpointRanking(Model):
    """The ranking of the views of one viewpoint, as fused into the score map."""

    viewpoint: Annotated[int, Field(ge=0)]
    position: tuple[Finite, Finite]
    headings_deg: list[Finite]
    """Heading of each view, in view-index order."""
    ranking: list[int]
    """View indices, best first."""
    scores: list[Finite]
    """Reciprocal-rank score of each view, in view-index order."""
    rooms: list[str] = Field(default_factory=list)
    status: RankStatus = "ok"
    llm_calls: Annotated[int, Field(ge=0)] = 0
    sector_deg: Annotated[float, Field(gt=0, le=360)] = 45.0
    range_m: Annotated[float, Field(gt=0)] = 5.0


class MapState(Message):
    robot_id: str
    episode_id: str
    viewpoint: Annotated[int, Field(ge=0)]
    """The index of the last integrated viewpoint (0 also before any: see `viewpoints`)."""
    viewpoints: Annotated[int, Field(ge=0)] = 0
    """Viewpoints integrated in this map: 0 before the first, even where a site map (MRID) already
    fills the grid. A mapper that restarted without its snapshot counts those since."""
    pose: RobotPose
    grid_info: GridInfo
    grid: EncodedArray
    """(rows, cols) uint8 of CellState."""
    score_map: EncodedArray | None = None
    """(rows, cols) float32 fused score map (the paper's query-based occupancy map)."""
    frontiers: list[Frontier] = Field(default_factory=list)
    objects: list[ObjectInstance] = Field(default_factory=list)
    ranking: ViewpointRanking | None = None
    """The ranking of the last viewpoint."""
    unreachable: list[int] = Field(default_factory=list)
    """Frontier ids blacklisted as unreachable."""
    ranker_calls: Annotated[int, Field(ge=0)] = 0
    """Ranking requests sent for this episode so far."""
    ranker_failures: Annotated[int, Field(ge=0)] = 0
    """Of those, how many failed and were scored neutrally (degraded mode)."""


class SnapshotQuery(Message):
    """`lgr/{r}/mapper/snapshot`: ask for the full map state of the robot's current episode."""

    episode_id: str | None = None


class FrontierFeedback(Message):
    """`lgr/{r}/mapper/feedback`: the navigator reports frontiers it cannot reach; the answer is
    the updated MapState."""

    episode_id: str
    unreachable: list[Annotated[int, Field(ge=0)]] = Field(default_factory=list)
    pose: RobotPose | None = None
    target: Annotated[str, Field(min_length=1, max_length=100)] | None = None
    """The episode's target ("toilet"): the navigator sends it once, before the first capture,
    so the mapper can ask the ranker. A feedback with a target starts a run of the episode: a new
    map for a new id, and for an id whose map already holds something (a run again)."""
    site: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.:\-]+$")] | None = None
    """With the target: the site (house world frame) the episode runs in; the mapper then feeds
    this episode's detections and negative observations into the site's MRID memory. None: no
    memory is fed (the behaviour before MRID)."""
