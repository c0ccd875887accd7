"""The score map (the paper's query-based occupancy map, QOM) and reciprocal-rank fusion.

For one viewpoint, the ranker orders its views best first; view at rank r scores
`reciprocal_rank(r, k) = 1 / (k + r)`, and that score is added to every cell of the view's
sector (`sector_deg` wide, centred on its heading, within `range_m` of the viewpoint). Beside
the sum, each cell counts the rankings it received (`weights`). The fused map is the sum
(`fusion="sum"`, the paper) or the sum over the count (`"mean"`), optionally decayed: older
sums and counts are multiplied by `decay` before a new viewpoint is added, so the mean is then
an exponentially weighted one. A frontier's score aggregates the fused map over its cells.
"""

from __future__ import annotations

import math

import numpy as np

from lgr_common.geometry import GridFrame
from lgr_common.messages import RankRequest, RankResponse

from lgr_mapper.config import Aggregation, Fusion


def ranking_order(request: RankRequest, response: RankResponse) -> list[int] | None:
    """Candidate indices of `request`, best first, read from `response.ranking`.

    The ranker promises a permutation; if it breaks that promise, unknown and repeated ids are
    dropped and the candidates it left out follow in request order (they get the lowest ranks).
    None when the ranking names no candidate at all: nothing can be learnt from it."""
    index = {c.id: i for i, c in enumerate(request.candidates)}
    order: list[int] = []
    for candidate_id in response.ranking:
        i = index.get(candidate_id)
        if i is not None and i not in order:
            order.append(i)
    if not order:
        return None
    return order + [i for i in range(len(request.candidates)) if i not in order]


def is_permutation(request: RankRequest, response: RankResponse) -> bool:
    return sorted(response.ranking) == sorted(c.id for c in request.candidates)


class ScoreMap:
    """Two float32 layers aligned with the occupancy grid: the sum of the reciprocal ranks each
    cell received (`values`) and how many rankings that was (`weights`)."""

    def __init__(self, values: np.ndarray | None = None, weights: np.ndarray | None = None,
                 fusion: Fusion = "sum") -> None:
        self.values = values if values is not None else np.zeros((0, 0), dtype=np.float32)
        self.weights = weights if weights is not None else np.zeros_like(self.values)
        self.fusion = fusion

    def decay(self, factor: float) -> None:
        if factor != 1.0:
            self.values *= np.float32(factor)
            self.weights *= np.float32(factor)

    def add_viewpoint(self, frame: GridFrame, position: tuple[float, float], headings_deg: list[float],
                      scores: list[float], sector_deg: float, range_m: float) -> None:
        """Add each view's score to the cells of its sector (and count one ranking there).
        Sectors are half-open, so with 8 views of 45° every cell in range gets exactly one
        view's score."""
        x, z = position
        # Cell centres within range_m: the slack of one cell diagonal keeps the far edge of what
        # the viewpoint freed (where its frontiers lie) inside its sectors.
        reach = range_m + math.sqrt(2) * frame.resolution
        row0, col0 = frame.to_cell(x - reach, z - reach)
        row1, col1 = frame.to_cell(x + reach, z + reach)
        row0, col0 = max(row0, 0), max(col0, 0)
        row1, col1 = min(row1 + 1, frame.rows), min(col1 + 1, frame.cols)
        if row1 <= row0 or col1 <= col0:
            return
        dx = (frame.origin_x + (np.arange(col0, col1) + 0.5) * frame.resolution - x)[None, :]
        dz = (frame.origin_z + (np.arange(row0, row1) + 0.5) * frame.resolution - z)[:, None]
        in_range = np.hypot(dx, dz) <= reach
        bearing = np.degrees(np.arctan2(dx, dz))
        window = self.values[row0:row1, col0:col1]
        counts = self.weights[row0:row1, col0:col1]
        half = sector_deg / 2.0
        for heading, score in zip(headings_deg, scores):
            offset = (bearing - heading + 180.0) % 360.0 - 180.0
            sector = in_range & (offset >= -half) & (offset < half)
            window[sector] += np.float32(score)
            counts[sector] += np.float32(1.0)

    def fused(self) -> np.ndarray:
        """The fused map (float32): the sum, or the mean where a cell was ranked (0 elsewhere)."""
        if self.fusion == "sum":
            return self.values
        out = np.zeros_like(self.values)
        np.divide(self.values, self.weights, out=out, where=self.weights > 0)
        return out

    def _fused_at(self, cells: np.ndarray) -> np.ndarray:
        values = self.values[cells[:, 0], cells[:, 1]].astype(np.float64)
        if self.fusion == "sum":
            return values
        weights = self.weights[cells[:, 0], cells[:, 1]].astype(np.float64)
        return np.divide(values, weights, out=np.zeros_like(values), where=weights > 0)

    def aggregate(self, cells: np.ndarray, how: Aggregation) -> float:
        """A frontier's score from its (N, 2) cells: max, mean or sum of the fused map over them."""
        if len(cells) == 0:
            return 0.0
        values = self._fused_at(cells)
        if how == "max":
            return float(values.max())
        if how == "sum":
            return float(values.sum())
        return float(values.mean())

    def rankings_at(self, cells: np.ndarray) -> float:
        """The mean number of rankings the (N, 2) cells received (0 for none)."""
        if len(cells) == 0:
            return 0.0
        return float(self.weights[cells[:, 0], cells[:, 1]].astype(np.float64).mean())
