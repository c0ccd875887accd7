"""What the learned detector sees, in one place: the training data and the detector both use it.

Views are rendered at 320x240; the network works at half that (`SCALE` = 2, 160x120), which
keeps a forward pass over 8 views within the bench's budget on 2 cores. RGB is averaged over
each 2x2 block (anti-aliased); depth and the instance ids take the top-left pixel of the block,
the same sample grid, so an id's pixels and their depth agree. Classes: 0 is background
(structure, building parts, unlabelled ids), then `DETECTABLE_TYPES` in order.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from lgr_perception.confusion import DETECTABLE_TYPES

SCALE = 2
CLASSES: tuple[str, ...] = ("background", *DETECTABLE_TYPES)
CLASS_INDEX: dict[str, int] = {name: i for i, name in enumerate(CLASSES)}
DEPTH_MAX_M = 5.0
"""Depth is fed as depth / DEPTH_MAX_M (0 where there is no return) plus a validity channel."""
CHANNELS = 5


def downsample_rgb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H/SCALE, W/SCALE, 3) uint8, mean of each block."""
    h, w, _ = rgb.shape
    blocks = rgb[: h - h % SCALE, : w - w % SCALE].reshape(h // SCALE, SCALE, w // SCALE, SCALE, 3)
    return (blocks.mean(axis=(1, 3), dtype=np.float32) + 0.5).astype(np.uint8)


def downsample_nearest(image: np.ndarray) -> np.ndarray:
    """Top-left pixel of each SCALE x SCALE block (depth, instance ids)."""
    return image[::SCALE, ::SCALE]


def class_map(ids: np.ndarray, labels: Mapping[int, str]) -> np.ndarray:
    """Per-pixel class index (uint8) of an instance id image and its id -> type labels."""
    lookup = np.zeros(int(ids.max()) + 1 if ids.size else 1, dtype=np.uint8)
    for instance, object_type in labels.items():
        if 0 < instance < len(lookup):
            lookup[instance] = CLASS_INDEX.get(object_type, 0)
    return lookup[ids]


def network_input(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(N, CHANNELS, h, w) float32 from (N, h, w, 3) uint8 RGB and (N, h, w) depth in metres
    (NaN = no return): RGB in [-0.5, 0.5], depth / DEPTH_MAX_M, depth validity."""
    rgb = np.asarray(rgb)
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth)
    out = np.empty((rgb.shape[0], CHANNELS, rgb.shape[1], rgb.shape[2]), dtype=np.float32)
    out[:, :3] = rgb.transpose(0, 3, 1, 2)
    out[:, :3] *= 1.0 / 255.0
    out[:, :3] -= 0.5
    out[:, 3] = np.where(valid, depth, 0.0) / DEPTH_MAX_M
    out[:, 4] = valid
    return out
