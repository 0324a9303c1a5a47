"""How the link and the session read what a vehicle answers, against a scripted peer
that answers as ArduPilot Rover does (the order and shape measured on its SITL, see
docs/mavlink.md#sitl-timings-and-limits): refusal reasons sent just after the
COMMAND_ACK, multi-part STATUSTEXTs, denied message rates, a clock faster than real
time."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from stack.messages import antfield as af
from stack.messages.topics import CLOCK, LOG, VEHICLE_STATUS
from stack.nodes.clock import VehicleClock
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.transport.memory import InMemoryBus
from stack.vehicle.mavlink_link import (
    CommandRejected,
    LinkConfig,
    MavlinkLink,
    StatusText,
    StatusTextJoiner,
    open_connection,
    refusal_reason,
)
from stack.vehicle.session import ArmingFailed, RateMeter, SessionConfig, VehicleSession
from tests.helpers.procs import wait_until

pytestmark = pytest.mark.timeout(60)

RATE_TEXT = ("Requested rate for message ID 32 too fast. Increas", "e SCHED_LOOP_RATE")
LONG_REASON = "PreArm: Logging failed to start, check the SD card and LOG_BACKEND_TYPE"
MAX_RATE_HZ = 40.0  # ArduPilot at SCHED_LOOP_RATE 50: 0.8 x the loop rate


class ScriptedRover:
    """A MAVLink peer answering as ArduPilot Rover: HEARTBEAT, ATTITUDE and
    LOCAL_POSITION_NED stamped with a boot clock ``speedup`` times wall time;
    SET_MESSAGE_INTERVAL above 40 Hz denied, with the two-part "too fast" STATUSTEXT
    before the ACK, the stream left at its old rate; arming refused until the vehicle's
    clock reaches ``arm_after_s``, the ACK first, then "Arm: Gyros inconsistent" and a
    two-part PreArm text, an unrelated "AHRS: DCM active" just before the ACK."""

    def __init__(self, port: int, *, speedup: float = 1.0, arm_after_s: float = math.inf,
                 stream_hz: float = 1.0, obey_rates: bool = True) -> None:
        self.conn = open_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                    source_component=1)
        self.speedup = speedup
        self.arm_after_s = arm_after_s
        self.rate_hz = stream_hz
        self.obey_rates = obey_rates
        self.armed = False
        self.t0 = time.monotonic()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def boot_s(self) -> float:
        return (time.monotonic() - self.t0) * self.speedup

    def _text(self, severity: int, text: str, text_id: int = 0, seq: int = 0) -> None:
        self.conn.mav.send(mav.MAVLink_statustext_message(severity, text.encode(), text_id,
                                                          seq))

    def _ack(self, command: int, result: int) -> None:
        self.conn.mav.send(mav.MAVLink_command_ack_message(command, result, 0, 0, 255, 190))

    def _command(self, m: Any) -> None:
        if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            hz = 1e6 / m.param2 if m.param2 > 0 else 0.0
            if hz > MAX_RATE_HZ:
                for seq, part in enumerate(RATE_TEXT):
                    self._text(mav.MAV_SEVERITY_INFO, part, 1, seq)
                self._ack(m.command, mav.MAV_RESULT_DENIED)
                return
            if self.obey_rates and int(m.param1) == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.rate_hz = hz
            self._ack(m.command, mav.MAV_RESULT_ACCEPTED)
        elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1.0:
            if self.boot_s() >= self.arm_after_s:
                self.armed = True
                self._ack(m.command, mav.MAV_RESULT_ACCEPTED)
                return
            self._text(mav.MAV_SEVERITY_INFO, "AHRS: DCM active")
            self._ack(m.command, mav.MAV_RESULT_FAILED)
            time.sleep(0.01)
            self._text(mav.MAV_SEVERITY_CRITICAL, "Arm: Gyros inconsistent")
            self._text(mav.MAV_SEVERITY_CRITICAL, LONG_REASON[:50], 7, 0)
            self._text(mav.MAV_SEVERITY_CRITICAL, LONG_REASON[50:], 7, 1)
        else:
            self._ack(m.command, mav.MAV_RESULT_ACCEPTED)

    def _run(self) -> None:
        next_hb = next_pos = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            boot_ms = int(self.boot_s() * 1000)
            if now >= next_hb:
                next_hb = now + 0.2
                self.conn.mav.send(mav.MAVLink_heartbeat_message(
                    mav.MAV_TYPE_GROUND_ROVER, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                    mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if self.armed else 0), 15,
                    mav.MAV_STATE_ACTIVE, 3))
                self.conn.mav.send(mav.MAVLink_attitude_message(boot_ms, 0, 0, 0, 0, 0, 0))
            if self.rate_hz > 0 and now >= next_pos:
                next_pos = max(next_pos + 1.0 / (self.rate_hz * self.speedup), now)
                self.conn.mav.send(mav.MAVLink_local_position_ned_message(
                    boot_ms, 0, 0, 0, 0, 0, 0))
            m = self.conn.recv_match(blocking=False)
            while m is not None:
                if m.get_type() == "COMMAND_LONG":
                    self._command(m)
                m = self.conn.recv_match(blocking=False)
            self.stop.wait(0.001)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.conn.close()


MakePeer = Callable[..., tuple[MavlinkLink, ScriptedRover]]


@pytest.fixture
def peer() -> Iterator[MakePeer]:
    made: list[tuple[MavlinkLink, ScriptedRover]] = []

    def make(**rover_kw: Any) -> tuple[MavlinkLink, ScriptedRover]:
        link = MavlinkLink(LinkConfig(url="udpin:127.0.0.1:0")).start()
        assert link.local_port is not None
        rover = ScriptedRover(link.local_port, **rover_kw)
        made.append((link, rover))
        link.wait_heartbeat(5)
        return link, rover

    yield make
    for link, rover in made:
        rover.close()
        link.close()


def chunk(text: str, text_id: int, seq: int, severity: int = 6) -> Any:
    return mav.MAVLink_statustext_message(severity, text.encode(), text_id, seq)


# --- pure rules --------------------------------------------------------------------------

def test_statustext_chunks_with_one_id_are_one_text() -> None:
    j = StatusTextJoiner(max_age_s=0.5)
    assert [t.text for t in j.feed(chunk("whole", 0, 0), 1.0)] == ["whole"]
    assert j.feed(chunk(RATE_TEXT[0], 3, 0), 1.0) == []
    (joined,) = j.feed(chunk(RATE_TEXT[1], 3, 1), 1.01)
    assert joined.text == "".join(RATE_TEXT) and joined.t == 1.01  # when it was complete
    # a text of exactly 50 characters has no short last chunk: it ends when overdue
    assert j.feed(chunk("x" * 50, 4, 0), 2.0) == []
    assert j.flush(2.2) == []
    assert [t.text for t in j.flush(2.6)] == ["x" * 50]


def test_the_reason_is_what_follows_the_ack_warnings_first() -> None:
    def st(text: str, severity: int = 2, t: float = 1.01) -> StatusText:
        return StatusText(severity, text, t)

    dcm = st("AHRS: DCM active", 6, t=0.99)
    assert refusal_reason([dcm], [st("Arm: Gyros inconsistent"),
                                  st("Arm: Compass not healthy")], 1.0) == (
        "Arm: Gyros inconsistent; Arm: Compass not healthy")
    assert refusal_reason([], [st("EKF3 IMU0 tilt alignment complete", 6),
                               st("Arm: Gyros inconsistent")], 1.0) == "Arm: Gyros inconsistent"
    rate = st("Requested rate too fast", 6, t=0.999)  # in the same burst as the ACK
    assert refusal_reason([rate], [], 1.0) == "Requested rate too fast"
    # an information text that merely happens to arrive around the refusal is no reason
    assert refusal_reason([st("AHRS: DCM active", 6, t=0.5)], [], 1.0) is None
    assert refusal_reason([], [st("EKF3 IMU0 origin set", 6, t=1.15)], 1.0) is None
    assert refusal_reason([], [], 1.0) is None


def test_rate_meter_counts_the_vehicles_time() -> None:
    meter = RateMeter(window_s=2.0)
    for k in range(200):  # 40 Hz of vehicle time, however fast they arrive
        meter.add(10.0 + k / 40.0)
    assert meter.rate_hz() == pytest.approx(40.0)
    assert meter.rate_hz(now_s=20.0) == 0.0  # nothing for a whole window
    meter.add(0.5)  # the vehicle rebooted
    assert meter.rate_hz() is None


# --- against the scripted rover ------------------------------------------------------------

def test_a_refusal_is_explained_by_the_texts_after_its_ack(peer: MakePeer) -> None:
    link, _ = peer()
    with pytest.raises(CommandRejected) as err:
        link.arm()
    assert err.value.reason == f"Arm: Gyros inconsistent; {LONG_REASON}"
    assert link.snapshot().rejected_commands[-1].reason == err.value.reason
    wait_until(lambda: LONG_REASON in [t.text for t in link.statustexts()], 2)


def test_a_denied_rate_falls_back_to_the_fastest_one_granted(peer: MakePeer) -> None:
    link, _ = peer(speedup=3.0)
    session = VehicleSession(link, SessionConfig())
    assert session.request_rate("LOCAL_POSITION_NED", 50.0) == MAX_RATE_HZ
    assert session.granted_rates == {"LOCAL_POSITION_NED": MAX_RATE_HZ}
    (warning,) = session.warnings
    assert "refused 50 Hz" in warning and "granted 40 Hz" in warning
    assert "".join(RATE_TEXT) in warning  # the vehicle's two-part reason, joined
    time.sleep(1.2 * session.odom_meter.window_s / 3.0)  # a whole window at the new rate
    rate = session.odom_rate_hz()  # on the vehicle's clock: 40, not 120 Hz of wall time
    assert rate is not None and rate == pytest.approx(MAX_RATE_HZ, rel=0.15)


def test_arming_waits_count_the_vehicles_time(peer: MakePeer) -> None:
    """A vehicle at 10x real time that arms after 15 s of its own time is armed within a
    20 s bound (1.5 s of wall time); one needing 60 s fails a 10 s bound after about 1 s
    of wall time, not 10."""
    link, rover = peer(speedup=10.0, arm_after_s=15.0)
    session = VehicleSession(link, SessionConfig(arm_timeout_s=20.0))
    t0 = time.monotonic()
    session._arm_with_retries()
    assert rover.armed and time.monotonic() - t0 < 4.0
    link2, _ = peer(speedup=10.0, arm_after_s=60.0)
    session2 = VehicleSession(link2, SessionConfig(arm_timeout_s=10.0))
    t0 = time.monotonic()
    with pytest.raises(ArmingFailed) as err:
        session2._arm_with_retries()
    assert time.monotonic() - t0 < 4.0
    assert err.value.reasons[-1] == f"Arm: Gyros inconsistent; {LONG_REASON}"


def test_vehicle_clock_follows_the_vehicles_boot_time() -> None:
    clock = VehicleClock(window_s=1.0)
    assert not clock.running and clock.message() is None
    w0 = time.monotonic_ns() - 1_100_000_000
    for k in range(40):  # 5 vehicle seconds per wall second
        clock.observe(10_000 + k * 125, mono_ns=w0 + k * 25_000_000)
    assert clock.running and clock.rate == pytest.approx(5.0)
    clock.observe(2_000, mono_ns=w0 + 41 * 25_000_000)  # rebooted: time goes on
    assert clock.now_ns() >= 10_000_000_000 + 39 * 125_000_000


class BridgeOnPeer:
    def __init__(self, **params: Any) -> None:
        self.bus = InMemoryBus("t", synchronous=False)
        self.probe = InMemoryBus("t", network=self.bus.network, synchronous=False)
        self.status: list[af.VehicleStatus] = []
        self.logs: list[str] = []
        self.clock: list[af.Clock] = []
        self.probe.subscribe(VEHICLE_STATUS, lambda s: self.status.append(s.msg))
        self.probe.subscribe(LOG, lambda s: self.logs.append(s.msg.message))
        self.probe.subscribe(CLOCK, lambda s: self.clock.append(s.msg))
        self.node = VehicleBridgeNode(self.bus, VehicleBridgeParams(
            url="udpin:127.0.0.1:0", arm_timeout_s=2.0, **params))
        self.node.start()
        self.thread = threading.Thread(target=self.node.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.node.request_stop()
        self.thread.join(timeout=10)
        self.node.close()
        self.probe.close()


def test_the_bridge_reports_the_odometry_rate_it_gets() -> None:
    """A vehicle that accepts 20 Hz but keeps streaming 1 Hz: vehicle/status says 1 Hz
    measured and 20 Hz granted, and the log says it is far below what was asked."""
    h = BridgeOnPeer(telemetry_rate_hz=20.0)
    assert h.node.link.local_port is not None
    rover = ScriptedRover(h.node.link.local_port, speedup=4.0, obey_rates=False,
                          arm_after_s=0.0)
    try:
        wait_until(lambda: any("far below" in m for m in h.logs), 15)
        # the status measures it too (over a whole window, so not the first statuses)
        wait_until(lambda: abs((h.status[-1].odom_rate_hz or 0.0) - 1.0) < 0.2, 5)
        assert h.status[-1].odom_rate_granted_hz == 20.0
    finally:
        rover.close()
        h.close()


def test_the_bridge_as_clock_master_publishes_the_vehicles_time() -> None:
    h = BridgeOnPeer(clock_master=True)
    assert h.node.link.local_port is not None
    rover = ScriptedRover(h.node.link.local_port, speedup=5.0, arm_after_s=0.0)
    try:
        wait_until(lambda: len(h.clock) > 20, 10)
        first, w0 = h.clock[-1], time.monotonic()
        time.sleep(1.0)
        last, w1 = h.clock[-1], time.monotonic()
        rate = (last.sim_time_ns - first.sim_time_ns) / 1e9 / (w1 - w0)
        assert rate == pytest.approx(5.0, rel=0.15)
        assert last.rate == pytest.approx(5.0, rel=0.15)
        assert abs(last.sim_time_ns / 1e9 - rover.boot_s()) < 0.5
        assert h.node.clock.now_ns() == pytest.approx(rover.boot_s() * 1e9, abs=0.5e9)
    finally:
        rover.close()
        h.close()
