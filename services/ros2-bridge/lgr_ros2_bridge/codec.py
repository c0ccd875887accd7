"""ROS 2 messages <-> LGR's arrays and models: CDR through `rosbags`' typestores, frames, images.

Frames. LGR's world is the robot's ROS `map` frame seen from above the same way: LGR x = ROS x,
LGR z = ROS y (both right-handed pictures from above, so nothing is mirrored). LGR's heading is
degrees clockwise from +z (0 faces +z, 90 faces +x); ROS's yaw is radians counter-clockwise
from +x (REP-103): yaw = radians(90 - heading). A turn that raises the heading is a negative
`angular.z`.

Pixels. ROS's CameraInfo puts the centre of pixel (u, v) at (u, v); LGR's intrinsics put it at
(u + 0.5, v + 0.5) (`lgr_common.geometry.backproject`): cx and cy gain half a pixel.

Every function raises `BadInput` (a ValueError) saying what is wrong with a message.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from lgr_common.messages import CellState, Intrinsics, MapState
from rosbags.typesys import Stores, get_typestore

from lgr_ros2_bridge import rmw

IMAGE, CAMERA_INFO, ODOMETRY, TF = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "nav_msgs/msg/Odometry",
                                    "tf2_msgs/msg/TFMessage")
OCCUPANCY_GRID, POSE_STAMPED = "nav_msgs/msg/OccupancyGrid", "geometry_msgs/msg/PoseStamped"
TWIST, TWIST_STAMPED = "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"
GOAL_STATUS_ARRAY, STRING = "action_msgs/msg/GoalStatusArray", "std_msgs/msg/String"
STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED}
"""The ROS 2 distributions the bridge speaks (rosbags' typestores)."""

# action_msgs/msg/GoalStatus
STATUS_UNKNOWN, STATUS_ACCEPTED, STATUS_EXECUTING, STATUS_CANCELING, STATUS_SUCCEEDED, STATUS_CANCELED, \
    STATUS_ABORTED = range(7)
TERMINAL = {STATUS_SUCCEEDED: "succeeded", STATUS_CANCELED: "canceled", STATUS_ABORTED: "aborted"}

RGB_ENCODINGS = {"rgb8": (3, False), "bgr8": (3, True), "rgba8": (4, False), "bgra8": (4, True)}
DEPTH_ENCODINGS = {"16UC1": (np.uint16, 0.001), "mono16": (np.uint16, 0.001), "32FC1": (np.float32, 1.0)}
"""Depth: 16-bit millimetres (REP-118's alternative) or 32-bit float metres (REP-118)."""
ID_ENCODINGS = {"16UC1": np.uint16, "mono16": np.uint16, "32SC1": np.int32}


class BadInput(ValueError):
    """A ROS message the bridge cannot use; `reason` is the counter label."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class Codec:
    """CDR of one ROS 2 distribution, and its RIHS01 type hashes (Humble has none)."""

    def __init__(self, distro: str = "jazzy") -> None:
        if distro not in STORES:
            raise ValueError(f"unknown ROS 2 distribution {distro!r}; accepted: {', '.join(STORES)}")
        self.distro = distro
        self.store = get_typestore(STORES[distro])
        self.types = self.store.types

    def type_hash(self, msgtype: str) -> str:
        return rmw.NO_TYPE_HASH if self.distro == "humble" else self.store.hash_rihs01(msgtype)

    def encode(self, message: object, msgtype: str) -> bytes:
        """XCDR1 little-endian, header `00 01 00 00` (what rmw_zenoh and DDS put on the wire)."""
        return bytes(self.store.serialize_cdr(message, msgtype, little_endian=True))

    def decode(self, payload: bytes | memoryview, msgtype: str) -> object:
        if len(payload) < 4 or payload[0] != 0 or payload[1] not in (0, 1):
            raise BadInput("bad_cdr", f"{msgtype}: not a CDR payload (header {bytes(payload[:4]).hex() or 'empty'})")
        try:
            return self.store.deserialize_cdr(payload, msgtype)
        except Exception as exc:  # rosbags raises several kinds on a short or foreign buffer
            raise BadInput("bad_cdr", f"{msgtype}: the CDR does not decode ({type(exc).__name__}: {exc})") from None

    # -- building messages -------------------------------------------------------------------------
    def header(self, stamp_s: float, frame_id: str) -> object:
        sec = math.floor(stamp_s)
        return self.types["std_msgs/msg/Header"](stamp=self.types["builtin_interfaces/msg/Time"](
            sec=int(sec), nanosec=min(int(round((stamp_s - sec) * 1e9)), 999_999_999)), frame_id=frame_id)

    def pose(self, x: float, z: float, heading_deg: float) -> object:
        t = self.types
        qz, qw = yaw_quaternion(yaw_of_heading(heading_deg))
        return t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=float(x), y=float(z), z=0.0),
                                           orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw))

    def pose_stamped(self, x: float, z: float, heading_deg: float, frame_id: str, stamp_s: float) -> object:
        return self.types[POSE_STAMPED](header=self.header(stamp_s, frame_id), pose=self.pose(x, z, heading_deg))

    def twist(self, angular_z: float, linear_x: float = 0.0) -> object:
        vector = self.types["geometry_msgs/msg/Vector3"]
        return self.types[TWIST](linear=vector(x=float(linear_x), y=0.0, z=0.0),
                                 angular=vector(x=0.0, y=0.0, z=float(angular_z)))

    def twist_stamped(self, angular_z: float, frame_id: str, stamp_s: float) -> object:
        return self.types[TWIST_STAMPED](header=self.header(stamp_s, frame_id), twist=self.twist(angular_z))

    def occupancy_grid(self, state: MapState, frame_id: str, stamp_s: float) -> object:
        """The mapper's grid: unknown -1, free 0, occupied 100; row r is ROS y (LGR z), col c is x."""
        grid = state.grid.to_numpy()
        info = state.grid_info
        if grid.shape != (info.rows, info.cols):
            raise BadInput("bad_map", f"map grid {grid.shape} does not match its info {(info.rows, info.cols)}")
        values = np.full(grid.shape, -1, dtype=np.int8)
        values[grid == CellState.FREE] = 0
        values[grid == CellState.OCCUPIED] = 100
        t = self.types
        meta = t["nav_msgs/msg/MapMetaData"](
            map_load_time=self.header(stamp_s, frame_id).stamp, resolution=float(info.resolution_m),
            width=int(info.cols), height=int(info.rows), origin=self.pose(info.origin_x, info.origin_z, 90.0))
        return t[OCCUPANCY_GRID](header=self.header(stamp_s, frame_id), info=meta, data=values.ravel())


def header_stamp(payload: bytes | memoryview) -> float:
    """The `std_msgs/Header` stamp of a message that begins with one (Image, CameraInfo, Odometry,
    PoseStamped), read from the CDR without decoding the rest."""
    if len(payload) < 12:
        raise BadInput("bad_cdr", f"a {len(payload)}-byte payload holds no header")
    order = "<" if payload[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(f"{order}iI", payload, 4)
    return sec + nanosec * 1e-9


def stamp_of(header: object) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9  # type: ignore[attr-defined]


# -- frames -------------------------------------------------------------------------------------

def yaw_of_heading(heading_deg: float) -> float:
    return math.radians(90.0 - heading_deg)


def heading_of_yaw(yaw_rad: float) -> float:
    return (90.0 - math.degrees(yaw_rad)) % 360.0


def yaw_quaternion(yaw_rad: float) -> tuple[float, float]:
    """(z, w) of a rotation by `yaw_rad` about +z."""
    return math.sin(yaw_rad / 2), math.cos(yaw_rad / 2)


def quaternion_yaw(q: object) -> float:
    x, y, z, w = q.x, q.y, q.z, q.w  # type: ignore[attr-defined]
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class Planar:
    """A 2-D rigid transform (x, y, yaw) in ROS's convention."""

    x: float
    y: float
    yaw: float

    @classmethod
    def of(cls, translation: object, rotation: object) -> Planar:
        return cls(translation.x, translation.y, quaternion_yaw(rotation))  # type: ignore[attr-defined]

    def then(self, other: Planar) -> Planar:
        """self ∘ other: `other` expressed in self's child frame, composed into self's parent."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Planar(self.x + c * other.x - s * other.y, self.y + s * other.x + c * other.y, self.yaw + other.yaw)

    def lgr(self) -> tuple[float, float, float]:
        """(x, z, heading_deg) in LGR's world."""
        return self.x, self.y, heading_of_yaw(self.yaw)


def odometry_pose(odometry: object) -> Planar:
    pose = odometry.pose.pose  # type: ignore[attr-defined]
    return Planar.of(pose.position, pose.orientation)


# -- images -------------------------------------------------------------------------------------

@dataclass
class Frame:
    """One decoded camera frame: RGB, metric depth (NaN = no return), optional instance ids."""

    stamp_s: float
    rgb: np.ndarray
    depth_m: np.ndarray
    instances: np.ndarray | None = None

    @cached_property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[1], self.rgb.shape[0]


def _rows(image: object, channels: int, itemsize: int) -> np.ndarray:
    """The image's bytes as (height, width * channels * itemsize), honouring `step` padding."""
    height, width, step = int(image.height), int(image.width), int(image.step)  # type: ignore[attr-defined]
    data = np.asarray(image.data, dtype=np.uint8)  # type: ignore[attr-defined]
    row = width * channels * itemsize
    if height <= 0 or width <= 0 or step < row or data.size < step * (height - 1) + row:
        raise BadInput("bad_image", f"image {width}x{height}, step {step}: {data.size} bytes do not hold it")
    if step == row and data.size == row * height:
        return data.reshape(height, row)
    return np.lib.stride_tricks.as_strided(data, (height, row), (step, 1))


def rgb_array(image: object) -> np.ndarray:
    encoding = str(image.encoding)  # type: ignore[attr-defined]
    if encoding not in RGB_ENCODINGS:
        raise BadInput("unknown_encoding", f"colour image encoding {encoding!r}; accepted: {', '.join(RGB_ENCODINGS)}")
    channels, bgr = RGB_ENCODINGS[encoding]
    pixels = _rows(image, channels, 1).reshape(int(image.height), int(image.width), channels)  # type: ignore[attr-defined]
    pixels = pixels[:, :, 2::-1] if bgr else pixels[:, :, :3]
    return np.ascontiguousarray(pixels)


def _typed(image: object, dtype: np.dtype) -> np.ndarray:
    dtype = np.dtype(dtype).newbyteorder(">" if image.is_bigendian else "<")  # type: ignore[attr-defined]
    rows = _rows(image, 1, dtype.itemsize)
    return np.ascontiguousarray(rows).view(dtype).reshape(int(image.height), int(image.width))  # type: ignore[attr-defined]


def depth_array(image: object) -> np.ndarray:
    """Metres as float32, NaN where the sensor had no return (0, NaN or inf)."""
    encoding = str(image.encoding)  # type: ignore[attr-defined]
    if encoding not in DEPTH_ENCODINGS:
        raise BadInput("unknown_encoding", f"depth image encoding {encoding!r}; accepted: {', '.join(DEPTH_ENCODINGS)}")
    dtype, scale = DEPTH_ENCODINGS[encoding]
    raw = _typed(image, dtype)
    depth = raw.astype(np.float32) * np.float32(scale)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


def id_array(image: object) -> np.ndarray:
    encoding = str(image.encoding)  # type: ignore[attr-defined]
    if encoding not in ID_ENCODINGS:
        raise BadInput("unknown_encoding", f"instance image encoding {encoding!r}; accepted: {', '.join(ID_ENCODINGS)}")
    ids = _typed(image, ID_ENCODINGS[encoding]).astype(np.int64)
    if ids.size and (ids.min() < 0 or ids.max() > 65535):
        raise BadInput("bad_image", "instance ids must lie in 0..65535")
    return ids


def intrinsics(info: object, depth_min_m: float, depth_max_m: float) -> Intrinsics:
    k = [float(v) for v in info.k]  # type: ignore[attr-defined]
    if len(k) != 9 or k[0] <= 0 or k[4] <= 0:
        raise BadInput("bad_camera_info", f"camera_info K {k} has no positive focal lengths")
    return Intrinsics(width=int(info.width), height=int(info.height), fx=k[0], fy=k[4],  # type: ignore[attr-defined]
                      cx=k[2] + 0.5, cy=k[5] + 0.5, depth_min_m=depth_min_m, depth_max_m=depth_max_m)


def goal_statuses(array: object) -> dict[bytes, int]:
    """Goal UUID -> status of a GoalStatusArray."""
    return {bytes(np.asarray(s.goal_info.goal_id.uuid, dtype=np.uint8)): int(s.status)  # type: ignore[attr-defined]
            for s in array.status_list}  # type: ignore[attr-defined]
