"""RIHS01 hashes against the values ROS 2 Jazzy publishes, and the attachment's bytes.

The hashes (tests/helpers/ros2.py) are quoted, not computed: std_msgs/String from ros2/rmw_zenoh
docs/design.md's key expression examples; LaserScan, Twist and OccupancyGrid as
``ros2 topic info -v`` printed them on Jazzy graphs; the others as rosidl-generated
code for Jazzy carries them. rosbags' Jazzy store must give each one.
"""

from __future__ import annotations

import struct

import pytest

from stack.errors import TransportError
from stack.ros2 import convert as rc
from stack.ros2.attachment import ATTACHMENT_SIZE, Attachment, decode_attachment
from tests.helpers.ros2 import JAZZY_HASHES


@pytest.mark.parametrize("msgtype", sorted(JAZZY_HASHES))
def test_rosbags_gives_the_hash_jazzy_publishes(msgtype: str) -> None:
    assert rc.type_hash(msgtype) == "RIHS01_" + JAZZY_HASHES[msgtype]


def test_every_type_the_bridge_speaks_is_in_the_table() -> None:
    used = {t.msgtype for t in (*rc.OUTBOUND, rc.GOAL_POSE, rc.TELEOP_TWIST)}
    assert used <= set(JAZZY_HASHES)


def test_the_attachment_is_the_design_documents_33_bytes() -> None:
    gid = bytes(range(16))
    att = Attachment(7, 1_700_000_000_123_456_789, gid)
    raw = att.encode()
    # design.md: 8 bytes int64 LE, 8 bytes int64 LE, 1 byte GID length (16), 16 bytes
    assert raw == struct.pack("<qqB16s", 7, 1_700_000_000_123_456_789, 16, gid)
    assert len(raw) == ATTACHMENT_SIZE == 33
    assert decode_attachment(raw) == att
    assert decode_attachment(struct.pack("<qqB16s", -1, 0, 16, b"\xff" * 16)).sequence_number == -1


BAD = [None, b"", b"\x00" * 32, struct.pack("<qqB16s", 1, 2, 15, bytes(16))]


@pytest.mark.parametrize("raw", BAD)
def test_a_sample_without_rmw_zenohs_attachment_is_a_typed_error(raw: bytes | None) -> None:
    with pytest.raises(TransportError, match="attachment"):
        decode_attachment(raw)


def test_a_gid_is_sixteen_bytes() -> None:
    with pytest.raises(TransportError, match="16 bytes"):
        Attachment(1, 2, b"short")
