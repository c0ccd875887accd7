"""The bridge's settings: one class, `LGR_ROS2_*`, a wrong value named in one line."""

from __future__ import annotations

import pytest
from lgr_common.errors import SettingsError

from lgr_ros2_bridge.settings import Ros2BridgeSettings


def test_defaults_follow_ros_conventions() -> None:
    s = Ros2BridgeSettings.load()
    assert (s.ros2_convention, s.ros2_distro, s.ros2_domain_id, s.ros2_mode) == ("rmw_zenoh", "jazzy", 0, "client")
    assert s.ros2_connect == ["tcp/127.0.0.1:7447"] and s.ros2_goal_topic == "/goal_pose"
    assert s.ros2_goal_status_topic == "/navigate_to_pose/_action/status" and s.ros2_map_topic == "/lgr/map"


def test_environment(monkeypatch) -> None:
    monkeypatch.setenv("LGR_ROS2_CONNECT", "tcp/192.168.1.20:7447")
    monkeypatch.setenv("LGR_ROS2_DOMAIN_ID", "7")
    monkeypatch.setenv("LGR_ROS2_CONVENTION", "ros2dds")
    monkeypatch.setenv("LGR_ROS2_RGB_TOPIC", "/robot1/camera/image")
    s = Ros2BridgeSettings.load()
    assert (s.ros2_connect, s.ros2_domain_id, s.ros2_convention, s.ros2_rgb_topic) == (
        ["tcp/192.168.1.20:7447"], 7, "ros2dds", "/robot1/camera/image")


@pytest.mark.parametrize("variable, value, named", [
    ("LGR_ROS2_RGB_TOPIC", "camera/image", "LGR_ROS2_RGB_TOPIC='camera/image'"),
    ("LGR_ROS2_DOMAIN_ID", "300", "LGR_ROS2_DOMAIN_ID='300'"),
    ("LGR_ROS2_DISTRO", "noetic", "LGR_ROS2_DISTRO='noetic'"),
    ("LGR_ROS2_CONNECT", "192.168.1.20", "LGR_ROS2_CONNECT"),
    ("LGR_ROS2_INSTANCES_TOPIC", "/camera/instances", "LGR_ROS2_INSTANCE_LABELS_TOPIC"),
])
def test_a_wrong_value_is_named(monkeypatch, variable, value, named) -> None:
    monkeypatch.setenv(variable, value)
    with pytest.raises(SettingsError) as exc:
        Ros2BridgeSettings.load()
    assert named in exc.value.message
