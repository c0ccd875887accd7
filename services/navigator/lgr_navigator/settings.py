"""Configuration of the navigator service (environment, prefix `LGR_`).

Every field of the core's `NavigatorConfig` is settable as `LGR_NAVIGATOR_<FIELD>` (for example
`LGR_NAVIGATOR_UNKNOWN_COST=3`, `LGR_NAVIGATOR_FUSED_WEIGHT=inverse`); `config()` builds the
plain object the core takes.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Annotated

from pydantic import Field

from lgr_common.settings import LgrSettings

from lgr_navigator.config import NavigatorConfig, WeightForm

_DEFAULTS = NavigatorConfig()


class NavigatorSettings(LgrSettings):
    navigator_robot_radius_m: Annotated[float, Field(gt=0)] = _DEFAULTS.robot_radius_m
    navigator_inflation_margin_m: Annotated[float, Field(ge=0)] = _DEFAULTS.inflation_margin_m
    navigator_success_distance_m: Annotated[float, Field(gt=0)] = _DEFAULTS.success_distance_m
    navigator_target_margin_m: Annotated[float, Field(ge=0)] = _DEFAULTS.target_margin_m
    navigator_target_min_detections: Annotated[int, Field(ge=1)] = _DEFAULTS.target_min_detections
    navigator_verify_distances_m: tuple[Annotated[float, Field(gt=0)], ...] = _DEFAULTS.verify_distances_m
    """A JSON list in the environment: `LGR_NAVIGATOR_VERIFY_DISTANCES_M=[2.0,1.2]`."""
    navigator_lookout_spacing_m: Annotated[float, Field(gt=0)] | None = _DEFAULTS.lookout_spacing_m
    navigator_memory_min_confidence: Annotated[float, Field(ge=0, le=1)] = _DEFAULTS.memory_min_confidence
    navigator_memory_look_m: Annotated[float, Field(gt=0)] = _DEFAULTS.memory_look_m
    navigator_memory_look_min_m: Annotated[float, Field(gt=0)] = _DEFAULTS.memory_look_min_m
    navigator_memory_looks: Annotated[int, Field(ge=1)] = _DEFAULTS.memory_looks
    navigator_memory_attempts: Annotated[int, Field(ge=0)] = _DEFAULTS.memory_attempts
    navigator_memory_max_viewpoints: Annotated[int, Field(ge=1)] = _DEFAULTS.memory_max_viewpoints
    navigator_unknown_cost: Annotated[float, Field(ge=1)] | None = _DEFAULTS.unknown_cost
    navigator_fused_weight: WeightForm = _DEFAULTS.fused_weight
    navigator_fused_scale_m: Annotated[float, Field(gt=0)] = _DEFAULTS.fused_scale_m
    navigator_fused_score_floor: Annotated[float, Field(ge=0)] = _DEFAULTS.fused_score_floor
    navigator_lgr_sector_deg: Annotated[float, Field(gt=0, le=360)] = _DEFAULTS.lgr_sector_deg
    navigator_hysteresis: Annotated[float, Field(ge=0)] = _DEFAULTS.hysteresis
    navigator_goal_tolerance_m: Annotated[float, Field(gt=0)] = _DEFAULTS.goal_tolerance_m
    navigator_max_segment_m: Annotated[float, Field(gt=0)] | None = _DEFAULTS.max_segment_m
    navigator_max_replans: Annotated[int, Field(ge=0)] = _DEFAULTS.max_replans
    navigator_contact_radius_m: Annotated[float, Field(ge=0)] = _DEFAULTS.contact_radius_m
    navigator_stuck_distance_m: Annotated[float, Field(ge=0)] = _DEFAULTS.stuck_distance_m
    navigator_stuck_viewpoints: Annotated[int, Field(ge=1)] = _DEFAULTS.stuck_viewpoints
    navigator_progress_window_m: Annotated[float, Field(gt=0)] = _DEFAULTS.progress_window_m
    navigator_oscillation_limit: Annotated[int, Field(ge=0)] = _DEFAULTS.oscillation_limit
    navigator_map_retries: Annotated[int, Field(ge=0)] = _DEFAULTS.map_retries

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
        return NavigatorConfig(**{f.name: getattr(self, f"navigator_{f.name}") for f in fields(NavigatorConfig)})
