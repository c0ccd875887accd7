"""A tiny grid world for the navigator's tests: hand-made map states, and fake simulator and
mapper ports whose world may hide obstacles the map does not show (so the bumper fires)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import (
    CaptureCommand,
    CaptureResult,
    CellState,
    EncodedArray,
    Frontier,
    FrontierFeedback,
    MapState,
    MoveCommand,
    MoveResult,
    ObjectInstance,
    RobotPose,
    ViewpointRanking,
)

RES = 0.1


def room(rows: int = 40, cols: int = 40) -> np.ndarray:
    """A walled room of free cells (row along z, col along x), origin at (0, 0)."""
    grid = np.full((rows, cols), CellState.FREE, dtype=np.uint8)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = CellState.OCCUPIED
    return grid


def frontier(fid: int, cell: tuple[int, int], score: float = 0.0, size: int = 10) -> Frontier:
    frame = GridFrame(0.0, 0.0, RES, 1, 1)
    return Frontier(id=fid, cells=EncodedArray.from_numpy(np.array([cell], dtype=np.int32)), size=size,
                    representative=cell, representative_xz=frame.to_world(*cell), score=score, age=0)


def target(label: str, x: float, z: float, count: int = 3) -> ObjectInstance:
    return ObjectInstance(id=1, label=label, position=(x, 0.5, z), count=count, score=0.9, first_viewpoint=0,
                          last_viewpoint=0)


def map_state(grid: np.ndarray, pose: RobotPose, *, viewpoint: int = 0, frontiers: list[Frontier] = (),
              objects: list[ObjectInstance] = (), ranking: ViewpointRanking | None = None,
              episode_id: str = "ep", unreachable: list[int] = ()) -> MapState:
    """A map that has integrated viewpoints 0 to `viewpoint`."""
    rows, cols = grid.shape
    frame = GridFrame(0.0, 0.0, RES, rows, cols)
    return MapState(robot_id="robot0", episode_id=episode_id, viewpoint=viewpoint, viewpoints=viewpoint + 1,
                    pose=pose, grid_info=frame.info(),
                    grid=EncodedArray.from_numpy(grid), frontiers=list(frontiers), objects=list(objects),
                    ranking=ranking, unreachable=list(unreachable), ranker_calls=viewpoint + 1)


@dataclass
class FakeSim:
    """Kinematic robot on a true occupancy grid; stops (bumper) before a blocked true cell."""

    truth: np.ndarray
    pose: RobotPose
    radius_m: float = 0.18
    moves: list[MoveCommand] = field(default_factory=list)
    captures: int = 0
    driven_m: float = 0.0

    def _hits(self, x: float, z: float) -> tuple[float, float] | None:
        reach = int(math.ceil(self.radius_m / RES)) + 1
        r0, c0 = int(z // RES), int(x // RES)
        for r in range(r0 - reach, r0 + reach + 1):
            for c in range(c0 - reach, c0 + reach + 1):
                if not (0 <= r < self.truth.shape[0] and 0 <= c < self.truth.shape[1]):
                    continue
                if self.truth[r, c] != CellState.OCCUPIED:
                    continue
                # Nearest point of the cell's square to the robot centre.
                nx = min(max(x, c * RES), (c + 1) * RES)
                nz = min(max(z, r * RES), (r + 1) * RES)
                if math.hypot(nx - x, nz - z) < self.radius_m:
                    return nx, nz
        return None

    async def capture(self, command: CaptureCommand) -> CaptureResult:
        self.captures += 1
        return CaptureResult(episode_id=command.episode_id, viewpoint=command.viewpoint, pose=self.pose, views=8)

    async def move(self, command: MoveCommand) -> MoveResult:
        self.moves.append(command)
        distance, reached = 0.0, 0
        for wx, wz in command.waypoints:
            x, z = self.pose.x, self.pose.z
            length = math.hypot(wx - x, wz - z)
            steps = max(1, int(length / 0.01))
            yaw = math.degrees(math.atan2(wx - x, wz - z)) % 360 if length > 0 else self.pose.yaw_deg
            for i in range(1, steps + 1):
                nx, nz = x + (wx - x) * i / steps, z + (wz - z) * i / steps
                contact = self._hits(nx, nz)
                if contact is not None:
                    self.driven_m += distance
                    return MoveResult(episode_id=command.episode_id, pose=self.pose, bumped=True,
                                      contact_xz=contact, distance_m=distance, path_length_m=self.driven_m,
                                      waypoints_reached=reached)
                distance += math.hypot(nx - self.pose.x, nz - self.pose.z)
                self.pose = RobotPose(x=nx, z=nz, yaw_deg=yaw)
            reached += 1
        self.driven_m += distance
        return MoveResult(episode_id=command.episode_id, pose=self.pose, distance_m=distance,
                          path_length_m=self.driven_m, waypoints_reached=reached)


@dataclass
class FakeMapper:
    """Answers with map states a test function builds from (viewpoint, pose, unreachable)."""

    sim: FakeSim
    build: object
    feedbacks: list[FrontierFeedback] = field(default_factory=list)
    unreachable: set[int] = field(default_factory=set)
    viewpoint: int = 0

    async def map_after(self, episode_id: str, viewpoint: int) -> MapState:
        self.viewpoint = viewpoint
        return self.build(viewpoint, self.sim.pose, sorted(self.unreachable))

    async def feedback(self, feedback: FrontierFeedback) -> MapState:
        self.feedbacks.append(feedback)
        self.unreachable.update(feedback.unreachable)
        return self.build(self.viewpoint, self.sim.pose, sorted(self.unreachable))
