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
    grouping: str = "class"
    """`class`: components of each class (`extract`); `objects`: components of all object pixels,
    labelled by their majority class (`extract_objects`)."""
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


def extract_objects(probabilities: np.ndarray, depth: np.ndarray, config: InstanceConfig
                    ) -> tuple[np.ndarray, list[int], list[float]]:
    """Like `extract`, but the components are those of the *object* pixels (arg-max not
    background), whatever their class, split at depth steps; each takes the class with the most
    probability summed over its pixels, and scores that class's mean probability. A weak network
    that calls one chair half `Chair`, half `ArmChair` gives one instance, not two fragments.

    `probabilities` (classes, h, w), class 0 = background."""
    classes = probabilities.argmax(axis=0)
    mask = classes > 0
    out = np.zeros(classes.shape, dtype=np.int32)
    components, n = ndimage.label(mask & ~depth_edges(depth, config), structure=_FOUR)
    if n == 0:
        return out, [], []
    grown = ndimage.grey_dilation(components, footprint=_FOUR)
    components = np.where(mask & (components == 0), grown, components)
    flat = components.ravel()
    inside = flat > 0
    area = np.bincount(flat[inside], minlength=n + 1)[1:]
    # summed probability of each class over each component: (n, classes)
    sums = np.stack([np.bincount(flat[inside], weights=p.ravel()[inside], minlength=n + 1)[1:]
                     for p in probabilities[1:]], axis=1)
    best = sums.argmax(axis=1)
    score = sums[np.arange(n), best] / np.maximum(area, 1)
    kept = (area >= config.min_area) & (score >= config.min_score)
    lookup = np.zeros(n + 1, dtype=np.int32)
    lookup[1:][kept] = 1 + np.arange(int(kept.sum()))
    out = lookup[components]
    return out, [int(c) + 1 for c in best[kept]], [float(s) for s in score[kept]]
