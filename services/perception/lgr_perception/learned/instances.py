"""From per-pixel class probabilities to instances: Mask R-CNN's contract (mask, label, score).

Per class present in the arg-max map, its pixels are split into connected components (4-connected)
after removing the pixels that lie across a depth discontinuity from a neighbour (two chairs side
by side are one blob of `Chair` pixels, but the farther one's rim steps back in depth). Each
component is an instance; its score is the mean probability of its class over its pixels. A
component smaller than `min_area` pixels (at the network's resolution) or below `min_score` is
dropped. Pure numpy and scipy.ndimage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

_FOUR = ndimage.generate_binary_structure(2, 1)


@dataclass(frozen=True)
class InstanceConfig:
    min_area: int = 4
    """Pixels at the network's resolution (x SCALE**2 at the camera's)."""
    min_score: float = 0.5
    depth_step_m: float = 0.15
    depth_step_fraction: float = 0.06
    """Neighbours differing in depth by more than max(depth_step_m, fraction x depth) are apart."""


def depth_edges(depth: np.ndarray, config: InstanceConfig) -> np.ndarray:
    """Pixels whose right, left, lower or upper neighbour lies nearer by more than the step:
    the far side of each depth discontinuity (the near object keeps its rim)."""
    d = np.where(np.isfinite(depth), depth, np.inf)
    edge = np.zeros(depth.shape, dtype=bool)
    limit = np.maximum(config.depth_step_m, config.depth_step_fraction * np.where(np.isfinite(d), d, 0.0))
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):  # inf - inf (no return on both sides): no step
            diff = np.diff(d, axis=axis)
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        # d[hi] - d[lo] > limit: the second is farther; < -limit: the first is farther
        with np.errstate(invalid="ignore"):
            edge[tuple(hi)] |= diff > limit[tuple(hi)]
            edge[tuple(lo)] |= -diff > limit[tuple(lo)]
    edge &= np.isfinite(depth)
    return edge


def extract(classes: np.ndarray, confidence: np.ndarray, depth: np.ndarray, config: InstanceConfig
            ) -> tuple[np.ndarray, list[int], list[float]]:
    """(label image 0..K with 0 = none, class of each instance 1..K, score of each) of one view.

    `classes` (h, w) arg-max class (0 = background), `confidence` (h, w) the probability of that
    class, `depth` (h, w) metres, NaN without a return."""
    out = np.zeros(classes.shape, dtype=np.int32)
    labels: list[int] = []
    scores: list[float] = []
    edges = depth_edges(depth, config)
    for c in np.unique(classes):
        if c == 0:
            continue
        mask = classes == c
        split = mask & ~edges
        components, n = ndimage.label(split, structure=_FOUR)
        if n == 0:
            continue
        # edge pixels of the class join the component they touch (dilation by one, first wins)
        grown = ndimage.grey_dilation(components, footprint=_FOUR)
        components = np.where(mask & (components == 0), grown, components)
        index = np.arange(1, n + 1)
        area = ndimage.sum_labels(np.ones_like(confidence), components, index)
        mean = ndimage.mean(confidence, components, index)
        kept = (area >= config.min_area) & (mean >= config.min_score)
        if not kept.any():
            continue
        lookup = np.zeros(n + 1, dtype=np.int32)
        lookup[index[kept]] = len(labels) + 1 + np.arange(int(kept.sum()))
        labels.extend([int(c)] * int(kept.sum()))
        scores.extend(float(s) for s in mean[kept])
        np.maximum(out, lookup[components], out=out)
    return out, labels, scores
