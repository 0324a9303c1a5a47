"""Rover node on an in-memory bus: kinematics under commands, the 0.5 s stop, bad input."""

from __future__ import annotations

import math

import pytest

from robot_sim.rover import RoverLimits, RoverState, step_state
from stack.messages.convert import command_from
from stack.messages.topics import CMD_VEL, ODOM, TF
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.clock import ManualClock
from stack.nodes.rover import RoverNode, RoverNodeParams
from stack.transport.memory import InMemoryBus, MemoryNetwork

RATE = 50.0

Graph = tuple[RoverNode, InMemoryBus, ManualClock]


@pytest.fixture
def graph() -> Graph:
    net = MemoryNetwork()
    clock = ManualClock(0)
    node = RoverNode(
        InMemoryBus(network=net),
        RoverNodeParams(rate_hz=RATE, start=(1.0, 2.0), start_yaw_rad=0.0),
        clock=clock,
    )
    node.start()
    return node, InMemoryBus(network=net), clock


def _run(node: RoverNode, clock: ManualClock, seconds: float) -> None:
    for _ in range(round(seconds * RATE)):
        clock.advance_s(1.0 / RATE)
        node.tick(clock.now_ns())


def test_odometry_follows_the_kinematics_of_robot_sim(graph: Graph) -> None:
    node, test, clock = graph
    odom = test.subscribe(ODOM)
    tf = test.subscribe(TF)
    cmd = Velocity(0.4, 0.0, 0.3)
    expected = RoverState(Pose2D(1.0, 2.0, 0.0), Velocity())
    for _ in range(20):
        test.publish(CMD_VEL, command_from(cmd, clock.now_ns()))
        clock.advance_s(1.0 / RATE)
        node.tick(clock.now_ns())
        expected = step_state(expected, cmd, 1.0 / RATE, RoverLimits())
    last = odom.drain()[-1].msg
    assert (last.pose.x, last.pose.y, last.pose.yaw) == pytest.approx(
        (expected.pose.x, expected.pose.y, expected.pose.yaw), abs=1e-9
    )
    assert last.twist.vx == pytest.approx(expected.velocity.vx)
    assert tf.drain()[-1].msg.translation.x == pytest.approx(expected.pose.x)


def test_stops_half_a_second_after_the_last_command(graph: Graph) -> None:
    node, test, clock = graph
    odom = test.subscribe(ODOM)
    for _ in range(50):
        test.publish(CMD_VEL, command_from(Velocity(0.5), clock.now_ns()))
        clock.advance_s(1.0 / RATE)
        node.tick(clock.now_ns())
    assert odom.drain()[-1].msg.twist.vx == pytest.approx(0.5)
    _run(node, clock, 0.48)
    assert odom.drain()[-1].msg.twist.vx == pytest.approx(0.5), "still within the timeout"
    _run(node, clock, 0.06)
    stopped = odom.drain()[-1].msg
    assert stopped.twist.vx == 0.0 and stopped.twist.wz == 0.0
    _run(node, clock, 1.0)
    later = odom.drain()[-1].msg
    assert (later.pose.x, later.pose.y) == (stopped.pose.x, stopped.pose.y)
    assert node.counters["cmd_timeouts"] == 1


def test_garbage_commands_are_counted_and_the_rover_keeps_going(graph: Graph) -> None:
    node, test, clock = graph
    odom = test.subscribe(ODOM)
    test.publish_raw(test.key(CMD_VEL), b"not json", CMD_VEL.encoding)
    test.publish_raw(test.key(CMD_VEL), b'{"stamp_ns": -1}', CMD_VEL.encoding)
    _run(node, clock, 0.1)
    assert node.bus.stats["cmd_vel"].decode_errors == 2
    test.publish(CMD_VEL, command_from(Velocity(0.5), clock.now_ns()))
    _run(node, clock, 0.2)
    assert odom.drain()[-1].msg.pose.x > 1.0


def test_start_pose_from_the_scenario_faces_the_goal() -> None:
    node = RoverNode(InMemoryBus(), RoverNodeParams(scenario="scenarios/u_trap.yaml"))
    pose = node.rover.pose
    assert (pose.x, pose.y) == (2.5, 9.5)
    assert pose.yaw == pytest.approx(0.0)
    assert math.isfinite(node.limits.max_speed_m_s)


def test_loop_runs_at_rate_and_a_paused_sim_clock_pauses_it() -> None:
    import threading
    import time

    from stack.messages import antfield as af
    from stack.messages.topics import CLOCK

    net = MemoryNetwork()
    node = RoverNode(
        InMemoryBus(network=net, synchronous=False), RoverNodeParams(rate_hz=50.0),
        use_sim_time=True,
    )
    test = InMemoryBus(network=net)
    node.start()
    thread = threading.Thread(target=node.spin, daemon=True)
    thread.start()
    time.sleep(0.2)
    assert node.counters.get("ticks", 0) == 0, "no clock yet: not started"
    test.publish(CLOCK, af.Clock(stamp_ns=time.time_ns(), sim_time_ns=0, rate=2.0))
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.3:
        test.publish(CLOCK, af.Clock(stamp_ns=time.time_ns(),
                                     sim_time_ns=round((time.monotonic() - t0) * 2e9), rate=2.0))
        time.sleep(0.01)
    ticks = node.counters["ticks"]
    assert 20 <= ticks <= 40, ticks  # 0.3 s wall at 2x = 0.6 s sim at 50 Hz
    test.publish(CLOCK, af.Clock(stamp_ns=time.time_ns(), sim_time_ns=600_000_000, paused=True))
    time.sleep(0.05)
    paused = node.counters["ticks"]
    time.sleep(0.2)
    assert node.counters["ticks"] == paused
    node.request_stop()
    thread.join(2.0)
    assert not thread.is_alive()
    node.close()
