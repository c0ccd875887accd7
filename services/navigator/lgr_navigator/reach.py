"""Planning for one viewpoint: what the robot can reach from where it stands, and subgoals on it.

A `ReachMap` is the cost map of this viewpoint (the inflated grid plus the episode's bumper
contacts) and one Dijkstra field from the robot's cell; every question asked of it (which
frontiers are reachable, the nearest reachable cell near a point, the frontier that best
approaches a point, where on a path to stop short, where a place is in sight from) is answered
without changing anything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgr_common.errors import PlanningError
from lgr_common.messages import Frontier, MapState

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.costmap import CostMap, disk_cells
from lgr_navigator.map_search import in_sight_from
from lgr_navigator.planning import DistanceField, GridPlanner, simplify
from lgr_navigator.vocabulary import XZ, Cell, Path, ReachableFrontier, Subgoal, SubgoalKind


def subgoal_along(costmap: CostMap, kind: SubgoalKind, goal: Cell, path: Path | PlanningError,
                  frontier_id: int | None = None) -> Subgoal:
    """The subgoal that drives along `path` to `goal`, its waypoints the path's corners."""
    assert isinstance(path, Path), "goals come from a field where they are reachable"
    kept = simplify(costmap.cost, path.cells)[1:]
    waypoints = [costmap.world((int(r), int(c))) for r, c in kept]
    return Subgoal(kind, goal, costmap.world(goal), path, waypoints, frontier_id)


@dataclass(frozen=True)
class FrontierGoals:
    """The frontiers of one viewpoint sorted out by reach."""

    reachable: list[ReachableFrontier]
    """Ordered by frontier id."""
    unreachable: list[int]
    """No cell of theirs is reachable: to report to the mapper."""
    stood_on: list[int]
    """The robot stands on them and has just looked: nothing more to see from there."""


@dataclass(frozen=True)
class ReachMap:
    costmap: CostMap
    distances: DistanceField

    @classmethod
    def build(cls, state: MapState, config: NavigatorConfig, robot_xz: XZ,
              contacts: list[XZ]) -> ReachMap | PlanningError:
        costmap = CostMap.build(state, config, robot_xz, contacts)
        distances = GridPlanner(costmap.cost).distances_from(costmap.cell(*robot_xz))
        return distances if isinstance(distances, PlanningError) else cls(costmap, distances)

    def subgoal(self, kind: SubgoalKind, goal: Cell, frontier_id: int | None = None) -> Subgoal:
        return subgoal_along(self.costmap, kind, goal, self.distances.path_to(goal), frontier_id)

    def frontier_goals(self, frontiers: list[Frontier], excluded: set[int], robot_xz: XZ,
                       tolerance_m: float) -> FrontierGoals:
        """Each frontier not `excluded`, by id: its representative cell, or its nearest reachable
        cell when that is not reachable."""
        resolution = self.costmap.frame.resolution
        reachable, unreachable, stood_on = [], [], []
        for frontier in sorted(frontiers, key=lambda f: f.id):
            if frontier.id in excluded:
                continue
            goal = tuple(frontier.representative)
            if not math.isfinite(self.distances.cost_to(goal)):
                goal = self._nearest_cell(frontier.cells.to_numpy())
            if goal is None:
                unreachable.append(frontier.id)
                continue
            goal_xz = self.costmap.world(goal)
            if math.dist(goal_xz, robot_xz) <= tolerance_m:
                stood_on.append(frontier.id)
                continue
            reachable.append(ReachableFrontier(frontier, goal, goal_xz, self.distances.cost_to(goal) * resolution))
        return FrontierGoals(reachable, unreachable, stood_on)

    def _nearest_cell(self, cells: np.ndarray) -> Cell | None:
        if cells.size == 0:
            return None
        cells = cells.reshape(-1, 2)
        rows, cols = self.distances.dist.shape
        inside = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        cells = cells[inside]
        if len(cells) == 0:
            return None
        costs = self.distances.dist[cells[:, 0], cells[:, 1]]
        best = int(np.argmin(costs))
        return (int(cells[best, 0]), int(cells[best, 1])) if math.isfinite(costs[best]) else None

    def nearest_within(self, points_xz: list[XZ], radius_m: float) -> Cell | None:
        """The nearest reachable cell within `radius_m` of any of `points_xz` (None: none)."""
        best: tuple[float, Cell] | None = None
        for x, z in points_xz:
            rows, cols = disk_cells(self.costmap.frame, x, z, radius_m)
            if len(rows) == 0:
                continue
            costs = self.distances.dist[rows, cols]
            i = int(np.argmin(costs))
            if math.isfinite(costs[i]) and (best is None or costs[i] < best[0]):
                best = (float(costs[i]), (int(rows[i]), int(cols[i])))
        return None if best is None else best[1]

    def approach(self, points_xz: list[XZ], candidates: list[ReachableFrontier]) -> Subgoal | None:
        """A point is known but no cell near it is reachable yet: the frontier minimising path
        length plus the straight distance left from it to the nearest of `points_xz`."""
        def left(c: ReachableFrontier) -> float:
            return min(math.dist(c.goal_xz, xz) for xz in points_xz)

        chosen = min(candidates, key=lambda c: (c.distance_m + left(c), c.frontier.id), default=None)
        if chosen is None:
            return None
        return self.subgoal("approach", chosen.goal, chosen.frontier.id)

    def stop_within(self, subgoal: Subgoal, point_xz: XZ, distance_m: float) -> Subgoal | None:
        """`subgoal` cut at the first cell of its path within `distance_m` of `point_xz` (a
        `verify` subgoal), or None where the path starts that close or never gets there."""
        xs, zs = self.costmap.frame.to_world(subgoal.path.cells[:, 0], subgoal.path.cells[:, 1])
        close = np.flatnonzero(np.hypot(xs - point_xz[0], zs - point_xz[1]) <= distance_m)
        if len(close) == 0 or close[0] == 0:
            return None
        # A prefix of a shortest path is the shortest path to its end: same field, same cells.
        goal = (int(subgoal.path.cells[close[0], 0]), int(subgoal.path.cells[close[0], 1]))
        return self.subgoal("verify", goal)

    def nearest_in_sight(self, place_xz: XZ, extent_m: float, min_m: float, max_m: float,
                         grid: np.ndarray) -> Cell | None:
        """The reachable cell nearest the robot between `min_m` (plus the place's extent) and
        `max_m` from `place_xz` from which the place is in sight on the map's `grid`; None when
        none is (yet)."""
        frame = self.costmap.frame
        rows, cols = disk_cells(frame, place_xz[0], place_xz[1], max_m)
        if not len(rows):
            return None
        xs, zs = frame.to_world(rows, cols)
        costs = self.distances.dist[rows, cols]
        keep = np.isfinite(costs) & (np.hypot(xs - place_xz[0], zs - place_xz[1]) >= min_m + extent_m)
        if not keep.any():
            return None
        candidates = np.flatnonzero(keep)
        seen = in_sight_from(grid, frame, np.stack([xs[candidates], zs[candidates]], axis=1), place_xz,
                             extent_m + 0.1)
        if not seen.any():
            return None
        sighted = candidates[seen]
        i = sighted[int(np.argmin(costs[sighted]))]
        return int(rows[i]), int(cols[i])
