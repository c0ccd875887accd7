"""The occupancy grid: depth views in, log-odds cells out (unknown / free / occupied).

How one view becomes evidence (`scan_view`): its depth is back-projected with
`lgr_common.geometry.backproject`; points in the obstacle height band (floor and ceiling
excluded) are obstacle hits. On a level camera an image column is one bearing, so each column is
a vertical fan of rays along that bearing and works as one beam of a virtual laser scan: the
space along the bearing is free up to the nearest obstacle hit of the column. A column with no
obstacle hit is free up to the range when some of its pixels had no return (the ray escaped
beyond the range, which is what no return means for the pixels near the horizon: the lower ones
always reach the floor within ~3 m), else up to its farthest return. A column with no return at
all is ambiguous (everything too close, or a sensor fault) and frees nothing.

Ray casting is done in the cell domain (`free_window`): every cell of the view's wedge is
projected into the camera, finds its column, and is free when it lies nearer than that column's
free range. That is exactly the union of the beams, costs one vectorised pass over the wedge, and
leaves no unvisited cells between diverging beams (a line-drawing ray caster must cast about
twice as many rays as there are cells on the far arc to avoid such holes, which would become
spurious frontiers).

The depth is subsampled (`row_stride` rows, and columns so that neighbouring beams are at most
one cell apart at the maximum range): finer sampling changes no cell at 5 cm, only costs time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgr_common.errors import ContractError
from lgr_common.geometry import GridFrame, backproject
from lgr_common.imaging import decode_depth
from lgr_common.messages import CellState, View

from lgr_mapper.config import MapperConfig
from lgr_mapper.grid import Bounds, frame_around, grown, regrid


@dataclass(frozen=True)
class ViewScan:
    """What one view says about the plane: per-column free ranges and the obstacle hits."""

    origin: np.ndarray
    """Camera position (x, y, z) in the world."""
    rotation: np.ndarray
    """Camera-to-world rotation (3x3)."""
    fx: float
    cx: float
    width: int
    column_u: np.ndarray
    """Pixel x (centre) of each sampled column."""
    free_range: np.ndarray
    """Horizontal free distance (m) along each sampled column's bearing."""
    obstacles: np.ndarray
    """(K, 2) world (x, z) of the obstacle hits."""
    max_range: float

    def bounds(self) -> Bounds:
        """The plane region this view can touch (its wedge, plus the obstacle hits)."""
        arc = np.linspace(0.0, self.width, 9)
        directions = self.rotation @ np.stack([(arc - self.cx) / self.fx, np.zeros_like(arc), np.ones_like(arc)])
        horizontal = directions[[0, 2]] / np.maximum(np.hypot(directions[0], directions[2]), 1e-9)
        xs = np.concatenate([[self.origin[0]], self.origin[0] + self.max_range * horizontal[0], self.obstacles[:, 0]])
        zs = np.concatenate([[self.origin[2]], self.origin[2] + self.max_range * horizontal[1], self.obstacles[:, 1]])
        return float(xs.min()), float(zs.min()), float(xs.max()), float(zs.max())

    def free_window(self, frame: GridFrame, margin_m: float) -> tuple[int, int, np.ndarray]:
        """(row0, col0, mask) of the cells this view sees as free, over the window of its wedge."""
        x0, z0, x1, z1 = self.bounds()
        row0, col0 = frame.to_cell(x0, z0)
        row1, col1 = frame.to_cell(x1, z1)
        row0, col0 = max(row0, 0), max(col0, 0)
        row1, col1 = min(row1 + 1, frame.rows), min(col1 + 1, frame.cols)
        if row1 <= row0 or col1 <= col0:
            return 0, 0, np.zeros((0, 0), dtype=bool)
        # Cell centres at the camera's height, projected into the camera.
        xs = frame.origin_x + (np.arange(col0, col1) + 0.5) * frame.resolution - self.origin[0]
        zs = frame.origin_z + (np.arange(row0, row1) + 0.5) * frame.resolution - self.origin[2]
        dx, dz = xs[None, :], zs[:, None]
        r = self.rotation  # camera = R^T (world - origin), only x and z of the world offset are non-zero
        x_cam = r[0, 0] * dx + r[2, 0] * dz
        z_cam = r[0, 2] * dx + r[2, 2] * dz
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx + self.fx * x_cam / z_cam
        in_view = (z_cam > 1e-6) & (u >= 0) & (u < self.width)
        spacing = self.column_u[1] - self.column_u[0] if len(self.column_u) > 1 else 1.0
        column = np.clip(np.rint((np.where(in_view, u, 0.0) - self.column_u[0]) / spacing), 0,
                         len(self.column_u) - 1).astype(np.intp)
        distance = np.hypot(dx, dz)
        free = in_view & (distance < self.free_range[column] - margin_m)
        return row0, col0, free


def column_stride(fx: float, resolution: float, max_range: float) -> int:
    """Columns used per sampled column: neighbouring beams at most one cell apart at max range."""
    return max(1, math.floor(resolution * fx / max_range))


def scan_view(view: View, config: MapperConfig) -> ViewScan:
    """A view's depth as a virtual laser scan (see the module docstring). Raises ContractError
    for a corrupt depth image or a camera pose that is not a rigid transform."""
    intrinsics = view.intrinsics
    transform = np.asarray(view.camera_to_world, dtype=np.float64).reshape(4, 4)
    rotation = transform[:3, :3]
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-3) or not np.allclose(transform[3], [0, 0, 0, 1]):
        raise ContractError(f"view {view.index}: camera_to_world is not a rigid transform")
    depth = decode_depth(view.depth)
    max_range = min(config.max_range_m, intrinsics.depth_max_m)
    stride = column_stride(intrinsics.fx, config.resolution_m, max_range)
    rows = np.arange(config.row_stride // 2, intrinsics.height, config.row_stride)
    cols = np.arange(stride // 2, intrinsics.width, stride)
    grid_rows, grid_cols = np.meshgrid(rows, cols, indexing="ij")
    sampled = depth[grid_rows, grid_cols]
    returned = np.isfinite(sampled) & (sampled >= intrinsics.depth_min_m) & (sampled <= max_range)
    # Back-project every sampled pixel (no-return ones at unit depth, to keep the array's shape).
    filled = np.ones_like(depth)
    filled[grid_rows, grid_cols] = np.where(returned, sampled, 1.0)
    points = backproject(filled, intrinsics, transform, pixels=(grid_rows.ravel(), grid_cols.ravel()))
    points = points.reshape(len(rows), len(cols), 3)
    origin = transform[:3, 3]
    horizontal = np.hypot(points[..., 0] - origin[0], points[..., 2] - origin[2])
    height = points[..., 1]
    obstacle = (returned & (height >= config.obstacle_min_height_m) & (height <= config.obstacle_max_height_m)
                & (horizontal <= max_range))
    nearest_obstacle = np.where(obstacle, horizontal, np.inf).min(axis=0)
    farthest_return = np.where(returned, horizontal, 0.0).max(axis=0)
    escaped = (~returned).any(axis=0)
    free_range = np.where(
        np.isfinite(nearest_obstacle), nearest_obstacle,
        np.where(returned.any(axis=0), np.where(escaped, max_range, farthest_return), 0.0),
    )
    return ViewScan(
        origin=origin, rotation=rotation, fx=intrinsics.fx, cx=intrinsics.cx, width=intrinsics.width,
        column_u=cols + 0.5, free_range=np.minimum(free_range, max_range),
        obstacles=points[obstacle][:, [0, 2]], max_range=max_range,
    )


def disc_cells(frame: GridFrame, x: float, z: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells whose centres lie within `radius` of (x, z), always including
    the cell of (x, z) itself; clipped to the grid."""
    reach = math.ceil(radius / frame.resolution) + 1
    row, col = frame.to_cell(x, z)
    rows, cols = np.mgrid[row - reach:row + reach + 1, col - reach:col + reach + 1]
    cx, cz = frame.to_world(rows, cols)
    keep = (np.hypot(cx - x, cz - z) <= radius) | ((rows == row) & (cols == col))
    keep &= (rows >= 0) & (rows < frame.rows) & (cols >= 0) & (cols < frame.cols)
    return rows[keep], cols[keep]


class OccupancyGrid:
    """Log-odds occupancy over a growing grid, plus the bumper contacts (occupied for good:
    the camera cannot see what the bumper felt, e.g. a low footstool, so no free ray may erase it).

    `observed` marks the cells this episode's views have updated. A grid seeded with a prior
    (the site map, `seed`) holds the prior's log-odds in the other cells: the first time a view
    updates a cell, the prior is dropped and the live evidence alone decides (things that moved
    are where the robot sees them now). Without a prior, every unobserved cell is 0 and the mask
    changes nothing."""

    def __init__(self, config: MapperConfig, frame: GridFrame | None = None,
                 logodds: np.ndarray | None = None, contact: np.ndarray | None = None,
                 observed: np.ndarray | None = None) -> None:
        self.config = config
        self.frame = frame
        shape = (frame.rows, frame.cols) if frame else (0, 0)
        self.logodds = logodds if logodds is not None else np.zeros(shape, dtype=np.float32)
        self.contact = contact if contact is not None else np.zeros(shape, dtype=bool)
        self.observed = observed if observed is not None else self.logodds != 0
        self._states: np.ndarray | None = None

    def seed(self, prior: np.ndarray) -> None:
        """Start from a prior over the current frame (the site map pasted on it): every cell not
        yet observed by this episode takes the prior's log-odds (clipped to this grid's range)."""
        assert self.frame is not None and prior.shape == self.shape
        clipped = np.clip(prior, self.config.logodds_min, self.config.logodds_max).astype(np.float32)
        self.logodds = np.where(self.observed, self.logodds, clipped)
        self._states = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.logodds.shape  # type: ignore[return-value]

    def ensure(self, bounds: Bounds) -> tuple[int, int] | None:
        """Grow the grid to hold `bounds`; returns the (row, col) offset of the old cells in the
        new grid (other layers must move by it), or None when nothing changed."""
        margin = self.config.grow_margin_m
        if self.frame is None:
            self.frame = frame_around(bounds, self.config.resolution_m, margin)
            offset = (0, 0)
        else:
            change = grown(self.frame, bounds, margin)
            if change is None:
                return None
            self.frame, offset = change
        shape = (self.frame.rows, self.frame.cols)
        self.logodds = regrid(self.logodds, offset, shape, 0.0)
        self.contact = regrid(self.contact, offset, shape, False)
        self.observed = regrid(self.observed, offset, shape, False)
        self._states = None
        return offset

    def integrate(self, scans: list[ViewScan], footprint_xz: tuple[float, float] | None = None) -> None:
        """One viewpoint's evidence: each cell seen gets one update (occupied wins over free), so
        the rays that converge near the camera do not count many times over."""
        assert self.frame is not None, "ensure() the grid before integrating"
        config, frame = self.config, self.frame
        free = np.zeros(self.shape, dtype=bool)
        for scan in scans:
            row0, col0, window = scan.free_window(frame, margin_m=0.5 * config.resolution_m)
            free[row0:row0 + window.shape[0], col0:col0 + window.shape[1]] |= window
        if footprint_xz is not None:  # the robot stands there
            free[disc_cells(frame, *footprint_xz, config.robot_radius_m)] = True
        occupied = np.zeros(self.shape, dtype=bool)
        hits = np.concatenate([scan.obstacles for scan in scans]) if scans else np.zeros((0, 2))
        rows, cols = frame.to_cell(hits[:, 0], hits[:, 1])
        inside = (rows >= 0) & (rows < frame.rows) & (cols >= 0) & (cols < frame.cols)
        occupied[rows[inside], cols[inside]] = True
        free &= ~occupied
        first = (free | occupied) & ~self.observed
        self.logodds[first] = 0.0  # a prior's value gives way to the first live observation
        self.observed |= free | occupied
        self.logodds[free] += np.float32(config.logodds_miss)
        self.logodds[occupied] += np.float32(config.logodds_hit)
        np.clip(self.logodds, config.logodds_min, config.logodds_max, out=self.logodds)
        self._states = None

    def mark_contact(self, x: float, z: float) -> None:
        assert self.frame is not None
        self.contact[disc_cells(self.frame, x, z, self.config.bump_radius_m)] = True
        self._states = None

    def states(self) -> np.ndarray:
        """(rows, cols) uint8 CellState (cached until the next change; do not modify)."""
        if self._states is None:
            states = np.zeros(self.shape, dtype=np.uint8)
            states[self.logodds <= self.config.free_threshold] = CellState.FREE
            states[(self.logodds >= self.config.occupied_threshold) | self.contact] = CellState.OCCUPIED
            self._states = states
        return self._states
