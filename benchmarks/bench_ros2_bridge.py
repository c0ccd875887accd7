"""The ROS 2 bridge's time per camera frame, beside a bare `rosbags` deserialise of the same CDR.

Two measures, at 320x240 (LGR's camera) and 640x480 (a RealSense's colour stream), rgb8 colour
and 16UC1 depth:

- `ros2_bridge.frame_arrival_ms.*`: what the bridge does with every frame the robot streams, on
  Zenoh's thread (`RobotLink._on_sample`: the key's type and hash checked, the 33-byte attachment
  read, the payload copied out, its header stamp read, kept in the ring). Peer: deserialising
  the colour image with rosbags (what any Python subscriber would do at least). Goal: <= 2 ms.
- `ros2_bridge.frame_decode_ms.*`: what a capture does with the one colour+depth pair it takes
  per heading, up to arrays (`Bridge.decode_frame`: both deserialised with rosbags, colour and
  millimetres to metres, sizes checked). Peer: the two bare rosbags deserialises; `added_ms` =
  value - peer. Goal: <= 2 ms.
- `ros2_bridge.frame_to_view_ms.*`: the same pair all the way to a `View` (`decode_frame` + `_view`:
  plus LGR's wire images, RGB JPEG and depth 16-bit PNG by `lgr_common.imaging`, and the camera
  pose). Most of it is that compression, which every robot and the simulator pay alike (the
  16-bit depth PNG alone is about 4 ms at 320x240 here).

Medians over repeated runs; the machine is shared and noisy, so ratios are what count.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import zenoh

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks.common import emit, log, median_ms  # noqa: E402
from lgr_common.metrics import Counters  # noqa: E402

from lgr_ros2_bridge import codec, rmw  # noqa: E402
from lgr_ros2_bridge.bridge import Bridge  # noqa: E402
from lgr_ros2_bridge.robot import RobotLink  # noqa: E402
from lgr_ros2_bridge.settings import Ros2BridgeSettings  # noqa: E402


class Sample:
    """What RobotLink reads of a zenoh.Sample."""

    def __init__(self, key: str, payload: bytes, attachment: bytes) -> None:
        self.key_expr, self.payload, self.attachment = key, zenoh.ZBytes(payload), zenoh.ZBytes(attachment)


def frame_pair(c: codec.Codec, width: int, height: int) -> tuple[bytes, bytes]:
    rng = np.random.default_rng(0)
    # a smooth picture (a random one compresses like no camera image does)
    y, x = np.mgrid[0:height, 0:width]
    rgb = np.stack([(x * 255 // width), (y * 255 // height), ((x + y) % 256)], axis=2).astype(np.uint8)
    depth = (1000 + 3 * x + 2 * y + rng.integers(0, 5, (height, width))).astype(np.uint16)

    def image(array: np.ndarray, encoding: str) -> bytes:
        data = np.ascontiguousarray(array).view(np.uint8).ravel()
        message = c.types[codec.IMAGE](header=c.header(time.time(), "cam"), height=height, width=width,
                                       encoding=encoding, is_bigendian=0, step=data.size // height, data=data)
        return c.encode(message, codec.IMAGE)

    return image(rgb, "rgb8"), image(depth, "16UC1")


def camera_info(c: codec.Codec, width: int, height: int) -> bytes:
    t = c.types
    f = width / (2 * np.tan(np.radians(45) / 2))
    message = t[codec.CAMERA_INFO](
        header=c.header(0, "cam"), height=height, width=width, distortion_model="plumb_bob", d=np.zeros(5),
        k=np.array([f, 0, width / 2 - 0.5, 0, f, height / 2 - 0.5, 0, 0, 1]), r=np.eye(3).ravel(), p=np.zeros(12),
        binning_x=0, binning_y=0, roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0,
                                                                            width=0, do_rectify=False))
    return c.encode(message, codec.CAMERA_INFO)


def main() -> None:
    config = zenoh.Config()
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    settings = Ros2BridgeSettings.load()
    link = RobotLink(settings, Counters(), session=session)
    bridge = Bridge("bench", link, settings, link.counters)
    store = link.codec.store
    endpoint = link.endpoints["rgb"]
    key = link.convention.data_key(endpoint)
    attachment = rmw.Attachment(1, time.time_ns(), bytes(16)).encode()
    try:
        for width, height in ((320, 240), (640, 480)):
            size = f"{width}x{height}"
            rgb, depth = frame_pair(link.codec, width, height)
            link._latest["camera_info"] = camera_info(link.codec, width, height)
            sample = Sample(key, rgb, attachment)
            bare = median_ms(lambda: store.deserialize_cdr(rgb, codec.IMAGE), repeat=200, warmup=20)
            arrival = median_ms(lambda: link._on_sample("rgb", endpoint, sample), repeat=200, warmup=20)
            emit(f"ros2_bridge.frame_arrival_ms.{size}", arrival, "ms", "rosbags deserialize_cdr (colour image)", bare,
                 goal_ms=2.0)
            bare_pair = median_ms(lambda: (store.deserialize_cdr(rgb, codec.IMAGE),
                                           store.deserialize_cdr(depth, codec.IMAGE)), repeat=30, warmup=3)
            decode = median_ms(lambda: bridge.decode_frame(0.0, rgb, depth), repeat=50, warmup=5)
            emit(f"ros2_bridge.frame_decode_ms.{size}", decode, "ms", "rosbags deserialize_cdr (colour + depth)",
                 bare_pair, added_ms=round(decode - bare_pair, 4), goal_ms=2.0)
            pose = link.pose_at(0.0) or type("P", (), {"x": 0.0, "z": 0.0, "heading_deg": 0.0, "stamp_s": 0.0})()

            def to_view() -> None:
                bridge._view(0, bridge.decode_frame(0.0, rgb, depth), pose)

            view_ms = median_ms(to_view, repeat=30, warmup=3)
            emit(f"ros2_bridge.frame_to_view_ms.{size}", view_ms, "ms", "rosbags deserialize_cdr (colour + depth)",
                 bare_pair, added_ms=round(view_ms - bare_pair, 4), rgb_format=settings.ros2_rgb_format)
            log(f"{size}: arrival {arrival:.4f} ms (bare deserialise {bare:.4f} ms); decoded pair {decode:.4f} ms, "
                f"to a view {view_ms:.2f} ms (bare pair {bare_pair:.4f} ms)")
    finally:
        link.close()


if __name__ == "__main__":
    main()
