"""The environment of the perception service becomes the core's PerceptionConfig."""

from __future__ import annotations

import math

import pytest
from lgr_perception import NoiseModel, PerceptionConfig, noise_preset
from lgr_perception.settings import NOISE_PARAMETERS, PerceptionSettings


def test_defaults_are_the_semantic_detector_with_the_default_noise():
    config = PerceptionSettings().config()
    assert config == PerceptionConfig(detector="semantic", seed=0, noise=noise_preset("default"))


def test_every_noise_parameter_has_a_setting():
    assert set(NOISE_PARAMETERS) == {name for name in vars(NoiseModel()) if name != "name"}
    assert all(f"perception_{name}" in PerceptionSettings.model_fields for name in NOISE_PARAMETERS)


def test_presets_and_overrides_from_the_environment(monkeypatch):
    monkeypatch.setenv("LGR_PERCEPTION_NOISE", "perfect")
    monkeypatch.setenv("LGR_PERCEPTION_SEED", "42")
    assert PerceptionSettings().config().noise == noise_preset("perfect")
    monkeypatch.setenv("LGR_PERCEPTION_CONFUSION_RATE", "0.2")
    monkeypatch.setenv("LGR_PERCEPTION_MIN_PIXEL_AREA", "20")
    config = PerceptionSettings().config()
    assert config.seed == 42
    assert config.noise.name == "custom" and config.noise.confusion_rate == 0.2 and config.noise.min_pixel_area == 20
    assert config.noise.max_recall == 1.0 and math.isinf(config.noise.half_recall_range_m)  # the rest is perfect


@pytest.mark.parametrize("name,value,message", [
    ("NOISE", "sloppy", "accepted values: default, learned, perfect"),
    ("CONFUSION_RATE", "1.5", "noise.confusion_rate must lie in"),
    ("SEED", "-1", "seed must be >= 0"),
    ("MIN_PIXEL_AREA", "0", "noise.min_pixel_area must be >= 1"),
    ("RANGE_SCALE_M", "0", "noise.range_scale_m must be finite and > 0"),
    ("FALSE_POSITIVES_PER_VIEW", "nan", "noise.false_positives_per_view must be finite"),
])
def test_invalid_values_are_refused_with_the_parameter_named(monkeypatch, name, value, message):
    monkeypatch.setenv(f"LGR_PERCEPTION_{name}", value)
    with pytest.raises(ValueError, match=message):
        PerceptionSettings().config()


def test_the_core_config_validates_itself():
    with pytest.raises(ValueError, match="noise.max_recall"):
        NoiseModel(max_recall=2.0)
    assert noise_preset("default").replace() is noise_preset("default")


def test_the_learned_detectors_settings_reach_its_config(monkeypatch):
    monkeypatch.setenv("LGR_PERCEPTION_DETECTOR", "learned")
    monkeypatch.setenv("LGR_PERCEPTION_THREADS", "3")
    monkeypatch.setenv("LGR_PERCEPTION_MIN_SCORE", "0.4")
    monkeypatch.setenv("LGR_PERCEPTION_GROUPING", "objects")
    config = PerceptionSettings().config()
    assert config.detector == "learned"
    assert (config.learned.threads, config.learned.min_score, config.learned.grouping) == (3, 0.4, "objects")
    monkeypatch.setenv("LGR_PERCEPTION_GROUPING", "pixels")
    with pytest.raises(ValueError, match="learned.grouping must be class or objects"):
        PerceptionSettings().config()
