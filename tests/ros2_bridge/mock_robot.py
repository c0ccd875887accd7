"""A mock ROS 2 robot on rmw_zenoh, for the bridge's tests: one Zenoh router session on loopback
that plays `rmw_zenohd` and the robot's nodes, with rmw_zenoh's rules written here again,
independently of the bridge's code (so the bridge is checked against a second reading of the
sources, not against itself):

- every endpoint is announced with a liveliness token; the graph is read back from the tokens
  of others as `Entity::make` parses them (liveliness_utils.cpp);
- a subscriber drops a sample without an attachment (rmw_subscription_data.cpp), and keeps the
  gid of every sample it takes, which must be the XXH3-128 of a publisher token on that topic
  (checked once the tokens are in: a token and the first samples travel separately);
- it publishes camera frames (rgb8, depth 16UC1 millimetres or 32FC1 metres, an instance id
  image and its labels), CameraInfo and /odom, rendered by lgr_simulator's `Simulator` in a
  ProcTHOR house;
- it turns on `/cmd_vel` (integrated at 100 Hz) and answers as Nav2 would: a goal on
  `/goal_pose` becomes a navigate_to_pose goal, shown ACCEPTED, EXECUTING, then SUCCEEDED or
  ABORTED on `/navigate_to_pose/_action/status`, after driving the robot along its own
  shortest path on the house's navigable grid (the bumper stops it where the simulator says).
"""

from __future__ import annotations

import json
import math
import os
import struct
import threading
import time
import uuid
from dataclasses import dataclass, field

import numpy as np
import xxhash
import zenoh
import zenoh.ext
from lgr_common.messages import HouseRef, MoveCommand, ResetCommand, RobotPose
from lgr_simulator import RenderConfig, Simulator, SimulatorConfig
from rosbags.typesys import Stores, get_typestore
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
DEFAULT_QOS = "::,:,:,:,,"


def hash_of(msgtype: str) -> str:
    return STORE.hash_rihs01(msgtype)


def dds(msgtype: str) -> str:
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def key_of(domain: int, topic: str, msgtype: str) -> str:
    return f"{domain}/{topic.strip('/')}/{dds(msgtype)}/{hash_of(msgtype)}"


def gid(token: str) -> bytes:
    h = xxhash.xxh3_128_intdigest(token.encode())
    return struct.pack("<QQ", h & (2**64 - 1), h >> 64)


@dataclass
class Token:
    """A liveliness token as `Entity::make` reads it."""

    kind: str
    node: str
    topic: str | None
    type_name: str | None
    type_hash: str | None
    qos: str | None
    key: str


def parse_token(key: str) -> Token:
    parts = key.split("/")
    if len(parts) < 9 or "" in parts or parts[0] != "@ros2_lv" or parts[5] not in ("NN", "MP", "MS", "SS", "SC"):
        raise ValueError(f"invalid liveliness token {key}")
    if parts[5] == "NN":
        return Token("NN", parts[8].replace("%", "/"), None, None, None, None, key)
    if len(parts) < 13:
        raise ValueError(f"endpoint token without topic info: {key}")
    qos = parts[12].split(":")
    if len(qos) < 6 or len(qos[2].split(",")) < 2 or len(qos[5].split(",")) < 3:
        raise ValueError(f"invalid qos {parts[12]}")
    return Token(parts[5], parts[8].replace("%", "/"), parts[9].replace("%", "/"), parts[10], parts[11], parts[12], key)


@dataclass
class Counts:
    dropped_no_attachment: int = 0
    received: dict[str, int] = field(default_factory=dict)
    goals: int = 0
    maps: int = 0


class MockRobot:
    def __init__(self, port: int, house: dict, start: RobotPose, *, width: int = 160, height: int = 120,
                 hfov_deg: float = 45.0, depth_encoding: str = "16UC1", rgb_encoding: str = "rgb8", domain: int = 0,
                 camera_hz: float = 15.0,
                 target: str = "") -> None:
        self.domain, self.depth_encoding, self.rgb_encoding = domain, depth_encoding, rgb_encoding
        self.width, self.height = width, height
        config = zenoh.Config()
        config.insert_json5("mode", '"router"')
        config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        config.insert_json5("scouting/multicast/enabled", "false")
        self.session = zenoh.open(config)
        self.zid = str(self.session.zid())
        self.counts = Counts()
        self.graph: dict[str, Token] = {}
        self.senders: dict[str, set[bytes]] = {}
        self.lock = threading.RLock()
        render = RenderConfig(renderer="tiny", meshes=False, width=width, height=height, hfov_deg=hfov_deg, views=8)
        self.sim = Simulator("mock", SimulatorConfig(render=render))
        ref = HouseRef(house_id="mock", house=house)
        result = self.sim.reset(ResetCommand(episode_id="mock", house=ref, start=start, target=target))
        assert result.ok, result.error
        self.x, self.z, self.heading = start.x, start.z, start.yaw_deg
        self.angular_z = 0.0
        self.labels = {obj.instance_id: obj.object_type for obj in self.sim.house.objects}
        self.goal_status: dict[bytes, tuple[int, float]] = {}
        self.path_m = 0.0
        self.stop = threading.Event()
        self._declared: list = []
        self._pubs: dict[str, tuple] = {}
        self._seq: dict[str, int] = {}
        self.maps: list = []
        self._cache: tuple | None = None
        # the robot's nodes: camera, base, nav2's bt_navigator
        for node, nid in (("camera", 0), ("base", 1), ("bt_navigator", 2)):
            self._token(f"@ros2_lv/{domain}/{self.zid}/{nid}/{nid}/NN/%/%/{node}")
        self._publisher("/camera/color/image_raw", "sensor_msgs/msg/Image", "camera", 0, 1, "2::,5:,:,:,,")
        self._publisher("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image", "camera", 0, 2,
                        "2::,5:,:,:,,")
        self._publisher("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", "camera", 0, 3, "2::,5:,:,:,,")
        self._publisher("/camera/instances", "sensor_msgs/msg/Image", "camera", 0, 4, "2::,5:,:,:,,")
        self._publisher("/camera/instance_labels", "std_msgs/msg/String", "camera", 0, 5, ":1:,1:,:,:,,", latched=True)
        self._publisher("/odom", "nav_msgs/msg/Odometry", "base", 1, 6, DEFAULT_QOS)
        self._publisher("/navigate_to_pose/_action/status", "action_msgs/msg/GoalStatusArray", "bt_navigator", 2, 7,
                        ":1:,1:,:,:,,", latched=True)
        self._subscriber("/cmd_vel", "geometry_msgs/msg/Twist", "base", 1, 8, self._on_cmd_vel)
        self._subscriber("/goal_pose", "geometry_msgs/msg/PoseStamped", "bt_navigator", 2, 9, self._on_goal)
        self._subscriber("/lgr/map", "nav_msgs/msg/OccupancyGrid", "bt_navigator", 2, 10, self._on_map,
                         qos=":1:,1:,:,:,,", latched=True)
        self._declared.append(self.session.liveliness().declare_subscriber(f"@ros2_lv/{domain}/**", self._on_token,
                                                                           history=True))
        self._put("/camera/instance_labels", T["std_msgs/msg/String"](data=json.dumps(self.labels)))
        self._publish_status()
        self._threads = [threading.Thread(target=self._physics, daemon=True),
                         threading.Thread(target=self._camera, args=(camera_hz,), daemon=True)]
        for thread in self._threads:
            thread.start()

    # -- rmw_zenoh's graph and rules ---------------------------------------------------------------
    def _token(self, key: str) -> None:
        self._declared.append(self.session.liveliness().declare_token(key))

    def _publisher(self, topic, msgtype, node, nid, eid, qos, latched=False) -> None:
        token = (f"@ros2_lv/{self.domain}/{self.zid}/{nid}/{eid}/MP/%/%/{node}/{topic.replace('/', '%')}/"
                 f"{dds(msgtype)}/{hash_of(msgtype)}/{qos}")
        self._token(token)
        key = key_of(self.domain, topic, msgtype)
        if latched:
            publisher = zenoh.ext.declare_advanced_publisher(
                self.session, key, cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
                sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5))
        else:
            publisher = self.session.declare_publisher(key)
        self._pubs[topic] = (publisher, msgtype, gid(token))
        self._seq[topic] = 0

    def _subscriber(self, topic, msgtype, node, nid, eid, handler, qos=DEFAULT_QOS, latched=False) -> None:
        self._token(f"@ros2_lv/{self.domain}/{self.zid}/{nid}/{eid}/MS/%/%/{node}/{topic.replace('/', '%')}/"
                    f"{dds(msgtype)}/{hash_of(msgtype)}/{qos}")
        key = key_of(self.domain, topic, msgtype)

        def on_sample(sample: zenoh.Sample) -> None:
            attachment = sample.attachment
            if attachment is None:
                self.counts.dropped_no_attachment += 1  # "Unable to obtain attachment"
                return
            data = attachment.to_bytes()
            _, _, size = struct.unpack_from("<qqB", data)
            with self.lock:
                self.senders.setdefault(topic, set()).add(data[17:17 + size])
            self.counts.received[topic] = self.counts.received.get(topic, 0) + 1
            handler(STORE.deserialize_cdr(sample.payload.to_bytes(), msgtype))

        if latched:  # as RViz2's map display subscribes: transient local, history of late publishers
            subscriber = zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample, history=zenoh.ext.HistoryConfig(detect_late_publishers=True,
                                                                               max_samples=1),
                recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True), subscriber_detection=True)
        else:
            subscriber = self.session.declare_subscriber(key, on_sample)
        self._declared.append(subscriber)

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        with self.lock:
            if sample.kind == zenoh.SampleKind.DELETE:
                self.graph.pop(key, None)
                return
            self.graph[key] = parse_token(key)  # raises (and so fails the test's checks) on a malformed one

    def unknown_senders(self) -> dict[str, set[bytes]]:
        """Per topic, the gids of taken samples that no publisher token on that topic hashes to."""
        with self.lock:
            out = {}
            for topic, senders in self.senders.items():
                known = {gid(t.key) for t in self.graph.values() if t.kind == "MP" and t.topic == topic}
                if senders - known:
                    out[topic] = senders - known
            return out

    def tokens_of(self, node: str) -> list[Token]:
        with self.lock:
            return [t for t in self.graph.values() if t.node == node]

    def _put(self, topic: str, message: object, attachment: bool = True) -> None:
        publisher, msgtype, own = self._pubs[topic]
        payload = bytes(STORE.serialize_cdr(message, msgtype))
        with self.lock:
            self._seq[topic] += 1
            seq = self._seq[topic]
        extra = struct.pack("<qqB", seq, time.time_ns(), 16) + own
        if attachment:
            publisher.put(payload, attachment=extra)
        else:
            publisher.put(payload)

    # -- messages ----------------------------------------------------------------------------------
    @staticmethod
    def header(stamp: float, frame: str):
        sec = math.floor(stamp)
        time_ = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int((stamp - sec) * 1e9))
        return T["std_msgs/msg/Header"](stamp=time_, frame_id=frame)

    def _image(self, stamp: float, array: np.ndarray, encoding: str, frame: str = "camera_color_optical_frame"):
        h, w = array.shape[:2]
        data = np.ascontiguousarray(array).view(np.uint8).ravel()
        return T["sensor_msgs/msg/Image"](header=self.header(stamp, frame), height=h, width=w, encoding=encoding,
                                          is_bigendian=0, step=data.size // h, data=data)

    def _camera_info(self, stamp: float):
        f = self.width / (2 * math.tan(math.radians(self.sim.config.render.hfov_deg) / 2))
        cx, cy = self.width / 2 - 0.5, self.height / 2 - 0.5  # ROS: pixel centres at integers
        k = np.array([f, 0, cx, 0, f, cy, 0, 0, 1], dtype=np.float64)
        p = np.array([f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0], dtype=np.float64)
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return T["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp, "camera_color_optical_frame"), height=self.height, width=self.width,
            distortion_model="plumb_bob", d=np.zeros(5), k=k, r=np.eye(3).ravel(), p=p, binning_x=0, binning_y=0,
            roi=roi)

    def _odometry(self, stamp: float):
        yaw = math.radians(90.0 - self.heading)
        g = "geometry_msgs/msg/"
        pose = T[g + "Pose"](position=T[g + "Point"](x=self.x, y=self.z, z=0.0),
                             orientation=T[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))
        zero = T[g + "Vector3"](x=0.0, y=0.0, z=0.0)
        return T["nav_msgs/msg/Odometry"](
            header=self.header(stamp, "odom"), child_frame_id="base_link",
            pose=T[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T[g + "TwistWithCovariance"](twist=T[g + "Twist"](linear=zero, angular=T[g + "Vector3"](
                x=0.0, y=0.0, z=self.angular_z)), covariance=np.zeros(36)))

    def _publish_status(self) -> None:
        a = "action_msgs/msg/"
        with self.lock:
            items = list(self.goal_status.items())
        statuses = [T[a + "GoalStatus"](goal_info=T[a + "GoalInfo"](
            goal_id=T["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(goal, dtype=np.uint8)),
            stamp=self.header(accepted, "").stamp), status=status) for goal, (status, accepted) in items]
        self._put("/navigate_to_pose/_action/status", T[a + "GoalStatusArray"](status_list=statuses))

    # -- the robot's body --------------------------------------------------------------------------
    def _physics(self) -> None:
        dt, last_odom = 0.01, 0.0
        while not self.stop.is_set():
            with self.lock:
                # ROS's yaw rate (counter-clockwise) lowers LGR's heading
                self.heading = (self.heading - math.degrees(self.angular_z) * dt) % 360.0
            now = time.time()
            if now - last_odom >= 0.02:
                with self.lock:
                    odometry = self._odometry(now)
                self._put("/odom", odometry)
                last_odom = now
            time.sleep(dt)

    def _camera(self, hz: float) -> None:
        while not self.stop.is_set():
            with self.lock:
                pose = (self.x, self.z, self.heading)
            stamp = time.time()
            if self._cache is None or self._cache[0] != pose:
                self._cache = (pose, self.sim.render(*pose))
            frame = self._cache[1]
            depth = frame.depth_m
            if self.depth_encoding == "16UC1":
                depth = np.where(np.isfinite(depth), np.rint(depth * 1000), 0).astype(np.uint16)
            else:
                depth = np.where(np.isfinite(depth), depth, np.nan).astype(np.float32)
            rgb = frame.rgb[:, :, ::-1] if self.rgb_encoding == "bgr8" else frame.rgb
            self._put("/camera/color/image_raw", self._image(stamp, rgb, self.rgb_encoding))
            self._put("/camera/aligned_depth_to_color/image_raw", self._image(stamp, depth, self.depth_encoding))
            self._put("/camera/instances", self._image(stamp, frame.instances.astype(np.uint16), "16UC1"))
            self._put("/camera/color/camera_info", self._camera_info(stamp))
            time.sleep(1.0 / hz)

    def _on_cmd_vel(self, twist) -> None:
        with self.lock:
            self.angular_z = float(twist.angular.z)

    def _on_map(self, grid) -> None:
        self.counts.maps += 1
        self.maps.append(grid)

    # -- Nav2 --------------------------------------------------------------------------------------
    def _on_goal(self, goal) -> None:
        self.counts.goals += 1
        threading.Thread(target=self._navigate, args=(goal,), daemon=True).start()

    def _navigate(self, goal) -> None:
        goal_id = uuid.uuid4().bytes
        accepted = time.time()
        for status in (1, 2):  # ACCEPTED, EXECUTING
            with self.lock:
                self.goal_status[goal_id] = (status, accepted)
            self._publish_status()
            time.sleep(0.02)
        target = (float(goal.pose.position.x), float(goal.pose.position.y))
        path = self.plan((self.x, self.z), target)
        outcome = 6  # ABORTED
        if path is not None:
            result = self.sim.move(MoveCommand(episode_id="mock", waypoints=path))[0]
            reached = path[: result.waypoints_reached]
            for x, z in reached:  # odometry along the way
                with self.lock:
                    self.x, self.z = x, z
                self._put("/odom", self._odometry(time.time()))
                time.sleep(0.005)
            with self.lock:
                self.x, self.z, self.heading = result.pose.x, result.pose.z, result.pose.yaw_deg
                self.path_m += result.distance_m
            if not result.bumped and math.dist((self.x, self.z), target) < 0.25:
                outcome = 4  # SUCCEEDED
        with self.lock:
            self.goal_status[goal_id] = (outcome, accepted)
        self._publish_status()

    def plan(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]] | None:
        """Nav2's planner here: the shortest 8-connected path over the house's navigable cells."""
        truth = self.sim.ground_truth
        free, frame = truth.navigable, truth.frame
        rows, cols = free.shape
        index = -np.ones(free.shape, dtype=np.int64)
        cells = np.argwhere(free)
        index[free] = np.arange(len(cells))
        edges, weights = [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r2, c2 = cells[:, 0] + dr, cells[:, 1] + dc
            ok = (r2 >= 0) & (r2 < rows) & (c2 >= 0) & (c2 < cols)
            ok[ok] &= free[r2[ok], c2[ok]]
            a, b = index[cells[ok, 0], cells[ok, 1]], index[r2[ok], c2[ok]]
            edges += [a, b]
            weights += [np.full(len(a), math.hypot(dr, dc)), np.full(len(a), math.hypot(dr, dc))]
        src = np.concatenate(edges[0::2] + edges[1::2])
        dst = np.concatenate(edges[1::2] + edges[0::2])
        w = np.concatenate(weights[0::2] + weights[1::2])
        graph = csr_matrix((w, (src, dst)), shape=(len(cells), len(cells)))

        def snap(x: float, z: float) -> int | None:
            r, c = frame.to_cell(x, z)
            best = None
            for rr in range(r - 3, r + 4):
                for cc in range(c - 3, c + 4):
                    if 0 <= rr < rows and 0 <= cc < cols and free[rr, cc]:
                        d = math.dist((rr, cc), (r, c))
                        if best is None or d < best[0]:
                            best = (d, index[rr, cc])
            return None if best is None else int(best[1])

        a, b = snap(*start), snap(*goal)
        if a is None or b is None:
            return None
        _, predecessors = dijkstra(graph, indices=a, return_predecessors=True)
        if b != a and predecessors[b] < 0:
            return None
        chain, node = [], b
        while node != a and node >= 0:
            chain.append(node)
            node = predecessors[node]
        points = [frame.to_world(*cells[n]) for n in reversed(chain)]
        points = [(float(x), float(z)) for x, z in points] + [goal]
        shortened = self.sim.ground_truth.plan.shorten(np.array([start, *points]))
        return [(float(x), float(z)) for x, z in shortened[1:]]

    def publish_without_attachment(self, topic: str) -> None:
        """A sample rmw_zenoh would never send (for the bridge's bad-input test)."""
        self._put(topic, self._camera_info(time.time()) if "info" in topic else self._odometry(time.time()),
                  attachment=False)

    def close(self) -> None:
        self.stop.set()
        for thread in self._threads:
            thread.join(timeout=2)
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:
                pass
        for publisher, _, _ in self._pubs.values():
            try:
                publisher.undeclare()
            except Exception:
                pass
        self.session.close()
        self.sim.close()


os.environ.setdefault("LGR_SIM_RENDERER", "tiny")
