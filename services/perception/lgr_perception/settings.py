"""Configuration of the perception service (environment, prefix `LGR_`).

`LGR_PERCEPTION_NOISE` picks a preset of the noise model (`default` or `perfect`); each
`LGR_PERCEPTION_<PARAMETER>` that is set overrides one of its parameters, and the model is then
named `custom`. The bounds of every value live in `lgr_perception.config`, which `config()`
applies (a ValueError names the offending parameter).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Annotated

from lgr_common.settings import LgrSettings, one_of

from lgr_perception.config import NOISE_PRESETS, LearnedConfig, NoiseModel, PerceptionConfig, noise_preset
from lgr_perception.detector import available_detectors

NOISE_PARAMETERS = tuple(f.name for f in fields(NoiseModel) if f.name != "name")


class PerceptionSettings(LgrSettings):
    perception_detector: Annotated[str, one_of(available_detectors)] = "semantic"
    """Built in or registered under the `lgr.detectors` entry points."""
    perception_noise: Annotated[str, one_of(lambda: NOISE_PRESETS)] = "default"
    perception_seed: int = 0
    # Overrides of the preset's parameters (lgr_perception.config.NoiseModel); unset = the preset's.
    perception_max_recall: float | None = None
    perception_half_recall_area_px: float | None = None
    perception_area_slope: float | None = None
    perception_half_recall_range_m: float | None = None
    perception_range_scale_m: float | None = None
    perception_min_pixel_area: int | None = None
    perception_confusion_rate: float | None = None
    perception_false_positives_per_view: float | None = None
    perception_score_threshold: float | None = None
    perception_score_noise: float | None = None
    # The `learned` detector (lgr_perception.config.LearnedConfig).
    perception_weights: str = ""
    perception_threads: int = 1
    perception_min_score: float = 0.5
    perception_grouping: str = "class"

    def check(self) -> None:
        self.config()

    def config(self) -> PerceptionConfig:
        """The core's config; raises ValueError naming a value out of its bounds."""
        overrides = {name: getattr(self, f"perception_{name}") for name in NOISE_PARAMETERS}
        noise = noise_preset(self.perception_noise).replace(**overrides)
        learned = LearnedConfig(weights=self.perception_weights, threads=self.perception_threads,
                                min_score=self.perception_min_score, grouping=self.perception_grouping)
        return PerceptionConfig(detector=self.perception_detector, seed=self.perception_seed, noise=noise,
                                learned=learned)
