"""Settings: every core option is an `LGR_MAPPER_*` variable with the core's own default."""

from __future__ import annotations

from dataclasses import fields

import pytest

from lgr_mapper.config import MapperConfig
from lgr_mapper.settings import MapperSettings


def test_every_config_field_is_a_setting_with_the_same_default(monkeypatch):
    for name in [n for n in __import__("os").environ if n.startswith("LGR_")]:
        monkeypatch.delenv(name)
    assert MapperSettings().mapper_config() == MapperConfig()
    assert {f"mapper_{f.name}" for f in fields(MapperConfig)} <= set(MapperSettings.model_fields)


def test_the_environment_configures_the_core_and_the_client(monkeypatch):
    monkeypatch.setenv("LGR_MAPPER_RESOLUTION_M", "0.1")
    monkeypatch.setenv("LGR_MAPPER_SCORE_AGGREGATION", "max")
    monkeypatch.setenv("LGR_MAPPER_ROOM_CATEGORIES", "bathroom, kitchen")
    monkeypatch.setenv("LGR_RANKER_URL", "http://ranker:9000")
    monkeypatch.setenv("LGR_RANKER_AUTH_TOKEN", "")
    settings = MapperSettings()
    config = settings.mapper_config()
    assert (config.resolution_m, config.score_aggregation) == (0.1, "max")
    assert config.room_categories == ("bathroom", "kitchen")
    assert settings.ranker_url == "http://ranker:9000" and settings.ranker_auth_token is None


def test_the_ranker_token_is_a_secret(monkeypatch):
    monkeypatch.setenv("LGR_RANKER_AUTH_TOKEN", "t0ken-s3cret")
    settings = MapperSettings()
    assert settings.ranker_auth_token.get_secret_value() == "t0ken-s3cret"
    assert "t0ken-s3cret" not in repr(settings) and "t0ken-s3cret" not in settings.model_dump_json()


@pytest.mark.parametrize("values, message", [({"resolution_m": 0}, "resolution_m"),
                                             ({"score_decay": 1.5}, "score_decay"),
                                             ({"list_query_max_frontiers": 40}, "32"),
                                             ({"obstacle_min_height_m": 2.0}, "obstacle")])
def test_inconsistent_values_are_rejected_with_the_field_named(values, message):
    with pytest.raises(ValueError, match=message):
        MapperConfig(**values)
