"""Settings of the ROS 2 bridge (environment, prefix `LGR_ROS2_`): the robot's Zenoh router, the
key convention, the ROS distribution and domain, topic names, frames and the capture's motion.

The bridge has two Zenoh sessions: LGR's bus (`LGR_ZENOH_*`, as every service) and the robot's
(`LGR_ROS2_CONNECT`, client mode to the robot's `rmw_zenohd` by default).
"""

from __future__ import annotations

from typing import Annotated, Literal

from lgr_common.robot import ROBOT
from lgr_common.settings import ZENOH_ENDPOINT, CsvList, LgrSettings, _split_csv
from pydantic import Field, field_validator
from pydantic_core import PydanticCustomError

from lgr_ros2_bridge.rmw import WireError, check_topic

Topic = Annotated[str, Field(min_length=1)]
OptionalTopic = str
"""A topic, or empty for none."""
TOPIC_FIELDS = ("ros2_rgb_topic", "ros2_depth_topic", "ros2_camera_info_topic", "ros2_odom_topic", "ros2_tf_topic",
                "ros2_cmd_vel_topic", "ros2_map_topic", "ros2_goal_topic", "ros2_goal_status_topic",
                "ros2_instances_topic", "ros2_instance_labels_topic")


class Ros2BridgeSettings(LgrSettings):
    # -- the robot's Zenoh --------------------------------------------------------------------
    ros2_connect: CsvList = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    """The robot's Zenoh router (`ros2 run rmw_zenoh_cpp rmw_zenohd` listens on 7447)."""
    ros2_mode: Literal["client", "peer"] = "client"
    ros2_listen: CsvList = Field(default_factory=list)
    """Only in peer mode."""
    ros2_convention: Literal["rmw_zenoh", "ros2dds"] = "rmw_zenoh"
    """`rmw_zenoh`: ROS 2 on rmw_zenoh_cpp; `ros2dds`: a DDS robot behind zenoh-bridge-ros2dds."""
    ros2_ros2dds_namespace: str = ""
    """zenoh-bridge-ros2dds's `--namespace`, when it was started with one."""
    ros2_distro: Literal["humble", "jazzy", "kilted"] = "jazzy"
    """The robot's ROS 2 distribution: its message definitions and type hashes."""
    ros2_attachment: Literal["plain", "labelled"] = "plain"
    """The attachment the bridge writes: `plain` (33 bytes, rmw_zenoh since Jazzy 0.2.4, Rolling
    0.6.0, Kilted) or `labelled` (older releases). It reads either."""
    ros2_domain_id: Annotated[int, Field(ge=0, le=232)] = 0
    """ROS_DOMAIN_ID of the robot."""
    ros2_node_name: Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$")] = "lgr_bridge"
    ros2_node_namespace: Annotated[str, Field(pattern=r"^/([A-Za-z_][A-Za-z0-9_/]*[A-Za-z0-9_])?$")] = "/"
    # -- topics -------------------------------------------------------------------------------
    ros2_rgb_topic: Topic = "/camera/color/image_raw"
    ros2_depth_topic: Topic = "/camera/aligned_depth_to_color/image_raw"
    """Depth registered to the colour camera (same size): 16UC1 millimetres or 32FC1 metres."""
    ros2_camera_info_topic: Topic = "/camera/color/camera_info"
    ros2_pose_source: Literal["odom", "tf"] = "odom"
    """Where the robot's pose comes from: `/odom` (nav_msgs/Odometry), or `/tf` composed from
    the map frame to the base frame (map -> odom -> base_link, as a localiser publishes it)."""
    ros2_odom_topic: Topic = "/odom"
    ros2_tf_topic: Topic = "/tf"
    ros2_cmd_vel_topic: Topic = "/cmd_vel"
    ros2_cmd_vel_stamped: bool = False
    """geometry_msgs/TwistStamped on the velocity topic (Nav2's default from Kilted on) instead of Twist."""
    ros2_map_topic: Topic = "/lgr/map"
    ros2_goal_topic: Topic = "/goal_pose"
    ros2_goal_status_topic: Topic = "/navigate_to_pose/_action/status"
    ros2_instances_topic: OptionalTopic = ""
    """Optional: per-pixel instance ids registered to the colour image (16UC1 / 32SC1), as a
    simulator's segmentation camera gives them; empty: none (use a detector that reads RGB)."""
    ros2_instance_labels_topic: OptionalTopic = ""
    """With `ros2_instances_topic`: std_msgs/String, JSON `{"<id>": "<object type>"}`."""
    # -- frames -------------------------------------------------------------------------------
    ros2_map_frame: Topic = "map"
    ros2_odom_frame: Topic = "odom"
    ros2_base_frame: Topic = "base_link"
    # -- the camera on the robot --------------------------------------------------------------
    ros2_camera_height_m: Annotated[float, Field(gt=0)] = ROBOT.camera_height_m
    ros2_camera_forward_m: float = 0.0
    """How far ahead of the base frame's origin the camera sits (a level camera looking forward)."""
    ros2_depth_min_m: Annotated[float, Field(ge=0)] = ROBOT.depth_min_m
    ros2_depth_max_m: Annotated[float, Field(gt=0)] = ROBOT.depth_max_m
    ros2_rgb_format: Literal["png", "jpeg"] = "jpeg"
    # -- the 8-view capture: turn in place with /cmd_vel ---------------------------------------
    ros2_views: Annotated[int, Field(ge=1, le=32)] = 8
    ros2_turn_speed_dps: Annotated[float, Field(gt=0)] = 45.0
    ros2_turn_tolerance_deg: Annotated[float, Field(gt=0)] = 2.0
    ros2_cmd_rate_hz: Annotated[float, Field(gt=0)] = 20.0
    ros2_settle_s: Annotated[float, Field(ge=0)] = 0.3
    """Still time after a turn before a frame counts (motion blur, rolling shutter)."""
    ros2_turn_timeout_s: Annotated[float, Field(gt=0)] = 30.0
    ros2_frame_timeout_s: Annotated[float, Field(gt=0)] = 5.0
    ros2_sync_tolerance_s: Annotated[float, Field(ge=0)] = 0.05
    """Colour and depth frames are a pair when their stamps differ by at most this."""
    ros2_max_pose_age_s: Annotated[float, Field(gt=0)] = 0.25
    """A frame whose nearest pose is further from it in time is not used (stale pose)."""
    # -- driving: /goal_pose to Nav2 -----------------------------------------------------------
    ros2_accept_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    """How long Nav2 may take to show a new goal on the status topic."""
    ros2_goal_timeout_s: Annotated[float, Field(gt=0)] = 300.0

    @field_validator("ros2_connect", "ros2_listen", mode="before")
    @classmethod
    def _ros2_csv(cls, value: object) -> object:
        return _split_csv(value)

    @field_validator("ros2_connect", "ros2_listen")
    @classmethod
    def _ros2_endpoints(cls, value: list[str]) -> list[str]:
        import re

        for endpoint in value:
            if not re.match(ZENOH_ENDPOINT, endpoint):
                raise PydanticCustomError("zenoh_endpoint", "'{endpoint}' is no endpoint (accepted values: PROTOCOL"
                                          "/ADDRESS, comma-separated: tcp/192.168.1.20:7447)", {"endpoint": endpoint})
        return value

    @field_validator(*TOPIC_FIELDS)
    @classmethod
    def _topic(cls, value: str) -> str:
        if value == "":
            return value
        try:
            return check_topic(value)
        except WireError as exc:
            raise PydanticCustomError("ros2_topic", str(exc), {}) from None

    def check(self) -> None:
        for required in set(TOPIC_FIELDS) - {"ros2_instances_topic", "ros2_instance_labels_topic"}:
            if getattr(self, required) == "":
                raise ValueError(f"{required} must name a topic")
        if bool(self.ros2_instances_topic) != bool(self.ros2_instance_labels_topic):
            raise ValueError("ros2_instances_topic and ros2_instance_labels_topic go together")
        if self.ros2_depth_min_m >= self.ros2_depth_max_m:
            raise ValueError("ros2_depth_min_m must be below ros2_depth_max_m")
        if self.ros2_mode == "client" and not self.ros2_connect:
            raise ValueError("ros2_connect must name the robot's router in client mode")
