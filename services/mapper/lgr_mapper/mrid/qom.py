"""The query-based occupancy map (QOM) of a type over a site, pure.

Per cell, how likely the queried object is there:
- **memory where it has evidence**: every cell within an item's extent plus `radius_m` takes the
  item's confidence (the largest, where items overlap);
- **LGR elsewhere**: the last fused reciprocal-rank score map any robot of the site built while
  searching for that type (`LgrLayer`, pooled to the QOM's resolution), scaled to at most
  `lgr_weight` (a ranking says "promising direction", never "seen there");
- 0 where neither says anything.

The grid is aligned to whole multiples of the resolution and covers the LGR layer and every
item (plus a margin), so two QOMs of a site line up cell for cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import RememberedObject


@dataclass(frozen=True)
class LgrLayer:
    """A fused score map pooled to a coarse grid (what the site keeps per type)."""

    frame: GridFrame
    values: np.ndarray
    """(rows, cols) float32, the mean fused score of the fine cells that had one (0: none)."""


def pool(frame: GridFrame, values: np.ndarray, resolution_m: float) -> LgrLayer:
    """Mean of the non-zero fine cells in each coarse cell (coarse origins: whole multiples of
    `resolution_m`)."""
    col0 = math.floor(frame.origin_x / resolution_m)
    row0 = math.floor(frame.origin_z / resolution_m)
    col1 = math.ceil((frame.origin_x + frame.cols * frame.resolution) / resolution_m)
    row1 = math.ceil((frame.origin_z + frame.rows * frame.resolution) / resolution_m)
    coarse = GridFrame(col0 * resolution_m, row0 * resolution_m, resolution_m, max(row1 - row0, 0), max(col1 - col0, 0))
    if values.size == 0 or coarse.rows == 0 or coarse.cols == 0:
        return LgrLayer(coarse, np.zeros((coarse.rows, coarse.cols), dtype=np.float32))
    xs, zs = frame.to_world(np.arange(frame.rows)[:, None], np.arange(frame.cols)[None, :])
    rows, cols = coarse.to_cell(np.broadcast_to(xs, values.shape), np.broadcast_to(zs, values.shape))
    rows, cols = np.clip(rows, 0, coarse.rows - 1), np.clip(cols, 0, coarse.cols - 1)
    scored = values > 0
    total = np.zeros((coarse.rows, coarse.cols), dtype=np.float64)
    count = np.zeros_like(total)
    np.add.at(total, (rows[scored], cols[scored]), values[scored])
    np.add.at(count, (rows[scored], cols[scored]), 1.0)
    out = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    return LgrLayer(coarse, out.astype(np.float32))


def qom(objects: list[RememberedObject], lgr: LgrLayer | None, resolution_m: float = 0.25,
        radius_m: float = 0.5, lgr_weight: float = 0.5, margin_m: float = 1.0) -> tuple[GridFrame, np.ndarray, dict[str, int]] | None:
    """(frame, values in [0, 1], cells by source) of the QOM; None when the site knows nothing."""
    boxes = []
    if lgr is not None and lgr.frame.rows and lgr.frame.cols:
        f = lgr.frame
        boxes.append((f.origin_x, f.origin_z, f.origin_x + f.cols * f.resolution, f.origin_z + f.rows * f.resolution))
    for o in objects:
        reach = o.extent_m + radius_m + margin_m
        boxes.append((o.position[0] - reach, o.position[2] - reach, o.position[0] + reach, o.position[2] + reach))
    if not boxes:
        return None
    b = np.array(boxes)
    col0, row0 = math.floor(b[:, 0].min() / resolution_m), math.floor(b[:, 1].min() / resolution_m)
    col1, row1 = math.ceil(b[:, 2].max() / resolution_m), math.ceil(b[:, 3].max() / resolution_m)
    frame = GridFrame(col0 * resolution_m, row0 * resolution_m, resolution_m, row1 - row0, col1 - col0)
    values = np.zeros((frame.rows, frame.cols), dtype=np.float32)
    source = np.zeros(values.shape, dtype=np.uint8)  # 0 none, 1 lgr, 2 memory
    if lgr is not None and lgr.values.size and float(lgr.values.max()) > 0:
        r0 = round((lgr.frame.origin_z - frame.origin_z) / resolution_m)
        c0 = round((lgr.frame.origin_x - frame.origin_x) / resolution_m)
        scaled = lgr_weight * lgr.values / float(lgr.values.max())
        window = values[r0:r0 + lgr.frame.rows, c0:c0 + lgr.frame.cols]
        window[...] = scaled[:window.shape[0], :window.shape[1]]
        source[r0:r0 + lgr.frame.rows, c0:c0 + lgr.frame.cols][window > 0] = 1
    xs, zs = frame.to_world(np.arange(frame.rows)[:, None], np.arange(frame.cols)[None, :])
    memory = np.zeros_like(values)
    near_any = np.zeros(values.shape, dtype=bool)
    for o in objects:
        near = np.hypot(xs - o.position[0], zs - o.position[2]) <= o.extent_m + radius_m
        memory[near] = np.maximum(memory[near], o.confidence)
        near_any |= near
    values[near_any] = memory[near_any]
    source[near_any] = 2
    counts = {"memory": int((source == 2).sum()), "lgr": int((source == 1).sum()), "none": int((source == 0).sum())}
    return frame, values, counts
