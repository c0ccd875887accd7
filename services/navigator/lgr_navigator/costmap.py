"""From the mapper's occupancy grid to the cost grid the planner searches.

Occupied cells (the mapper's, plus the navigator's own bumper contacts) are inflated by the
robot's radius, so the robot is planned as a point; unknown cells are blocked or costly by
configuration; the robot's own footprint is always passable, so a robot that a bumper stop left
closer to a wall than the inflation can still drive away from it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import CellState, MapState

from lgr_navigator.config import NavigatorConfig
from lgr_navigator.vocabulary import Cell


@lru_cache(maxsize=32)
def disk_offsets(radius_cells: float) -> tuple[np.ndarray, np.ndarray]:
    """(dr, dc) of every cell whose centre lies within `radius_cells` of the origin cell's."""
    reach = int(math.floor(radius_cells))
    dr, dc = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    inside = dr * dr + dc * dc <= radius_cells * radius_cells + 1e-9
    return dr[inside], dc[inside]


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within `radius_cells` (centre to centre) of a True cell."""
    rows, cols = mask.shape
    out = mask.copy()
    if not mask.any():
        return out
    for dr, dc in zip(*disk_offsets(radius_cells)):
        if dr == 0 and dc == 0:
            continue
        # out[r + dr, c + dc] |= mask[r, c] over the overlapping window.
        r0, r1 = max(0, dr), min(rows, rows + dr)
        c0, c1 = max(0, dc), min(cols, cols + dc)
        if r0 < r1 and c0 < c1:
            out[r0:r1, c0:c1] |= mask[r0 - dr : r1 - dr, c0 - dc : c1 - dc]
    return out


def disk_cells(frame: GridFrame, x: float, z: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) inside the grid whose centres lie within `radius_m` of world (x, z)."""
    reach = int(math.ceil(radius_m / frame.resolution)) + 1
    row0, col0 = frame.to_cell(x, z)
    rows, cols = np.mgrid[row0 - reach : row0 + reach + 1, col0 - reach : col0 + reach + 1]
    cx, cz = frame.to_world(rows, cols)
    inside = ((cx - x) ** 2 + (cz - z) ** 2 <= radius_m * radius_m) & (rows >= 0) & (rows < frame.rows) \
        & (cols >= 0) & (cols < frame.cols)
    return rows[inside], cols[inside]


@dataclass(frozen=True)
class CostMap:
    frame: GridFrame
    cost: np.ndarray
    """(rows, cols) float32 cost per unit length; inf = blocked."""

    @classmethod
    def build(cls, state: MapState, config: NavigatorConfig, robot_xz: tuple[float, float],
              contacts: Iterable[tuple[float, float]] = ()) -> CostMap:
        frame = GridFrame.from_info(state.grid_info)
        grid = state.grid.to_numpy()
        if grid.shape != (frame.rows, frame.cols):
            raise ValueError(f"map grid is {grid.shape}, grid_info says {(frame.rows, frame.cols)}")
        occupied = grid == CellState.OCCUPIED
        for x, z in contacts:
            occupied[disk_cells(frame, x, z, config.contact_radius_m)] = True
        # Half a cell on top of the clearance: an occupied cell's obstacle may reach its edge.
        inflation = (config.robot_radius_m + config.inflation_margin_m) / frame.resolution + 0.5
        blocked = dilate(occupied, inflation)
        unknown = np.inf if config.unknown_cost is None else config.unknown_cost
        cost = np.where(grid == CellState.FREE, np.float32(1.0), np.float32(unknown)).astype(np.float32)
        cost[blocked] = np.inf
        footprint = disk_cells(frame, *robot_xz, config.robot_radius_m)
        free_footprint = ~occupied[footprint]
        cost[footprint[0][free_footprint], footprint[1][free_footprint]] = 1.0
        return cls(frame, cost)

    def cell(self, x: float, z: float) -> Cell:
        return self.frame.to_cell(x, z)

    def world(self, cell: Cell) -> tuple[float, float]:
        return self.frame.to_world(cell[0], cell[1])

    def passable(self, cell: Cell) -> bool:
        r, c = cell
        return self.frame.contains(r, c) and bool(np.isfinite(self.cost[r, c]))
