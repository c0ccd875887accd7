"""Grid path planning: 8-connected A* and Dijkstra with octile move lengths, compiled by numba.

A cost grid holds, per cell, the cost of entering it per unit of length: 1 for free space, more
for cells that are merely tolerated (unknown space, when the configuration allows it), `inf` for
cells the robot cannot enter. A straight move has length 1, a diagonal one sqrt(2), and a
diagonal move may not cut the corner of a blocked cell (the robot would scrape it). With every
cost >= 1 the octile distance is an admissible, consistent heuristic, so A* returns true octile
shortest paths (pyastar2d, by contrast, charges a diagonal move like a straight one).

Failures are values, not exceptions: `plan` and `distances_from` return `StartOccupied`,
`GoalOccupied` or `NoPathFound` (from `lgr_common.errors`) so the episode loop can react.

One Dijkstra field from the robot gives the path length to every frontier at once, which is
what the subgoal policies need; A* serves single-goal replans.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from lgr_common.errors import GoalOccupied, NoPathFound, PlanningError, StartOccupied

from lgr_navigator.vocabulary import Cell, Path

SQRT2 = math.sqrt(2.0)

# Neighbour moves: the four straight ones first, then the diagonals.
_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)
_LEN = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])
_CLOSED = -2


@numba.njit(cache=True)
def _search(flat, rows, cols, start, goal, dist, parent):
    """A* from `start` to `goal` (flat indices), or Dijkstra over the whole grid when goal < 0.
    Fills `dist` (inf where not reached) and `parent` (-1 at the start); returns whether the
    goal was reached (always False in Dijkstra mode).

    The open list is a binary heap indexed by cell (`slot`), so an improved cell moves up in
    place (decrease-key) instead of being pushed again: the heap never exceeds the grid and
    stays small, which is what makes this as fast as a C++ A*."""
    n = rows * cols
    slot = np.full(n, -1, dtype=np.int64)  # heap position; -1 never opened, _CLOSED settled
    keys = np.empty(n, dtype=np.float64)
    items = np.empty(n, dtype=np.int64)
    offsets = _DR * cols + _DC
    goal_r = goal // cols if goal >= 0 else 0
    goal_c = goal % cols if goal >= 0 else 0
    dist[start] = 0.0
    parent[start] = -1
    keys[0], items[0], slot[start], size = 0.0, start, 0, 1
    while size > 0:
        current = items[0]
        slot[current] = _CLOSED
        size -= 1
        if size > 0:  # move the last item to the root and sift it down
            last_key, last = keys[size], items[size]
            i = 0
            while True:
                child = 2 * i + 1
                if child >= size:
                    break
                if child + 1 < size and keys[child + 1] < keys[child]:
                    child += 1
                if last_key <= keys[child]:
                    break
                keys[i], items[i] = keys[child], items[child]
                slot[items[i]] = i
                i = child
            keys[i], items[i], slot[last] = last_key, last, i
        if current == goal:
            return True
        r = current // cols
        c = current - r * cols
        g = dist[current]
        for k in range(8):
            nr = r + _DR[k]
            nc = c + _DC[k]
            if nr < 0 or nr >= rows or nc < 0 or nc >= cols:
                continue
            neighbour = current + offsets[k]
            if slot[neighbour] == _CLOSED:
                continue
            step = flat[neighbour]
            if not step < np.inf:
                continue
            if k >= 4 and not (flat[current + _DC[k]] < np.inf and flat[current + _DR[k] * cols] < np.inf):
                continue  # no corner cutting
            candidate = g + _LEN[k] * step
            if candidate < dist[neighbour]:
                dist[neighbour] = candidate
                parent[neighbour] = current
                key = candidate
                if goal >= 0:
                    dr = abs(nr - goal_r)
                    dc = abs(nc - goal_c)
                    # Octile heuristic; the 1e-9 nudge breaks ties on f towards the goal and
                    # cannot reorder cells whose f differ by a real move.
                    key += ((SQRT2 - 1.0) * min(dr, dc) + max(dr, dc)) * (1.0 + 1e-9)
                i = slot[neighbour]
                if i < 0:
                    i = size
                    size += 1
                while i > 0:  # sift up
                    up = (i - 1) >> 1
                    if keys[up] <= key:
                        break
                    keys[i], items[i] = keys[up], items[up]
                    slot[items[i]] = i
                    i = up
                keys[i], items[i], slot[neighbour] = key, neighbour, i
    return False


@numba.njit(cache=True)
def _trace(parent, cols, goal):
    length = 0
    node = goal
    while node >= 0:
        length += 1
        node = parent[node]
    path = np.empty((length, 2), dtype=np.int32)
    node = goal
    for i in range(length - 1, -1, -1):
        path[i, 0] = node // cols
        path[i, 1] = node % cols
        node = parent[node]
    return path


class DistanceField:
    """Dijkstra from one start cell: the path cost to every cell and a path to any of them."""

    def __init__(self, start: Cell, dist: np.ndarray, parent: np.ndarray) -> None:
        self.start = start
        self.dist = dist
        """(rows, cols) float64 path cost in cells; inf where unreachable."""
        self._parent = parent

    def cost_to(self, cell: Cell) -> float:
        r, c = cell
        rows, cols = self.dist.shape
        return float(self.dist[r, c]) if 0 <= r < rows and 0 <= c < cols else math.inf

    def path_to(self, cell: Cell) -> Path | NoPathFound:
        cost = self.cost_to(cell)
        if not math.isfinite(cost):
            return NoPathFound(f"no path from {self.start} to {cell}", start=list(self.start), goal=list(cell))
        cols = self.dist.shape[1]
        return Path(_trace(self._parent, cols, cell[0] * cols + cell[1]), cost)


class GridPlanner:
    """Plans on one cost grid (float32, cost per unit length, inf = blocked)."""

    def __init__(self, cost: np.ndarray) -> None:
        if cost.ndim != 2:
            raise ValueError(f"cost grid must be 2-D, got shape {cost.shape}")
        self.cost = np.ascontiguousarray(cost, dtype=np.float32)

    def _blocked(self, cell: Cell) -> bool:
        r, c = cell
        rows, cols = self.cost.shape
        return not (0 <= r < rows and 0 <= c < cols) or not math.isfinite(self.cost[r, c])

    def _buffers(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.cost.size
        return np.full(n, np.inf), np.full(n, -1, dtype=np.int64)

    def plan(self, start: Cell, goal: Cell) -> Path | PlanningError:
        """The octile shortest path from `start` to `goal` (A*), or why there is none."""
        if self._blocked(start):
            return StartOccupied(f"start cell {start} is blocked or outside the grid", start=list(start))
        if self._blocked(goal):
            return GoalOccupied(f"goal cell {goal} is blocked or outside the grid", goal=list(goal))
        cols = self.cost.shape[1]
        dist, parent = self._buffers()
        goal_index = goal[0] * cols + goal[1]
        if not _search(self.cost.ravel(), *self.cost.shape, start[0] * cols + start[1], goal_index, dist, parent):
            return NoPathFound(f"no path from {start} to {goal}", start=list(start), goal=list(goal))
        return Path(_trace(parent, cols, goal_index), float(dist[goal_index]))

    def distances_from(self, start: Cell) -> DistanceField | StartOccupied:
        """Path costs from `start` to every cell (Dijkstra)."""
        if self._blocked(start):
            return StartOccupied(f"start cell {start} is blocked or outside the grid", start=list(start))
        cols = self.cost.shape[1]
        dist, parent = self._buffers()
        _search(self.cost.ravel(), *self.cost.shape, start[0] * cols + start[1], -1, dist, parent)
        return DistanceField(start, dist.reshape(self.cost.shape), parent)


def octile_length(cells: np.ndarray) -> float:
    """Geometric length (in cells) of a path of 8-connected cells."""
    if len(cells) < 2:
        return 0.0
    steps = np.abs(np.diff(cells.astype(np.int64), axis=0)).sum(axis=1)
    return float(np.count_nonzero(steps == 1) + SQRT2 * np.count_nonzero(steps == 2))


@numba.njit(cache=True)
def _segment_clear(cost, r0, c0, r1, c1):
    """Whether every cell a straight segment between two cell centres touches is free (cost
    finite): a supercover walk, so the segment cannot slip between two diagonal cells."""
    dr = r1 - r0
    dc = c1 - c0
    n = max(abs(dr), abs(dc))
    if n == 0:
        return cost[r0, c0] < np.inf
    # Sample at a quarter cell and check the cells around each sample point.
    steps = 4 * n
    for i in range(steps + 1):
        t = i / steps
        r = r0 + t * dr
        c = c0 + t * dc
        ra = int(math.floor(r + 0.5))
        ca = int(math.floor(c + 0.5))
        if not cost[ra, ca] < np.inf:
            return False
        # Near a cell boundary the swept robot centre touches the neighbour too.
        fr = r + 0.5 - ra
        fc = c + 0.5 - ca
        rb = ra + (1 if fr > 0.75 else (-1 if fr < 0.25 else 0))
        cb = ca + (1 if fc > 0.75 else (-1 if fc < 0.25 else 0))
        if (rb != ra or cb != ca) and 0 <= rb < cost.shape[0] and 0 <= cb < cost.shape[1]:
            if not (cost[rb, ca] < np.inf and cost[ra, cb] < np.inf and cost[rb, cb] < np.inf):
                return False
    return True


@numba.njit(cache=True)
def _simplify(cost, cells):
    keep = np.zeros(len(cells), dtype=np.bool_)
    keep[0] = True
    keep[len(cells) - 1] = True
    anchor = 0
    i = 1
    while i < len(cells):
        if not _segment_clear(cost, cells[anchor, 0], cells[anchor, 1], cells[i, 0], cells[i, 1]):
            keep[i - 1] = True
            anchor = i - 1
        i += 1
    return keep


def simplify(cost: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Few waypoints for a path: greedy string pulling that keeps a cell only where the straight
    segment from the last kept cell would cross a blocked cell. Returns the kept cells (M, 2)."""
    if len(cells) <= 2:
        return cells
    cost = np.ascontiguousarray(cost, dtype=np.float32)
    return cells[_simplify(cost, np.ascontiguousarray(cells, dtype=np.int64))]
