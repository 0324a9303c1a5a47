"""A stand-in for a ROS 2 node on rmw_zenoh, written from ros2/rmw_zenoh ``docs/design.md``
alone (not from stack.ros2): one plain Zenoh session on loopback that declares the node's
and its endpoints' liveliness tokens, puts CDR with the 33-byte attachment, subscribes to
data key expressions and lists the graph's tokens. Keys and tokens are spelled out here
by hand, so the bridge is checked against the document, not against itself."""

from __future__ import annotations

import math
import queue
import re
import struct
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
import zenoh.ext

from stack.messages import Message
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.transport.config import TransportConfig

Z: Any = zenoh
ZX: Any = zenoh.ext

# The grammar of design.md, "Topic and Service name mapping" and "Graph Cache".
CHUNK = r"[^/*$?#@]+"
DATA_KEY = re.compile(
    r"^(?P<domain>\d+)/(?P<name>[A-Za-z_][A-Za-z0-9_/]*)/(?P<type>[A-Za-z0-9_]+::msg::dds_::"
    r"[A-Za-z0-9_]+_)/(?P<hash>RIHS01_[0-9a-f]{64})$"
)
NODE_TOKEN = re.compile(
    rf"^@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<nid>\d+)/(?P=nid)/NN/(?P<enclave>{CHUNK})/"
    rf"(?P<ns>{CHUNK})/(?P<name>{CHUNK})$"
)
ENTITY_TOKEN = re.compile(
    rf"^@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<nid>\d+)/(?P<id>\d+)/(?P<kind>MP|MS|SS|SC)/"
    rf"(?P<enclave>{CHUNK})/(?P<ns>{CHUNK})/(?P<name>{CHUNK})/(?P<topic>%[^/]+)/"
    r"(?P<type>[A-Za-z0-9_]+::(msg|srv)::dds_::[A-Za-z0-9_]+_)/(?P<hash>RIHS01_[0-9a-f]{64})/"
    r"(?P<qos>[0-9]*:[0-9]*:[0-9]*,[0-9]*:[0-9]*,[0-9]*:[0-9]*,[0-9]*:[0-9]*,[0-9]*,[0-9]*)$"
)

# The hashes below are quoted, not computed: std_msgs/String from ros2/rmw_zenoh
# docs/design.md's key expression examples; LaserScan, Twist and OccupancyGrid as
# ``ros2 topic info -v`` printed them on Jazzy graphs; the others as rosidl-generated
# code for Jazzy carries them.
JAZZY_HASHES = {
    "std_msgs/msg/String": "df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "sensor_msgs/msg/LaserScan": "64c191398013af96509d518dac71d5164f9382553fce5c1f8cca5be7924bd828",
    "geometry_msgs/msg/Twist": "9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    "nav_msgs/msg/OccupancyGrid":
        "8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    "geometry_msgs/msg/TwistStamped":
        "5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "geometry_msgs/msg/PoseStamped":
        "10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "nav_msgs/msg/Odometry": "3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "nav_msgs/msg/Path": "1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "rosgraph_msgs/msg/Clock": "692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    "tf2_msgs/msg/TFMessage": "e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}


def session_config(connect: str | None = None, listen: str = "tcp/127.0.0.1:0") -> Any:
    """Peer on loopback, multicast scouting off (TransportConfig's defaults)."""
    return TransportConfig(connect=(connect,) if connect else (), listen=(listen,)).to_zenoh()


@dataclass
class Received:
    key: str
    payload: bytes
    attachment: bytes | None
    arrived: float


class RmwPeer:
    """``node`` is the ROS 2 node's name; ``domain`` its ROS_DOMAIN_ID."""

    GID = bytes(range(100, 116))

    def __init__(self, connect: str, *, node: str = "rviz2", domain: int = 0) -> None:
        self.session: Any = Z.open(session_config(connect))
        self.zid = str(self.session.zid())
        self.domain = domain
        self.node = node
        self._entities: list[Any] = []
        self._next = 10
        self._seq = 0
        self._entities.append(self.session.liveliness().declare_token(
            f"@ros2_lv/{domain}/{self.zid}/0/0/NN/%/%/{node}"))

    def _token(self, kind: str, topic: str, dds_type: str, type_hash: str, qos: str) -> None:
        self._next += 1
        key = (f"@ros2_lv/{self.domain}/{self.zid}/0/{self._next}/{kind}/%/%/{self.node}/"
               f"{topic.replace('/', '%')}/{dds_type}/{type_hash}/{qos}")
        self._entities.append(self.session.liveliness().declare_token(key))

    def publisher(
        self, topic: str, dds_type: str, type_hash: str, qos: str = "::,10:,:,:,,"
    ) -> Any:
        self._token("MP", topic, dds_type, type_hash, qos)
        pub = ZX.declare_advanced_publisher(self.session, f"{self.domain}/{topic.strip('/')}/"
                                            f"{dds_type}/{type_hash}")
        self._entities.append(pub)
        return pub

    def put(self, pub: Any, cdr: bytes) -> None:
        self._seq += 1
        att = struct.pack("<qqB16s", self._seq, time.time_ns(), 16, self.GID)
        pub.put(cdr, attachment=att)

    def subscribe(self, topic: str, dds_type: str, type_hash: str, *,
                  transient_local: bool = False) -> queue.Queue[Received]:
        """Samples of one topic, as an rmw_zenoh subscription gets them (an advanced
        subscriber with history for a transient-local one, as rmw_zenoh's)."""
        q: queue.Queue[Received] = queue.Queue()
        key = f"{self.domain}/{topic.strip('/')}/{dds_type}/{type_hash}"

        def cb(s: Any) -> None:
            att = s.attachment
            q.put(Received(str(s.key_expr), s.payload.to_bytes(),
                           None if att is None else att.to_bytes(), time.perf_counter()))

        qos = ":1:,1:,:,:,," if transient_local else "2::,5:,:,:,,"
        self._token("MS", topic, dds_type, type_hash, qos)
        if transient_local:
            sub = ZX.declare_advanced_subscriber(
                self.session, key, cb,
                history=ZX.HistoryConfig(detect_late_publishers=True, max_samples=1))
        else:
            sub = self.session.declare_subscriber(key, cb)
        self._entities.append(sub)
        return q

    def tokens(self, timeout_s: float = 2.0) -> list[str]:
        """Every rmw_zenoh liveliness token of the domain (``liveliness_get``)."""
        replies = self.session.liveliness().get(f"@ros2_lv/{self.domain}/**", timeout=timeout_s)
        out = []
        for r in replies:
            if r.ok is not None:
                out.append(str(r.ok.key_expr))
        return out

    def wait_tokens(self, pred: Any, timeout_s: float = 10.0) -> list[str]:
        end = time.monotonic() + timeout_s
        toks: list[str] = []
        while time.monotonic() < end:
            toks = self.tokens(1.0)
            if pred(toks):
                return toks
            threading.Event().wait(0.1)
        raise AssertionError(f"tokens never matched within {timeout_s} s: {sorted(toks)}")

    def close(self) -> None:
        for e in reversed(self._entities):
            try:
                e.undeclare()
            except zenoh.ZError:
                pass
        self.session.close()


def check_ros2_message(msg: Message, ros: object) -> None:
    """One ROS 2 message (rosbags' or mcap-ros2-support's object) against the bus message
    it came from: the fields the conversion keeps (stack.ros2.convert)."""
    r: object = ros
    if isinstance(msg, af.Odometry):
        p = r.pose.pose  # type: ignore[attr-defined]
        assert (p.position.x, p.position.y) == (msg.pose.x, msg.pose.y)
        q = p.orientation
        assert math.atan2(2 * q.w * q.z, 1 - 2 * q.z * q.z) == pytest.approx(msg.pose.yaw)
        assert r.twist.twist.linear.x == msg.twist.vx  # type: ignore[attr-defined]
    elif isinstance(msg, fg.LaserScan):
        got = np.asarray(r.ranges, dtype=np.float32)  # type: ignore[attr-defined]
        want = np.asarray(msg.ranges, dtype=np.float32)
        assert np.array_equal(np.isinf(got), np.isinf(want))
        assert np.array_equal(got[np.isfinite(got)], want[np.isfinite(want)])
        assert r.angle_min == msg.start_angle  # type: ignore[attr-defined]
    elif isinstance(msg, fg.Grid):
        assert r.info.width == msg.column_count  # type: ignore[attr-defined]
        assert bytes(np.asarray(r.data, dtype=np.int8).view(np.uint8)) == msg.data  # type: ignore
    elif isinstance(msg, af.GlobalPath):
        pts = [(s.pose.position.x, s.pose.position.y) for s in r.poses]  # type: ignore
        assert pts == [tuple(p) for p in msg.points]
    elif isinstance(msg, af.VelocityCommand):
        assert (r.twist.linear.x, r.twist.angular.z) == (msg.vx, msg.wz)  # type: ignore
    elif isinstance(msg, af.Clock):
        c = r.clock  # type: ignore[attr-defined]
        assert c.sec * 10**9 + c.nanosec == msg.sim_time_ns
    elif isinstance(msg, af.Goal):
        assert (r.pose.position.x, r.pose.position.y) == (msg.x, msg.y)  # type: ignore
    elif isinstance(msg, fg.FrameTransform):
        (tr,) = r.transforms  # type: ignore[attr-defined]
        assert (tr.header.frame_id, tr.child_frame_id) == ("map", "base_link")
        assert tr.transform.rotation.w == msg.rotation.w
    elif isinstance(msg, fg.PoseInFrame):
        assert r.pose.position.x == msg.pose.position.x  # type: ignore[attr-defined]
        assert r.header.frame_id == msg.frame_id  # type: ignore[attr-defined]
    else:
        assert type(msg).model_validate_json(r.data) == msg  # type: ignore[attr-defined]


@dataclass(frozen=True)
class Ros2Bag:
    """A rosbag2 MCAP read twice: rosbags' connections and (topic, log time, message)
    decoded with the Jazzy typestore, and mcap-ros2-support's decoded tuples (schema,
    channel, message, decoded), both in log-time order."""

    connections: list[Any]
    by_rosbags: list[tuple[str, int, Any]]
    by_mcap: list[Any]


def read_ros2_bag(path: Path) -> Ros2Bag:
    """Every message of the rosbag2 MCAP at ``path`` by both independent readers; the
    file's profile must be ``ros2``."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(path) as reader:
        connections = list(reader.connections)
        by_rosbags = [(c.topic, t, ts.deserialize_cdr(raw, c.msgtype))
                      for c, t, raw in reader.messages()]
    with path.open("rb") as f:
        mcap_reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert mcap_reader.get_header().profile == "ros2"
        by_mcap = list(mcap_reader.iter_decoded_messages(log_time_order=True))
    return Ros2Bag(connections, by_rosbags, by_mcap)
