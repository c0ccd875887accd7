"""Optional sensor noise on a rendered view, as a real RGB-D camera has it (off by default).

RGB: Gaussian noise per pixel and channel. Depth: Gaussian noise whose standard deviation grows
with the square of the distance (structured-light and stereo cameras: Khoshelham & Elberink 2012
measured ~1.5 mm at 1 m to ~4 cm at 5 m on a Kinect). The generator is seeded by the caller (the
house and the camera pose), so a view is still the same on every run.
"""

from __future__ import annotations

import numpy as np


def add_noise(rgb: np.ndarray, depth_m: np.ndarray, rng: np.random.Generator, rgb_std: float,
              depth_coefficient: float, depth_min_m: float, depth_max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Noisy copies of (rgb uint8, depth float32 with NaN = no return); depth leaving the range
    becomes no return."""
    if rgb_std > 0:
        noisy = rgb.astype(np.float32) + rng.normal(0.0, rgb_std, rgb.shape).astype(np.float32)
        rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    if depth_coefficient > 0:
        sigma = np.float32(depth_coefficient) * np.nan_to_num(depth_m, nan=0.0) ** 2
        depth_m = depth_m + rng.standard_normal(depth_m.shape).astype(np.float32) * sigma
        depth_m[(depth_m < depth_min_m) | (depth_m > depth_max_m)] = np.nan
    return rgb, depth_m
