"""Fit the `semantic` detector's error model (`NoiseModel`) to a real detector's measured errors.

    noise = fit_noise_model(area, range_m, detected, confused_of_lookalikes, lookalike_detections,
                            false_positives, views)

`area`, `range_m`, `detected`: per visible instance its mask's pixels, the camera's distance to
its localised position (what the `semantic` detector feeds its model) and whether the detector
found it under any label. The detection curve (max_recall, half_recall_area_px, area_slope,
half_recall_range_m, range_scale_m) is fitted by maximum likelihood (Bernoulli, Nelder-Mead on a
log/logit scale); `confusion_rate` = confused / detections among types that have look-alikes;
`false_positives_per_view` = detections that match no instance under any label, per view. The
other parameters keep their defaults. The fitted model is named `calibrated`.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from lgr_perception.config import NoiseModel


def _probability(params: np.ndarray, area: np.ndarray, range_m: np.ndarray) -> np.ndarray:
    logit_max, log_half_area, log_slope, half_range, log_scale = params
    ceiling = 1.0 / (1.0 + math.exp(-logit_max))
    p = ceiling / (1.0 + (math.exp(log_half_area) / np.maximum(area, 1.0)) ** math.exp(log_slope))
    return p / (1.0 + np.exp(np.clip((range_m - half_range) / math.exp(log_scale), -50, 50)))


def fit_noise_model(area: np.ndarray, range_m: np.ndarray, detected: np.ndarray, confused: int,
                    lookalike_detections: int, false_positives: int, views: int,
                    start: NoiseModel | None = None) -> NoiseModel:
    """The NoiseModel whose detection curve, confusion rate and false-positive rate best match
    the records (see the module docstring); raises ValueError with fewer than 20 instances."""
    area = np.asarray(area, dtype=np.float64)
    range_m = np.where(np.isfinite(range_m), np.asarray(range_m, dtype=np.float64), 5.0)
    detected = np.asarray(detected, dtype=bool)
    if len(area) < 20 or views < 1:
        raise ValueError("need at least 20 visible instances and one view to fit the noise model")
    start = start or NoiseModel()
    x0 = np.array([math.log(start.max_recall / (1 - start.max_recall)), math.log(start.half_recall_area_px),
                   math.log(start.area_slope), start.half_recall_range_m, math.log(start.range_scale_m)])

    def nll(params: np.ndarray) -> float:
        p = np.clip(_probability(params, area, range_m), 1e-6, 1 - 1e-6)
        return -float(np.sum(np.where(detected, np.log(p), np.log1p(-p))))

    best = minimize(nll, x0, method="Nelder-Mead", options={"maxiter": 4000, "xatol": 1e-4, "fatol": 1e-6})
    logit_max, log_half_area, log_slope, half_range, log_scale = best.x
    return start.replace(
        name="calibrated",
        max_recall=round(1.0 / (1.0 + math.exp(-logit_max)), 4),
        half_recall_area_px=round(math.exp(log_half_area), 1),
        area_slope=round(math.exp(log_slope), 3),
        half_recall_range_m=round(float(half_range), 3) if half_range > 0 else 0.01,
        range_scale_m=round(math.exp(log_scale), 3),
        confusion_rate=round(confused / lookalike_detections, 4) if lookalike_detections else start.confusion_rate,
        false_positives_per_view=round(false_positives / views, 4),
    )
