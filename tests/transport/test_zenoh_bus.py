"""ZenohBus between real Zenoh sessions on explicit loopback endpoints (no multicast).

Every wait is on an event with a timeout. A publication once ``wait_for_subscribers``
is true arrives; where a test does not wait for matching, a first delivery is confirmed
by re-publishing until it arrives (``deliver``); everything after is exact.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
import zenoh.ext

from stack.errors import ConfigError, TransportError
from stack.messages import Message, convert
from stack.messages import topics as tp
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from stack.transport import zenoh_bus
from stack.transport.config import (
    HUB_ENDPOINT,
    TransportConfig,
    parse_cfg,
    transport_config_from_argv,
)
from stack.transport.liveliness import NodeEvent
from stack.transport.samples import RawSample
from stack.transport.subscriptions import RawSubscription, Subscription
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import wait_until

ROOT = Path(__file__).resolve().parents[2]
T0 = 1_700_000_000_000_000_000


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture
def hub() -> Iterator[tuple[str, ZenohBus]]:
    ep = free_endpoint()
    bus = ZenohBus(TransportConfig(listen=(ep,), connect=()), "t")
    try:
        yield ep, bus
    finally:
        bus.close()


def peer(ep: str) -> ZenohBus:
    return ZenohBus(TransportConfig(connect=(ep,)), "t")


def _raw_within(sub: RawSubscription, timeout: float) -> list[RawSample]:
    """What arrives on ``sub`` until nothing more comes for ``timeout`` s."""
    out = []
    while (raw := sub.get(timeout)) is not None:
        out.append(raw)
    return out


def deliver(pub: ZenohBus, topic: tp.Topic[Any], msg: Message, sub: Subscription[Any]) -> Any:
    """Publish until the subscription has a sample (route set-up), then return it."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        pub.publish(topic, msg)
        if sub.wait(0.05):
            got = sub.get(0.0)
            if got is not None:
                return got
    raise AssertionError(f"{topic.name}: nothing arrived within 5 s")


def test_pub_sub_between_two_sessions(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    with peer(ep) as b:
        assert a.open_s < 0.5 and b.open_s < 0.5  # scouting/delay 0
        sub = b.subscribe(tp.CMD_VEL)
        assert a.wait_for_subscribers(tp.CMD_VEL, 5.0)
        a.publish(tp.CMD_VEL, convert.command_from(Velocity(0.1, 0, 0), T0))
        first = sub.get(5.0)  # matched: the very first publication arrives
        assert first is not None
        assert first.raw.encoding == "application/json;antfield.VelocityCommand"
        assert first.timestamp_ns is not None and abs(first.timestamp_ns - time.time_ns()) < 5e9
        sub.drain()
        for i in range(20):
            a.publish(tp.CMD_VEL, convert.command_from(Velocity(float(i), 0, 0), T0 + i))
        got: list[float] = []
        while len(got) < 20:
            s = sub.get(5.0)
            assert s is not None, f"only {len(got)} of 20 arrived"
            got.append(s.msg.vx)
        assert got == [float(i) for i in range(20)]  # reliable, in order
        assert b.peers() and a.peers()


def test_wait_for_subscribers_is_false_until_one_matches(hub: tuple[str, ZenohBus]) -> None:
    """Regression: ``matching_status`` is a MatchingStatus object, always truthy, so the
    wait used to report a match at once, with nobody subscribed."""
    ep, a = hub
    t = time.monotonic()
    assert not a.wait_for_subscribers(tp.GOAL, 0.2)
    assert time.monotonic() - t >= 0.15
    with peer(ep) as b:
        b.subscribe(tp.GOAL, latched=False)
        assert a.wait_for_subscribers(tp.GOAL, 5.0)


def test_direct_mode_runs_handlers_on_the_node_thread(hub: tuple[str, ZenohBus]) -> None:
    """``subscribe(..., wake=event)`` on Zenoh: the Zenoh callback queues and sets the
    event, and the handler runs in ``run_pending`` on the thread that waited (the
    controller's scan path: one hand-off, no dispatcher thread)."""
    ep, a = hub
    with peer(ep) as b:
        wake = threading.Event()
        seen: list[tuple[float, str]] = []
        b.subscribe(
            tp.CMD_VEL, lambda s: seen.append((s.msg.vx, threading.current_thread().name)),
            wake=wake,
        )
        assert a.wait_for_subscribers(tp.CMD_VEL, 5.0)
        deadline = time.monotonic() + 5.0
        while not seen and time.monotonic() < deadline:
            a.publish(tp.CMD_VEL, convert.command_from(Velocity(1.0, 0, 0), T0))
            if wake.wait(0.05):
                wake.clear()
                b.run_pending()
        assert seen and {name for _, name in seen} == {threading.current_thread().name}
        assert not b.dispatcher.started  # no dispatcher thread was ever needed


def test_callback_mode_and_latency(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    with peer(ep) as b:
        arrived = threading.Event()
        lat_ns: list[int] = []

        def on_odom(s: Any) -> None:
            lat_ns.append(time.time_ns() - s.msg.stamp_ns)
            arrived.set()

        b.subscribe(tp.ODOM, on_odom)
        probe = b.subscribe(tp.ODOM)
        deliver(a, tp.ODOM, convert.odometry_from(Pose2D(0, 0), Velocity(), T0), probe)
        assert arrived.wait(5.0)
        lat_ns.clear()
        for _ in range(50):
            arrived.clear()
            a.publish(tp.ODOM, convert.odometry_from(Pose2D(1, 2), Velocity(), time.time_ns()))
            assert arrived.wait(5.0)
        lat_ns.sort()
        assert lat_ns[len(lat_ns) // 2] < 20_000_000  # loopback: well under 20 ms


def test_latched_late_joiner(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    grid = convert.grid_from(GridMap(np.eye(4, dtype=bool)), T0)
    a.publish(tp.MAP, grid)  # nobody is listening yet
    with peer(ep) as b:
        got = b.get_latched(tp.MAP, timeout=2.0)
        assert got is not None and got.msg == grid and got.raw.latched
        sub = b.subscribe(tp.MAP)  # asks once on subscribe
        first = sub.get(5.0)
        assert first is not None and first.msg == grid
        assert b.get_latched(tp.PATH, timeout=0.2) is None


def test_late_joiner_gets_latched_through_advanced_subscriber(hub: tuple[str, ZenohBus]) -> None:
    """The bus's latched publisher is a ``zenoh.ext`` AdvancedPublisher with a cache and
    publisher detection, and its latched subscription an AdvancedSubscriber with history:
    each interoperates with the plain ``zenoh.ext`` API in a session that joined late."""
    ep, a = hub
    grid = convert.grid_from(GridMap(np.eye(4, dtype=bool)), T0)
    a.publish(tp.MAP, grid)
    got: list[bytes] = []
    arrived = threading.Event()

    def on_sample(sample: Any) -> None:
        got.append(sample.payload.to_bytes())
        arrived.set()

    with peer(ep) as b:  # only for its session: a plain advanced subscriber on it
        zsub = zenoh.ext.declare_advanced_subscriber(
            b._session, a.key(tp.MAP), on_sample,
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
        )
        assert arrived.wait(5.0) and got == [tp.encode(grid)]
        zsub.undeclare()
    with peer(ep) as c:  # a plain advanced publisher with a cache; the bus joins late
        zpub = zenoh.ext.declare_advanced_publisher(
            c._session, a.key(tp.PATH), cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
            sample_miss_detection=zenoh.ext.MissDetectionConfig(),
        )
        path = convert.path_from([(0, 0), (1, 1)], T0, planner="astar")
        zpub.put(tp.encode(path), encoding=tp.encoding_for(tp.PATH))
        with peer(ep) as late:
            first = late.subscribe(tp.PATH).get(5.0)
            assert first is not None and first.msg == path and first.raw.latched
        zpub.undeclare()


def test_missed_samples_of_a_congested_subscriber_are_counted(
    hub: tuple[str, ZenohBus], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The subscriber session's Zenoh callback is held while the publisher sends large
    scans (congestion DROP): the link backs up and the publisher drops samples. Once the
    callback is released, the next sample shows the gap in the publisher's sequence
    numbers: the typed subscription (an AdvancedSubscriber's sample-miss listener) and the
    raw one (the bus's own count) each count it, and every sample published after the
    first is either received or missed."""
    ep, a = hub
    with peer(ep) as b:
        key = a.key(tp.SCAN)
        typed = b.subscribe(tp.SCAN, queue_size=4)
        raw = b.subscribe_raw(key, queue_size=4)
        assert a.wait_for_subscribers(tp.SCAN, 5.0)
        scan = convert.scan_from(ScanData(np.ones(4, dtype=np.float32), -1.0, 0.5, 10.0), T0)
        a.publish(tp.SCAN, scan)
        assert typed.wait(5.0) and raw.wait(5.0)  # both know the publisher now
        held, release = threading.Event(), threading.Event()
        real_raw_of = zenoh_bus._raw_of

        def held_raw_of(sample: Any, *args: Any) -> Any:
            if not held.is_set():
                held.set()
                release.wait(10.0)
            return real_raw_of(sample, *args)

        monkeypatch.setattr(zenoh_bus, "_raw_of", held_raw_of)
        a.publish(tp.SCAN, scan)
        assert held.wait(5.0)
        big, n_big = b"x" * 200_000, 800
        for _ in range(n_big):
            a.publish_raw(key, big, tp.encoding_for(tp.SCAN))
        release.set()
        # the backlog drains: small probes (dropped too while the link is still full)
        # until one comes through, then a final scan that nothing is queued behind
        probe = tp.encode(scan)
        n_probes, deadline = 0, time.monotonic() + 20.0
        while True:
            assert time.monotonic() < deadline, "the link never drained"
            a.publish_raw(key, probe, tp.encoding_for(tp.SCAN))
            n_probes += 1
            if any(r.payload == probe for r in _raw_within(raw, 0.1)):
                break
        final = convert.scan_from(ScanData(np.zeros(4, dtype=np.float32), -1.0, 0.5, 10.0), T0 + 1)
        a.publish(tp.SCAN, final)
        while (r := raw.get(15.0)) is None or r.payload != tp.encode(final):
            assert r is not None, "the final scan never arrived (raw)"
        while (s := typed.latest(15.0)) is None or s.msg != final:
            assert s is not None, "the final scan never arrived (typed)"
        after_first = 1 + n_big + n_probes + 1  # the held one, the big ones, probes, final
        names = ("scan", f"raw:{key}")

        def accounted() -> bool:
            return all(b.stats[n].received + b.stats[n].missed == 1 + after_first for n in names)

        # zenoh-ext's miss listener can report a large gap after the sample behind it has
        # been delivered, so the typed count is awaited rather than read at once
        try:
            wait_until(accounted, 10.0)
        except AssertionError:
            raise AssertionError({n: b.stats[n] for n in names}) from None
        for name in names:
            assert b.stats[name].missed > 0, f"{name}: nothing dropped; publish more, larger scans"
        assert b.stats["scan"].missed == b.stats[f"raw:{key}"].missed
        assert b.missed() == {key: 2 * b.stats["scan"].missed}


def test_garbage_counted_and_next_message_arrives(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    with peer(ep) as b:
        sub = b.subscribe(tp.GOAL, latched=False)
        deliver(a, tp.GOAL, convert.goal_from((1, 1), T0), sub)
        key = a.key(tp.GOAL)
        a.publish_raw(key, b"\xff\xfe not json", tp.encoding_for(tp.GOAL))
        a.publish_raw(key, b'{"x": 1}', tp.encoding_for(tp.GOAL))
        a.publish(tp.GOAL, convert.goal_from((3, 4), T0, goal_id=9))
        got = sub.get(5.0)
        assert got is not None and got.msg.goal_id == 9
        assert b.stats["goal"].decode_errors == 2


def test_a_too_large_payload_is_counted_before_it_is_copied(hub: tuple[str, ZenohBus]) -> None:
    """The subscription's Zenoh callback checks the size first: the 36 MB path that froze
    the demo is counted as too_large, never queued, and the next path arrives."""
    ep, a = hub
    with peer(ep) as b:
        sub = b.subscribe(tp.PATH, latched=False)
        everything = b.subscribe_raw(a.key(tp.PATH))
        first = convert.path_from([(0, 0), (1, 1)], T0, planner="p")
        deliver(a, tp.PATH, first, sub)
        received = b.stats["path"].received
        a.publish_raw(a.key(tp.PATH), b"[" * (36 * 1024 * 1024), tp.encoding_for(tp.PATH))
        a.publish(tp.PATH, convert.path_from([(0, 0), (2, 2)], T0, planner="p", plan_id=7))
        got = sub.get(10.0)
        assert got is not None and got.msg.plan_id == 7
        st = b.stats["path"]
        assert (st.too_large, st.decode_errors, st.received - received) == (1, 0, 2)
        assert sub.pending == 0
        sizes = [len(r.payload) for r in _raw_within(everything, 1.0)]
        assert 36 * 1024 * 1024 in sizes  # a raw subscription (the recorder) still gets it


def test_liveliness_token_appears_and_vanishes_on_close(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    events: list[NodeEvent] = []
    up, down = threading.Event(), threading.Event()

    def on_node(e: NodeEvent) -> None:
        events.append(e)
        (up if e.alive else down).set()

    a.watch_nodes(on_node)
    c = peer(ep)
    try:
        c.declare_node("planner")
        assert up.wait(5.0)
        assert [e.name for e in a.list_nodes(timeout=1.0)] == ["planner"]
    finally:
        t = time.monotonic()
        c.close()
    assert down.wait(1.0), "token did not vanish within 1 s of the session closing"
    assert time.monotonic() - t < 1.0
    assert [(e.namespace, e.name, e.alive) for e in events] == [
        ("t", "planner", True), ("t", "planner", False),
    ]


CHILD = """
import sys, time
from stack.messages import convert
from stack.messages.topics import ODOM
from stack.nav.interfaces import Pose2D, Velocity
from stack.transport.config import TransportConfig
from stack.transport.zenoh_bus import ZenohBus
bus = ZenohBus(TransportConfig(connect=(sys.argv[1],)), "t")
bus.advertise(ODOM)
bus.declare_node("rover")
print("up", flush=True)
while True:
    bus.publish(ODOM, convert.odometry_from(Pose2D(1.0, 2.0), Velocity(), time.time_ns()))
    time.sleep(0.01)
"""


def test_other_process_and_sigkill_is_noticed(hub: tuple[str, ZenohBus]) -> None:
    ep, a = hub
    down = threading.Event()
    up = threading.Event()
    a.watch_nodes(lambda e: (up if e.alive else down).set())
    sub = a.subscribe(tp.ODOM)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, ep], cwd=ROOT, env=env, stdout=subprocess.PIPE
    )
    try:
        assert up.wait(20.0), "child node never appeared"
        got = sub.get(10.0)
        assert got is not None and got.msg.pose.x == 1.0
        t = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        assert down.wait(1.0), "SIGKILLed node still alive after 1 s"
        assert time.monotonic() - t < 1.0
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()


# --- configuration --------------------------------------------------------------------------


def test_default_config() -> None:
    tc = TransportConfig()
    assert tc.endpoints() == ((HUB_ENDPOINT,), ("tcp/127.0.0.1:0",))
    conf = tc.to_zenoh()
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("scouting/delay")) == 0
    assert json.loads(conf.get_json("timestamping/enabled")) is True
    assert json.loads(conf.get_json("connect/endpoints")) == [HUB_ENDPOINT]
    hub_cfg = TransportConfig(listen=(HUB_ENDPOINT,))
    assert hub_cfg.endpoints() == ((), (HUB_ENDPOINT,))  # never connects to itself


def test_of_two_listening_peers_one_dials() -> None:
    """A listening peer dials only peers of a smaller Zenoh id; one that listens nowhere
    (nobody could dial it) keeps Zenoh's default of dialling every peer it learns of."""
    strategy = "scouting/gossip/autoconnect_strategy"
    listening = json.loads(TransportConfig().to_zenoh().get_json(strategy))
    assert listening["peer"] == {"to_router": "always", "to_peer": "greater-zid"}
    deaf = json.loads(TransportConfig(listen=()).to_zenoh().get_json(strategy))
    assert deaf is None or deaf.get("peer", {}).get("to_peer") != "greater-zid"


def test_flags_to_config(tmp_path: Path) -> None:
    tc = transport_config_from_argv(
        [
            "--mode", "client", "--connect", "tcp/10.0.0.1:7447",
            "--cfg", "transport/link/tx/lease:2000", "--cfg", "metadata:{name: 'rover'}",
        ]
    )
    assert tc.mode == "client" and tc.endpoints() == (("tcp/10.0.0.1:7447",), ())
    conf = tc.to_zenoh()
    assert json.loads(conf.get_json("transport/link/tx/lease")) == 2000
    assert json.loads(conf.get_json("mode")) == "client"
    assert parse_cfg("connect/endpoints:[\"tcp/1.2.3.4:7447\"]") == (
        "connect/endpoints", '["tcp/1.2.3.4:7447"]',
    )
    with pytest.raises(ConfigError, match="KEY:VALUE"):
        parse_cfg("novalue")
    with pytest.raises(ConfigError, match="--cfg"):
        TransportConfig(cfg=("no/such/key:1",)).to_zenoh()


def test_json5_config_file(tmp_path: Path) -> None:
    path = tmp_path / "z.json5"
    path.write_text(
        "{\n  // a comment, JSON5 style\n  mode: 'peer',\n"
        "  scouting: { multicast: { enabled: false }, delay: 0, },\n}\n"
    )
    ep = free_endpoint()
    tc = TransportConfig(zenoh_config=path, listen=(ep,), connect=())
    conf = tc.to_zenoh()
    assert json.loads(conf.get_json("listen/endpoints")) == [ep]
    with ZenohBus(tc, "t") as bus:
        assert bus.zid
    with pytest.raises(ConfigError, match="no such file"):
        TransportConfig(zenoh_config=tmp_path / "missing.json5").to_zenoh()
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="not a valid Zenoh JSON5"):
        TransportConfig(zenoh_config=bad).to_zenoh()


def test_timestamping_is_on_in_every_config(tmp_path: Path) -> None:
    """The advanced publishers' caches and the samples' timestamps need it; Zenoh's own
    default (and its template's per-mode value) is off for peers."""
    path = tmp_path / "z.json5"
    for body in ("{ mode: 'peer' }",
                 "{ timestamping: { enabled: { router: true, peer: false, client: false } } }"):
        path.write_text(body)
        conf = TransportConfig(zenoh_config=path, connect=()).to_zenoh()
        assert json.loads(conf.get_json("timestamping/enabled")) is True
    path.write_text("{ timestamping: { enabled: false } }")
    with pytest.raises(ConfigError, match="timestamping/enabled is false"):
        TransportConfig(zenoh_config=path).to_zenoh()
    with pytest.raises(ConfigError, match="timestamping/enabled is false"):
        TransportConfig(cfg=("timestamping/enabled:false",)).to_zenoh()


def test_client_without_router_is_a_transport_error() -> None:
    with pytest.raises(TransportError, match="could not open a Zenoh session"):
        ZenohBus(TransportConfig(mode="client", connect=(free_endpoint(),)))


def test_clients_reach_each_other_through_a_router() -> None:
    """The multi-machine layout: a router (a ``zenohd`` stands in the same place) and
    two client sessions that only know its endpoint. Samples, a latched late-joiner
    answer and liveliness all cross the router; clients never talk to each other
    directly, so this fails if routing does."""
    ep = free_endpoint()
    with ZenohBus(TransportConfig(mode="router", listen=(ep,), connect=()), "t"):
        client = TransportConfig(mode="client", connect=(ep,))
        with ZenohBus(client, "t") as a:
            grid = convert.grid_from(GridMap(np.eye(3, dtype=bool)), T0)
            a.publish(tp.MAP, grid)  # latched: b asks for it when it joins
            a.declare_node("pub_node")
            with ZenohBus(client, "t") as b:
                got = b.get_latched(tp.MAP, timeout=5.0)
                assert got is not None and got.msg == grid
                odom = b.subscribe(tp.ODOM)
                msg = convert.odometry_from(Pose2D(3, 4), Velocity(0.5), T0)
                assert deliver(a, tp.ODOM, msg, odom).msg == msg
                assert [e.name for e in b.list_nodes(timeout=2.0)] == ["pub_node"]
