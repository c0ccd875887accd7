"""The frontier list and its add/remove rules (the paper's frontier-list maintenance).

Each rule is one small function:
- `too_small`: a cluster below the minimum size is no frontier (never enters, or leaves);
- `match_frontiers`: a new cluster that continues an old frontier (overlap, else a nearby
  centroid) keeps its id and list score; `explored`: an old frontier nothing continues is gone;
- `is_suppressed`: a cluster where a frontier was reached or reported unreachable does not come
  back under a new id (the blacklist is by id and by location);
- `is_reached`: a frontier whose representative the robot came close to is removed;
- `wants_list_query`: when the list is short, all its frontiers are ranked in one query.
New frontiers enter with the current map's scores: a frontier's score is always the score map
aggregated over its current cells (see `score_map`), plus what list queries gave its id.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from lgr_common.geometry import GridFrame

from lgr_mapper.config import MapperConfig
from lgr_mapper.frontiers import Clusters

SuppressReason = Literal["reached", "unreachable"]


@dataclass(frozen=True)
class TrackedFrontier:
    id: int
    cells: np.ndarray
    """(N, 2) int32 (row, col) in the current grid."""
    centroid_xz: tuple[float, float]
    representative: tuple[int, int]
    list_score: float
    """Sum of the reciprocal-rank scores the frontier-list queries gave this id."""
    entered: int
    """Viewpoints integrated when the frontier entered the list (age = viewpoints - entered)."""
    list_count: float = 0.0
    """How many list queries ranked this id (decayed like `list_score`), for the mean fusion."""


@dataclass(frozen=True)
class Suppressed:
    """A location where no new frontier may enter: one was reached or found unreachable there."""

    frontier_id: int
    x: float
    z: float
    reason: SuppressReason


@dataclass(frozen=True)
class ListUpdate:
    """What one update did (for logs and tests)."""

    added: list[int]
    continued: list[int]
    removed: dict[int, str]


# -- the rules ---------------------------------------------------------------------------------

def too_small(sizes: np.ndarray | int, min_cells: int) -> np.ndarray | bool:
    return np.asarray(sizes) < min_cells


def is_reached(representative_xz: tuple[float, float], robot_xz: tuple[float, float], radius_m: float) -> bool:
    return math.dist(representative_xz, robot_xz) <= radius_m


def is_suppressed(centroid_xz: tuple[float, float], suppressed: list[Suppressed], radius_m: float) -> bool:
    return any(math.dist(centroid_xz, (s.x, s.z)) <= radius_m for s in suppressed)


def wants_list_query(frontiers: int, max_frontiers: int) -> bool:
    """Rank the whole list in one query when it holds 2..max_frontiers frontiers (one alone
    needs no ranking)."""
    return 2 <= frontiers <= max_frontiers


def match_frontiers(old_cells: list[np.ndarray], old_centroids: np.ndarray, new_cells: list[np.ndarray],
                    new_centroids: np.ndarray, radius_m: float) -> list[int | None]:
    """For each new cluster, the index of the old frontier it continues, or None.

    Candidates are pairs that share cells or whose centroids (world metres) lie within
    `radius_m`; they are taken greedily, most shared cells first, then nearest centroids, each
    old and each new frontier at most once. So a frontier that moves a little keeps its id, the
    larger part of a split keeps it, and of two merging frontiers the one sharing more cells
    passes its id on."""
    n, m = len(new_cells), len(old_cells)
    if n == 0 or m == 0:
        return [None] * n
    keyed_old = [_cell_keys(c) for c in old_cells]
    old_keys = np.concatenate(keyed_old)
    owner = np.repeat(np.arange(m), [len(k) for k in keyed_old])
    order = np.argsort(old_keys)
    old_keys, owner = old_keys[order], owner[order]
    keyed_new = [_cell_keys(c) for c in new_cells]
    new_keys = np.concatenate(keyed_new)
    new_owner = np.repeat(np.arange(n), [len(k) for k in keyed_new])
    position = np.clip(np.searchsorted(old_keys, new_keys), 0, len(old_keys) - 1)
    shared = old_keys[position] == new_keys
    overlap = np.bincount(new_owner[shared] * m + owner[position[shared]], minlength=n * m).reshape(n, m)
    distance = np.linalg.norm(new_centroids[:, None, :] - old_centroids[None, :, :], axis=2)
    new_i, old_j = np.nonzero((overlap > 0) | (distance <= radius_m))
    ranked = np.lexsort((new_i, old_j, distance[new_i, old_j], -overlap[new_i, old_j]))
    result: list[int | None] = [None] * n
    taken: set[int] = set()
    for k in ranked:
        i, j = int(new_i[k]), int(old_j[k])
        if result[i] is None and j not in taken:
            result[i] = j
            taken.add(j)
    return result


def explored(old_count: int, matches: list[int | None]) -> list[int]:
    """Indices of the old frontiers that no new cluster continues: they are no longer frontiers."""
    continued = {j for j in matches if j is not None}
    return [j for j in range(old_count) if j not in continued]


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per (row, col), comparable across frontiers of the same grid."""
    return (cells[:, 0].astype(np.int64) << 32) + cells[:, 1].astype(np.int64)


# -- the list ----------------------------------------------------------------------------------

class FrontierList:
    def __init__(self, config: MapperConfig, frontiers: list[TrackedFrontier] | None = None,
                 suppressed: list[Suppressed] | None = None, unreachable: list[int] | None = None,
                 next_id: int = 0) -> None:
        self.config = config
        self.frontiers = list(frontiers or [])
        self.suppressed = list(suppressed or [])
        self.unreachable = list(unreachable or [])
        self.next_id = next_id

    def __len__(self) -> int:
        return len(self.frontiers)

    def __iter__(self):
        return iter(self.frontiers)

    def ids(self) -> list[int]:
        return [f.id for f in self.frontiers]

    def update(self, clusters: Clusters, frame: GridFrame, robot_xz: tuple[float, float], viewpoints: int) -> ListUpdate:
        """Replace the list with this extraction's clusters, applying every rule."""
        config = self.config
        keep = np.flatnonzero(~too_small(clusters.sizes, config.min_frontier_cells))
        new_cells = [clusters.cells_of(int(i)) for i in keep]
        rows, cols = clusters.centroids[keep, 0], clusters.centroids[keep, 1]
        new_centroids = np.stack(frame.to_world(rows, cols), axis=1) if len(keep) else np.zeros((0, 2))
        old = self.frontiers
        old_centroids = np.array([f.centroid_xz for f in old]).reshape(-1, 2)
        matches = match_frontiers([f.cells for f in old], old_centroids, new_cells, new_centroids,
                                  config.frontier_match_radius_m)
        removed = {old[j].id: "explored" for j in explored(len(old), matches)}
        added, continued, result = [], [], []
        for k, (i, j) in enumerate(zip(keep, matches)):
            centroid = (float(new_centroids[k, 0]), float(new_centroids[k, 1]))
            representative = (int(clusters.representatives[i, 0]), int(clusters.representatives[i, 1]))
            if j is not None:
                result.append(replace(old[j], cells=new_cells[k], centroid_xz=centroid, representative=representative))
                continued.append(old[j].id)
            elif not is_suppressed(centroid, self.suppressed, config.suppress_radius_m):
                result.append(TrackedFrontier(self.next_id, new_cells[k], centroid, representative, 0.0, viewpoints))
                added.append(self.next_id)
                self.next_id += 1
        self.frontiers = sorted(result, key=lambda f: f.id)
        removed.update({i: "reached" for i in self.remove_reached(frame, robot_xz)})
        return ListUpdate(added, continued, removed)

    def remove_reached(self, frame: GridFrame, robot_xz: tuple[float, float]) -> list[int]:
        reached = [f for f in self.frontiers
                   if is_reached(frame.to_world(*f.representative), robot_xz, self.config.reach_radius_m)]
        for frontier in reached:
            self._suppress(frontier, "reached")
        return [f.id for f in reached]

    def mark_unreachable(self, frontier_ids: list[int]) -> None:
        """The navigator cannot reach these: blacklisted by id, and by location if still listed."""
        for frontier in [f for f in self.frontiers if f.id in frontier_ids]:
            self._suppress(frontier, "unreachable")
        for frontier_id in frontier_ids:
            if frontier_id not in self.unreachable:
                self.unreachable.append(frontier_id)

    def _suppress(self, frontier: TrackedFrontier, reason: SuppressReason) -> None:
        self.frontiers.remove(frontier)
        self.suppressed.append(Suppressed(frontier.id, *frontier.centroid_xz, reason))

    def add_list_score(self, frontier_id: int, score: float) -> None:
        self.frontiers = [replace(f, list_score=f.list_score + score, list_count=f.list_count + 1.0)
                          if f.id == frontier_id else f for f in self.frontiers]

    def decay(self, factor: float) -> None:
        if factor != 1.0:
            self.frontiers = [replace(f, list_score=f.list_score * factor, list_count=f.list_count * factor)
                              for f in self.frontiers]

    def shift(self, offset: tuple[int, int]) -> None:
        """The grid grew: move the cells by the old grid's offset in the new one."""
        if offset == (0, 0):
            return
        delta = np.array(offset, dtype=np.int32)
        self.frontiers = [replace(f, cells=f.cells + delta,
                                  representative=(f.representative[0] + offset[0], f.representative[1] + offset[1]))
                          for f in self.frontiers]
