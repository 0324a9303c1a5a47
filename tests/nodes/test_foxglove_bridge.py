"""The Foxglove bridge: bus samples reach a WebSocket viewer as the recorder writes them
(Foxglove-typed topics as foxglove-sdk's protobuf, antfield's own as the bus's JSON bytes),
with the same schemas, and a late viewer still gets the latched map.

The viewer is a plain ``websockets`` client speaking the Foxglove WebSocket protocol
(serverInfo, advertise, subscribe, binary messageData with opcode 1), so the test checks
the wire protocol the Foxglove app sees, not the SDK's own objects. It offers both
subprotocol names as the app does: the SDK server (0.30) accepts only
``foxglove.sdk.v1``, the same wire format as the older ``foxglove.websocket.v1``.
Buses are real Zenoh sessions on explicit loopback endpoints (multicast scouting
off); the server binds 127.0.0.1 on a free port. Every wait has a deadline;
everything is stopped in finally.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from stack.messages import convert
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.nav.grid import GridMap
from stack.nodes.foxglove_bridge import (
    HOST,
    READY_PREFIX,
    FoxgloveBridge,
    FoxgloveBridgeNode,
    FoxgloveBridgeParams,
    main,
)
from stack.recording.recorder import registry_channel
from stack.transport.config import TransportConfig
from stack.transport.memory import InMemoryBus, MemoryNetwork
from stack.transport.zenoh_bus import ZenohBus

ROOT = Path(__file__).resolve().parents[2]
NS = "fgtest"
T0 = 1_700_000_000_000_000_000
SUBPROTOCOL = "foxglove.sdk.v1"
OFFERED = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
OP_MESSAGE_DATA = 0x01
UNKNOWN_CHANNEL = "Unknown channel ID: "
"""The start of the SDK server's status message refusing a subscription."""
DEADLINE_S = 30.0
"""How long a publish-until-seen loop may take. A deadline, not a pause: passing runs
take a fraction of it; a loaded 2-core machine has needed more than 10 s."""


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def scan(i: int) -> fg.LaserScan:
    return fg.LaserScan(
        timestamp=fg.Time.from_ns(T0 + i),
        frame_id="map",
        pose=fg.Pose(),
        start_angle=0.0,
        end_angle=1.0,
        ranges=(1.0 + i, 2.0, float("inf")),
    )


def wire(msg: Any, topic: tp.Topic[Any]) -> bytes:
    """The bytes the bridge sends for a message: the recorder's default profile's."""
    ch = registry_channel(topic)
    payload = tp.encode(msg, topic)
    return payload if ch.codec is None else ch.codec.encode(payload, msg)


def assert_advertised(ch: dict[str, Any], topic: tp.Topic[Any]) -> None:
    """The advertisement carries the recorder's channel type for the topic (a protobuf
    schema is a base64 FileDescriptorSet in the WebSocket protocol)."""
    want = registry_channel(topic)
    assert ch["schemaName"] == topic.schema_name
    assert (ch["schemaEncoding"], ch["encoding"]) == (want.schema_encoding,
                                                      want.message_encoding)
    if want.schema_encoding == "jsonschema":
        assert json.loads(ch["schema"]) == tp.json_schema(topic)
    else:
        assert base64.b64decode(ch["schema"]) == want.schema_data


def grid() -> fg.Grid:
    return convert.grid_from(GridMap(np.eye(6, dtype=bool)), T0)


# --- a minimal Foxglove WebSocket viewer --------------------------------------------------


class Viewer:
    """A Foxglove WebSocket protocol client: keeps every advertised channel by topic and
    every messageData by subscription id."""

    def __init__(self, ws: ClientConnection) -> None:
        self.ws = ws
        assert self.ws.subprotocol == SUBPROTOCOL
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self.advertised: list[dict[str, Any]] = []
        """Every channel ever advertised, in the order the server sent them."""
        self.messages: dict[int, list[tuple[int, bytes]]] = {}
        self._next_sub = 1
        self._subs: dict[int, int] = {}
        self._retries = 0

    def pump(self, until: Callable[[], bool], timeout: float = DEADLINE_S) -> bool:
        """Read frames until ``until()`` holds (True) or ``timeout`` s pass (False)."""
        deadline = time.monotonic() + timeout
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                frame = self.ws.recv(timeout=min(left, 0.2))
            except TimeoutError:
                continue
            except ConnectionClosed:
                return until()
            self._handle(frame)
        return True

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, bytes):
            if frame[0] == OP_MESSAGE_DATA:
                sub_id, stamp = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(sub_id, []).append((stamp, frame[13:]))
            return
        msg = json.loads(frame)
        if msg["op"] == "serverInfo":
            self.server_info = msg
        elif msg["op"] == "advertise":
            for ch in msg["channels"]:
                self.channels[ch["topic"]] = ch
                self.advertised.append(ch)
        elif msg["op"] == "unadvertise":
            gone = set(msg["channelIds"])
            self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
        elif msg["op"] == "status" and str(msg.get("message", "")).startswith(UNKNOWN_CHANNEL):
            # the SDK server can refuse a subscribe sent right after the advertisement
            # (its client's channel map lags the advertise frame): subscribe again
            channel_id = int(str(msg["message"])[len(UNKNOWN_CHANNEL):])
            for sub_id, ch_id in self._subs.items():
                if ch_id == channel_id and self._retries < 100:
                    self._retries += 1
                    self._send_subscribe(sub_id, ch_id)

    def subscribe(self, topic: str) -> int:
        sub_id, self._next_sub = self._next_sub, self._next_sub + 1
        channel_id = self.channels[topic]["id"]
        self._subs[sub_id] = channel_id
        self._send_subscribe(sub_id, channel_id)
        return sub_id

    def _send_subscribe(self, sub_id: int, channel_id: int) -> None:
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": sub_id, "channelId": channel_id}]}))

    def payloads(self, sub_id: int) -> list[bytes]:
        return [p for _, p in self.messages.get(sub_id, [])]


@contextlib.contextmanager
def open_viewer(url: str) -> Iterator[Viewer]:
    offered = [Subprotocol(p) for p in OFFERED]
    with connect(url, subprotocols=offered, open_timeout=DEADLINE_S) as ws:
        yield Viewer(ws)


# --- fixtures -------------------------------------------------------------------------------


@pytest.fixture
def hub() -> Iterator[tuple[str, ZenohBus]]:
    """The publishing side: a Zenoh session listening on a free loopback port."""
    ep = free_endpoint()
    bus = ZenohBus(TransportConfig(listen=(ep,), connect=()), NS)
    try:
        yield ep, bus
    finally:
        bus.close()


def bridge_bus(ep: str) -> ZenohBus:
    return ZenohBus(TransportConfig(connect=(ep,), listen=(free_endpoint(),)), NS)


def publish_until_advertised(
    pub: ZenohBus, viewer: Viewer, topic: tp.Topic[Any], make: Callable[[int], Any]
) -> int:
    """Publish until the bridge advertises the topic's key (Zenoh routes form on the first
    samples); returns how many were published."""
    key = pub.key(topic)
    deadline = time.monotonic() + DEADLINE_S
    i = 0
    while time.monotonic() < deadline:
        pub.publish(topic, make(i))
        i += 1
        if viewer.pump(lambda: key in viewer.channels, timeout=0.1):
            return i
    raise AssertionError(f"{key} was not advertised within {DEADLINE_S} s")


# --- tests ----------------------------------------------------------------------------------


def test_viewer_gets_scan_bytes_with_registry_schema_and_late_viewer_gets_map(
    hub: tuple[str, ZenohBus],
) -> None:
    ep, pub = hub
    the_map = grid()
    pub.publish(tp.MAP, the_map)  # before the bridge exists: fetched by its start-up query
    bus = bridge_bus(ep)
    # the start-up query returns as soon as the map's answer arrives; the timeout is only
    # its bound, generous for a loaded machine (the default 1 s has been too short)
    bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=0, latched_timeout_s=DEADLINE_S / 3),
                            namespace=NS)
    viewers = contextlib.ExitStack()
    try:
        bridge.start()
        assert bridge.url.startswith(f"ws://{HOST}:") and bridge.port > 0
        first = viewers.enter_context(open_viewer(bridge.url))
        assert first.pump(lambda: first.server_info is not None)
        assert first.server_info is not None and first.server_info["name"] == "antfield"

        publish_until_advertised(pub, first, tp.SCAN, scan)
        scan_key, map_key = pub.key(tp.SCAN), pub.key(tp.MAP)
        assert scan_key == f"antfield/{NS}/scan"  # channels are named by the full key
        ch = first.channels[scan_key]
        assert ch["schemaName"] == tp.SCAN.schema_name == "foxglove.LaserScan"
        assert ch["schemaEncoding"] == "protobuf" and ch["encoding"] == "protobuf"
        assert_advertised(ch, tp.SCAN)

        sub = first.subscribe(scan_key)
        sent: list[bytes] = []
        deadline = time.monotonic() + DEADLINE_S
        # the first samples after a subscribe may precede it: publish until one arrives
        while not first.payloads(sub) and time.monotonic() < deadline:
            msg = scan(1000 + len(sent))
            sent.append(wire(msg, tp.SCAN))
            pub.publish(tp.SCAN, msg)
            first.pump(lambda: bool(first.payloads(sub)), timeout=0.1)
        assert first.payloads(sub), "no scan reached the viewer"
        # from now on every scan arrives, byte-identical and in order
        more = [scan(2000 + i) for i in range(20)]
        for msg in more:
            sent.append(wire(msg, tp.SCAN))
            pub.publish(tp.SCAN, msg)
        assert first.pump(lambda: first.payloads(sub)[-1:] == sent[-1:])
        got = first.payloads(sub)
        assert all(p in sent for p in got)
        assert got[-20:] == sent[-20:]
        # decoded against the advertised schema by google.protobuf: no return stays +inf
        files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(ch["schema"]))
        pool = descriptor_pool.DescriptorPool()
        for f in files.file:
            pool.Add(f)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.LaserScan"))
        assert list(cls.FromString(got[-1]).ranges) == [2020.0, 2.0, float("inf")]
        stamps = [s for s, _ in first.messages[sub]]
        assert all(abs(s - time.time_ns()) < 60e9 for s in stamps)  # receive time, wall clock

        # the map came from the start-up query: advertised with its schema, re-sent on subscribe
        assert first.pump(lambda: map_key in first.channels)
        assert first.channels[map_key]["schemaName"] == "foxglove.Grid"
        map_sub = first.subscribe(map_key)
        assert first.pump(lambda: bool(first.payloads(map_sub)))
        assert first.payloads(map_sub)[0] == wire(the_map, tp.MAP)

        # a new map, then a viewer that connects after it: it still gets the newest map
        new_map = convert.grid_from(GridMap(np.zeros((3, 5), dtype=bool)), T0 + 5)
        pub.publish(tp.MAP, new_map)
        new_bytes = wire(new_map, tp.MAP)
        assert first.pump(lambda: first.payloads(map_sub)[-1:] == [new_bytes])
        late = viewers.enter_context(open_viewer(bridge.url))
        assert late.pump(lambda: map_key in late.channels and scan_key in late.channels)
        late_sub = late.subscribe(map_key)
        assert late.pump(lambda: bool(late.payloads(late_sub)))
        assert late.payloads(late_sub) == [new_bytes]
        assert bridge.stats.resent.get(map_key, 0) >= 2
        assert bridge.channels()[scan_key] == "foxglove.LaserScan"
    finally:
        viewers.close()
        bridge.stop()
        bus.close()


# junk before any valid message (issue 14 §1): per topic, the junk kinds a careless or
# hostile publisher sends; the recorder's test uses the same three topics
JUNK_TOPICS = (tp.CLOCK_CONTROL, tp.PATH_BLOCKED, tp.SIM_TRUTH)


def junk_for(topic: tp.Topic[Any]) -> list[tuple[bytes, str, str]]:
    """(payload, encoding, counted as): JSON that is not the topic's message, in the
    topic's encoding; bytes of another encoding; JSON claiming another schema; a payload
    over the topic's limit."""
    enc = tp.encoding_for(topic)
    return [
        (b'{"junk": 1}', enc, "invalid"),
        (b"\x00junk", "text/plain", "invalid"),
        (b'{"junk": 2}', tp.encoding_for(tp.SCAN), "invalid"),
        (b"x" * (topic.max_payload_bytes + 1), enc, "too_large"),
    ]


def valid_for(topic: tp.Topic[Any], i: int) -> Any:
    if topic is tp.CLOCK_CONTROL:
        from stack.messages import antfield as af

        return af.ClockControl(stamp_ns=T0 + i, action="speed", speed=1.0 + i % 7)
    if topic is tp.PATH_BLOCKED:
        from stack.messages import antfield as af

        return af.PathBlocked(stamp_ns=T0 + i, plan_id=i, reason=f"blocked {i}")
    return fg.PoseInFrame(timestamp=fg.Time.from_ns(T0 + i), frame_id="map", pose=fg.Pose())


def test_junk_before_any_valid_message_never_makes_a_channel(
    hub: tuple[str, ZenohBus],
) -> None:
    """Junk on three registered topics before any valid message: counted per key as
    invalid / too_large with a reason, never advertised; the first valid message then
    makes the channel with the registry's schema, and the viewer gets only valid
    messages on it, junk published meanwhile included. Every wait is on the bridge's
    counters or the viewer's frames, per key: nothing depends on which topic's samples
    arrive first."""
    ep, pub = hub
    bus = bridge_bus(ep)
    bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=0, latched_timeout_s=0.05),
                            namespace=NS)
    viewers = contextlib.ExitStack()
    keys = {t.name: pub.key(t) for t in JUNK_TOPICS}
    try:
        bridge.start()
        v = viewers.enter_context(open_viewer(bridge.url))
        assert v.pump(lambda: v.server_info is not None)

        def junk_counted(st: Any) -> bool:
            return all(st.invalid.get(k, 0) >= 3 and st.too_large.get(k, 0) >= 1
                       for k in keys.values())

        # publish junk until the bridge has counted every kind on every key (the first
        # samples can be lost while Zenoh's routes form)
        deadline = time.monotonic() + DEADLINE_S
        while not bridge.wait_for(junk_counted, timeout=0.2):
            assert time.monotonic() < deadline, f"junk not counted: {bridge.stats.as_dict()}"
            for topic in JUNK_TOPICS:
                for payload, enc, _ in junk_for(topic):
                    pub.publish_raw(keys[topic.name], payload, enc)
        for topic in JUNK_TOPICS:
            key = keys[topic.name]
            assert key not in bridge.channels(), "junk made a channel"
            assert bridge.stats.forwarded.get(key, 0) == 0
            assert bridge.stats.reasons[key], "the reason is kept"
        totals = bridge.stats.totals()
        assert totals["invalid"] >= 9 and totals["too_large"] >= 3
        assert totals["listed"] == totals["invalid"] + totals["too_large"]
        assert v.pump(lambda: bridge.diagnostics_key in v.channels)
        assert_advertised(v.channels[bridge.diagnostics_key], tp.RECORDER_REJECTED)

        # the first valid message makes the channel, with the registry's schema
        first_valid: dict[str, set[bytes]] = {}
        for topic in JUNK_TOPICS:
            n = publish_until_advertised(pub, v, topic, partial_valid(topic))
            first_valid[topic.name] = {wire(valid_for(topic, i), topic) for i in range(n)}
            assert_advertised(v.channels[keys[topic.name]], topic)
            assert bridge.channels()[keys[topic.name]] == topic.schema_name

        # valid and junk interleaved on a subscribed channel: only the valid ones arrive
        for topic in JUNK_TOPICS:
            key = keys[topic.name]
            sub = v.subscribe(key)
            sent = set(first_valid[topic.name])  # those may still be on their way
            last = b""
            deadline = time.monotonic() + DEADLINE_S
            i = 1000
            while last not in v.payloads(sub) or len(v.payloads(sub)) < 5:
                assert time.monotonic() < deadline, f"{key}: {len(v.payloads(sub))} arrived"
                msg = valid_for(topic, i)
                i += 1
                last = wire(msg, topic)
                sent.add(last)
                pub.publish(topic, msg)
                for payload, enc, _ in junk_for(topic):
                    pub.publish_raw(key, payload, enc)
                v.pump(lambda last=last, sub=sub: last in v.payloads(sub), timeout=0.1)
            assert set(v.payloads(sub)) <= sent, "a junk payload reached the viewer"

        # no schemaless advertisement of these keys, ever; one diagnostics channel
        for ch in v.advertised:
            if ch["topic"] in keys.values():
                assert ch["schemaName"] and ch["schema"], ch
        assert sum(1 for ch in v.advertised if ch["topic"] in keys.values()) == len(keys)
        assert set(v.channels) == {*keys.values(), bridge.diagnostics_key}
        assert sum(1 for ch in v.advertised if ch["topic"] == bridge.diagnostics_key) == 1
    finally:
        viewers.close()
        bridge.stop()
        bus.close()


def partial_valid(topic: tp.Topic[Any]) -> Callable[[int], Any]:
    return lambda i: valid_for(topic, i)


def test_the_node_status_counts_what_was_not_valid() -> None:
    """The bridge's node/status carries the invalid and too_large totals beside
    forwarded; in-memory bus, in-process node."""
    net = MemoryNetwork()
    pub, bus = InMemoryBus(NS, network=net), InMemoryBus(NS, network=net)
    node = FoxgloveBridgeNode(bus, FoxgloveBridgeParams(port=0, latched_timeout_s=0.05),
                              namespace=NS)
    try:
        node.setup()
        assert node.bridge is not None
        key = pub.key(tp.PATH_BLOCKED)
        for payload, enc, _ in junk_for(tp.PATH_BLOCKED):
            pub.publish_raw(key, payload, enc)
        assert node.bridge.wait_for(
            lambda st: st.invalid.get(key, 0) == 3 and st.too_large.get(key, 0) == 1, DEADLINE_S
        ), node.bridge.stats.as_dict()
        counters = node.status().counters
        assert counters["invalid"] == 3 and counters["too_large"] == 1
        assert counters["listed"] == 4
        assert counters["forwarded"] == 0 and counters["channels"] == 1  # the diagnostics
        assert node.bridge.channels() == {node.bridge.diagnostics_key: "antfield.RejectedSample"}
        pub.publish(tp.PATH_BLOCKED, valid_for(tp.PATH_BLOCKED, 1))
        assert node.bridge.wait_for(lambda st: st.forwarded.get(key, 0) == 1, DEADLINE_S)
        counters = node.status().counters
        assert counters["forwarded"] == 1 and counters["channels"] == 2
    finally:
        node.on_stop()
        pub.close()
        bus.close()


def test_the_viewer_gets_every_refusal_on_one_diagnostics_channel() -> None:
    """A viewer subscribed to the diagnostics channel gets one RejectedSample per refused
    sample, whatever key it came on, with its reason and at most 64 bytes of it; the
    junk keys get no channel. In-memory bus, real server."""
    from stack.messages import antfield as af

    net = MemoryNetwork()
    pub, bus = InMemoryBus(NS, network=net), InMemoryBus(NS, network=net)
    bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=0, latched_timeout_s=0.05),
                            namespace=NS)
    try:
        bridge.start()
        assert bridge.diagnostics_key == f"antfield/{NS}/recorder/rejected"
        with open_viewer(bridge.url) as v:
            assert v.pump(lambda: v.server_info is not None)
            first = pub.key(tp.CLOCK_CONTROL)
            pub.publish_raw(first, b"{", tp.encoding_for(tp.CLOCK_CONTROL))
            assert v.pump(lambda: bridge.diagnostics_key in v.channels)
            assert_advertised(v.channels[bridge.diagnostics_key], tp.RECORDER_REJECTED)
            sub = v.subscribe(bridge.diagnostics_key)
            sent: list[tuple[str, bytes, str]] = []
            deadline = time.monotonic() + DEADLINE_S
            # a subscription takes effect a moment after it is sent: junk until it lists
            while not v.payloads(sub):
                assert time.monotonic() < deadline, "no listing reached the viewer"
                pub.publish_raw(first, b"{", tp.encoding_for(tp.CLOCK_CONTROL))
                v.pump(lambda: bool(v.payloads(sub)), timeout=0.1)
            already = len(v.payloads(sub))
            for topic in JUNK_TOPICS:
                for payload, enc, kind in junk_for(topic):
                    pub.publish_raw(pub.key(topic), payload, enc)
                    sent.append((pub.key(topic), payload, kind))
            last_key, last_payload, _ = sent[-1]

            def all_listed() -> bool:
                """Every junk sample listed: at least as many listings, the last of them
                the last one sent (a "{" still in flight from the loop above may arrive
                after ``already`` was counted)."""
                got = v.payloads(sub)
                if len(got) < already + len(sent):
                    return False
                r = af.RejectedSample.model_validate_json(got[-1])
                return (r.key, r.size_bytes) == (last_key, len(last_payload))

            assert v.pump(all_listed)
            listed = [af.RejectedSample.model_validate_json(p) for p in v.payloads(sub)]
            tail = listed[-len(sent):]
            assert [(r.key, r.size_bytes, r.counted_as) for r in tail] == [
                (k, len(p), kind) for k, p, kind in sent]
            for r, (_, payload, _) in zip(tail, sent, strict=True):
                assert r.head == payload[: af.REJECTED_HEAD_BYTES] and r.reason
                assert len(r.reason) <= 2 * af.REJECTED_TEXT_CHARS
            assert set(v.channels) == {bridge.diagnostics_key}
            assert bridge.stats.totals()["forwarded"] == 0
    finally:
        bridge.stop()
        pub.close()
        bus.close()


def test_unregistered_and_changed_encodings_on_an_in_memory_bus() -> None:
    net = MemoryNetwork()
    pub, bus = InMemoryBus(NS, network=net), InMemoryBus(NS, network=net)
    bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=0, latched_timeout_s=0.05),
                            namespace=NS)
    viewers = contextlib.ExitStack()
    try:
        bridge.start()
        v = viewers.enter_context(open_viewer(bridge.url))
        key = f"antfield/{NS}/custom/thing"
        pub.publish_raw(key, b'{"a":1}', "application/json")
        assert v.pump(lambda: key in v.channels)
        assert v.channels[key]["encoding"] == "json"  # plain JSON, no registry schema
        sub = v.subscribe(key)
        deadline = time.monotonic() + DEADLINE_S
        # the first sample may reach the viewer late (it was published before the
        # subscription): publish the second until it arrives
        while b'{"a":2}' not in v.payloads(sub) and time.monotonic() < deadline:
            pub.publish_raw(key, b'{"a":2}', "application/json")
            v.pump(lambda: b'{"a":2}' in v.payloads(sub), timeout=0.1)
        assert b'{"a":2}' in v.payloads(sub)
        # the same key with another encoding is refused, binary payloads are never advertised
        pub.publish_raw(key, b"\x00\x01", "application/octet-stream")
        pub.publish_raw(f"antfield/{NS}/blob", b"\x00\x01", "application/octet-stream")
        done = threading.Event()

        def refused() -> bool:
            if len(bridge.stats.refused) == 2:
                done.set()
            return done.is_set()

        assert v.pump(refused)
        assert f"antfield/{NS}/blob" not in v.channels
    finally:
        viewers.close()
        bridge.stop()
        pub.close()
        bus.close()


def test_full_queue_drops_the_oldest_and_counts_it() -> None:
    bus = InMemoryBus(NS)
    bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=0, queue_size=2), namespace=NS)
    try:
        # not started: the relay thread is not draining, so the third sample evicts the first
        for i in range(3):
            bridge._on_raw(bus_raw(f"antfield/{NS}/scan", i))
        assert bridge.stats.dropped == {f"antfield/{NS}/scan": 1}
        assert [r.payload for r in bridge._queue] == [b"1", b"2"]
    finally:
        bridge.stop()
        bus.close()


def bus_raw(key: str, i: int) -> Any:
    from stack.transport.samples import RawSample

    return RawSample(key, str(i).encode(), tp.encoding_for("scan"), None, time.time_ns())


def test_the_node_process_prints_its_url_and_stops_on_sigint(
    hub: tuple[str, ZenohBus],
) -> None:
    ep, pub = hub
    with socket.socket() as s:
        s.bind((HOST, 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "view", "--namespace", NS, "--port", str(port),
         "--connect", ep, "--listen", free_endpoint()],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    viewers = contextlib.ExitStack()
    try:
        assert proc.stdout is not None
        lines: list[str] = []
        ready = threading.Event()

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line.rstrip("\n"))
                if line.startswith(READY_PREFIX):
                    ready.set()

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        # a deadline, not a pause: a cold start (imports, the Zenoh session) on a loaded
        # 2-core machine has taken over 20 s
        assert ready.wait(90.0), f"no ready line: {lines}"
        url = f"ws://{HOST}:{port}"
        assert any(url in line and "Foxglove WebSocket" in line for line in lines)
        layout = ROOT / "out" / "foxglove" / f"antfield-{NS}.json"
        assert any(f"Import from file -> {layout.relative_to(ROOT)}" in line for line in lines)
        assert f'"antfield/{NS}/scan"' in layout.read_text(), "the layout names this namespace"
        with open_viewer(url) as v:
            publish_until_advertised(pub, v, tp.SCAN, scan)
            assert v.channels[pub.key(tp.SCAN)]["schemaName"] == "foxglove.LaserScan"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(DEADLINE_S) == 0
        reader.join(DEADLINE_S)
        assert any(line.startswith("relayed ") for line in lines)
    finally:
        viewers.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5.0)


def test_the_node_refuses_a_bad_namespace(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--namespace", "a/b", "--for", "1", "--name", "x"]) == 2
    err = capsys.readouterr().err.strip()
    assert "namespace" in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_the_node_relays_every_namespace_unless_given_one(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Without --namespace the node relays antfield/** (its own token and status in
    default); with one, only antfield/NS/**. Run in-process on an in-memory bus."""
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for argv, expr in (([], "antfield/**"), (["--namespace", NS], f"antfield/{NS}/**")):
            bus = InMemoryBus(NS if argv else "default")
            assert main([*argv, "--port", "0", "--for", "0.2",
                         "--params-json", '{"latched_timeout_s": 0.05}'], bus=bus) == 0
            assert bus.closed
            out = capsys.readouterr().out.splitlines()
            ready = [line for line in out if line.startswith(READY_PREFIX)]
            assert len(ready) == 1 and ready[0].endswith(f" keys={expr}"), out
            assert out[-1].startswith("relayed "), out
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def test_port_and_queue_size_flags_fold_into_the_parameters() -> None:
    from stack.nodes.base import build_parser

    args = build_parser(FoxgloveBridgeNode).parse_args(
        ["--port", "0", "--queue-size", "7", "--params-json", '{"port": 1, "server_name": "x"}'])
    assert FoxgloveBridgeNode.params_from_args(args) == FoxgloveBridgeParams(
        port=0, queue_size=7, server_name="x")
    assert args.namespace is None  # every namespace


def test_a_port_in_use_is_one_transport_error() -> None:
    from stack.errors import TransportError

    bus = InMemoryBus(NS)
    with socket.socket() as s:
        s.bind((HOST, 0))
        s.listen()
        port = s.getsockname()[1]
        bridge = FoxgloveBridge(bus, FoxgloveBridgeParams(port=port), namespace=NS)
        try:
            with pytest.raises(TransportError, match=f"{HOST}:{port}.*in use"):
                bridge.start()
        finally:
            bridge.stop()
            bus.close()
