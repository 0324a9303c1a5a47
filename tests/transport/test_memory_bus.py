"""InMemoryBus: the node-test bus has the semantics of the real one, deterministically."""

from __future__ import annotations

import logging
import queue
import threading

import numpy as np
import pytest
import zenoh

from stack.errors import TransportError, UnknownName
from stack.messages import convert
from stack.messages import topics as tp
from stack.messages.antfield import Odometry
from stack.messages.foxglove import Grid
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, Velocity
from stack.transport.liveliness import NodeEvent
from stack.transport.memory import InMemoryBus, MemoryNetwork, key_matches
from stack.transport.protocol import Bus
from stack.transport.samples import Sample

T0 = 1_700_000_000_000_000_000


def odom(x: float, stamp: int = T0) -> Odometry:
    return convert.odometry_from(Pose2D(x, 0.0, 0.0), Velocity(), stamp)


def grid_msg(n: int) -> Grid:
    return convert.grid_from(GridMap(np.zeros((2, n), dtype=bool)), T0)


@pytest.fixture
def net() -> MemoryNetwork:
    return MemoryNetwork()


def test_publish_then_get(net: MemoryNetwork) -> None:
    bus: Bus = InMemoryBus(network=net)
    other = InMemoryBus(network=net)
    sub = other.subscribe(tp.ODOM)
    assert sub.poll() is None and not other.wait(0.0)
    bus.publish("odom", odom(1.0))
    assert other.wait(0.0)
    sample = sub.get(0.0)
    assert isinstance(sample, Sample) and sample.msg == odom(1.0)
    assert sample.key == "antfield/default/odom"
    assert sample.raw.encoding == "application/json;antfield.Odometry"
    assert sample.timestamp_ns is not None and sample.timestamp_ns > T0
    assert bus.stats["odom"].published == 1 and other.stats["odom"].decoded == 1


def test_callback_runs_inside_publish(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)
    seen: list[float] = []
    bus.subscribe(tp.ODOM, lambda s: seen.append(s.msg.pose.x))
    bus.publish(tp.ODOM, odom(2.0))
    assert seen == [2.0]  # synchronous: delivered before publish returned


def test_queue_handler_and_overflow(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)
    q: queue.Queue[Sample[Odometry]] = queue.Queue(maxsize=2)
    bus.subscribe(tp.ODOM, q)
    for i in range(4):
        bus.publish(tp.ODOM, odom(float(i)))
    assert [q.get_nowait().msg.pose.x for _ in range(2)] == [0.0, 1.0]
    assert bus.stats["odom"].dropped == 2


def test_bounded_queue_keeps_newest(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)
    sub = bus.subscribe(tp.ODOM, queue_size=2)
    for i in range(5):
        bus.publish(tp.ODOM, odom(float(i)))
    assert [s.msg.pose.x for s in sub.drain()] == [3.0, 4.0]
    assert bus.stats["odom"].dropped == 3


def test_latest_skips_older(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)
    sub = bus.subscribe(tp.ODOM)
    for i in range(3):
        bus.publish(tp.ODOM, odom(float(i)))
    latest = sub.latest()
    assert latest is not None and latest.msg.pose.x == 2.0
    assert sub.pending == 0 and bus.stats["odom"].superseded == 2


def test_namespaces_and_remaps_isolate(net: MemoryNetwork) -> None:
    a = InMemoryBus("a", network=net)
    b = InMemoryBus("b", network=net)
    r = InMemoryBus("a", network=net, remaps={"odom": "odom_raw"})
    sub_b, sub_r = b.subscribe(tp.ODOM), r.subscribe(tp.ODOM)
    a.publish(tp.ODOM, odom(1.0))
    assert sub_b.poll() is None and sub_r.poll() is None
    assert r.key(tp.ODOM) == "antfield/a/odom_raw"
    with pytest.raises(UnknownName):
        InMemoryBus(network=net, remaps={"nope": "x"})


def test_garbage_is_counted_dropped_and_warned_once(
    net: MemoryNetwork, caplog: pytest.LogCaptureFixture
) -> None:
    bus = InMemoryBus(network=net, warn_interval_s=60.0)
    seen: list[Sample[Odometry]] = []
    bus.subscribe(tp.ODOM, seen.append)
    queued = bus.subscribe(tp.ODOM)
    key = bus.key(tp.ODOM)
    with caplog.at_level(logging.WARNING, logger="stack.transport"):
        bus.publish_raw(key, b"\x00garbage", tp.encoding_for(tp.ODOM))
        bus.publish_raw(key, b'{"stamp_ns": 1}', tp.encoding_for(tp.ODOM))
        bus.publish(tp.ODOM, odom(5.0))
        got = queued.get(0.0)
    assert [s.msg.pose.x for s in seen] == [5.0]
    assert got is not None and got.msg.pose.x == 5.0
    st = bus.stats["odom"]
    assert st.decode_errors == 4 and st.decoded == 2  # two subscribers, two bad payloads each
    assert "odom: invalid" in st.last_error
    warnings = [r for r in caplog.records if "dropped an invalid payload" in r.getMessage()]
    assert len(warnings) == 1  # rate-limited


def test_callback_exception_is_contained(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)

    def boom(_: Sample[Odometry]) -> None:
        raise RuntimeError("node bug")

    bus.subscribe(tp.ODOM, boom)
    bus.publish(tp.ODOM, odom(1.0))  # does not raise
    assert bus.stats["odom"].callback_errors == 1


def test_latched_late_joiner(net: MemoryNetwork) -> None:
    pub = InMemoryBus(network=net)
    pub.publish(tp.MAP, grid_msg(3))
    pub.publish(tp.MAP, grid_msg(4))
    late = InMemoryBus(network=net)
    sub = late.subscribe(tp.MAP)
    first = sub.get(0.0)
    assert first is not None and first.raw.latched and first.msg.column_count == 4
    assert sub.poll() is None  # only the current value, once
    got = late.get_latched(tp.MAP, timeout=0.1)
    assert got is not None and got.msg.column_count == 4
    assert late.get_latched(tp.ODOM, timeout=0.05) is None  # nothing latched there


def test_latched_no_duplicate_for_early_subscriber(net: MemoryNetwork) -> None:
    pub = InMemoryBus(network=net)
    early = InMemoryBus(network=net).subscribe(tp.PATH)
    path = convert.path_from([(0, 0), (1, 1)], T0, planner="astar")
    pub.publish(tp.PATH, path)
    second = InMemoryBus(network=net).subscribe(tp.PATH)
    assert [s.msg for s in early.drain()] == [path]
    assert [s.msg for s in second.drain()] == [path]


def test_declare_latched_on_any_topic(net: MemoryNetwork) -> None:
    pub = InMemoryBus(network=net)
    pub.declare_latched(tp.ODOM, odom(7.0))
    got = InMemoryBus(network=net).get_latched(tp.ODOM)
    assert got is not None and got.msg.pose.x == 7.0


def test_lost_samples_are_counted_as_missed(net: MemoryNetwork) -> None:
    """``MemoryNetwork.lose`` drops publications on the way, as a congested link does: a
    subscription that had the publisher's previous sample sees the gap in its sequence
    numbers at the next one (typed and raw alike); one that had nothing of it yet cannot
    tell. Samples a slow reader drops are ``dropped``, not missed."""
    pub = InMemoryBus(network=net)
    sub_bus = InMemoryBus(network=net)
    key = pub.key(tp.ODOM)
    typed = sub_bus.subscribe(tp.ODOM)
    raw = sub_bus.subscribe_raw(key)
    pub.publish(tp.ODOM, odom(0.0))
    net.lose(key, 3)
    for i in range(1, 4):
        pub.publish(tp.ODOM, odom(float(i)))  # lost
    late = InMemoryBus(network=net).subscribe(tp.ODOM)  # joins during the loss
    pub.publish(tp.ODOM, odom(4.0))
    assert [s.msg.pose.x for s in typed.drain()] == [0.0, 4.0]
    assert [r.key for r in raw.drain()] == [key, key]
    assert sub_bus.stats["odom"].missed == 3 and sub_bus.stats[f"raw:{key}"].missed == 3
    assert sub_bus.missed() == {key: 6}  # both subscriptions missed the same three
    assert [s.msg.pose.x for s in late.drain()] == [4.0]
    slow = InMemoryBus(network=net)
    slow.subscribe(tp.ODOM, queue_size=1)
    for i in range(3):
        pub.publish(tp.ODOM, odom(float(i)))
    assert slow.stats["odom"].dropped == 2 and slow.missed() == {}


def test_missed_counts_reach_the_stats_snapshot(net: MemoryNetwork) -> None:
    """What a node reports in its node/status counters (``<topic>.missed``)."""
    pub, sub_bus = InMemoryBus(network=net), InMemoryBus(network=net)
    sub_bus.subscribe(tp.ODOM)
    pub.publish(tp.ODOM, odom(0.0))
    net.lose(pub.key(tp.ODOM))
    pub.publish(tp.ODOM, odom(1.0))
    pub.publish(tp.ODOM, odom(2.0))
    assert sub_bus.stats.snapshot()["odom"]["missed"] == 1


def test_liveliness(net: MemoryNetwork) -> None:
    watcher = InMemoryBus(network=net)
    planner = InMemoryBus("r1", network=net)
    token = planner.declare_node("planner")
    events: list[NodeEvent] = []
    watcher.watch_nodes(events.append)
    assert events == [NodeEvent("r1", "planner", True, "antfield/r1/@node/planner")]
    controller = InMemoryBus("r1", network=net)
    controller.declare_node("controller")
    assert [e.name for e in watcher.list_nodes()] == ["controller", "planner"]
    token.close()
    controller.close()  # a closing (or dying) process takes its tokens with it
    assert [(e.name, e.alive) for e in events[1:]] == [
        ("controller", True), ("planner", False), ("controller", False),
    ]
    assert watcher.list_nodes(namespace="r1") == []
    with pytest.raises(TransportError, match="node name"):
        watcher.declare_node("a/b")


def test_raw_subscription_sees_topics_not_tokens(net: MemoryNetwork) -> None:
    bus = InMemoryBus(network=net)
    raw = bus.subscribe_raw()
    bus.declare_node("x")
    bus.publish(tp.ODOM, odom(1.0))
    bus.publish_raw("antfield/default/custom", b"\x01\x02", "application/octet-stream")
    keys = [(r.key, r.encoding) for r in raw.drain()]
    assert keys == [
        ("antfield/default/odom", "application/json;antfield.Odometry"),
        ("antfield/default/custom", "application/octet-stream"),
    ]


@pytest.mark.parametrize(
    ("expr", "key"),
    [
        ("antfield/**", "antfield/a/scan"),
        ("antfield/**", "antfield/a/@node/x"),
        ("antfield/*/@node/*", "antfield/a/@node/x"),
        ("antfield/*/scan", "antfield/a/scan"),
        ("antfield/*/scan", "antfield/a/b/scan"),
        ("antfield/a/**/scan", "antfield/a/scan"),
        ("antfield/a/**", "antfield/a"),
        ("other/**", "antfield/a"),
    ],
)
def test_key_matching_agrees_with_zenoh(expr: str, key: str) -> None:
    assert key_matches(expr, key) == zenoh.KeyExpr(expr).intersects(zenoh.KeyExpr(key))


def test_threaded_mode_and_wait_wakes() -> None:
    bus = InMemoryBus(synchronous=False)
    got = threading.Event()
    bus.subscribe(tp.ODOM, lambda s: got.set())
    sub = bus.subscribe(tp.GOAL)
    timer = threading.Timer(0.05, lambda: bus.publish(tp.GOAL, convert.goal_from((1, 1), T0)))
    timer.start()
    try:
        assert bus.wait(5.0)
        assert sub.get(1.0) is not None
        bus.publish(tp.ODOM, odom(1.0))
        assert got.wait(5.0)
    finally:
        timer.cancel()
        bus.close()


def test_direct_mode_runs_handlers_on_the_waiting_thread() -> None:
    """subscribe(..., wake=event): the transport only queues and sets the event; the
    handler runs in run_pending on the caller's thread, never on another one."""
    bus = InMemoryBus(synchronous=False)
    wake = threading.Event()
    seen: list[tuple[float, str]] = []
    bus.subscribe(
        tp.ODOM, lambda s: seen.append((s.msg.pose.x, threading.current_thread().name)),
        wake=wake,
    )
    try:
        publisher = threading.Thread(target=lambda: [bus.publish(tp.ODOM, odom(x))
                                                     for x in (1.0, 2.0)])
        publisher.start()
        publisher.join(5.0)
        assert wake.wait(5.0) and seen == []
        assert bus.run_pending() >= 1
        me = threading.current_thread().name
        assert seen == [(1.0, me), (2.0, me)]
        assert bus.run_pending() == 0
    finally:
        bus.close()


def test_close_is_idempotent_and_final() -> None:
    bus = InMemoryBus()
    sub = bus.subscribe(tp.ODOM)
    with bus:
        pass
    bus.close()
    assert bus.closed and sub.closed and sub.get(0.01) is None
    with pytest.raises(TransportError, match="closed"):
        bus.publish(tp.ODOM, odom(1.0))


def test_wrong_model_refused() -> None:
    with InMemoryBus() as bus, pytest.raises(tp.MessageError, match="expected Odometry"):
        bus.publish(tp.ODOM, convert.goal_from((1, 1), T0))
