"""How ROS 2 topics sit on Zenoh: one small strategy, two conventions.

- `RmwZenoh` (default): the robot runs ROS 2 on `rmw_zenoh_cpp`; keys, attachments and
  liveliness tokens as `lgr_ros2_bridge.rmw` pins them from the rmw_zenoh sources.
- `Ros2Dds`: the robot runs DDS and `zenoh-bridge-ros2dds`; a topic `/a/b` is the key `a/b`
  (under the bridge's optional namespace), the payload the raw CDR DDS carries, no attachment,
  no type in the key, and no graph tokens of ours (that bridge announces routes itself).

The two do not interoperate: pick the robot's (`LGR_ROS2_CONVENTION`).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

from lgr_ros2_bridge import rmw
from lgr_ros2_bridge.rmw import Attachment, Entity, Qos, TopicInfo, WireError


class TypeMismatch(WireError):
    """A sample on the topic's key whose type name or type hash is not the one expected."""


@dataclass(frozen=True)
class Endpoint:
    """One topic the bridge publishes or subscribes to."""

    topic: str
    msgtype: str
    """`sensor_msgs/msg/Image`."""
    type_hash: str
    qos: Qos
    kind: str
    """rmw.PUBLISHER or rmw.SUBSCRIPTION."""


class Convention(Protocol):
    name: str

    def data_key(self, endpoint: Endpoint) -> str:
        """The key the bridge publishes on."""

    def subscribe_key(self, endpoint: Endpoint) -> str:
        """What the bridge subscribes to: wide enough to see (and count) a mismatching type."""

    def check_key(self, key: str, endpoint: Endpoint) -> None:
        """Raise TypeMismatch when a sample's key names another type or hash."""

    def read_attachment(self, attachment: bytes | None) -> Attachment | None:
        """Raise WireError for a sample this convention's subscriber would drop."""

    def publisher(self, endpoint: Endpoint, entity_id: int) -> Publisher:
        """Sequence numbers and attachments of one publisher."""

    def tokens(self, endpoints: Iterable[tuple[int, Endpoint]]) -> list[str]:
        """The liveliness tokens announcing the bridge's node and its endpoints."""


class Publisher:
    def __init__(self, gid: bytes | None, layout: str = "plain") -> None:
        self.gid, self.layout = gid, layout
        self.sequence = 0

    def attachment(self, now_ns: int | None = None) -> bytes | None:
        if self.gid is None:
            return None
        self.sequence += 1  # rmw_zenoh's publishers count from 1
        return Attachment(self.sequence, time.time_ns() if now_ns is None else now_ns, self.gid).encode(self.layout)


class RmwZenoh:
    name = "rmw_zenoh"

    def __init__(self, domain: int, zid: str, namespace: str, node: str, enclave: str = "/",
                 attachment: str = "plain") -> None:
        self.domain, self.attachment = domain, attachment
        self.node = Entity(domain=domain, zid=zid, node_id="0", entity_id="0", kind=rmw.NODE, namespace=namespace,
                           node=node, enclave=enclave)

    def _type_name(self, endpoint: Endpoint) -> str:
        return rmw.dds_type(endpoint.msgtype)

    def data_key(self, endpoint: Endpoint) -> str:
        return rmw.topic_key(self.domain, endpoint.topic, self._type_name(endpoint), endpoint.type_hash)

    def subscribe_key(self, endpoint: Endpoint) -> str:
        return f"{self.domain}/{rmw.strip_slashes(endpoint.topic)}/*/*"

    def check_key(self, key: str, endpoint: Endpoint) -> None:
        type_name, type_hash = key.rsplit("/", 2)[-2:]
        if type_name != self._type_name(endpoint):
            raise TypeMismatch(f"{endpoint.topic} carries {type_name}, the bridge reads {self._type_name(endpoint)}")
        if type_hash != endpoint.type_hash:
            raise TypeMismatch(f"{endpoint.topic} ({endpoint.msgtype}) has type hash {type_hash}, the bridge's "
                               f"is {endpoint.type_hash}: another ROS 2 distribution (LGR_ROS2_DISTRO) or "
                               "another definition of the type")

    def read_attachment(self, attachment: bytes | None) -> Attachment:
        return Attachment.decode(attachment)

    def entity(self, endpoint: Endpoint, entity_id: int) -> Entity:
        return self.node.endpoint(entity_id, endpoint.kind, TopicInfo(endpoint.topic, self._type_name(endpoint),
                                                                      endpoint.type_hash, endpoint.qos))

    def publisher(self, endpoint: Endpoint, entity_id: int) -> Publisher:
        return Publisher(self.entity(endpoint, entity_id).gid(), self.attachment)

    def tokens(self, endpoints: Iterable[tuple[int, Endpoint]]) -> list[str]:
        return [self.node.key()] + [self.entity(endpoint, entity_id).key() for entity_id, endpoint in endpoints]


class Ros2Dds:
    name = "ros2dds"

    def __init__(self, namespace: str = "") -> None:
        self.prefix = rmw.strip_slashes(namespace)

    def data_key(self, endpoint: Endpoint) -> str:
        topic = rmw.strip_slashes(endpoint.topic)
        return f"{self.prefix}/{topic}" if self.prefix else topic

    def subscribe_key(self, endpoint: Endpoint) -> str:
        return self.data_key(endpoint)

    def check_key(self, key: str, endpoint: Endpoint) -> None:
        return None  # the key carries no type: a wrong type shows as a CDR that does not decode

    def read_attachment(self, attachment: bytes | None) -> None:
        return None

    def publisher(self, endpoint: Endpoint, entity_id: int) -> Publisher:
        return Publisher(None)

    def tokens(self, endpoints: Iterable[tuple[int, Endpoint]]) -> list[str]:
        return []
