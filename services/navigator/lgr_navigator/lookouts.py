"""Lookouts: when no frontier is left and the target was not found, look again from elsewhere.

A map without frontiers is complete, the search is not: the detector misses far, small and high
objects, so another look from the nearest reachable place at least `lookout_spacing_m` from
every viewpoint so far can still find the target (NavigatorConfig.lookout_spacing_m)."""

from __future__ import annotations

import numpy as np

from lgr_navigator.reach import ReachMap
from lgr_navigator.vocabulary import XZ, Cell


class Lookouts:
    def __init__(self, spacing_m: float | None) -> None:
        self.spacing_m = spacing_m
        self.viewpoints_xz: list[XZ] = []
        """Where the robot captured its viewpoints (lookouts keep away from them)."""

    def looked_from(self, xz: XZ) -> None:
        self.viewpoints_xz.append(xz)

    def goal(self, reach: ReachMap) -> Cell | None:
        """The nearest reachable cell at least `spacing_m` from every viewpoint so far, or None
        (off, or the whole reachable map is that close to where the robot looked)."""
        if self.spacing_m is None:
            return None
        rows, cols = np.nonzero(np.isfinite(reach.distances.dist))
        xs, zs = reach.costmap.frame.to_world(rows, cols)
        away = np.ones(len(rows), dtype=bool)
        for x, z in self.viewpoints_xz:
            away &= np.hypot(xs - x, zs - z) >= self.spacing_m
        if not away.any():
            return None
        rows, cols = rows[away], cols[away]
        best = int(np.argmin(reach.distances.dist[rows, cols]))
        return (int(rows[best]), int(cols[best]))
