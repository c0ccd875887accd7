"""rmw_zenoh's wire conventions pinned by golden values from its sources (ros2/rmw_zenoh):

- docs/design.md: the data keys and liveliness tokens of its demo_nodes_cpp examples, the
  attachment layout ("Publishers"), the String type hash;
- rmw_zenoh_cpp/src/detail/liveliness_utils.cpp: `TopicInfo` (strip_slashes), `Entity::Entity`
  (mangling, a node token ending at its name, the gid: XXH3-128 low then high), `qos_to_keyexpr`,
  `keyexpr_to_qos`, `Entity::make` (what a token must hold);
- qos.cpp: the defaults (KEEP_LAST 42, RELIABLE, VOLATILE); attachment_helpers.cpp: int64, int64,
  then the 16-byte array as zenoh-ext serialises it (its length first);
- type_support_common.hpp `_create_type_name`; cdr.cpp (DDS_CDR, host endianness).

And bytes captured from ROS 2 Jazzy's talker (rmw_zenoh_cpp 0.2.13) as a third-party test suite
records them (found with the code search; its repository is not named by the index): the
publisher's token, one sample's attachment and its payload. Those are the only values here that
came off a real ROS 2 wire; this machine has no ROS.
"""

from __future__ import annotations

import pytest
import xxhash
import zenoh.ext
from rosbags.typesys import Stores, get_typestore

from lgr_ros2_bridge import rmw
from lgr_ros2_bridge.rmw import Attachment, Entity, Qos, TopicInfo, WireError

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"  # docs/design.md
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
STRING = "std_msgs::msg::dds_::String_"

# docs/design.md, "Graph Cache"
LISTENER_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
LISTENER_SUB = ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
                f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
TALKER_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/"
              f"{STRING_HASH}/::,7:,:,:,,")
SERVER = ("@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/%add_two_ints/"
          f"example_interfaces::srv::dds_::AddTwoInts_/{ADD_TWO_INTS_HASH}/::,10:,:,:,,")

# Captured from ROS 2 Jazzy's `talker` on domain 87 (rmw_zenoh_cpp 0.2.13), third-party record.
JAZZY_TALKER_PUB = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/11/MP/%/%/talker/%chatter/std_msgs::msg::dds_::"
                    f"String_/{STRING_HASH}/::,7:,:,:,,")
JAZZY_ROSOUT_PUB = ("@ros2_lv/87/78cf7f7f723020cd89f943acf3eb2710/0/1/MP/%/%/talker/%rosout/rcl_interfaces::msg::dds_::"
                    "Log_/RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac/:1:,1000:,:10,0:,,")
JAZZY_ATTACHMENT = bytes.fromhex("0300000000000000dca5f02d39ace8181031b1bb10e2fda68e3b7018e216540748")
JAZZY_PAYLOAD = bytes.fromhex("000100000f00000048656c6c6f20576f726c643a203300")  # "Hello World: 3"


def test_data_keys_of_the_design_document() -> None:
    assert rmw.topic_key(0, "/chatter", STRING, STRING_HASH) == f"0/chatter/{STRING}/{STRING_HASH}"
    assert rmw.topic_key(0, "/robot1/chatter", STRING, STRING_HASH) == f"0/robot1/chatter/{STRING}/{STRING_HASH}"
    assert rmw.topic_key(2, "/add_two_ints", "example_interfaces::srv::dds_::AddTwoInts_", ADD_TWO_INTS_HASH) == \
        f"2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/{ADD_TWO_INTS_HASH}"
    # strip_slashes removes one leading and one trailing slash; actions are topics like any other
    assert rmw.strip_slashes("/navigate_to_pose/_action/status/") == "navigate_to_pose/_action/status"


def test_dds_type_names() -> None:
    assert rmw.dds_type("std_msgs/msg/String") == STRING
    assert rmw.dds_type("example_interfaces/srv/AddTwoInts") == "example_interfaces::srv::dds_::AddTwoInts_"
    assert rmw.dds_type("sensor_msgs/msg/Image") == "sensor_msgs::msg::dds_::Image_"
    with pytest.raises(WireError):
        rmw.dds_type("sensor_msgs/Image")


def test_rihs01_hashes_from_rosbags_match_the_design_document() -> None:
    for store in (Stores.ROS2_JAZZY, Stores.ROS2_KILTED):
        assert get_typestore(store).hash_rihs01("std_msgs/msg/String") == STRING_HASH


@pytest.mark.parametrize("token", [LISTENER_NODE, LISTENER_SUB, TALKER_PUB, SERVER, JAZZY_TALKER_PUB, JAZZY_ROSOUT_PUB])
def test_tokens_parse_as_entity_make_and_write_back_identically(token: str) -> None:
    assert Entity.parse(token).key() == token


def test_token_fields() -> None:
    node = Entity.parse(LISTENER_NODE)
    assert (node.domain, node.kind, node.node, node.namespace, node.enclave, node.topic) == (2, "NN", "listener", "/",
                                                                                             "/", None)
    sub = Entity.parse(LISTENER_SUB)
    assert sub.topic == TopicInfo("/chatter", STRING, STRING_HASH, Qos(depth=10))
    assert Entity.parse(JAZZY_ROSOUT_PUB).topic.qos == Qos(durability=rmw.TRANSIENT_LOCAL, depth=1000, lifespan=(10, 0))


def test_tokens_written_for_our_own_endpoints() -> None:
    node = Entity(domain=2, zid="aac3178e146ba6f1fc6e6a4085e77f21", node_id="0", entity_id="0", kind=rmw.NODE,
                  namespace="/", node="listener")
    assert node.key() == LISTENER_NODE
    sub = node.endpoint(10, rmw.SUBSCRIPTION, TopicInfo("/chatter", STRING, STRING_HASH, Qos(depth=10)))
    assert sub.key() == LISTENER_SUB
    # a namespaced node: every "/" of the namespace and the topic mangled to "%"
    ns = Entity(domain=0, zid="z", node_id="1", entity_id="1", kind=rmw.NODE, namespace="/robot1/arm", node="n")
    assert ns.key() == "@ros2_lv/0/z/1/1/NN/%/%robot1%arm/n"


@pytest.mark.parametrize("bad", [
    "@ros2_lv/2/zid/0/0/NN/%/%",                      # 8 parts
    LISTENER_NODE.replace("/NN/", "/XX/"),             # unknown entity kind
    LISTENER_NODE.replace("@ros2_lv", "@ros2_xx"),     # admin space
    LISTENER_NODE.replace("/%/%/", "//%/"),            # an empty part
    LISTENER_SUB.rsplit("/", 1)[0],                    # an endpoint without QoS
    LISTENER_SUB.replace("::,10:", ":9:,10:"),         # durability 9 is no rmw value
    LISTENER_SUB.replace("::,10:,:,:,,", "::,10:,:,"),  # too few QoS parts
])
def test_tokens_entity_make_refuses(bad: str) -> None:
    with pytest.raises(WireError):
        Entity.parse(bad)


def test_qos_keyexpr_writes_only_what_differs_from_rmw_zenohs_defaults() -> None:
    assert Qos().key() == "::,:,:,:,,"
    assert Qos(depth=10).key() == "::,10:,:,:,,"  # design.md's listener
    assert Qos(depth=7).key() == "::,7:,:,:,,"  # design.md's talker
    assert rmw.MAP_QOS.key() == ":1:,1:,:,:,,"  # transient local, depth 1: /lgr/map
    assert rmw.SENSOR_QOS.key() == "2::,5:,:,:,,"  # best effort, depth 5
    for qos in (Qos(), rmw.MAP_QOS, rmw.SENSOR_QOS, Qos(history=rmw.KEEP_ALL, deadline=(1, 5), lease=(3, 0))):
        assert Qos.parse(qos.key()) == qos


def test_gid_is_xxh3_128_of_the_token_low_half_first() -> None:
    # XXH3-128 itself: the reference value of the empty input (xxHash's test vectors).
    assert xxhash.xxh3_128(b"").hexdigest() == "99aa06d3014798d86001c324468d497f"
    value = xxhash.xxh3_128_intdigest(TALKER_PUB.encode())
    gid = rmw.gid_of(TALKER_PUB)
    assert gid[:8] == (value & (2**64 - 1)).to_bytes(8, "little") and gid[8:] == (value >> 64).to_bytes(8, "little")
    # ... and the gid a real Jazzy talker put in its attachment is that of its publisher's token.
    assert Attachment.decode(JAZZY_ATTACHMENT).gid == rmw.gid_of(JAZZY_TALKER_PUB)


def test_attachment_layout() -> None:
    gid = bytes(range(16))
    data = Attachment(3, 1_700_000_000_123_456_789, gid).encode()
    assert len(data) == 33
    assert data == (3).to_bytes(8, "little") + (1_700_000_000_123_456_789).to_bytes(8, "little") + b"\x10" + gid
    # zenoh-ext's own serialiser writes the same bytes (what rmw_zenoh's C++ zenoh::ext::Serializer does)
    # (a sequence of bytes: its length as a LEB128 varint, then the bytes)
    ours = zenoh.ext.z_serialize((zenoh.ext.Int64(3), zenoh.ext.Int64(1_700_000_000_123_456_789), gid))
    assert ours.to_bytes() == data
    captured = Attachment.decode(JAZZY_ATTACHMENT)
    assert captured.sequence == 3 and captured.source_timestamp_ns > 1_700_000_000 * 10**9
    assert captured.encode() == JAZZY_ATTACHMENT


@pytest.mark.parametrize("bad", [None, b"", JAZZY_ATTACHMENT[:-1],
                                 JAZZY_ATTACHMENT[:16] + b"\x0f" + JAZZY_ATTACHMENT[17:], b'{"sequence_number": 1}'])
def test_attachment_refused(bad) -> None:
    with pytest.raises(WireError):
        Attachment.decode(bad)


def test_cdr_of_the_captured_talker_sample() -> None:
    store = get_typestore(Stores.ROS2_JAZZY)
    message = store.deserialize_cdr(JAZZY_PAYLOAD, "std_msgs/msg/String")
    assert message.data == "Hello World: 3"
    encoded = bytes(store.serialize_cdr(message, "std_msgs/msg/String"))
    assert encoded == JAZZY_PAYLOAD and encoded[:4] == rmw.CDR_LE_HEADER


def test_the_labelled_attachment_of_older_releases_is_read_and_written() -> None:
    """Before ros2/rmw_zenoh#605 (Jazzy 0.2.4) / #601 (Rolling 0.6.0) each value came after its name."""
    gid = bytes(range(16))
    older = zenoh.ext.z_serialize(("sequence_number", zenoh.ext.Int64(5), "source_timestamp", zenoh.ext.Int64(99),
                                   "source_gid", gid)).to_bytes()
    assert len(older) == 77 and Attachment(5, 99, gid).encode("labelled") == older
    assert Attachment.decode(older) == Attachment(5, 99, gid)
    with pytest.raises(WireError):
        Attachment.decode(older.replace(b"source_gid", b"source_gix"))
