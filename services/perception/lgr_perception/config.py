"""The perception core's configuration: plain frozen dataclasses, no environment reads.

`NoiseModel` is the error model of the `semantic` detector; its presets are `default` (what a
Mask R-CNN does in a home at 320x240; the reasoning is in the README) and `perfect` (every
instance of at least `min_pixel_area` pixels, its true label, score 1, no false positives).
`PerceptionSettings.config()` builds a `PerceptionConfig` from the environment.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class NoiseModel:
    """Seeded error model of a detector that reads a simulator's instance segmentation.

    A visible instance (mask of `pixel_area` >= `min_pixel_area` pixels, at `range_m`) is
    detected with probability

        p = max_recall * 1 / (1 + (half_recall_area_px / pixel_area) ** area_slope)
                       * 1 / (1 + exp((range_m - half_recall_range_m) / range_scale_m))

    Occlusion and truncation need no term of their own: the mask holds only the visible pixels.
    A detected instance keeps its label, or with `confusion_rate` takes a similar type's
    (`lgr_perception.confusion`); each view adds Poisson(`false_positives_per_view`) detections
    of random vocabulary labels on real pixels. Scores lie in [score_threshold, 1]."""

    name: str = "default"
    max_recall: float = 0.92
    half_recall_area_px: float = 380.0
    area_slope: float = 1.4
    half_recall_range_m: float = 4.5
    range_scale_m: float = 0.6
    min_pixel_area: int = 50
    confusion_rate: float = 0.08
    false_positives_per_view: float = 0.05
    score_threshold: float = 0.5
    score_noise: float = 0.1

    def __post_init__(self) -> None:
        for name in ("max_recall", "confusion_rate", "score_threshold"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"noise.{name} must lie in [0, 1], got {value}")
        for name in ("half_recall_area_px", "area_slope", "false_positives_per_view", "score_noise"):
            value = getattr(self, name)
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"noise.{name} must be finite and >= 0, got {value}")
        if not self.half_recall_range_m > 0.0:
            raise ValueError(f"noise.half_recall_range_m must be > 0 (inf disables it), got {self.half_recall_range_m}")
        if not (self.range_scale_m > 0.0 and math.isfinite(self.range_scale_m)):
            raise ValueError(f"noise.range_scale_m must be finite and > 0, got {self.range_scale_m}")
        if self.min_pixel_area < 1:
            raise ValueError(f"noise.min_pixel_area must be >= 1, got {self.min_pixel_area}")

    def replace(self, **changes: object) -> NoiseModel:
        """A copy with some parameters changed; it is named `custom` unless a name is given."""
        changes = {k: v for k, v in changes.items() if v is not None}
        if not changes:
            return self
        return dataclasses.replace(self, **{"name": "custom", **changes})


NOISE_PRESETS: dict[str, NoiseModel] = {
    "default": NoiseModel(),
    "perfect": NoiseModel(
        name="perfect", max_recall=1.0, half_recall_area_px=0.0, half_recall_range_m=math.inf,
        confusion_rate=0.0, false_positives_per_view=0.0, score_noise=0.0,
    ),
    # Fitted to the shipped `learned` detector's errors (weights learned:5b8787ce) on the tuning
    # houses (`lgr perception eval --set tuning --samples 8 --seed 1 --detector learned
    # --fit-noise`; README, "Recalibration"): the fast model that imitates the network, for
    # evaluations that cannot afford it.
    "learned": NoiseModel(
        name="learned", max_recall=0.6707, half_recall_area_px=5322.3, area_slope=1.234,
        half_recall_range_m=27.157, range_scale_m=0.669, confusion_rate=0.2404, false_positives_per_view=0.6763,
    ),
}


def noise_preset(name: str) -> NoiseModel:
    try:
        return NOISE_PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown noise preset {name!r}; choose from {sorted(NOISE_PRESETS)}") from None


@dataclass(frozen=True)
class LocalisationConfig:
    """How a mask and the depth under it become a world position (`lgr_perception.localisation`).

    Pixels are sampled on a grid per instance, every `sample_stride` pixels or coarser so that
    it gives about `max_samples`, away from the mask's edge (where a segmentation bleeds onto
    the background): the pixels `erode_px` away in the four directions must carry the same id.
    An instance left with fewer than `min_interior_px` samples uses its whole mask. Of those
    pixels, the ones within max(`band_min_m`, `band_fraction` x median) of the median depth
    are back-projected and averaged."""

    sample_stride: int = 2
    max_samples: int = 400
    erode_px: int = 1
    min_interior_px: int = 8
    band_min_m: float = 0.15
    band_fraction: float = 0.05
    depth_bin_m: float = 0.01
    """Resolution of the per-instance depth histogram that gives the median."""

    def __post_init__(self) -> None:
        if min(self.sample_stride, self.max_samples, self.min_interior_px) < 1 or self.erode_px < 0:
            raise ValueError("localisation.sample_stride, max_samples and min_interior_px must be >= 1, "
                             "erode_px >= 0")
        if not (self.band_min_m > 0 and self.band_fraction >= 0 and self.depth_bin_m > 0):
            raise ValueError("localisation.band_min_m and depth_bin_m must be > 0, band_fraction >= 0")


@dataclass(frozen=True)
class LearnedConfig:
    """The `learned` detector (`lgr_perception.learned`): which weights, how many torch threads,
    the lowest score reported."""

    weights: str = ""
    """A weights file of `lgr perception train`; "" = the shipped ones (lgr_perception/learned/weights)."""
    threads: int = 1
    """Upper bound on torch's intra-op threads (set process-wide when the detector is built). 1:
    on the shared 2-core machine 2 threads took 667 ms per 8-view message against 108 ms for 1
    (shipped weights, load 3-4; OpenMP's threads wait on each other when the cores are oversubscribed)."""
    min_score: float = 0.5
    grouping: str = "class"
    """How pixels become instances: `class` (components per class) or `objects` (components of
    all object pixels, labelled by their majority class); `lgr_perception.learned.instances`."""

    def __post_init__(self) -> None:
        if self.grouping not in ("class", "objects"):
            raise ValueError(f"learned.grouping must be class or objects, got {self.grouping!r}")
        if self.threads < 1:
            raise ValueError(f"learned.threads must be >= 1, got {self.threads}")
        if not 0.0 <= self.min_score <= 1.0:
            raise ValueError(f"learned.min_score must lie in [0, 1], got {self.min_score}")


@dataclass(frozen=True)
class PerceptionConfig:
    """Everything `build_detector` needs: the detector's name, the noise seed and models."""

    detector: str = "semantic"
    seed: int = 0
    noise: NoiseModel = field(default_factory=NoiseModel)
    localisation: LocalisationConfig = field(default_factory=LocalisationConfig)
    learned: LearnedConfig = field(default_factory=LearnedConfig)

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
