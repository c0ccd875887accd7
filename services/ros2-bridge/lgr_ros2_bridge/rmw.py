"""rmw_zenoh's wire conventions, as its sources give them (ros2/rmw_zenoh, rmw_zenoh_cpp/src/detail/):

- data key `<domain>/<fully qualified name without leading/trailing "/">/<DDS type>/<type hash>`
  (liveliness_utils.cpp `TopicInfo::TopicInfo`, `strip_slashes`); the DDS type is
  `pkg::msg::dds_::Name_` (type_support_common.hpp `_create_type_name`); the hash is RIHS01
  (REP-2016; Humble has none and writes `TypeHashNotSupported`);
- payload: XCDR1 (fastcdr `DDS_CDR`, the host's endianness: little-endian, so the encapsulation
  header `00 01 00 00`) (cdr.cpp, type_support.cpp `serialize_ros_message`);
- attachment on every sample: int64 sequence number | int64 source timestamp (ns since the
  epoch) | the gid as zenoh-ext serialises a `std::array<uint8_t, 16>`: its length as a LEB128
  varint (one byte, 16) then the 16 bytes; little-endian, 33 bytes (attachment_helpers.cpp
  `serialize_to_zbytes`; docs/design.md "Publishers"); a subscriber drops a sample without
  one (rmw_subscription_data.cpp `on_sample`: "Unable to obtain attachment"); publishers
  count from 1 (rmw_publisher_data.cpp `sequence_number_(1)`). Releases before Jazzy 0.2.4 /
  Rolling 0.6.0 (ros2/rmw_zenoh#605, #601) wrote each value after its name (`LABELLED`);
- the gid of an entity: XXH3-128 of its liveliness key, low 64 bits then high 64 bits, each in
  host (little-endian) order (liveliness_utils.cpp `Entity::Entity`);
- liveliness tokens `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/
  <node>[/<topic>/<type>/<hash>/<qos>]`, every name "mangled" (`/` written `%`), parsed by
  `Entity::make(keyexpr)`: at least 9 parts, none empty, admin space `@ros2_lv`, kind one of
  NN MP MS SS SC, and for a non-node all 13 with a QoS that `keyexpr_to_qos` reads;
- QoS as `qos_to_keyexpr` writes it: `reliability:durability:history,depth:deadline_s,
  deadline_ns:lifespan_s,lifespan_ns:liveliness,lease_s,lease_ns`, each field empty where it
  equals rmw_zenoh's default (qos.cpp: KEEP_LAST 42, RELIABLE, VOLATILE, infinite durations,
  AUTOMATIC liveliness).

Pure functions and values: no Zenoh session here. tests/ros2_bridge/test_rmw.py pins each one.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field, replace

import xxhash

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)
NO_TYPE_HASH = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes where later distributions write the RIHS01 hash."""
CDR_LE_HEADER = b"\x00\x01\x00\x00"
"""Encapsulation header of XCDR1 (plain CDR) little-endian."""
GID_SIZE = 16
ATTACHMENT = struct.Struct("<qqB16s")
ATTACHMENT_SIZE = ATTACHMENT.size  # 33

# rmw/types.h enumerations (the numbers the QoS part of a token carries)
RELIABILITY_SYSTEM_DEFAULT, RELIABLE, BEST_EFFORT, RELIABILITY_UNKNOWN, RELIABILITY_BEST_AVAILABLE = range(5)
DURABILITY_SYSTEM_DEFAULT, TRANSIENT_LOCAL, VOLATILE, DURABILITY_UNKNOWN, DURABILITY_BEST_AVAILABLE = range(5)
HISTORY_SYSTEM_DEFAULT, KEEP_LAST, KEEP_ALL, HISTORY_UNKNOWN = range(4)
(LIVELINESS_SYSTEM_DEFAULT, AUTOMATIC, _MANUAL_BY_NODE, MANUAL_BY_TOPIC, LIVELINESS_UNKNOWN,
 LIVELINESS_BEST_AVAILABLE) = range(6)
INFINITE = (9223372036, 854775807)
"""RMW_DURATION_INFINITE as (sec, nsec)."""

_RELIABILITIES = {RELIABILITY_SYSTEM_DEFAULT, RELIABLE, BEST_EFFORT, RELIABILITY_UNKNOWN}
_DURABILITIES = {DURABILITY_SYSTEM_DEFAULT, TRANSIENT_LOCAL, VOLATILE, DURABILITY_UNKNOWN}
_HISTORIES = {HISTORY_SYSTEM_DEFAULT, KEEP_LAST, KEEP_ALL, HISTORY_UNKNOWN}
_LIVELINESSES = {LIVELINESS_SYSTEM_DEFAULT, AUTOMATIC, MANUAL_BY_TOPIC, LIVELINESS_UNKNOWN, LIVELINESS_BEST_AVAILABLE}


class WireError(ValueError):
    """Bytes or a key that do not follow rmw_zenoh's conventions; the message says what is wrong."""


@dataclass(frozen=True)
class Qos:
    """An endpoint's QoS as rmw_zenoh adapts it (qos.cpp `best_available_qos`); the defaults are
    rmw_zenoh's own."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: int = AUTOMATIC
    lease: tuple[int, int] = INFINITE

    def key(self) -> str:
        """`qos_to_keyexpr`."""
        d = DEFAULT_QOS

        def own(value, default) -> str:
            return "" if value == default else str(value)

        return (f"{own(self.reliability, d.reliability)}:{own(self.durability, d.durability)}:"
                f"{own(self.history, d.history)},{own(self.depth, d.depth)}:"
                f"{own(self.deadline[0], d.deadline[0])},{own(self.deadline[1], d.deadline[1])}:"
                f"{own(self.lifespan[0], d.lifespan[0])},{own(self.lifespan[1], d.lifespan[1])}:"
                f"{own(self.liveliness, d.liveliness)},{own(self.lease[0], d.lease[0])},"
                f"{own(self.lease[1], d.lease[1])}")

    @classmethod
    def parse(cls, text: str) -> Qos:
        """`keyexpr_to_qos`: raises WireError where it returns nullopt."""
        parts = text.split(":")
        if len(parts) < 6:
            raise WireError(f"QoS {text!r} has {len(parts)} of 6 ':'-separated parts")
        history, deadline, lifespan, liveliness = (parts[i].split(",") for i in (2, 3, 4, 5))
        if len(history) < 2 or len(deadline) < 2 or len(lifespan) < 2 or len(liveliness) < 3:
            raise WireError(f"QoS {text!r}: a part lacks its ','-separated fields")
        d = DEFAULT_QOS

        def enum(value: str, default: int, accepted: set[int], what: str) -> int:
            if value == "":
                return default
            if not value.isdigit() or int(value) not in accepted:
                raise WireError(f"QoS {text!r}: {what} {value!r} is not an rmw value")
            return int(value)

        def number(value: str, default: int) -> int:
            if value == "":
                return default
            if not value.isdigit():
                raise WireError(f"QoS {text!r}: {value!r} is not a number")
            return int(value)

        return cls(reliability=enum(parts[0], d.reliability, _RELIABILITIES, "reliability"),
                   durability=enum(parts[1], d.durability, _DURABILITIES, "durability"),
                   history=enum(history[0], d.history, _HISTORIES, "history"),
                   depth=number(history[1], d.depth),
                   deadline=(number(deadline[0], d.deadline[0]), number(deadline[1], d.deadline[1])),
                   lifespan=(number(lifespan[0], d.lifespan[0]), number(lifespan[1], d.lifespan[1])),
                   liveliness=enum(liveliness[0], d.liveliness, _LIVELINESSES, "liveliness"),
                   lease=(number(liveliness[1], d.lease[0]), number(liveliness[2], d.lease[1])))


DEFAULT_QOS = Qos()
SENSOR_QOS = Qos(reliability=BEST_EFFORT, depth=5)
"""rclcpp's SensorDataQoS (what camera drivers publish with)."""
MAP_QOS = Qos(durability=TRANSIENT_LOCAL, depth=1)
"""A latched map, as map_server and slam_toolbox publish /map (RViz2's map display asks for it)."""
STATUS_QOS = Qos(durability=TRANSIENT_LOCAL, depth=1)
"""rcl_action's status topic QoS (`rcl_action_qos_profile_status_default`)."""


def dds_type(msgtype: str) -> str:
    """`sensor_msgs/msg/Image` -> `sensor_msgs::msg::dds_::Image_`."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv", "action") or not all(parts):
        raise WireError(f"{msgtype!r} is no ROS 2 type name (expected pkg/msg/Name)")
    return f"{parts[0]}::{parts[1]}::dds_::{parts[2]}_"


def strip_slashes(name: str) -> str:
    """liveliness_utils.cpp `strip_slashes`: one leading and one trailing `/` removed."""
    start = 1 if name.startswith("/") else 0
    end = len(name) - 1 if len(name) > 1 and name.endswith("/") else len(name)
    return name[start:end]


def topic_key(domain: int, topic: str, type_name: str, type_hash: str) -> str:
    """The data key of a topic, service or action part (`TopicInfo::topic_keyexpr_`)."""
    return f"{domain}/{strip_slashes(topic)}/{type_name}/{type_hash}"


def mangle(name: str) -> str:
    return name.replace("/", "%")


def demangle(name: str) -> str:
    return name.replace("%", "/")


_TOPIC = re.compile(r"^/[A-Za-z_~{][A-Za-z0-9_/{}~]*$")


def check_topic(topic: str) -> str:
    """A fully qualified ROS 2 name (`/camera/image_raw`); raises WireError otherwise."""
    if not _TOPIC.match(topic) or "//" in topic or (len(topic) > 1 and topic.endswith("/")):
        raise WireError(f"{topic!r} is no fully qualified ROS 2 topic name (expected /like/this)")
    return topic


@dataclass(frozen=True)
class TopicInfo:
    name: str
    """Fully qualified (`/chatter`)."""
    type_name: str
    """DDS type name (`std_msgs::msg::dds_::String_`)."""
    type_hash: str
    qos: Qos = field(default_factory=Qos)


@dataclass(frozen=True)
class Entity:
    """A node or endpoint of the ROS graph, as its liveliness token names it."""

    domain: int
    zid: str
    node_id: str
    entity_id: str
    kind: str
    namespace: str
    node: str
    enclave: str = "/"
    topic: TopicInfo | None = None

    def key(self) -> str:
        """The liveliness token (`Entity::Entity`): parts joined by `/`, a node's ending at its name."""
        parts = [ADMIN_SPACE, str(self.domain), self.zid, self.node_id, self.entity_id, self.kind,
                 mangle(self.enclave), mangle(self.namespace), mangle(self.node)]
        if self.topic is not None:
            parts += [mangle(self.topic.name), mangle(self.topic.type_name), mangle(self.topic.type_hash),
                      self.topic.qos.key()]
        return "/".join(parts)

    def gid(self) -> bytes:
        return gid_of(self.key())

    def endpoint(self, entity_id: int | str, kind: str, topic: TopicInfo) -> Entity:
        """An endpoint of this node."""
        return replace(self, entity_id=str(entity_id), kind=kind, topic=topic)

    @classmethod
    def parse(cls, key: str) -> Entity:
        """`Entity::make(keyexpr)`: raises WireError where it returns nullptr."""
        parts = key.split("/")
        if len(parts) < 9:
            raise WireError(f"liveliness token with {len(parts)}/9 parts: {key}")
        if any(p == "" for p in parts):
            raise WireError(f"liveliness token with empty parts: {key}")
        if parts[0] != ADMIN_SPACE:
            raise WireError(f"liveliness token with admin space {parts[0]!r}, not {ADMIN_SPACE}: {key}")
        kind = parts[5]
        if kind not in KINDS:
            raise WireError(f"liveliness token with invalid entity {kind!r}: {key}")
        if not parts[1].isdigit():
            raise WireError(f"liveliness token with domain {parts[1]!r}: {key}")
        topic = None
        if kind != NODE:
            if len(parts) < 13:
                raise WireError(f"liveliness token of a {kind} without topic, type, hash and QoS: {key}")
            topic = TopicInfo(demangle(parts[9]), demangle(parts[10]), demangle(parts[11]), Qos.parse(parts[12]))
        return cls(domain=int(parts[1]), zid=parts[2], node_id=parts[3], entity_id=parts[4], kind=kind,
                   enclave=demangle(parts[6]), namespace=demangle(parts[7]), node=demangle(parts[8]), topic=topic)


def gid_of(token: str) -> bytes:
    """XXH3-128 of a liveliness key: low 64 bits, then high 64 bits, little-endian each."""
    value = xxhash.xxh3_128_intdigest(token.encode())
    return (value & 0xFFFF_FFFF_FFFF_FFFF).to_bytes(8, "little") + (value >> 64).to_bytes(8, "little")


_LABELS = (b"sequence_number", b"source_timestamp", b"source_gid")
LABELLED = struct.Struct(f"<B{len(_LABELS[0])}sqB{len(_LABELS[1])}sqB{len(_LABELS[2])}sB16s")
"""The attachment before rmw_zenoh 0.2.4 (Jazzy) / 0.6.0 (Rolling), "Change serialization format
in attachment_helpers.cpp" (ros2/rmw_zenoh#605, #601): each value preceded by its name, as
zenoh-ext serialises strings (a LEB128 length, then the bytes); 77 bytes."""
LAYOUTS = ("plain", "labelled")


@dataclass(frozen=True)
class Attachment:
    sequence: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self, layout: str = "plain") -> bytes:
        if len(self.gid) != GID_SIZE:
            raise WireError(f"a gid has {GID_SIZE} bytes, not {len(self.gid)}")
        if layout == "labelled":
            a, b, c = _LABELS
            return LABELLED.pack(len(a), a, self.sequence, len(b), b, self.source_timestamp_ns, len(c), c, GID_SIZE,
                                 self.gid)
        return ATTACHMENT.pack(self.sequence, self.source_timestamp_ns, GID_SIZE, self.gid)

    @classmethod
    def decode(cls, data: bytes | None) -> Attachment:
        """Either layout (the plain one of current rmw_zenoh, the labelled one of older releases)."""
        if data is None:
            raise WireError("sample without attachment (rmw_zenoh drops it)")
        if len(data) == LABELLED.size and data[1:1 + len(_LABELS[0])] == _LABELS[0]:
            fields = LABELLED.unpack(data)
            if (fields[1], fields[4], fields[7]) != _LABELS or fields[8] != GID_SIZE:
                raise WireError("labelled attachment with other labels or gid size than rmw_zenoh's")
            return cls(fields[2], fields[5], fields[9])
        if len(data) != ATTACHMENT_SIZE:
            raise WireError(f"attachment of {len(data)} bytes, rmw_zenoh's has {ATTACHMENT_SIZE} "
                            "(int64 sequence, int64 timestamp, gid length 16, 16-byte gid)")
        sequence, stamp, size, gid = ATTACHMENT.unpack(data)
        if size != GID_SIZE:
            raise WireError(f"attachment announces a gid of {size} bytes, not {GID_SIZE}")
        return cls(sequence, stamp, gid)
