"""The robot: one description of its body, camera and task, read by every service.

`ROBOT` holds the values of DESIGN §7 (a round base of 0.18 m radius, a level pinhole camera
0.88 m up with a 45 deg field of view, 320 x 240 pixels and depth from 0.1 to 5 m, success within
1.0 m of the target). The simulator's, mapper's and navigator's settings take their defaults from
it (`LGR_SIM_ROBOT_RADIUS_M`, `LGR_MAPPER_ROBOT_RADIUS_M`, `LGR_NAVIGATOR_ROBOT_RADIUS_M`, ... still
override one service's copy), so no number of the robot is written twice.
"""

from __future__ import annotations

from dataclasses import dataclass

from lgr_common.geometry import heading_vector
from lgr_common.messages import RobotPose


@dataclass(frozen=True)
class RobotSpec:
    radius_m: float = 0.18
    """The base is a disc of this radius (the simulator's collision body, the planners' footprint)."""
    height_m: float = 1.0
    """Objects whose box reaches below this height block the robot."""
    camera_height_m: float = 0.88
    camera_hfov_deg: float = 45.0
    camera_width: int = 320
    camera_height: int = 240
    depth_min_m: float = 0.1
    depth_max_m: float = 5.0
    success_distance_m: float = 1.0
    """Habitat's ObjectNav success: the robot stops within this distance of a target instance."""

    def __post_init__(self) -> None:
        if min(self.radius_m, self.height_m, self.camera_height_m, self.success_distance_m) <= 0:
            raise ValueError("radius, height, camera height and success distance must be positive")
        if not 0 < self.camera_hfov_deg < 180 or self.camera_width <= 0 or self.camera_height <= 0:
            raise ValueError("need 0 < camera_hfov_deg < 180 and a positive image size")
        if not 0 <= self.depth_min_m < self.depth_max_m:
            raise ValueError("need 0 <= depth_min_m < depth_max_m")


ROBOT = RobotSpec()


def bumper_contact(pose: RobotPose, radius_m: float = ROBOT.radius_m) -> tuple[float, float]:
    """Where the bumper touches when the simulator does not say: straight ahead, on the body's
    edge (the simulator's own contacts are the obstacle point nearest the body, at that distance)."""
    dx, dz = heading_vector(pose.yaw_deg)
    return pose.x + radius_m * dx, pose.z + radius_m * dz
