"""`CoreFields`: a core's config dataclass becomes settings once (names, defaults, bounds, lists)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import pytest

from lgr_common.bounds import Ge, Gt
from lgr_common.errors import SettingsError
from lgr_common.settings import CoreFields, settings_class


@dataclass(frozen=True)
class _Core:
    radius_m: Annotated[float, Gt(0)] = 0.5
    cells: Annotated[int, Ge(1)] = 3
    rooms: tuple[str, ...] = field(default=("kitchen", "bathroom"))
    limit_m: Annotated[float, Gt(0)] | None = 2.0
    cache_dir: str = ""
    internal: int = 7


CORE = CoreFields(_Core, prefix="demo_", rename={"cache_dir": "demo_cache"}, exclude=("internal",))


class _Settings(settings_class("_DemoCore", CORE)):
    demo_own: int = 1

    def config(self) -> _Core:
        return CORE.build(self)


@pytest.fixture(autouse=True)
def _clean(monkeypatch):
    for name in [n for n in __import__("os").environ if n.startswith("LGR_")]:
        monkeypatch.delenv(name)


def test_the_fields_are_settings_with_the_dataclass_defaults() -> None:
    assert set(_Settings.model_fields) >= {"demo_radius_m", "demo_cells", "demo_rooms", "demo_limit_m", "demo_cache",
                                           "demo_own"}
    assert "demo_internal" not in _Settings.model_fields and "demo_cache_dir" not in _Settings.model_fields
    assert _Settings().config() == _Core()


def test_the_environment_sets_them(monkeypatch) -> None:
    monkeypatch.setenv("LGR_DEMO_RADIUS_M", "0.25")
    monkeypatch.setenv("LGR_DEMO_ROOMS", "hall, attic")
    monkeypatch.setenv("LGR_DEMO_LIMIT_M", "")
    monkeypatch.setenv("LGR_DEMO_CACHE", "/tmp/x")
    assert _Settings().config() == _Core(radius_m=0.25, rooms=("hall", "attic"), limit_m=None, cache_dir="/tmp/x")


def test_the_dataclass_bounds_are_checked_and_the_variable_named(monkeypatch) -> None:
    monkeypatch.setenv("LGR_DEMO_RADIUS_M", "0")
    monkeypatch.setenv("LGR_DEMO_CELLS", "0")
    with pytest.raises(SettingsError) as caught:
        _Settings.load()
    assert "LGR_DEMO_RADIUS_M='0'" in str(caught.value) and "LGR_DEMO_CELLS='0'" in str(caught.value)


def test_overrides_leave_unset_fields_to_the_config() -> None:
    overrides = CoreFields(_Core, prefix="demo_", only=("radius_m", "cells"), overrides=True)
    settings = settings_class("_DemoOverrides", overrides)(demo_cells=5)
    assert settings.demo_radius_m is None
    assert overrides.values(settings) == {"cells": 5}
