"""Configuration of the simulator service (environment, prefix `LGR_`).

The camera's fields (`RenderConfig`) are `LGR_SIM_<FIELD>` (`LGR_SIM_WIDTH`, `LGR_SIM_HFOV_DEG`,
...; `LGR_SIM_MESH_CACHE`, `LGR_SIM_RGB_NOISE`), and four of `SimulatorConfig`'s are too, with the
dataclasses' own defaults and bounds (`lgr_common.settings.CoreFields`; the robot's numbers come
from `lgr_common.robot.ROBOT`).
"""

from __future__ import annotations

from typing import Annotated

from lgr_common.settings import CoreFields, CsvList, settings_class
from pydantic import Field, field_validator

from lgr_simulator.config import RenderConfig, SimulatorConfig

RENDER = CoreFields(RenderConfig, prefix="sim_", rename={"mesh_cache_dir": "sim_mesh_cache",
                                                         "rgb_noise_std": "sim_rgb_noise"})
CORE = CoreFields(SimulatorConfig, prefix="sim_",
                  only=("robot_radius_m", "grid_resolution_m", "success_distance_m", "house_cache"))


class SimulatorSettings(settings_class("SimulatorCoreSettings", RENDER, CORE)):
    sim_max_robots: Annotated[int, Field(ge=1)] = 64
    """Robots one process serves (each holds a pybullet world)."""
    sim_robots: CsvList = Field(default_factory=list)
    """Robot ids this process answers for; empty: every robot id. Set it to split robots over
    several simulator processes (each id in exactly one)."""

    @field_validator("sim_robots", mode="before")
    @classmethod
    def _csv_robots(cls, value: object) -> object:
        return [part.strip() for part in value.split(",") if part.strip()] if isinstance(value, str) else value

    def check(self) -> None:
        self.config()

    def config(self) -> SimulatorConfig:
        return CORE.build(self, render=RENDER.build(self))
