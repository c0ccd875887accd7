"""The one mechanism every settings class uses: `load()` turns any ValidationError (a field, a
registry name, the core config `check()` builds) into one line per wrong variable."""

from __future__ import annotations

from typing import Annotated

import pytest

from lgr_common.errors import SettingsError
from lgr_common.settings import LgrSettings, one_of

PLUGINS = ["alpha", "beta"]


class DemoSettings(LgrSettings):
    demo_plugin: Annotated[str, one_of(lambda: PLUGINS)] = "alpha"
    demo_low_m: float = 0.0
    demo_high_m: float = 1.0

    def check(self) -> None:
        if not self.demo_low_m < self.demo_high_m:
            raise ValueError(f"need low_m < high_m, got {self.demo_low_m} and {self.demo_high_m}")


def test_a_registry_name_is_checked_against_what_is_registered_now(monkeypatch):
    monkeypatch.setenv("LGR_DEMO_PLUGIN", "gamma")
    with pytest.raises(SettingsError) as error:
        DemoSettings.load()
    assert error.value.problems == ["LGR_DEMO_PLUGIN='gamma': accepted values: alpha, beta"]
    PLUGINS.append("gamma")  # a plugin installed later is accepted without a code change
    try:
        assert DemoSettings.load().demo_plugin == "gamma"
    finally:
        PLUGINS.remove("gamma")


def test_a_check_of_the_whole_names_the_variables_its_message_mentions(monkeypatch):
    monkeypatch.setenv("LGR_DEMO_LOW_M", "2")
    with pytest.raises(SettingsError) as error:
        DemoSettings.load()
    (problem,) = error.value.problems
    assert problem.startswith("LGR_DEMO_LOW_M='2', LGR_DEMO_HIGH_M=1.0: need low_m < high_m")


def test_every_wrong_field_is_named_on_one_line(monkeypatch):
    monkeypatch.setenv("LGR_ZENOH_MODE", "router")
    monkeypatch.setenv("LGR_HEARTBEAT_S", "-1")
    monkeypatch.setenv("LGR_ZENOH_CONNECT", "tcp/127.0.0.1:7447,127.0.0.1:7448")
    with pytest.raises(SettingsError) as error:
        LgrSettings.load()
    message = str(error.value)
    assert "\n" not in message and len(error.value.problems) == 3
    assert "LGR_ZENOH_MODE='router': input should be 'peer' or 'client'" in message
    assert "LGR_HEARTBEAT_S='-1': input should be greater than 0" in message
    assert "'127.0.0.1:7448' is no endpoint" in message


def test_secrets_are_not_echoed(monkeypatch):
    from lgr_ranker.settings import RankerSettings

    monkeypatch.setenv("LGR_RANKER_API_KEY", "sk-very-secret")
    monkeypatch.setenv("LGR_RANKER_BACKEND", "gpt")
    monkeypatch.setenv("LGR_RANKER_PROMPTS_DIR", "/nonexistent/prompts")
    with pytest.raises(SettingsError) as error:
        RankerSettings.load()
    assert "sk-very-secret" not in str(error.value) and "LGR_RANKER_BACKEND='gpt'" in str(error.value)
    monkeypatch.setenv("LGR_RANKER_BACKEND", "embedding")
    with pytest.raises(SettingsError, match="LGR_RANKER_PROMPTS_DIR='/nonexistent/prompts': ranker_prompts_dir"):
        RankerSettings.load()


def test_log_level_and_redis_url_are_checked(monkeypatch):
    monkeypatch.setenv("LGR_LOG_LEVEL", "debug")
    assert LgrSettings.load().log_level == "DEBUG"
    monkeypatch.setenv("LGR_REDIS_URL", "localhost:6379")
    with pytest.raises(SettingsError, match=r"LGR_REDIS_URL='localhost:6379': accepted values: redis://"):
        LgrSettings.load()
