"""Latched topics and late joiners behave the same on the InMemoryBus and on ZenohBus.

Every scenario runs on both: a publisher bus publishes first, then a late joiner (for
Zenoh a new session that only knows the hub, so it learns the publisher some
milliseconds after it opened) subscribes. Zenoh sessions use explicit loopback endpoints
and no multicast; every wait has a timeout.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from stack.messages import convert
from stack.messages import topics as tp
from stack.messages.antfield import Goal, Odometry
from stack.messages.foxglove import Grid
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, Velocity
from stack.transport.bus import BaseBus
from stack.transport.config import TransportConfig
from stack.transport.memory import InMemoryBus, MemoryNetwork
from stack.transport.subscriptions import Subscription
from stack.transport.zenoh_bus import ZenohBus

T0 = 1_700_000_000_000_000_000
NS = "latch"

MakeBus = Callable[[], BaseBus]


def grid(n: int) -> Grid:
    return convert.grid_from(GridMap(np.zeros((2, n), dtype=bool)), T0)


def odom(x: float) -> Odometry:
    return convert.odometry_from(Pose2D(x, 0.0, 0.0), Velocity(), T0)


def goal(goal_id: int) -> Goal:
    return convert.goal_from((1, 1), T0, goal_id=goal_id)


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@pytest.fixture(params=["memory", "zenoh"])
def make_bus(request: pytest.FixtureRequest) -> Iterator[MakeBus]:
    """A factory of buses on one network: the first is the publisher, later ones join it."""
    opened: list[BaseBus] = []
    if request.param == "memory":
        net = MemoryNetwork()

        def make() -> BaseBus:
            bus = InMemoryBus(NS, network=net)
            opened.append(bus)
            return bus
    else:
        ep = free_endpoint()
        opened.append(ZenohBus(TransportConfig(listen=(ep,), connect=()), NS))  # the hub

        def make() -> BaseBus:
            bus = ZenohBus(TransportConfig(connect=(ep,)), NS)
            opened.append(bus)
            return bus
    try:
        yield make
    finally:
        for bus in reversed(opened):
            bus.close()


def first(sub: Subscription[Any], timeout: float = 5.0) -> Any:
    got = sub.get(timeout)
    assert got is not None, f"{sub.key_expr}: nothing within {timeout} s"
    return got


def test_late_joiner_gets_the_current_value_once_then_live(make_bus: MakeBus) -> None:
    pub = make_bus()
    pub.publish(tp.MAP, grid(3))
    pub.publish(tp.MAP, grid(4))  # nobody is subscribed yet
    late = make_bus()
    sub = late.subscribe(tp.MAP)
    kept = first(sub)
    assert kept.msg == grid(4) and kept.raw.latched  # the newest only, from the cache
    pub.publish(tp.MAP, grid(5))
    live = first(sub)  # the next one is live: the cached grid(4) came once
    assert live.msg == grid(5) and not live.raw.latched
    got = late.get_latched(tp.MAP, timeout=5.0)
    assert got is not None and got.msg == grid(5) and got.raw.latched
    assert late.missed() == {}


def test_no_history_unless_latched(make_bus: MakeBus) -> None:
    pub = make_bus()
    pub.publish(tp.ODOM, odom(1.0))  # not a latched topic: kept by nobody
    pub.publish(tp.GOAL, goal(1))
    late = make_bus()
    odom_sub = late.subscribe(tp.ODOM, latched=True)
    goal_sub = late.subscribe(tp.GOAL, latched=False)
    assert late.get_latched(tp.ODOM, timeout=0.3) is None
    assert odom_sub.get(0.3) is None and goal_sub.get(0.3) is None


def test_declare_latched_latches_any_topic(make_bus: MakeBus) -> None:
    pub = make_bus()
    pub.publish(tp.ODOM, odom(1.0))
    pub.declare_latched(tp.ODOM, odom(7.0))
    late = make_bus()
    got = late.get_latched(tp.ODOM, timeout=5.0)
    assert got is not None and got.msg.pose.x == 7.0
    sub = late.subscribe(tp.ODOM, latched=True)
    kept = first(sub)
    assert kept.msg.pose.x == 7.0 and kept.raw.latched
    pub.publish(tp.ODOM, odom(8.0))  # from now on, the latest publication is the kept one
    assert first(sub).msg.pose.x == 8.0
    newer = make_bus().get_latched(tp.ODOM, timeout=5.0)
    assert newer is not None and newer.msg.pose.x == 8.0


def test_every_publisher_of_a_latched_key_answers(make_bus: MakeBus) -> None:
    """node/params-style: several buses latch the same key; a late joiner gets each one's
    newest sample, once."""
    a, b = make_bus(), make_bus()
    a.publish(tp.GOAL, goal(1))
    a.publish(tp.GOAL, goal(2))
    b.publish(tp.GOAL, goal(3))
    late = make_bus()
    sub = late.subscribe(tp.GOAL)
    got = {first(sub).msg.goal_id, first(sub).msg.goal_id}
    assert got == {2, 3}
    assert sub.get(0.3) is None  # nothing twice
