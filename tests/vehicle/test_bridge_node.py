"""The vehicle bridge node on an InMemoryBus against the simulated rover in a real
process over loopback UDP (free ports from the kernel; processes stopped by PID)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from stack.messages import antfield as af
from stack.messages.topics import (
    CMD_VEL,
    GOAL,
    LOG,
    MAVLINK_RAW,
    MISSION_STATUS,
    ODOM,
    PATH,
    VEHICLE_STATUS,
)
from stack.nav.interfaces import Pose2D
from stack.nodes.vehicle_bridge import (
    VehicleBridgeNode,
    VehicleBridgeParams,
    frame_msg_id,
    mission_items,
)
from stack.transport.memory import InMemoryBus
from stack.vehicle import convert
from tests.helpers.procs import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(90)




class Rover:
    """The simulated rover as a bare MAVLink process sending to ``port``."""

    def __init__(self, port: int, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
             "--url", f"udpout:127.0.0.1:{port}", "--estimate-delay-s", "0.3", *extra],
            cwd=ROOT, stdin=subprocess.DEVNULL,
        )

    def signal(self, sig: int) -> None:
        os.kill(self.proc.pid, sig)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)


class Harness:
    def __init__(self, params: VehicleBridgeParams, *rover_args: str) -> None:
        self.bus = InMemoryBus("t", synchronous=False)
        self.probe = InMemoryBus("t", network=self.bus.network, synchronous=False)
        self.received: dict[str, list[Any]] = {}
        for topic in (ODOM, VEHICLE_STATUS, LOG, MAVLINK_RAW):
            self.received[topic.name] = []
            self.probe.subscribe(topic, lambda s, n=topic.name: self.received[n].append(s.msg))
        self.node = VehicleBridgeNode(self.bus, params)
        self.node.start()
        port = self.node.link.local_port
        assert port is not None
        self.rover = Rover(port, *rover_args)
        self.thread = threading.Thread(target=self.node.spin, daemon=True)
        self.thread.start()

    def statuses(self) -> list[af.VehicleStatus]:
        return list(self.received[VEHICLE_STATUS.name])

    def last_status(self) -> af.VehicleStatus | None:
        s = self.statuses()
        return s[-1] if s else None

    def state_is(self, state: str) -> bool:
        st = self.last_status()
        return st is not None and st.system_status == state

    def odom(self) -> af.Odometry:
        return self.received[ODOM.name][-1]  # type: ignore[no-any-return]

    def command(self, vx: float, wz: float = 0.0) -> None:
        self.probe.publish(CMD_VEL, af.VelocityCommand(stamp_ns=time.time_ns(), vx=vx, wz=wz))

    def close(self) -> None:
        self.node.request_stop()
        self.thread.join(timeout=10)
        self.node.close()
        self.rover.stop()
        self.probe.close()


@pytest.fixture
def harness() -> Iterator[Callable[..., Harness]]:
    made: list[Harness] = []

    def make(*rover_args: str, **params: Any) -> Harness:
        base: dict[str, Any] = {"url": "udpin:127.0.0.1:0", "arm_timeout_s": 3.0,
                                "connect_timeout_s": 10.0}
        h = Harness(VehicleBridgeParams(**{**base, **params}), *rover_args)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()


def test_params_origin_from_text_and_scenario() -> None:
    assert VehicleBridgeParams(origin="1,2,0.5").origin == (1.0, 2.0, 0.5)
    assert VehicleBridgeParams(origin="").origin is None
    p = VehicleBridgeParams(scenario=str(ROOT / "scenarios/dynamic.yaml"))
    origin = p.resolve_origin()
    assert (origin.x, origin.y, origin.yaw) == (0.5, 0.5, 0.0)  # cell [0, 19] of a 20x20 map
    with pytest.raises(ValueError, match="X,Y,YAW"):
        VehicleBridgeParams(origin="1,2")


def test_frame_msg_id_v1_v2_and_garbage() -> None:
    assert frame_msg_id(bytes([0xFD, 9, 0, 0, 1, 1, 1, 84, 0, 0]) + b"\0" * 11) == 84
    assert frame_msg_id(bytes([0xFE, 9, 0, 1, 1, 0]) + b"\0" * 11) == 0
    assert frame_msg_id(b"\x00garbage") is None


def test_mission_items_round_trip_through_the_frames() -> None:
    origin = Pose2D(3.0, 4.0, 0.3)
    pts = [(3.0, 4.0), (5.0, 4.0), (5.0, 9.0)]
    items = mission_items(pts, origin, -35.0, 149.0, speed_m_s=0.8)
    assert items[1].command == 178 and items[1].params[1] == 0.8
    for (x, y), it in zip(pts[1:], items[2:], strict=True):
        n, e = convert.global_to_ned(-35.0, 149.0, it.x, it.y)
        mx, my = convert.ned_to_map(n, e, origin)
        assert math.hypot(mx - x, my - y) < 0.01


def test_bridge_drives_the_rover_and_publishes_odom_status_raw(
    harness: Callable[..., Harness],
) -> None:
    origin = (10.0, 5.0, 0.0)
    h = harness("--start", "10,5,0", origin=origin)
    wait_until(lambda: h.state_is("active"), 15)
    # mode and armed are what the vehicle's next HEARTBEAT says
    wait_until(lambda: (s := h.last_status()) is not None and s.armed and s.mode == "GUIDED", 2)
    st = h.last_status()
    assert st is not None and st.connected and st.battery_v == 12.6
    assert st.link == "ok" and st.last_statustext == "Arming motors"
    assert st.counters["rx_messages"] > 0 and st.counters["bad_frames"] == 0
    assert h.statuses()[0].link == "connecting"
    wait_until(lambda: bool(h.received[ODOM.name]), 3)
    o0 = h.odom()
    assert abs(o0.pose.x - 10.0) < 0.05 and abs(o0.pose.y - 5.0) < 0.05  # origin placed
    assert o0.frame_id == "map"

    def moved() -> bool:  # the controller keeps commanding, forward along map +x
        h.command(0.4)
        return h.odom().pose.x - o0.pose.x > 0.4

    wait_until(moved, 6, step_s=0.05)
    assert abs(h.odom().pose.y - o0.pose.y) < 0.1
    raw = h.received[MAVLINK_RAW.name]
    dirs = {r.direction for r in raw}
    assert dirs == {"from_vehicle", "to_vehicle"}
    assert 84 in {r.msg_id for r in raw if r.direction == "to_vehicle"}  # SET_POSITION_TARGET
    # the mission ends: HOLD, then disarm
    h.probe.publish(MISSION_STATUS, af.MissionStatus(stamp_ns=1, state="reached",
                                                     outcome="reached"))
    wait_until(lambda: h.state_is("stopped"), 5)
    wait_until(lambda: (s := h.last_status()) is not None and not s.armed
               and s.mode == "HOLD", 3)


def test_link_loss_reported_and_rearm_needs_a_new_goal(
    harness: Callable[..., Harness],
) -> None:
    h = harness()
    h.probe.publish(GOAL, af.Goal(stamp_ns=1, x=5.0, y=5.0, goal_id=1))
    wait_until(lambda: h.state_is("active"), 15)
    h.rover.signal(signal.SIGSTOP)
    t0 = time.monotonic()
    wait_until(lambda: h.state_is("link_lost"), 4.5)
    assert time.monotonic() - t0 < 3.6
    st = h.last_status()
    assert st is not None and not st.connected and st.link == "lost"
    sent = h.node.link.stats().setpoints_sent
    h.command(0.3)
    time.sleep(0.3)  # a window in which the streamer would have sent three setpoints
    assert h.node.link.stats().setpoints_sent == sent
    h.rover.signal(signal.SIGCONT)
    wait_until(lambda: h.state_is("link_recovered"), 4)
    time.sleep(0.3)
    assert h.state_is("link_recovered")  # no automatic re-arm
    h.probe.publish(GOAL, af.Goal(stamp_ns=2, x=6.0, y=5.0, goal_id=2))
    wait_until(lambda: h.state_is("active"), 10)
    assert any("re-arming" in m.message for m in h.received[LOG.name])


def test_arm_refusal_ends_the_node_with_the_vehicles_reason(
    harness: Callable[..., Harness],
) -> None:
    h = harness("--arm-refusal", "Hardware safety switch", arm_timeout_s=2.0)
    h.thread.join(timeout=20)
    assert not h.thread.is_alive()
    assert h.node.fatal is not None
    assert "Hardware safety switch" in str(h.node.fatal)
    logs = [m.message for m in h.received[LOG.name]]
    assert any("Hardware safety switch" in m for m in logs)
    st = h.last_status()  # the refusals are in the (recorded) vehicle status too
    assert st is not None and st.last_statustext == "PreArm: Hardware safety switch"
    arms = [rc for rc in st.rejected_commands if rc.operation == "arm"]
    assert arms and arms[-1].reason == "PreArm: Hardware safety switch"
    assert arms[-1].result == "MAV_RESULT_FAILED" and arms[-1].stamp_ns > 0


def test_garbage_on_the_port_is_counted_and_dropped(harness: Callable[..., Harness]) -> None:
    import socket

    h = harness()
    wait_until(lambda: h.state_is("active"), 15)
    port = h.node.link.local_port
    assert port is not None
    good = h.node.link.stats().rx_messages
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for i in range(50):
            s.sendto(os.urandom(40 + i), ("127.0.0.1", port))
        s.sendto(bytes([0xFD, 30, 0, 0, 0, 1, 1, 0, 0, 0, 1, 2, 3]), ("127.0.0.1", port))
    wait_until(lambda: h.node.link.stats().bad_frames >= 1, 3)
    wait_until(lambda: h.node.link.stats().rx_messages > good + 10, 3)
    assert h.state_is("active")
    h.node.tick(time.time_ns())
    assert h.node.counters["bad_frames"] >= 1


def test_mission_mode_uploads_the_path_and_runs_auto(harness: Callable[..., Harness]) -> None:
    h = harness("--start", "0,0,0", origin=(0.0, 0.0, 0.0), mission=True,
                mission_speed_m_s=0.5)
    h.probe.declare_latched(PATH, af.GlobalPath(
        stamp_ns=1, points=((0.0, 0.0), (1.2, 0.0), (1.2, 1.2)), planner="test", length_m=2.4,
        plan_id=1))
    wait_until(lambda: h.node.mission_uploads == 1, 15)
    wait_until(lambda: (s := h.last_status()) is not None and s.mode == "AUTO", 3)

    def near_end() -> bool:
        o = h.odom()
        return math.hypot(o.pose.x - 1.2, o.pose.y - 1.2) < 0.6

    wait_until(near_end, 15)
    wait_until(lambda: h.state_is("stopped"), 10)  # mission complete: HOLD, disarm
    wait_until(lambda: (s := h.last_status()) is not None and not s.armed
               and s.mode == "HOLD", 3)


def test_the_scan_reaches_the_vehicle_as_obstacle_distance(
    harness: Callable[..., Harness],
) -> None:
    """Every scan (at most obstacle_distance_rate_hz) goes to the vehicle as
    OBSTACLE_DISTANCE in the body FRD frame: a return on the left is at -90 degrees."""
    import numpy as np
    from pymavlink.dialects.v20 import ardupilotmega as mav

    from stack.messages.convert import scan_from
    from stack.messages.topics import SCAN
    from stack.nav.interfaces import ScanData

    h = harness()
    wait_until(lambda: h.state_is("active"), 15)
    ranges = np.full(360, np.inf, dtype=np.float32)
    ranges[270] = 1.5  # +90 deg, counter-clockwise from the nose: the left
    scan = ScanData(ranges, -math.pi, 2 * math.pi / 360, 8.0, 0.05)

    def sent() -> list[Any]:
        h.probe.publish(SCAN, scan_from(scan, time.time_ns(), frame_id="base_link"))
        parser = mav.MAVLink(None)
        return [parser.decode(bytearray(r.data)) for r in h.received[MAVLINK_RAW.name]
                if r.direction == "to_vehicle" and r.msg_id == mav.MAVLINK_MSG_ID_OBSTACLE_DISTANCE]

    wait_until(lambda: bool(sent()), 5, step_s=0.1)
    msg = sent()[-1]
    assert msg.frame == mav.MAV_FRAME_BODY_FRD and msg.max_distance == 800
    k = list(msg.distances).index(150)
    assert msg.angle_offset + k * msg.increment_f == pytest.approx(-90.0)
    assert h.node.counters["obstacle_distances"] >= 1


def test_mission_mode_holds_while_the_controller_yields(harness: Callable[..., Harness]) -> None:
    """In AUTO the vehicle does not see antfield's moving obstacles: while mission/status
    says the controller yields, the bridge holds the vehicle, and flies on in AUTO once
    it does not."""
    h = harness("--start", "0,0,0", origin=(0.0, 0.0, 0.0), mission=True,
                mission_speed_m_s=0.3)
    h.probe.declare_latched(PATH, af.GlobalPath(
        stamp_ns=1, points=((0.0, 0.0), (6.0, 0.0)), planner="test", length_m=6.0, plan_id=1))
    wait_until(lambda: (s := h.last_status()) is not None and s.mode == "AUTO", 30)

    def status(yielding: bool) -> None:
        h.probe.publish(MISSION_STATUS, af.MissionStatus(
            stamp_ns=time.time_ns(), state="driving", yielding=yielding))

    status(True)
    wait_until(lambda: (s := h.last_status()) is not None and s.mode == "HOLD", 5)
    assert h.node.counters["mission_yields"] == 1
    status(True)  # said again: nothing new to do
    status(False)
    status(True)  # a flicker: the way must stay clear mission_resume_after_s first
    t0 = time.monotonic()

    def clear_and_flying() -> bool:
        status(False)
        return (s := h.last_status()) is not None and s.mode == "AUTO"

    wait_until(clear_and_flying, 5, step_s=0.1)
    assert time.monotonic() - t0 >= 0.5
    assert h.node.counters["mission_yields"] == 1 and h.node.counters["mission_resumes"] == 1
    assert h.state_is("active")
