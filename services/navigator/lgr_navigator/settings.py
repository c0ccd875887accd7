"""Configuration of the navigator service (environment, prefix `LGR_`).

Every field of the core's `NavigatorConfig` is settable as `LGR_NAVIGATOR_<FIELD>` (for example
`LGR_NAVIGATOR_UNKNOWN_COST=3`, `LGR_NAVIGATOR_FUSED_WEIGHT=inverse`, a JSON list for a tuple:
`LGR_NAVIGATOR_VERIFY_DISTANCES_M=[2.0,1.2]`), with the field's own default and bounds
(`lgr_common.settings.CoreFields`); `config()` builds the plain object the core takes.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from lgr_common.settings import CoreFields, settings_class

from lgr_navigator.config import NavigatorConfig

CORE = CoreFields(NavigatorConfig, prefix="navigator_")


class NavigatorSettings(settings_class("NavigatorCoreSettings", CORE)):
    # The service's transport (not part of the core).
    navigator_command_timeout_s: Annotated[float, Field(gt=0)] = 60.0
    """How long a capture or move may take on the simulator."""
    navigator_map_timeout_s: Annotated[float, Field(gt=0)] = 120.0
    """How long to wait for the mapper to integrate a viewpoint (ranking included)."""
    navigator_snapshot_poll_s: Annotated[float, Field(gt=0)] = 5.0
    """While waiting for a map, ask the mapper for a snapshot this often (a lost publication)."""

    def check(self) -> None:
        self.config()

    def config(self) -> NavigatorConfig:
        return CORE.build(self)
