"""The navigator core's configuration: a plain frozen dataclass (the core never reads the
environment; `NavigatorSettings.config()` builds one from `LGR_*` variables)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from lgr_common.bounds import Ge, Gt, Le
from lgr_common.robot import ROBOT

WeightForm = Literal["exp", "inverse"]


@dataclass(frozen=True)
class NavigatorConfig:
    # Robot and success (DESIGN §7; `lgr_common.robot.ROBOT`).
    robot_radius_m: Annotated[float, Gt(0)] = ROBOT.radius_m
    inflation_margin_m: Annotated[float, Ge(0)] = 0.02
    """Kept between the robot's body and mapped obstacles, on top of its radius: map cells are
    coarse and the bumper stops a robot that scrapes a wall."""
    success_distance_m: Annotated[float, Gt(0)] = ROBOT.success_distance_m
    target_margin_m: Annotated[float, Ge(0)] = 0.25
    """Goal cells lie within success_distance - margin of a detected target's estimated
    position, so that noise in that estimate still leaves the robot inside the success region."""
    target_min_detections: Annotated[int, Ge(1)] = 2
    """Detections fused into an object before the robot believes it is the target and stops
    there; a target with fewer is verified first (`verify_distances_m`). 2 since issue 13: on the
    tuning set (28 paired episodes) it cut false targets 6 -> 2 for `random` (+0.042 SPL) and cost
    `lgr-fused` -0.009 (README); 1 turns verification off."""
    verify_distances_m: tuple[Annotated[float, Gt(0)], ...] = (2.0, 1.2)
    """An unconfirmed target is looked at again from these distances in turn (a viewpoint on the
    way to it); seen again, it is confirmed; missed from every one, it is dismissed as a false
    detection. Closer than the first already: believed at once."""

    lookout_spacing_m: Annotated[float, Gt(0)] | None = 2.0
    """When no frontier is left and the target was not found, look again from the nearest
    reachable place at least this far from every viewpoint so far (None: stop, `no_frontier`).
    A map without frontiers is complete, the search is not: the detector misses far, small and
    high objects (a television on a wall is out of the camera's view within ~3 m), so another
    look from elsewhere can still find the target. Shared by every policy."""

    # Map-based search first (MRID; `map_search.py`), when the episode names a site.
    memory_min_confidence: Annotated[float, Ge(0), Le(1)] = 0.7
    """Remembered places less confident than this (MRID's sigmoid of the evidence) are not tried."""
    memory_look_m: Annotated[float, Gt(0)] = 2.0
    """A remembered place is looked at from this far (a viewpoint on the way to it); not seen
    from there, it is reported absent."""
    memory_look_min_m: Annotated[float, Gt(0)] = 1.0
    """A lookout chosen on the map (in sight of the place) is at least this far from it (plus the
    place's extent): nearer, a low object falls below the camera's view."""
    memory_looks: Annotated[int, Ge(1)] = 2
    """Looks (viewpoints in range and in sight) without detecting the target before a remembered
    place is reported absent."""
    memory_attempts: Annotated[int, Ge(0)] = 2
    """Remembered places tried (nearest first) before searching with LGR."""
    memory_max_viewpoints: Annotated[int, Ge(1)] = 12
    """Viewpoints spent on one remembered place before it is given up (unreachable so far)."""

    # Planning.
    unknown_cost: Annotated[float, Ge(1)] | None = None
    """Cost per metre of driving through unknown cells (>= 1), or None to treat them as blocked."""

    # Subgoal policies (DESIGN §7).
    fused_weight: WeightForm = "exp"
    """Form of w(d) in lgr-fused's S = w(d) * score: `exp` = exp(-d/scale), `inverse` = 1/(1+d/scale)."""
    fused_scale_m: Annotated[float, Gt(0)] = 6.0
    fused_score_floor: Annotated[float, Ge(0)] = 0.05
    """Added to every frontier score before weighting, so a frontier the ranker never scored
    (score 0) is still ordered by distance instead of tying with every other."""
    fused_knowledge_weight: Annotated[float, Ge(0)] = 1.0
    """λ of lgr-fused's U = w(d) · (floor + explore · e + λ · score): the weight of the fused
    score (the ranker's knowledge, or reciprocal ranks)."""
    fused_explore_weight: Annotated[float, Ge(0)] = 0.0
    """`explore` of the same: the weight of the frontier's own exploration term e = min(1,
    cells / FULL_FRONTIER_CELLS), how much unknown space it borders (0: the ranker's exploration
    term, folded into its ranking, is the only one)."""
    lgr_sector_deg: Annotated[float, Gt(0), Le(360)] = ROBOT.camera_hfov_deg
    """Width of a ranked view's sector in the `lgr` policy (the views' HFOV in the paper)."""
    hysteresis: Annotated[float, Ge(0)] = 0.25
    """A scored policy drops its current subgoal only for one whose utility is this much higher
    (relative): stops the robot oscillating between two frontiers of near-equal utility."""

    # Driving.
    goal_tolerance_m: Annotated[float, Gt(0)] = 0.3
    """A subgoal counts as reached within this distance."""
    max_segment_m: Annotated[float, Gt(0)] | None = 3.0
    """Drive at most this far towards a subgoal before capturing the next viewpoint (None:
    drive all the way, the paper's behaviour). Looking again every few metres finds the target
    sooner; it raised SPL for every policy on the tuning houses (README)."""
    max_replans: Annotated[int, Ge(0)] = 3
    """Bumper stops tolerated on the way to one subgoal before it is reported unreachable."""
    contact_radius_m: Annotated[float, Ge(0)] = 0.1
    """Cells within this distance of a bumper contact are marked occupied in the local overlay."""
    stuck_distance_m: Annotated[float, Ge(0)] = 0.05
    """A viewpoint that moved the robot less than this made no progress."""
    stuck_viewpoints: Annotated[int, Ge(1)] = 3
    """Consecutive viewpoints without progress before the episode ends as `stuck`."""
    progress_window_m: Annotated[float, Gt(0)] = 8.0
    """Driving this far towards one subgoal without getting closer ends that subgoal."""
    oscillation_limit: Annotated[int, Ge(0)] = 2
    """Returns to the subgoal before last (A -> B -> A) tolerated before it is abandoned."""
    map_retries: Annotated[int, Ge(0)] = 2
    """When a viewpoint's map never comes (the mapper restarted and lost it), capture that
    viewpoint again this many times before the episode ends in an error."""

    def __post_init__(self) -> None:
        if self.unknown_cost is not None and self.unknown_cost < 1:
            raise ValueError(f"unknown_cost must be >= 1 (or None for blocked), got {self.unknown_cost}")
        if self.fused_weight not in ("exp", "inverse"):
            raise ValueError(f"fused_weight must be 'exp' or 'inverse', got {self.fused_weight!r}")
        if self.lookout_spacing_m is not None and self.lookout_spacing_m <= 0:
            raise ValueError(f"lookout_spacing_m must be > 0 (or None), got {self.lookout_spacing_m}")
        for name in ("robot_radius_m", "success_distance_m", "fused_scale_m", "goal_tolerance_m", "lgr_sector_deg"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not self.verify_distances_m or any(d <= 0 for d in self.verify_distances_m) or \
                list(self.verify_distances_m) != sorted(self.verify_distances_m, reverse=True):
            raise ValueError(f"verify_distances_m must be positive and decreasing, got {self.verify_distances_m}")
        if not 0 <= self.memory_min_confidence <= 1 or not 0 < self.memory_look_min_m < self.memory_look_m or self.memory_attempts < 0 or self.memory_looks < 1 \
                or self.memory_max_viewpoints < 1:
            raise ValueError("need 0 <= memory_min_confidence <= 1, 0 < memory_look_min_m < memory_look_m, memory_attempts >= 0, "
                             "memory_max_viewpoints >= 1")
        if self.target_margin_m >= self.success_distance_m:
            raise ValueError("target_margin_m must be smaller than success_distance_m")
