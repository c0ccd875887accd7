"""The bridge's Zenoh session to the robot: the endpoints it announces, what arrives on them (kept,
checked and counted on Zenoh's threads), and what it publishes.

Every sample is checked where it arrives, as the robot's own middleware would check it: the key's
type name and hash (a mismatch is counted, `ros2_dropped{reason="type_mismatch"}`), the
attachment (`no_attachment`, `bad_attachment`), then its CDR (`bad_cdr`). Camera frames are kept
raw (a few per topic, indexed by their header stamps) and decoded only when a capture takes one;
poses, goal statuses and labels are decoded as they come.
"""

from __future__ import annotations

import bisect
import json
import logging
import threading
from collections import deque
from dataclasses import dataclass

import zenoh
import zenoh.ext
from lgr_common.metrics import Counters

from lgr_ros2_bridge import codec, rmw
from lgr_ros2_bridge.codec import BadInput, Codec, Planar
from lgr_ros2_bridge.convention import Convention, Endpoint, RmwZenoh, Ros2Dds, TypeMismatch
from lgr_ros2_bridge.rmw import WireError
from lgr_ros2_bridge.settings import Ros2BridgeSettings

log = logging.getLogger(__name__)
FRAMES_KEPT = 16
POSES_KEPT = 4000


def robot_config(settings: Ros2BridgeSettings) -> zenoh.Config:
    """Client mode to the robot's router (rmw_zenohd), no multicast scouting."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(settings.ros2_mode))
    config.insert_json5("connect/endpoints", json.dumps(settings.ros2_connect))
    config.insert_json5("listen/endpoints", json.dumps(settings.ros2_listen if settings.ros2_mode == "peer" else []))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def convention_for(settings: Ros2BridgeSettings, zid: str) -> Convention:
    if settings.ros2_convention == "ros2dds":
        return Ros2Dds(settings.ros2_ros2dds_namespace)
    return RmwZenoh(settings.ros2_domain_id, zid, settings.ros2_node_namespace, settings.ros2_node_name,
                    attachment=settings.ros2_attachment)


@dataclass(frozen=True)
class PoseSample:
    stamp_s: float
    x: float
    z: float
    heading_deg: float


class RobotLink:
    """Endpoints by role (`rgb`, `depth`, `camera_info`, `pose`, `status`, `instances`, `labels`
    in; `cmd_vel`, `goal`, `map` out)."""

    def __init__(self, settings: Ros2BridgeSettings, counters: Counters, session: zenoh.Session | None = None) -> None:
        self.settings, self.counters = settings, counters
        self.codec = Codec(settings.ros2_distro)
        self.session = session if session is not None else zenoh.open(robot_config(settings))
        self.convention = convention_for(settings, str(self.session.zid()))
        self._lock = threading.Lock()
        self._frames: dict[str, deque[tuple[float, bytes]]] = {}
        self._latest: dict[str, bytes] = {}
        self._poses: deque[PoseSample] = deque(maxlen=POSES_KEPT)
        self._transforms: dict[tuple[str, str], tuple[float, Planar]] = {}
        self.goal_statuses: dict[bytes, int] = {}
        self.labels: dict[int, str] = {}
        self._warned: dict[tuple[str, str], int] = {}
        self.endpoints = self._endpoints()
        self._declared: list = []
        self._publishers: dict[str, tuple[object, object]] = {}
        for index, (role, endpoint) in enumerate(self.endpoints.items(), start=1):
            if endpoint.kind == rmw.SUBSCRIPTION:
                self._declared.append(self._subscriber(role, endpoint))
            else:
                self._publishers[role] = (self._publisher(role, endpoint), self.convention.publisher(endpoint, index))
        self.tokens = self.convention.tokens(enumerate(self.endpoints.values(), start=1))
        for token in self.tokens:
            self._declared.append(self.session.liveliness().declare_token(token))
        log.info("ros2: %s convention, ROS 2 %s, domain %d, %s to %s; node %s", self.convention.name,
                 settings.ros2_distro, settings.ros2_domain_id, settings.ros2_mode, ",".join(settings.ros2_connect),
                 settings.ros2_node_name)

    def _endpoints(self) -> dict[str, Endpoint]:
        s, h = self.settings, self.codec.type_hash

        def sub(topic: str, msgtype: str, qos: rmw.Qos = rmw.DEFAULT_QOS) -> Endpoint:
            return Endpoint(topic, msgtype, h(msgtype), qos, rmw.SUBSCRIPTION)

        def pub(topic: str, msgtype: str, qos: rmw.Qos = rmw.DEFAULT_QOS) -> Endpoint:
            return Endpoint(topic, msgtype, h(msgtype), qos, rmw.PUBLISHER)

        endpoints = {
            "rgb": sub(s.ros2_rgb_topic, codec.IMAGE, rmw.SENSOR_QOS),
            "depth": sub(s.ros2_depth_topic, codec.IMAGE, rmw.SENSOR_QOS),
            "camera_info": sub(s.ros2_camera_info_topic, codec.CAMERA_INFO, rmw.SENSOR_QOS),
            "pose": (sub(s.ros2_odom_topic, codec.ODOMETRY) if s.ros2_pose_source == "odom"
                     else sub(s.ros2_tf_topic, codec.TF, rmw.Qos(depth=100))),
            "status": sub(s.ros2_goal_status_topic, codec.GOAL_STATUS_ARRAY, rmw.STATUS_QOS),
            "cmd_vel": pub(s.ros2_cmd_vel_topic, codec.TWIST_STAMPED if s.ros2_cmd_vel_stamped else codec.TWIST,
                           rmw.Qos(depth=10)),
            "goal": pub(s.ros2_goal_topic, codec.POSE_STAMPED, rmw.Qos(depth=10)),
            "map": pub(s.ros2_map_topic, codec.OCCUPANCY_GRID, rmw.MAP_QOS),
        }
        if s.ros2_instances_topic:
            endpoints["instances"] = sub(s.ros2_instances_topic, codec.IMAGE, rmw.SENSOR_QOS)
            latched = rmw.Qos(durability=rmw.TRANSIENT_LOCAL, depth=1)
            endpoints["labels"] = sub(s.ros2_instance_labels_topic, codec.STRING, latched)
        return endpoints

    def _subscriber(self, role: str, endpoint: Endpoint):
        key = self.convention.subscribe_key(endpoint)

        def on_sample(sample: zenoh.Sample) -> None:
            self._on_sample(role, endpoint, sample)

        if endpoint.qos.durability == rmw.TRANSIENT_LOCAL:
            # As rmw_zenoh subscribes TRANSIENT_LOCAL (rmw_subscription_data.cpp): the history of
            # late-detected publishers' caches, heartbeat recovery, and detectable itself.
            return zenoh.ext.declare_advanced_subscriber(
                self.session, key, on_sample,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=endpoint.qos.depth),
                recovery=zenoh.ext.RecoveryConfig(periodic_queries=None, heartbeat=True), subscriber_detection=True)
        return self.session.declare_subscriber(key, on_sample)

    def _publisher(self, role: str, endpoint: Endpoint):
        key = self.convention.data_key(endpoint)
        if endpoint.qos.durability == rmw.TRANSIENT_LOCAL:
            # As rmw_zenoh publishes TRANSIENT_LOCAL + RELIABLE (rmw_publisher_data.cpp): a cache of
            # `depth` samples, publisher detection and sporadic heartbeats for late subscribers.
            return zenoh.ext.declare_advanced_publisher(
                self.session, key, cache=zenoh.ext.CacheConfig(endpoint.qos.depth), publisher_detection=True,
                sample_miss_detection=zenoh.ext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=0.5))
        return self.session.declare_publisher(key)

    # -- what arrives (Zenoh threads) ---------------------------------------------------------------
    def _on_sample(self, role: str, endpoint: Endpoint, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            self.convention.check_key(key, endpoint)
            attachment = sample.attachment
            self.convention.read_attachment(attachment.to_bytes() if attachment is not None else None)
            payload = sample.payload.to_bytes()
            self._take(role, endpoint, payload)
        except TypeMismatch as exc:
            self.drop(endpoint.topic, "type_mismatch", str(exc))
        except WireError as exc:
            self.drop(endpoint.topic, "no_attachment" if sample.attachment is None else "bad_attachment", str(exc))
        except BadInput as exc:
            self.drop(endpoint.topic, exc.reason, str(exc))
        except Exception as exc:  # a callback that raises would be lost on Zenoh's thread
            self.drop(endpoint.topic, "error", f"{type(exc).__name__}: {exc}")
        else:
            self.counters.inc("ros2_received", topic=endpoint.topic)

    def _take(self, role: str, endpoint: Endpoint, payload: bytes) -> None:
        if role in ("rgb", "depth", "instances"):
            stamp = codec.header_stamp(payload)
            with self._lock:
                frames = self._frames.setdefault(role, deque(maxlen=FRAMES_KEPT))
                frames.append((stamp, payload))
        elif role == "camera_info":
            self.codec.decode(payload, endpoint.msgtype)  # a broken one is counted now, not at capture
            with self._lock:
                self._latest[role] = payload
        elif role == "pose":
            message = self.codec.decode(payload, endpoint.msgtype)
            if endpoint.msgtype == codec.ODOMETRY:
                self._add_pose(codec.stamp_of(message.header), codec.odometry_pose(message))
            else:
                self._on_tf(message)
        elif role == "status":
            statuses = codec.goal_statuses(self.codec.decode(payload, endpoint.msgtype))
            with self._lock:
                self.goal_statuses.update(statuses)
        elif role == "labels":
            text = self.codec.decode(payload, endpoint.msgtype).data
            try:
                labels = {int(k): str(v) for k, v in json.loads(text).items()}
            except (ValueError, AttributeError) as exc:
                raise BadInput("bad_labels", f"instance labels are not JSON {{id: type}}: {exc}") from None
            with self._lock:
                self.labels = labels

    def _add_pose(self, stamp: float, pose: Planar) -> None:
        x, z, heading = pose.lgr()
        with self._lock:
            if self._poses and stamp < self._poses[-1].stamp_s:
                self._poses.clear()  # the robot's clock went back (a simulator restarted)
            self._poses.append(PoseSample(stamp, x, z, heading))

    def _on_tf(self, message: object) -> None:
        s = self.settings
        newest = None
        for transform in message.transforms:  # type: ignore[attr-defined]
            pair = (transform.header.frame_id.lstrip("/"), transform.child_frame_id.lstrip("/"))
            if pair in ((s.ros2_map_frame, s.ros2_odom_frame), (s.ros2_odom_frame, s.ros2_base_frame),
                        (s.ros2_map_frame, s.ros2_base_frame)):
                stamp = codec.stamp_of(transform.header)
                self._transforms[pair] = (stamp, Planar.of(transform.transform.translation,
                                                           transform.transform.rotation))
                if pair[1] == s.ros2_base_frame:
                    newest = stamp
        if newest is None:
            return
        direct = self._transforms.get((s.ros2_map_frame, s.ros2_base_frame))
        chained = (self._transforms.get((s.ros2_map_frame, s.ros2_odom_frame)),
                   self._transforms.get((s.ros2_odom_frame, s.ros2_base_frame)))
        if direct is not None and direct[0] == newest:
            self._add_pose(newest, direct[1])
        elif None not in chained:
            self._add_pose(newest, chained[0][1].then(chained[1][1]))  # type: ignore[index]

    def drop(self, topic: str, reason: str, text: str) -> None:
        """Count a sample the bridge cannot use; log the first of each kind and then every 100th."""
        self.counters.inc("ros2_dropped", topic=topic, reason=reason)
        seen = self._warned.get((topic, reason), 0)
        self._warned[(topic, reason)] = seen + 1
        if seen % 100 == 0:
            log.warning("ros2: dropped a sample on %s (%s%s): %s", topic, reason,
                        f", {seen + 1} so far" if seen else "", text)

    # -- reading ------------------------------------------------------------------------------------
    def latest_pose(self) -> PoseSample | None:
        with self._lock:
            return self._poses[-1] if self._poses else None

    def pose_at(self, stamp: float) -> PoseSample | None:
        """The pose nearest in time to `stamp`."""
        with self._lock:
            poses = list(self._poses)
        if not poses:
            return None
        i = bisect.bisect_left([p.stamp_s for p in poses], stamp)
        near = [p for p in poses[max(i - 1, 0): i + 1]]
        return min(near, key=lambda p: abs(p.stamp_s - stamp))

    def poses_between(self, start: float, end: float) -> list[PoseSample]:
        with self._lock:
            return [p for p in self._poses if start <= p.stamp_s <= end]

    def frames(self, role: str, after: float) -> list[tuple[float, bytes]]:
        """The raw frames of an image role stamped at or after `after`, oldest first."""
        with self._lock:
            return [f for f in self._frames.get(role, ()) if f[0] >= after]

    def camera_info(self) -> object | None:
        with self._lock:
            payload = self._latest.get("camera_info")
        return self.codec.decode(payload, codec.CAMERA_INFO) if payload is not None else None

    def statuses(self) -> dict[bytes, int]:
        with self._lock:
            return dict(self.goal_statuses)

    # -- publishing ---------------------------------------------------------------------------------
    def publish(self, role: str, message: object) -> None:
        publisher, sequence = self._publishers[role]
        endpoint = self.endpoints[role]
        payload = self.codec.encode(message, endpoint.msgtype)
        attachment = sequence.attachment()
        if attachment is None:
            publisher.put(payload)  # type: ignore[attr-defined]
        else:
            publisher.put(payload, attachment=attachment)  # type: ignore[attr-defined]
        self.counters.inc("ros2_published", topic=endpoint.topic)

    def close(self) -> None:
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:  # the session may be gone already
                pass
        for publisher, _ in self._publishers.values():
            try:
                publisher.undeclare()  # type: ignore[attr-defined]
            except Exception:
                pass
        self.session.close()
