"""Bad input from the robot, over real Zenoh on loopback: each is a log line and a counter
(`ros2_dropped{topic, reason}`), and the bridge keeps going (the next good sample is taken, the
next capture answered). And the ros2dds convention: plain keys, no attachments, no tokens."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time

import numpy as np
import pytest
import zenoh
from lgr_common.errors import QueryTimeout
from lgr_common.messages import CaptureCommand
from lgr_common.metrics import Counters
from rosbags.typesys import Stores, get_typestore

from lgr_ros2_bridge import rmw
from lgr_ros2_bridge.bridge import Bridge
from lgr_ros2_bridge.robot import RobotLink
from lgr_ros2_bridge.settings import Ros2BridgeSettings

from tests.conftest import free_port
from tests.ros2_bridge.mock_robot import key_of

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
GID = bytes(range(16))


class Robot:
    """A bare robot-side router that publishes hand-made samples."""

    def __init__(self, port: int, convention: str = "rmw_zenoh") -> None:
        config = zenoh.Config()
        config.insert_json5("mode", '"router"')
        config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        config.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(config)
        self.convention = convention
        self.seq = 0

    def key(self, topic: str, msgtype: str) -> str:
        return key_of(0, topic, msgtype) if self.convention == "rmw_zenoh" else topic.strip("/")

    def put(self, topic: str, msgtype: str, message=None, *, payload: bytes | None = None, key: str | None = None,
            attachment: bytes | None | str = "good") -> None:
        if payload is None:
            payload = bytes(STORE.serialize_cdr(message, msgtype))
        if attachment == "good":
            self.seq += 1
            plain = self.convention == "rmw_zenoh"
            attachment = rmw.Attachment(self.seq, time.time_ns(), GID).encode() if plain else None
        self.session.put(key or self.key(topic, msgtype), payload, attachment=attachment)

    @staticmethod
    def header(stamp: float, frame: str = "odom"):
        sec = math.floor(stamp)
        time_ = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int((stamp - sec) * 1e9))
        return T["std_msgs/msg/Header"](stamp=time_, frame_id=frame)

    def odom(self, stamp: float, x: float = 1.0, y: float = 2.0, yaw: float = math.pi / 2, **kw) -> None:
        g = "geometry_msgs/msg/"
        pose = T[g + "Pose"](position=T[g + "Point"](x=x, y=y, z=0.0),
                             orientation=T[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
        zero = T[g + "Vector3"](x=0.0, y=0.0, z=0.0)
        message = T["nav_msgs/msg/Odometry"](
            header=self.header(stamp), child_frame_id="base_link",
            pose=T[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T[g + "TwistWithCovariance"](twist=T[g + "Twist"](linear=zero, angular=zero),
                                               covariance=np.zeros(36)))
        self.put("/odom", "nav_msgs/msg/Odometry", message, **kw)

    def image(self, topic: str, stamp: float, array: np.ndarray, encoding: str) -> None:
        data = np.ascontiguousarray(array).view(np.uint8).ravel()
        message = T["sensor_msgs/msg/Image"](header=self.header(stamp, "cam"), height=array.shape[0],
                                             width=array.shape[1], encoding=encoding, is_bigendian=0,
                                             step=data.size // array.shape[0], data=data)
        self.put(topic, "sensor_msgs/msg/Image", message)

    def camera_info(self, stamp: float, width: int = 8, height: int = 6) -> None:
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        message = T["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp, "cam"), height=height, width=width, distortion_model="plumb_bob",
            d=np.zeros(5), k=np.array([8.0, 0, 3.5, 0, 8.0, 2.5, 0, 0, 1]), r=np.eye(3).ravel(), p=np.zeros(12),
            binning_x=0, binning_y=0, roi=roi)
        self.put("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", message)

    def frame(self, stamp: float, rgb_encoding: str = "rgb8") -> None:
        self.image("/camera/color/image_raw", stamp, np.full((6, 8, 3), 120, np.uint8), rgb_encoding)
        self.image("/camera/aligned_depth_to_color/image_raw", stamp, np.full((6, 8), 1500, np.uint16), "16UC1")

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def robot_port():
    return free_port()


@pytest.fixture
def robot(robot_port):
    r = Robot(robot_port)
    yield r
    r.close()


@pytest.fixture
def link(robot, robot_port):
    settings = Ros2BridgeSettings.load(ros2_connect=[f"tcp/127.0.0.1:{robot_port}"], ros2_views=1,
                                       ros2_settle_s=0.0, ros2_frame_timeout_s=0.6, ros2_max_pose_age_s=0.2)
    counters = Counters()
    link = RobotLink(settings, counters)
    yield link
    link.close()


async def until(check, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        assert time.monotonic() < deadline, "timed out"
        await asyncio.sleep(0.02)


async def connected(robot: Robot, link: RobotLink) -> None:
    """Until the bridge's subscriptions have reached the robot's router (a good odometry arrives)."""
    async def probe():
        while link.latest_pose() is None:
            robot.odom(time.time())
            await asyncio.sleep(0.05)
    await asyncio.wait_for(probe(), 10)


def dropped(link: RobotLink, topic: str, reason: str) -> float:
    return link.counters.get("ros2_dropped", topic=topic, reason=reason)


async def test_missing_or_malformed_attachment_is_dropped_and_counted(robot, link, caplog) -> None:
    await connected(robot, link)
    with caplog.at_level(logging.WARNING, logger="lgr_ros2_bridge.robot"):
        robot.odom(time.time(), x=9.0, attachment=None)
        await until(lambda: dropped(link, "/odom", "no_attachment") == 1)
        robot.odom(time.time(), x=9.0, attachment=b"\x01" * 32)
        await until(lambda: dropped(link, "/odom", "bad_attachment") == 1)
    assert link.latest_pose().x == 1.0  # neither was taken
    assert "dropped a sample on /odom (no_attachment)" in caplog.text and "rmw_zenoh drops it" in caplog.text
    robot.odom(time.time(), x=3.0)
    await until(lambda: link.latest_pose().x == 3.0)  # and the next good one is


async def test_a_type_hash_that_does_not_match_is_dropped_and_named(robot, link, caplog) -> None:
    await connected(robot, link)
    humble = f"0/odom/nav_msgs::msg::dds_::Odometry_/{rmw.NO_TYPE_HASH}"
    with caplog.at_level(logging.WARNING, logger="lgr_ros2_bridge.robot"):
        robot.odom(time.time(), x=7.0, key=humble)
        await until(lambda: dropped(link, "/odom", "type_mismatch") == 1)
        robot.odom(time.time(), x=7.0, key="0/odom/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_00")
        await until(lambda: dropped(link, "/odom", "type_mismatch") == 2)
    assert "has type hash TypeHashNotSupported" in caplog.text and "LGR_ROS2_DISTRO" in caplog.text
    assert link.latest_pose().x == 1.0


async def test_a_payload_that_is_not_cdr_is_dropped(robot, link) -> None:
    await connected(robot, link)
    robot.put("/odom", "nav_msgs/msg/Odometry", payload=b"\x00\x01\x00\x00\x05")
    await until(lambda: dropped(link, "/odom", "bad_cdr") == 1)
    robot.put("/odom", "nav_msgs/msg/Odometry", payload=b"not cdr at all")
    await until(lambda: dropped(link, "/odom", "bad_cdr") == 2)


async def test_unknown_encoding_and_stale_pose_fail_the_capture_not_the_bridge(robot, link) -> None:
    await connected(robot, link)
    bridge = Bridge("robot0", link, link.settings, link.counters)
    now = time.time()
    robot.odom(now, yaw=math.pi / 2)  # heading 0: no turn for the single view
    robot.camera_info(now)

    async def capture(viewpoint: int, frame_stamp: float, encoding: str = "rgb8"):
        async def feed():
            while True:
                robot.odom(time.time(), yaw=math.pi / 2)
                robot.frame(frame_stamp if frame_stamp else time.time(), encoding)
                await asyncio.sleep(0.05)
        feeder = asyncio.ensure_future(feed())
        try:
            return await bridge.capture(CaptureCommand(episode_id="ep", viewpoint=viewpoint))
        finally:
            feeder.cancel()

    result, views = await capture(0, 0.0, "yuv422")
    assert views is None and result.error is not None and result.error.code == "timeout"
    assert dropped(link, "/camera/color/image_raw", "unknown_encoding") >= 1
    # frames stamped a minute in the future: no pose near them
    result, views = await capture(0, time.time() + 60.0)
    assert views is None and dropped(link, "/camera/color/image_raw", "stale_pose") >= 1
    result, views = await capture(1, 0.0)
    assert result.ok and len(views.views) == 1
    view = views.views[0]
    assert (view.intrinsics.cx, view.intrinsics.cy) == (4.0, 3.0)  # ROS's pixel centres + half a pixel
    assert abs(view.heading_deg) < 1e-6 or abs(view.heading_deg - 360) < 1e-6
    assert view.camera_to_world[3] == pytest.approx(1.0) and view.camera_to_world[11] == pytest.approx(2.0)


async def test_ros2dds_convention_plain_keys_no_attachment_no_tokens(robot_port) -> None:
    robot = Robot(robot_port, convention="ros2dds")
    settings = Ros2BridgeSettings.load(ros2_connect=[f"tcp/127.0.0.1:{robot_port}"], ros2_convention="ros2dds")
    link = RobotLink(settings, Counters())
    seen: list[zenoh.Sample] = []
    subscriber = robot.session.declare_subscriber("goal_pose", seen.append)
    try:
        assert link.tokens == []
        await connected(robot, link)  # plain "odom", no attachment: taken
        assert link.counters.total("ros2_dropped") == 0
        await asyncio.sleep(0.3)
        link.publish("goal", link.codec.pose_stamped(1.0, 2.0, 90.0, "map", time.time()))
        await until(lambda: bool(seen))
        assert str(seen[0].key_expr) == "goal_pose" and seen[0].attachment is None
        goal = STORE.deserialize_cdr(seen[0].payload.to_bytes(), "geometry_msgs/msg/PoseStamped")
        assert (goal.pose.position.x, goal.pose.position.y, goal.header.frame_id) == (1.0, 2.0, "map")
    finally:
        subscriber.undeclare()
        link.close()
        robot.close()


async def test_pose_from_tf_composes_map_odom_base(robot, robot_port) -> None:
    settings = Ros2BridgeSettings.load(ros2_connect=[f"tcp/127.0.0.1:{robot_port}"], ros2_pose_source="tf")
    link = RobotLink(settings, Counters())
    g = "geometry_msgs/msg/"

    def transform(parent: str, child: str, x: float, yaw: float, stamp: float):
        return T[g + "TransformStamped"](header=Robot.header(stamp, parent), child_frame_id=child,
                                         transform=T[g + "Transform"](
                                             translation=T[g + "Vector3"](x=x, y=0.0, z=0.0),
                                             rotation=T[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2),
                                                                          w=math.cos(yaw / 2))))
    try:
        async def feed():
            while link.latest_pose() is None:
                now = time.time()
                message = T["tf2_msgs/msg/TFMessage"](transforms=[transform("map", "odom", 1.0, math.pi / 2, now),
                                                                  transform("odom", "base_link", 2.0, 0.0, now)])
                robot.put("/tf", "tf2_msgs/msg/TFMessage", message)
                await asyncio.sleep(0.05)
        await asyncio.wait_for(feed(), 10)
        pose = link.latest_pose()
        assert (pose.x, pose.z, pose.heading_deg) == pytest.approx((1.0, 2.0, 0.0))
    finally:
        link.close()


async def test_cmd_vel_stamped_when_asked(robot, robot_port) -> None:
    settings = Ros2BridgeSettings.load(ros2_connect=[f"tcp/127.0.0.1:{robot_port}"], ros2_cmd_vel_stamped=True,
                                       ros2_turn_speed_dps=90.0, ros2_turn_timeout_s=0.3)
    link = RobotLink(settings, Counters())
    seen: list[zenoh.Sample] = []
    subscriber = robot.session.declare_subscriber(key_of(0, "/cmd_vel", "geometry_msgs/msg/TwistStamped"), seen.append)
    try:
        await connected(robot, link)  # heading 0 (yaw 90 deg); asked for 90: it turns (and times out: no body here)
        with pytest.raises(QueryTimeout, match="did not turn"):
            await Bridge("robot0", link, settings, link.counters).turn_to(90.0)
        def twists():
            return [STORE.deserialize_cdr(s.payload.to_bytes(), "geometry_msgs/msg/TwistStamped") for s in seen]
        await until(lambda: any(t.twist.angular.z == 0.0 for t in twists()))  # stopped after the turn
        first = twists()[0]
        assert first.header.frame_id == "base_link" and first.twist.angular.z < 0.0  # clockwise: negative yaw rate
    finally:
        subscriber.undeclare()
        link.close()
