"""Key expressions, liveliness tokens and QoS strings against ros2/rmw_zenoh docs/design.md."""

from __future__ import annotations

import pytest

from stack.errors import ConfigError
from stack.ros2 import convert as rc
from stack.ros2.names import (
    MAP_QOS,
    RELIABLE_10,
    SENSOR_DATA,
    Durability,
    EntityKind,
    NodeInfo,
    QoS,
    Reliability,
    dds_type_name,
    entity_token,
    fully_qualified,
    node_token,
    parse_token,
    topic_keyexpr,
)
from tests.helpers.ros2 import DATA_KEY, ENTITY_TOKEN, NODE_TOKEN

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"

def test_the_design_documents_examples_are_built_exactly() -> None:
    assert topic_keyexpr(0, "/chatter", "std_msgs/msg/String", STRING_HASH) == (
        "0/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )
    assert topic_keyexpr(0, "/robot1/chatter", "std_msgs/msg/String", STRING_HASH) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )
    listener = NodeInfo(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener")
    assert node_token(listener) == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert entity_token(listener, 10, EntityKind.SUBSCRIPTION, "/chatter", "std_msgs/msg/String",
                        STRING_HASH, QoS(depth=10)) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,"
    )
    talker = NodeInfo(2, "8b20917502ee955ac4476e0266340d5c", 0, "talker")
    assert entity_token(talker, 10, EntityKind.PUBLISHER, "/chatter", "std_msgs/msg/String",
                        STRING_HASH, QoS(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
    )


def test_qos_strings_leave_rmw_zenohs_defaults_empty() -> None:
    assert MAP_QOS.keyexpr() == ":1:,1:,:,:,,"  # tf_static's in the wild: transient local, 1
    assert SENSOR_DATA.keyexpr() == "2::,5:,:,:,,"
    assert RELIABLE_10.keyexpr() == "::,10:,:,:,,"
    assert QoS(depth=42).keyexpr() == "::,:,:,:,,"
    for q in (MAP_QOS, SENSOR_DATA, RELIABLE_10, QoS(depth=42)):
        assert QoS.parse(q.keyexpr()) == q
    with pytest.raises(ConfigError, match="6 ':'-separated"):
        QoS.parse("::,10")


def test_every_topic_of_the_bridge_has_a_key_and_tokens_of_the_grammar() -> None:
    node = NodeInfo(0, "0123456789abcdef0123456789abcdef", 0, "antfield_bridge")
    assert NODE_TOKEN.match(node_token(node))
    for i, t in enumerate((*rc.OUTBOUND, rc.GOAL_POSE, rc.TELEOP_TWIST), start=1):
        key = topic_keyexpr(0, t.name, t.msgtype, t.type_hash)
        m = DATA_KEY.match(key)
        assert m, key
        assert m["name"] == t.name.lstrip("/") and m["type"] == dds_type_name(t.msgtype)
        tok = entity_token(node, i, EntityKind.PUBLISHER, t.name, t.msgtype, t.type_hash, t.qos)
        e = ENTITY_TOKEN.match(tok)
        assert e, tok
        assert e["topic"] == t.name.replace("/", "%") and e["ns"] == "%" and e["enclave"] == "%"
        parsed = parse_token(tok)
        assert (parsed.topic, parsed.msgtype, parsed.type_hash, parsed.qos) == (
            t.name, t.msgtype, t.type_hash, t.qos)


def test_namespaces_are_mangled_in_tokens_and_stripped_in_keys() -> None:
    node = NodeInfo(3, "ab", 1, "bridge", namespace="/robot1")
    topic = fully_qualified("scan", "/robot1")
    assert topic == "/robot1/scan"
    assert topic_keyexpr(3, topic, rc.LASER_SCAN, rc.type_hash(rc.LASER_SCAN)).startswith(
        "3/robot1/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")
    tok = entity_token(node, 2, EntityKind.PUBLISHER, topic, rc.LASER_SCAN,
                       rc.type_hash(rc.LASER_SCAN), SENSOR_DATA)
    assert "/MP/%/%robot1/bridge/%robot1%scan/" in tok
    assert parse_token(tok).namespace == "/robot1"


@pytest.mark.parametrize("name", ["9scan", "sc an", "a//b", ""])
def test_bad_ros_names_are_one_line_errors(name: str) -> None:
    with pytest.raises(ConfigError, match="ROS 2 name"):
        fully_qualified(name)


def test_parse_token_refuses_what_rmw_zenoh_refuses() -> None:
    with pytest.raises(ConfigError):
        parse_token("@ros2_lv/0/ab/0/0/NN/%/%")  # 8 chunks
    with pytest.raises(ConfigError):
        parse_token("@ros2_lv/0/ab/0/0/XX/%/%/n")
    assert parse_token("@ros2_lv/0/ab/0/0/NN/%/%/n").node_name == "n"
    assert Durability.TRANSIENT_LOCAL == 1 and Reliability.BEST_EFFORT == 2
