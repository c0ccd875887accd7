"""The site map: what every episode at a site mapped (its occupancy log-odds), merged; pure.

A new episode at the site starts from it (`MapperCore.seed_map`): the robot plans through space
already known and its frontiers are only those at the edge of what the site has never seen.
The stored map is a prior, never the truth: the first time an episode observes a cell, the
cell's prior log-odds are dropped and the live evidence alone decides (`OccupancyGrid.observed`),
so a chair that moved is where the robot now sees it, not where the site remembers it (cells
the episode does not look at keep the prior; a stale free cell is found by the bumper).

Merging (`merge`): the cells the episode observed replace the site's, every other cell of the
site keeps its value (another robot's observations, older episodes). The merge is idempotent, so
the mapper merges after every viewpoint and a lost viewpoint or a crash loses nothing else.

Encoding (`encode` / `decode`): the log-odds quantised to int8 in steps of `QUANTUM`
(±6.35 covers every clipped log-odds range the mapper allows), zlib-compressed, cropped to the
known cells; a map of more than `max_cells` cells is not stored (`SiteMapError`, counted by the
caller). Decoding checks what a stored map must be (int8, shape = its grid, the episode's
resolution) and raises `SiteMapError` naming what is wrong; the caller starts the episode with an
empty grid then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import EncodedArray, GridInfo, Message

QUANTUM = 0.05
"""Log-odds step of the stored map (int8: −6.4 … +6.35)."""
MAX_CELLS = 4_000_000
"""Default size bound: 100 m × 100 m at 5 cm (4 MB before compression, far less after)."""


class SiteMapError(ValueError):
    """A stored site map that cannot be used (corrupt, of another resolution or shape, too large)."""


@dataclass
class SiteMap:
    frame: GridFrame
    logodds: np.ndarray
    """(rows, cols) float32, 0 = never observed."""

    def __post_init__(self) -> None:
        if self.logodds.shape != (self.frame.rows, self.frame.cols):
            raise SiteMapError(f"site map of {self.logodds.shape} cells on a grid of "
                               f"{(self.frame.rows, self.frame.cols)}")

    @property
    def known_cells(self) -> int:
        return int(np.count_nonzero(self.logodds))


class SiteMapRecord(Message):
    """What the store holds of one site's map (`map/{site}`)."""

    site: str
    grid_info: GridInfo
    logodds: EncodedArray
    """int8, log-odds / QUANTUM."""
    episodes: list[str] = []
    """The episodes merged into it (the last 32), for provenance."""


def _cell_offset(outer: GridFrame, inner: GridFrame) -> tuple[int, int]:
    """(row, col) of `inner`'s first cell in `outer` (both aligned to whole cells)."""
    return (round((inner.origin_z - outer.origin_z) / outer.resolution),
            round((inner.origin_x - outer.origin_x) / outer.resolution))


def _same_resolution(a: GridFrame, b: GridFrame) -> bool:
    return math.isclose(a.resolution, b.resolution, rel_tol=1e-6)


def union_frame(a: GridFrame, b: GridFrame) -> GridFrame:
    """The smallest aligned frame holding both (same resolution)."""
    res = a.resolution
    col0 = min(round(a.origin_x / res), round(b.origin_x / res))
    row0 = min(round(a.origin_z / res), round(b.origin_z / res))
    col1 = max(round(a.origin_x / res) + a.cols, round(b.origin_x / res) + b.cols)
    row1 = max(round(a.origin_z / res) + a.rows, round(b.origin_z / res) + b.rows)
    return GridFrame(col0 * res, row0 * res, res, row1 - row0, col1 - col0)


def crop(frame: GridFrame, logodds: np.ndarray, mask: np.ndarray) -> tuple[GridFrame, np.ndarray, np.ndarray] | None:
    """The bounding box of `mask`'s cells (frame, logodds, mask), or None when it is empty."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return None
    r0, r1, c0, c1 = int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1
    res = frame.resolution
    sub = GridFrame(frame.origin_x + c0 * res, frame.origin_z + r0 * res, res, r1 - r0, c1 - c0)
    return sub, logodds[r0:r1, c0:c1], mask[r0:r1, c0:c1]


def merge(site: SiteMap | None, frame: GridFrame, logodds: np.ndarray, observed: np.ndarray) -> SiteMap | None:
    """The site map with an episode's observed cells (`observed` mask over `frame`) written over
    it; None when there is neither a site map nor an observed cell. Raises SiteMapError for an
    episode grid of another resolution than the site's."""
    cropped = crop(frame, logodds, observed)
    if cropped is None:
        return site
    sub, values, mask = cropped
    if site is None:
        return SiteMap(sub, np.where(mask, values, 0.0).astype(np.float32))
    if not _same_resolution(site.frame, sub):
        raise SiteMapError(f"episode grid at {sub.resolution} m, the site map at {site.frame.resolution} m")
    out_frame = union_frame(site.frame, sub)
    out = np.zeros((out_frame.rows, out_frame.cols), dtype=np.float32)
    r, c = _cell_offset(out_frame, site.frame)
    out[r:r + site.frame.rows, c:c + site.frame.cols] = site.logodds
    r, c = _cell_offset(out_frame, sub)
    window = out[r:r + sub.rows, c:c + sub.cols]
    window[mask] = values[mask]
    return SiteMap(out_frame, out)


def paste(site: SiteMap, frame: GridFrame) -> np.ndarray:
    """The site map's log-odds on `frame` (which must hold it; zeros elsewhere)."""
    if not _same_resolution(site.frame, frame):
        raise SiteMapError(f"site map at {site.frame.resolution} m, the episode grid at {frame.resolution} m")
    out = np.zeros((frame.rows, frame.cols), dtype=np.float32)
    r, c = _cell_offset(frame, site.frame)
    if r < 0 or c < 0 or r + site.frame.rows > frame.rows or c + site.frame.cols > frame.cols:
        raise SiteMapError("the episode grid does not hold the site map")
    out[r:r + site.frame.rows, c:c + site.frame.cols] = site.logodds
    return out


def bounds_of(frame: GridFrame) -> tuple[float, float, float, float]:
    return (frame.origin_x, frame.origin_z, frame.origin_x + frame.cols * frame.resolution,
            frame.origin_z + frame.rows * frame.resolution)


def encode(site_name: str, site: SiteMap, episodes: list[str], max_cells: int = MAX_CELLS) -> SiteMapRecord:
    """The record to store (cropped to the known cells). Raises SiteMapError above `max_cells`."""
    cropped = crop(site.frame, site.logodds, site.logodds != 0)
    frame, values = (cropped[0], cropped[1]) if cropped is not None else (site.frame, site.logodds)
    if frame.rows * frame.cols > max_cells:
        raise SiteMapError(f"site map of {frame.rows}x{frame.cols} cells exceeds {max_cells}")
    quantised = np.clip(np.rint(values / QUANTUM), -127, 127).astype(np.int8)
    # A cell observed with log-odds that round to 0 must stay "observed": nudge it by one step.
    quantised[(quantised == 0) & (values != 0)] = np.where(values[(quantised == 0) & (values != 0)] > 0, 1, -1)
    return SiteMapRecord(site=site_name, grid_info=frame.info(), logodds=EncodedArray.from_numpy(quantised, level=6),
                         episodes=episodes[-32:])


def decode(record: SiteMapRecord, resolution_m: float, max_cells: int = MAX_CELLS) -> SiteMap:
    """The stored map, checked. Raises SiteMapError for one that is corrupt, of another
    resolution than `resolution_m`, of another shape than its grid, or too large."""
    info = record.grid_info
    if not math.isclose(info.resolution_m, resolution_m, rel_tol=1e-6):
        raise SiteMapError(f"stored map at {info.resolution_m} m, the mapper works at {resolution_m} m")
    if info.rows * info.cols > max_cells:
        raise SiteMapError(f"stored map of {info.rows}x{info.cols} cells exceeds {max_cells}")
    if record.logodds.dtype != "int8":
        raise SiteMapError(f"stored map of dtype {record.logodds.dtype}, expected int8")
    if list(record.logodds.shape) != [info.rows, info.cols]:
        raise SiteMapError(f"stored map of shape {record.logodds.shape} on a grid of {info.rows}x{info.cols}")
    try:
        values = record.logodds.to_numpy()
    except Exception as exc:  # ContractError: truncated or corrupt payload
        raise SiteMapError(f"stored map unreadable: {exc}") from None
    return SiteMap(GridFrame.from_info(info), values.astype(np.float32) * np.float32(QUANTUM))
