"""Subgoal policies (DESIGN §7): which reachable frontier the robot drives to next.

A policy is a small object registered by name (`POLICIES`, `make_policy`). It sees only what the
robot knows: the reachable frontiers with their A* path lengths and fused scores, and the last
viewpoint's ranking. Randomness comes from a generator the episode seeds from
(seed, episode_id, viewpoint), so a run is reproducible whatever the transport.

- `random`: the paper's baseline (Random Frontier), a uniformly random reachable frontier.
- `nearest`: the frontier with the shortest path (classic frontier exploration).
- `lgr`: the paper's policy, a random frontier inside the 45° sector of the top-ranked view of
  the last viewpoint. When that sector holds no reachable frontier, the sectors of the next-ranked
  views are tried in rank order, and then any reachable frontier (uniformly), the baseline.
- `lgr-fused`: argmax over frontiers of U = w(d) * (floor + explore * e + λ * score), with w
  decreasing in the path length d (`exp(-d/scale)` or `1/(1 + d/scale)`), score the frontier's
  fused score and e = min(1, cells / FULL_FRONTIER_CELLS) its own exploration term: the
  fused-score rule of DESIGN §1 (explore 0, λ 1: S = w(d) * (score + floor)).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lgr_common.geometry import angle_diff_deg, heading_of
from lgr_common.messages import ViewpointRanking
from lgr_common.messages.ranking import FULL_FRONTIER_CELLS

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.vocabulary import ReachableFrontier


@dataclass(frozen=True)
class PolicyContext:
    ranking: ViewpointRanking | None
    """The ranking of the last viewpoint (None before the ranker answered anything)."""
    rng: np.random.Generator


class SubgoalPolicy(Protocol):
    name: str

    def choose(self, candidates: Sequence[ReachableFrontier], context: PolicyContext) -> ReachableFrontier | None:
        """The next subgoal among `candidates` (ordered by frontier id), or None when empty."""
        ...

    def utility(self, candidate: ReachableFrontier) -> float | None:
        """How good a subgoal is (higher is better), for hysteresis; None for policies that do
        not score subgoals (they keep a subgoal until it is reached or fails)."""
        ...


class RandomFrontier:
    name = "random"

    def __init__(self, config: NavigatorConfig) -> None:
        self.config = config

    def choose(self, candidates: Sequence[ReachableFrontier], context: PolicyContext) -> ReachableFrontier | None:
        if not candidates:
            return None
        return candidates[int(context.rng.integers(len(candidates)))]

    def utility(self, candidate: ReachableFrontier) -> float | None:
        return None


class NearestFrontier:
    name = "nearest"

    def __init__(self, config: NavigatorConfig) -> None:
        self.config = config

    def choose(self, candidates: Sequence[ReachableFrontier], context: PolicyContext) -> ReachableFrontier | None:
        return min(candidates, key=lambda c: (c.distance_m, c.frontier.id), default=None)

    def utility(self, candidate: ReachableFrontier) -> float | None:
        return -candidate.distance_m


def in_sector(ranking: ViewpointRanking, view: int, xz: tuple[float, float], sector_deg: float) -> bool:
    """Whether world point `xz` lies inside the sector of view `view` seen from the viewpoint."""
    dx, dz = xz[0] - ranking.position[0], xz[1] - ranking.position[1]
    if dx == 0 and dz == 0:
        return False
    return abs(angle_diff_deg(heading_of(dx, dz), ranking.headings_deg[view])) <= sector_deg / 2


class LgrSector:
    """The paper's policy: a random frontier in the top-ranked view's sector (fallbacks above)."""

    name = "lgr"

    def __init__(self, config: NavigatorConfig) -> None:
        self.config = config

    def choose(self, candidates: Sequence[ReachableFrontier], context: PolicyContext) -> ReachableFrontier | None:
        if not candidates:
            return None
        ranking = context.ranking
        if ranking is not None and ranking.status != "neutral":
            for view in ranking.ranking:
                if not 0 <= view < len(ranking.headings_deg):
                    continue
                inside = [c for c in candidates
                          if in_sector(ranking, view, c.frontier.representative_xz, self.config.lgr_sector_deg)]
                if inside:
                    return inside[int(context.rng.integers(len(inside)))]
        return candidates[int(context.rng.integers(len(candidates)))]

    def utility(self, candidate: ReachableFrontier) -> float | None:
        return None


def distance_weight(distance_m: float, config: NavigatorConfig) -> float:
    """w(d) of lgr-fused: 1 at d = 0, decreasing in d."""
    if config.fused_weight == "exp":
        return math.exp(-distance_m / config.fused_scale_m)
    return 1.0 / (1.0 + distance_m / config.fused_scale_m)


def exploration(frontier_cells: int) -> float:
    """A frontier's own exploration term: min(1, cells / FULL_FRONTIER_CELLS)."""
    return min(1.0, frontier_cells / FULL_FRONTIER_CELLS)


class LgrFused:
    """argmax over frontiers of w(d) * (floor + explore * e + λ * fused score); ties go to the
    nearer frontier."""

    name = "lgr-fused"

    def __init__(self, config: NavigatorConfig) -> None:
        self.config = config

    def utility(self, candidate: ReachableFrontier) -> float | None:
        config = self.config
        value = (config.fused_score_floor + config.fused_explore_weight * exploration(candidate.frontier.size)
                 + config.fused_knowledge_weight * max(candidate.frontier.score, 0.0))
        return distance_weight(candidate.distance_m, config) * value

    def choose(self, candidates: Sequence[ReachableFrontier], context: PolicyContext) -> ReachableFrontier | None:
        return max(candidates, key=lambda c: (self.utility(c), -c.distance_m, -c.frontier.id), default=None)


POLICIES: dict[str, Callable[[NavigatorConfig], SubgoalPolicy]] = {
    RandomFrontier.name: RandomFrontier,
    NearestFrontier.name: NearestFrontier,
    LgrSector.name: LgrSector,
    LgrFused.name: LgrFused,
}
"""Every subgoal policy by name; a new policy is one class and one entry here."""


def make_policy(name: str, config: NavigatorConfig) -> SubgoalPolicy:
    try:
        return POLICIES[name](config)
    except KeyError:
        raise ValueError(f"unknown policy {name!r}; choose from {sorted(POLICIES)}") from None
