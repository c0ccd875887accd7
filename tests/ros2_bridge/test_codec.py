"""CDR round trips of every message the bridge reads or writes, images, intrinsics, frames, the
occupancy grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
from lgr_common.geometry import GridFrame, heading_vector
from lgr_common.messages import CellState, RobotPose

from lgr_ros2_bridge import codec, rmw
from lgr_ros2_bridge.codec import BadInput, Codec, Planar

from tests.navigator.navigator_world import map_state

C = Codec("jazzy")
T = C.types


def image(array: np.ndarray, encoding: str, big: bool = False, pad: int = 0):
    rows = np.ascontiguousarray(array).view(np.uint8).reshape(array.shape[0], -1)
    if big:
        rows = np.ascontiguousarray(array.astype(array.dtype.newbyteorder(">"))).view(np.uint8).reshape(
            array.shape[0], -1)
    if pad:
        rows = np.hstack([rows, np.zeros((rows.shape[0], pad), np.uint8)])
    return T[codec.IMAGE](header=C.header(12.5, "cam"), height=array.shape[0], width=array.shape[1],
                          encoding=encoding, is_bigendian=int(big), step=rows.shape[1], data=rows.ravel())


def test_cdr_round_trips_of_the_bridges_messages() -> None:
    messages = {
        codec.IMAGE: image(np.arange(24, dtype=np.uint8).reshape(2, 4, 3), "rgb8"),
        codec.POSE_STAMPED: C.pose_stamped(1.5, -2.0, 30.0, "map", 100.25),
        codec.TWIST: C.twist(-0.7),
        codec.OCCUPANCY_GRID: C.occupancy_grid(map_state(np.full((3, 4), CellState.FREE, np.uint8),
                                                         RobotPose(x=0, z=0)), "map", 5.0),
        codec.STRING: T[codec.STRING](data='{"3": "Sofa"}'),
    }
    for msgtype, message in messages.items():
        payload = C.encode(message, msgtype)
        assert payload[:4] == rmw.CDR_LE_HEADER
        again = C.decode(payload, msgtype)
        assert C.encode(again, msgtype) == payload
        big = bytes(C.store.serialize_cdr(message, msgtype, little_endian=False))
        assert big[:4] == b"\x00\x00\x00\x00" and C.encode(C.decode(big, msgtype), msgtype) == payload
    assert codec.header_stamp(C.encode(messages[codec.POSE_STAMPED], codec.POSE_STAMPED)) == 100.25
    big = bytes(C.store.serialize_cdr(messages[codec.POSE_STAMPED], codec.POSE_STAMPED, little_endian=False))
    assert codec.header_stamp(big) == 100.25


def test_decode_refuses_what_is_not_cdr() -> None:
    for bad in (b"", b"\x07\x01\x00\x00", b"\x00\x01\x00\x00\x01"):
        with pytest.raises(BadInput) as exc:
            C.decode(bad, codec.ODOMETRY)
        assert exc.value.reason == "bad_cdr"


def test_type_hashes_per_distribution() -> None:
    assert Codec("humble").type_hash(codec.IMAGE) == rmw.NO_TYPE_HASH
    assert Codec("jazzy").type_hash(codec.STRING) == Codec("kilted").type_hash(codec.STRING) \
        == "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    with pytest.raises(ValueError):
        Codec("noetic")


def test_colour_images() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (5, 7, 3), dtype=np.uint8)
    assert np.array_equal(codec.rgb_array(image(rgb, "rgb8")), rgb)
    assert np.array_equal(codec.rgb_array(image(rgb[:, :, ::-1], "bgr8")), rgb)
    rgba = np.dstack([rgb, np.full((5, 7), 255, np.uint8)])
    assert np.array_equal(codec.rgb_array(image(rgba, "rgba8")), rgb)
    assert np.array_equal(codec.rgb_array(image(rgb, "rgb8", pad=3)), rgb)  # `step` wider than a row
    with pytest.raises(BadInput) as exc:
        codec.rgb_array(image(rgb, "yuv422"))
    assert exc.value.reason == "unknown_encoding"
    short = image(rgb, "rgb8")
    short.data = short.data[:-1]
    with pytest.raises(BadInput) as exc:
        codec.rgb_array(short)
    assert exc.value.reason == "bad_image"


def test_depth_images_in_millimetres_and_metres() -> None:
    mm = np.array([[0, 1500], [65535, 250]], dtype=np.uint16)
    depth = codec.depth_array(image(mm, "16UC1"))
    assert np.isnan(depth[0, 0]) and depth[0, 1] == pytest.approx(1.5) and depth[1, 1] == pytest.approx(0.25)
    assert np.array_equal(codec.depth_array(image(mm, "16UC1", big=True)), depth, equal_nan=True)
    metres = np.array([[np.nan, 2.0], [np.inf, 0.0]], dtype=np.float32)
    depth = codec.depth_array(image(metres, "32FC1"))
    assert depth[0, 1] == 2.0 and np.isnan(depth[[0, 1, 1], [0, 0, 1]]).all()
    with pytest.raises(BadInput):
        codec.depth_array(image(mm, "8UC1"))


def test_intrinsics_move_the_principal_point_half_a_pixel() -> None:
    info = T[codec.CAMERA_INFO](
        header=C.header(0, "cam"), height=240, width=320, distortion_model="plumb_bob", d=np.zeros(5),
        k=np.array([386.3, 0, 159.5, 0, 386.3, 119.5, 0, 0, 1.0]), r=np.eye(3).ravel(), p=np.zeros(12), binning_x=0,
        binning_y=0, roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                                do_rectify=False))
    k = codec.intrinsics(info, 0.1, 5.0)
    assert (k.cx, k.cy, k.fx, k.width, k.height) == (160.0, 120.0, 386.3, 320, 240)


def test_frames_lgr_heading_and_ros_yaw() -> None:
    # heading 0 faces LGR +z, which is ROS +y: yaw 90 deg; heading 90 faces +x: yaw 0
    assert codec.yaw_of_heading(0.0) == pytest.approx(math.pi / 2)
    assert codec.yaw_of_heading(90.0) == pytest.approx(0.0)
    for heading in (0.0, 33.0, 90.0, 181.0, 300.0):
        yaw = codec.yaw_of_heading(heading)
        assert codec.heading_of_yaw(yaw) == pytest.approx(heading)
        dx, dz = heading_vector(heading)  # the same direction in both frames
        assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((dx, dz))
    pose = C.pose_stamped(1.0, 2.0, 0.0, "map", 0.0).pose
    assert (pose.position.x, pose.position.y) == (1.0, 2.0)
    assert codec.quaternion_yaw(pose.orientation) == pytest.approx(math.pi / 2)


def test_tf_composition_map_odom_base() -> None:
    map_odom = Planar(1.0, 0.0, math.pi / 2)  # odom frame turned a quarter left, 1 m along x
    odom_base = Planar(2.0, 0.0, 0.0)  # 2 m along odom's x
    x, y, yaw = map_odom.then(odom_base).x, map_odom.then(odom_base).y, map_odom.then(odom_base).yaw
    assert (x, y, yaw) == pytest.approx((1.0, 2.0, math.pi / 2))
    assert Planar(1.0, 2.0, math.pi / 2).lgr() == pytest.approx((1.0, 2.0, 0.0))


def test_occupancy_grid_layout_and_values() -> None:
    grid = np.full((3, 4), CellState.UNKNOWN, np.uint8)
    grid[0, 1] = CellState.FREE
    grid[2, 3] = CellState.OCCUPIED
    state = map_state(grid, RobotPose(x=0, z=0))
    message = C.occupancy_grid(state, "map", 7.0)
    info = message.info
    assert (info.width, info.height) == (4, 3) and info.resolution == pytest.approx(state.grid_info.resolution_m)
    data = np.asarray(message.data).reshape(3, 4)
    assert data[0, 1] == 0 and data[2, 3] == 100 and (data[grid == CellState.UNKNOWN] == -1).all()
    # cell (row, col) is ROS (x, y) = LGR (x, z) of that cell: row along y, col along x
    frame = GridFrame.from_info(state.grid_info)
    x, z = frame.to_world(2, 3)
    res = info.resolution
    assert x == pytest.approx(info.origin.position.x + 3.5 * res)
    assert z == pytest.approx(info.origin.position.y + 2.5 * res)
    assert (info.origin.orientation.z, info.origin.orientation.w) == pytest.approx((0.0, 1.0))


def test_goal_statuses() -> None:
    a = "action_msgs/msg/"
    goal = bytes(range(16))
    array = T[a + "GoalStatusArray"](status_list=[T[a + "GoalStatus"](goal_info=T[a + "GoalInfo"](
        goal_id=T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(goal, np.uint8)), stamp=C.header(1, "").stamp),
        status=codec.STATUS_SUCCEEDED)])
    payload = C.encode(array, codec.GOAL_STATUS_ARRAY)
    assert codec.goal_statuses(C.decode(payload, codec.GOAL_STATUS_ARRAY)) == {goal: codec.STATUS_SUCCEEDED}
