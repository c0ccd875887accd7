"""Configuration of the simulator service (environment, prefix `LGR_`)."""

from __future__ import annotations

from typing import Annotated, Literal

from lgr_common.robot import ROBOT
from lgr_common.settings import CsvList, LgrSettings
from pydantic import Field, field_validator

from lgr_simulator.config import RenderConfig, SimulatorConfig


class SimulatorSettings(LgrSettings):
    sim_width: Annotated[int, Field(gt=0, le=4096)] = ROBOT.camera_width
    sim_height: Annotated[int, Field(gt=0, le=4096)] = ROBOT.camera_height
    sim_hfov_deg: Annotated[float, Field(gt=0, lt=180)] = ROBOT.camera_hfov_deg
    sim_depth_min_m: Annotated[float, Field(ge=0)] = ROBOT.depth_min_m
    sim_depth_max_m: Annotated[float, Field(gt=0)] = ROBOT.depth_max_m
    sim_camera_height_m: Annotated[float, Field(gt=0)] = ROBOT.camera_height_m
    sim_pitch_deg: Annotated[float, Field(ge=-89, le=89)] = 0.0
    sim_views: Annotated[int, Field(ge=1, le=32)] = 8
    sim_renderer: Literal["auto", "egl", "tiny"] = "auto"
    sim_rgb_format: Literal["png", "jpeg"] = "png"
    sim_meshes: bool = True
    sim_mesh_cache: str = ""
    sim_rgb_noise: Annotated[float, Field(ge=0)] = 0.0
    sim_depth_noise: Annotated[float, Field(ge=0)] = 0.0
    sim_robot_radius_m: Annotated[float, Field(gt=0)] = ROBOT.radius_m
    sim_grid_resolution_m: Annotated[float, Field(gt=0)] = 0.05
    sim_success_distance_m: Annotated[float, Field(gt=0)] = ROBOT.success_distance_m
    sim_house_cache: Annotated[int, Field(ge=1)] = 8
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
        render = RenderConfig(
            width=self.sim_width, height=self.sim_height, hfov_deg=self.sim_hfov_deg,
            depth_min_m=self.sim_depth_min_m, depth_max_m=self.sim_depth_max_m,
            camera_height_m=self.sim_camera_height_m, pitch_deg=self.sim_pitch_deg, views=self.sim_views,
            renderer=self.sim_renderer, rgb_format=self.sim_rgb_format, meshes=self.sim_meshes,
            mesh_cache_dir=self.sim_mesh_cache, rgb_noise_std=self.sim_rgb_noise, depth_noise=self.sim_depth_noise,
        )
        return SimulatorConfig(
            render=render, robot_radius_m=self.sim_robot_radius_m, grid_resolution_m=self.sim_grid_resolution_m,
            success_distance_m=self.sim_success_distance_m, house_cache=self.sim_house_cache,
        )
