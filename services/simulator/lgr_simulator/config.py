"""The simulator core's configuration: plain frozen dataclasses, no environment reads.

`lgr_simulator.settings.SimulatorSettings` builds one from `LGR_SIM_*` variables; the in-process
evaluation builds one directly. Defaults are DESIGN §7: the robot's from `lgr_common.robot.ROBOT`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from lgr_common.bounds import Ge, Gt, Le, Lt
from lgr_common.robot import ROBOT

RendererChoice = Literal["auto", "egl", "tiny"]


@dataclass(frozen=True)
class RenderConfig:
    """The camera: pinhole with square pixels, principal point at the image centre."""

    width: Annotated[int, Gt(0), Le(4096)] = ROBOT.camera_width
    height: Annotated[int, Gt(0), Le(4096)] = ROBOT.camera_height
    hfov_deg: Annotated[float, Gt(0), Lt(180)] = ROBOT.camera_hfov_deg
    depth_min_m: Annotated[float, Ge(0)] = ROBOT.depth_min_m
    depth_max_m: Annotated[float, Gt(0)] = ROBOT.depth_max_m
    camera_height_m: Annotated[float, Gt(0)] = ROBOT.camera_height_m
    pitch_deg: Annotated[float, Ge(-89), Le(89)] = 0.0
    """Positive looks up; 0 is the paper's level camera."""
    views: Annotated[int, Ge(1), Le(32)] = 8
    """Views per capture at headings 0, 360/views, ... (8 x 45 deg covers the circle at HFOV 45)."""
    renderer: RendererChoice = "auto"
    """`auto`: EGL when its plugin loads, else the tiny renderer. Never chosen by timing, so the
    same machine always renders the same pixels."""
    rgb_format: Literal["png", "jpeg"] = "png"
    meshes: bool = True
    """Draw objects with furniture meshes (`lgr_simulator.meshes`); False: every object a box."""
    mesh_cache_dir: str = ""
    """Where converted meshes are kept ("" = $XDG_CACHE_HOME/lgr/meshes, else ~/.cache/lgr/meshes)."""
    rgb_noise_std: Annotated[float, Ge(0)] = 0.0
    """Sensor noise: Gaussian RGB noise, standard deviation in 8-bit levels (0 = off)."""
    depth_noise: Annotated[float, Ge(0)] = 0.0
    """Sensor noise: Gaussian depth noise of standard deviation `depth_noise * z**2` metres (0 = off;
    ~0.0016 is a Kinect-class camera: 1.6 mm at 1 m, 4 cm at 5 m)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError("image width and height must be positive")
        if not 0 < self.hfov_deg < 180:
            raise ValueError("hfov_deg must lie in (0, 180)")
        if not 0 <= self.depth_min_m < self.depth_max_m:
            raise ValueError("need 0 <= depth_min_m < depth_max_m")
        if self.views < 1 or self.views > 32:
            raise ValueError("views must lie in 1..32")
        if self.rgb_noise_std < 0 or self.depth_noise < 0:
            raise ValueError("sensor noise must be non-negative")


@dataclass(frozen=True)
class SimulatorConfig:
    render: RenderConfig = field(default_factory=RenderConfig)
    robot_radius_m: Annotated[float, Gt(0)] = ROBOT.radius_m
    robot_height_m: float = ROBOT.height_m
    """Objects whose box reaches below this height (and above `min_obstacle_height_m`) block."""
    min_obstacle_height_m: float = 0.05
    """Flat things (a phone on the floor, a rug) are driven over."""
    wall_thickness_m: float = 0.05
    grid_resolution_m: Annotated[float, Gt(0)] = 0.05
    success_distance_m: Annotated[float, Gt(0)] = ROBOT.success_distance_m
    linear_speed_mps: float = 0.5
    """For the simulated clock (`time_s`) only: motion is kinematic."""
    turn_speed_dps: float = 90.0
    house_cache: Annotated[int, Ge(1)] = 8
    """Houses (parsed house + ground truth) kept per process, shared by every robot."""

    def __post_init__(self) -> None:
        if self.robot_radius_m <= 0 or self.grid_resolution_m <= 0 or self.success_distance_m <= 0:
            raise ValueError("robot radius, grid resolution and success distance must be positive")
        if self.robot_height_m <= self.min_obstacle_height_m:
            raise ValueError("robot_height_m must exceed min_obstacle_height_m")
