"""Configuration of the perception service (environment, prefix `LGR_`).

`LGR_PERCEPTION_NOISE` picks a preset of the noise model (`default` or `perfect`); each
`LGR_PERCEPTION_<PARAMETER>` of `NoiseModel` that is set overrides one of its parameters, and the
model is then named `custom`. The `learned` detector's fields (`LearnedConfig`) and the core's own
(`detector`, `seed`) are `LGR_PERCEPTION_<FIELD>` with the dataclasses' defaults
(`lgr_common.settings.CoreFields`). The bounds of every value live in `lgr_perception.config`,
which `config()` applies (a ValueError names the offending parameter).
"""

from __future__ import annotations

from typing import Annotated

from lgr_common.settings import CoreFields, one_of, settings_class

from lgr_perception.config import NOISE_PRESETS, LearnedConfig, NoiseModel, PerceptionConfig, noise_preset
from lgr_perception.detector import available_detectors

CORE = CoreFields(PerceptionConfig, prefix="perception_", only=("detector", "seed"),
                  extra={"detector": (one_of(available_detectors),)})
"""`detector`: built in or registered under the `lgr.detectors` entry points."""
NOISE = CoreFields(NoiseModel, prefix="perception_", exclude=("name",), overrides=True)
LEARNED = CoreFields(LearnedConfig, prefix="perception_")
NOISE_PARAMETERS = tuple(NOISE.names())


class PerceptionSettings(settings_class("PerceptionCoreSettings", CORE, NOISE, LEARNED)):
    perception_noise: Annotated[str, one_of(lambda: NOISE_PRESETS)] = "default"

    def check(self) -> None:
        self.config()

    def config(self) -> PerceptionConfig:
        """The core's config; raises ValueError naming a value out of its bounds."""
        noise = noise_preset(self.perception_noise).replace(**NOISE.values(self))
        return CORE.build(self, noise=noise, learned=LEARNED.build(self))
