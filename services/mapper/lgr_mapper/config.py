"""The mapper core's configuration: a plain, frozen, validated value (no environment reads).

`MapperSettings.mapper_config()` builds one from `LGR_MAPPER_*` variables; tests and the
in-process evaluation build one directly. Every field has a default that reproduces the paper.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, Literal

from lgr_common.messages import PAPER_ROOM_CATEGORIES
from lgr_common.robot import ROBOT

Aggregation = Literal["max", "mean", "sum"]
AGGREGATIONS: tuple[str, ...] = ("max", "mean", "sum")
Fusion = Literal["sum", "mean"]
FUSIONS: tuple[str, ...] = ("sum", "mean")
ScoreSource = Literal["rank", "knowledge"]
SCORE_SOURCES: tuple[str, ...] = ("rank", "knowledge")


@dataclass(frozen=True)
class MapperConfig:
    # -- occupancy grid ---------------------------------------------------------------------------
    resolution_m: float = 0.05
    obstacle_min_height_m: float = 0.1
    """Points below this height are floor: they free the ray, they are not obstacles."""
    obstacle_max_height_m: float = 1.6
    """Points above this height are ceiling (or too high to block the robot)."""
    max_range_m: float = 5.0
    """Depth is trusted up to this range (further capped by each view's `depth_max_m`)."""
    row_stride: int = 2
    """Depth rows used to find obstacles: every `row_stride`-th row (1.2 cm apart at 5 m for 2)."""
    logodds_hit: float = 0.85
    logodds_miss: float = -0.4
    logodds_min: float = -2.0
    logodds_max: float = 3.5
    occupied_threshold: float = 0.5
    """A cell is occupied when its log-odds is at least this."""
    free_threshold: float = -0.3
    """A cell is free when its log-odds is at most this; between the thresholds it is unknown."""
    grow_margin_m: float = 2.0
    """When the grid must grow it grows by this much beyond what is needed, so it rarely grows."""
    robot_radius_m: float = ROBOT.radius_m
    bump_radius_m: float = 0.05
    """Cells within this radius of a bumper contact are marked occupied for the whole episode."""
    # -- frontiers and the frontier list ----------------------------------------------------------
    min_frontier_cells: int = 8
    frontier_match_radius_m: float = 1.0
    """A new frontier whose centroid is within this distance of an old one (and overlaps it best)
    keeps the old id and list score."""
    reach_radius_m: float = 0.5
    """A frontier whose representative cell is this close to the robot counts as reached."""
    suppress_radius_m: float = 1.0
    """Reached or unreachable frontiers are remembered by location: a new frontier whose centroid
    lies this close to one of them does not enter the list."""
    list_query_max_frontiers: int = 0
    """When the list holds 2..this many frontiers, all are ranked in one list query (0 = never).
    The paper's frontier-list query (5 here before issue 13) is off by default: with the
    embedding ranker its rankings are at chance and only add noise to the fused scores (tuning
    set, lgr-fused, 40 paired episodes: +0.048 [−0.008, +0.109] SPL without them)."""
    list_objects_k: int = 8
    list_objects_radius_m: float = 4.0
    """A frontier is described to the ranker by the `list_objects_k` nearest remembered objects
    within this distance of its representative cell."""
    view_objects_range_m: float | None = None
    """A view is described to the ranker by the objects detected in it at most this far away
    (None: all of them, the paper's view-to-prompt)."""
    # -- score map (the paper's query-based occupancy map) ----------------------------------------
    score_source: ScoreSource = "rank"
    """What a view adds to its sector: `rank`, the reciprocal rank 1 / (k + r) of its place in
    the ranking (the paper's RRF), or `knowledge`, the ranker's P(target | view)
    (`RankResponse.knowledge`: magnitudes kept, no exploration term in it; a ranker that answers
    none, an old `/v1` server, gives its ranking's normalised reciprocal ranks)."""
    rrf_k: float = 0.0
    """Reciprocal rank 1 / (k + r); 0 reproduces the paper."""
    sector_deg: float = ROBOT.camera_hfov_deg
    """Width of a ranked view's sector on the score map (the views' HFOV in the paper)."""
    score_range_m: float = 5.0
    score_aggregation: Aggregation = "mean"
    score_fusion: Fusion = "mean"
    """How a cell's rankings over viewpoints combine: `sum` (the paper's plain addition) or
    `mean` (the sum divided by the number of rankings the cell received). A sum grows with how
    often a place was looked at, not with how promising it is: frontiers the robot saw from many
    viewpoints outscore a new one ranked first once, and the scores outgrow w(d). The mean keeps
    every score in [1/(k+N), 1/(k+1)], whatever the history (mapper README, "Mean fusion")."""
    score_decay: float = 1.0
    """Before each viewpoint's ranking is added, older scores are multiplied by this (1 = the
    paper's plain sum)."""
    room_categories: tuple[str, ...] = field(default=PAPER_ROOM_CATEGORIES)
    prompt_style: Literal["paper", "compact"] | None = None
    """None: the ranker's own default."""
    # -- object memory ----------------------------------------------------------------------------
    object_merge_m: float = 1.0
    """Detections of one label closer than this (horizontally) to an instance fuse into it."""
    min_detection_score: float = 0.0

    def __post_init__(self) -> None:
        positive = ("resolution_m", "max_range_m", "grow_margin_m", "robot_radius_m", "bump_radius_m",
                    "frontier_match_radius_m", "reach_radius_m", "suppress_radius_m", "list_objects_radius_m",
                    "sector_deg", "score_range_m", "object_merge_m", "logodds_hit")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.obstacle_min_height_m < self.obstacle_max_height_m:
            raise ValueError("need 0 <= obstacle_min_height_m < obstacle_max_height_m")
        if self.row_stride < 1 or self.min_frontier_cells < 1 or self.list_objects_k < 0:
            raise ValueError("row_stride and min_frontier_cells must be >= 1, list_objects_k >= 0")
        if not 0 <= self.list_query_max_frontiers <= 32:
            raise ValueError("list_query_max_frontiers must lie in 0..32 (the ranker takes 32 candidates)")
        if not (self.logodds_min < self.free_threshold < 0 < self.occupied_threshold <= self.logodds_max
                and self.logodds_miss < 0):
            raise ValueError("need logodds_min < free_threshold < 0 < occupied_threshold <= logodds_max "
                             "and logodds_miss < 0")
        if self.score_fusion not in FUSIONS:
            raise ValueError(f"score_fusion must be one of {FUSIONS}, got {self.score_fusion!r}")
        if self.score_source not in SCORE_SOURCES:
            raise ValueError(f"score_source must be one of {SCORE_SOURCES}, got {self.score_source!r}")
        if self.score_aggregation not in AGGREGATIONS:
            raise ValueError(f"score_aggregation must be one of {AGGREGATIONS}, got {self.score_aggregation!r}")
        if not 0 < self.score_decay <= 1:
            raise ValueError(f"score_decay must lie in (0, 1], got {self.score_decay!r}")
        if not 0 < self.sector_deg <= 360 or self.rrf_k < 0:
            raise ValueError("need 0 < sector_deg <= 360 and rrf_k >= 0")
        if not self.room_categories:
            raise ValueError("room_categories must name at least one room type")
        object.__setattr__(self, "room_categories", tuple(self.room_categories))

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "room_categories": list(self.room_categories)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> MapperConfig:
        """The inverse of `to_dict`; unknown keys (from a newer version) are ignored."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})
