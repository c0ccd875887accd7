"""The settings classes of the five services (and of the ROS 2 bridge), loaded together by a command that runs them
(`lgr up`, `lgr eval --mode inprocess`), so a wrong setting of any of them stops the command
before it starts work."""

from __future__ import annotations

from importlib import import_module

from lgr_common.errors import SettingsError
from lgr_common.keys import SERVICES
from lgr_common.settings import LgrSettings

SETTINGS_CLASSES: dict[str, str] = {
    "simulator": "lgr_simulator.settings:SimulatorSettings",
    "perception": "lgr_perception.settings:PerceptionSettings",
    "mapper": "lgr_mapper.settings:MapperSettings",
    "ranker": "lgr_ranker.settings:RankerSettings",
    "navigator": "lgr_navigator.settings:NavigatorSettings",
    "ros2-bridge": "lgr_ros2_bridge.settings:Ros2BridgeSettings",  # `lgr up --ros2`: in the simulator's place
}


def settings_class(service: str) -> type[LgrSettings]:
    module, _, name = SETTINGS_CLASSES[service].partition(":")
    return getattr(import_module(module), name)


def load_service_settings(services: tuple[str, ...] | list[str] = SERVICES) -> dict[str, LgrSettings]:
    """Each service's settings from the environment; one SettingsError naming every wrong
    variable of any of them (a shared one such as LGR_LOG_LEVEL once)."""
    loaded: dict[str, LgrSettings] = {}
    problems: list[str] = []
    for service in services:
        try:
            loaded[service] = settings_class(service).load()
        except SettingsError as exc:
            problems += [p for p in exc.problems if p not in problems]
    if problems:
        raise SettingsError(problems)
    return loaded
