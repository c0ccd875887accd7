"""The navigator's words, in one place: where (`XZ`, `Cell`), how to get there (`Path`,
`ReachableFrontier`), where to go next (`Subgoal`, of a `SubgoalKind`) and what a viewpoint's
decision says (`Decision`). Every module of the navigator speaks them; this one imports only the
contracts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from lgr_common.messages import Frontier
from lgr_common.messages.navigation import StopReason

XZ = tuple[float, float]
"""A point on the floor, world metres (Unity's x, z)."""
Cell = tuple[int, int]
"""A cell of the map's grid, (row, col)."""
SubgoalKind = Literal["frontier", "target", "verify", "approach", "lookout", "recall"]
"""Which source proposed a subgoal (navigator.py): `target` the target, `verify` a look again at a
target seen once, `recall` a remembered place (MRID), `frontier` the subgoal policy's frontier,
`approach` the frontier that best approaches a point not reachable yet, `lookout` a place to look
again from when no frontier is left."""


@dataclass(frozen=True)
class Path:
    """A planned path: cells (N, 2) int32 (row, col) from start to goal, and its cost-weighted
    octile length in cells (equal to the geometric length when every cost is 1)."""

    cells: np.ndarray
    cost: float

    @property
    def goal(self) -> Cell:
        return int(self.cells[-1, 0]), int(self.cells[-1, 1])


@dataclass(frozen=True)
class ReachableFrontier:
    """A reachable frontier and how to get there."""

    frontier: Frontier
    goal: Cell
    """The cell the robot drives to (the frontier's representative, or its nearest reachable cell)."""
    goal_xz: XZ
    distance_m: float
    """A* path length from the robot to `goal`."""


@dataclass(frozen=True)
class Subgoal:
    kind: SubgoalKind
    goal: Cell
    goal_xz: XZ
    path: Path
    waypoints: list[XZ]
    """World (x, z) points to drive through, the robot's position excluded."""
    frontier_id: int | None = None


@dataclass(frozen=True)
class Decision:
    subgoal: Subgoal | None = None
    stop: StopReason | None = None
    unreachable: list[int] = field(default_factory=list)
    """Frontier ids found unreachable (or abandoned) while deciding, to report to the mapper."""
    absent: list[int] = field(default_factory=list)
    """Remembered places (MRID item ids) looked at and found empty, to report to MRID."""
