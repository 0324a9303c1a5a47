"""MavlinkLink and VehicleSession against the simulated rover in a real process, over
loopback UDP (free ports from the kernel; processes started and stopped by PID)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from stack.errors import VehicleError
from stack.nav.interfaces import Pose2D, Velocity
from stack.vehicle.mavlink_link import (
    CommandRejected,
    LinkConfig,
    LinkTimeout,
    MavlinkLink,
    MissionItem,
)
from stack.vehicle.session import ArmingFailed, SessionConfig, SessionState, VehicleSession
from stack.vehicle.signing import signing_key_from_text
from tests.helpers.procs import free_port, wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(60)




def local_ned(link: MavlinkLink) -> Any:
    m = link.latest("LOCAL_POSITION_NED")
    assert m is not None
    return m


def state_of(session: VehicleSession) -> SessionState:
    return session.state


class RoverProcess:
    def __init__(self, port: int, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "robot_sim.nodes.mavlink_rover",
             "--url", f"udpout:127.0.0.1:{port}", "--estimate-delay-s", "0.5", *extra],
            cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE,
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


MakePair = Callable[..., tuple[MavlinkLink, RoverProcess]]


@pytest.fixture
def make_pair() -> Iterator[MakePair]:
    made: list[tuple[MavlinkLink, RoverProcess]] = []

    def make(*rover_args: str, **link_kw: object) -> tuple[MavlinkLink, RoverProcess]:
        link = MavlinkLink(LinkConfig(url="udpin:127.0.0.1:0", **link_kw)).start()
        port = link.local_port
        assert port is not None
        rover = RoverProcess(port, *rover_args)
        made.append((link, rover))
        return link, rover

    yield make
    for link, rover in made:
        rover.stop()
        link.close()


def test_no_heartbeat_error_names_url() -> None:
    with MavlinkLink(LinkConfig(url="udpin:127.0.0.1:0")) as link:
        with pytest.raises(LinkTimeout, match=r"no HEARTBEAT from udpin:127\.0\.0\.1:0"):
            link.wait_heartbeat(0.3)
        assert not link.link_ok


def test_session_guided_arm_and_velocity_moves(make_pair: MakePair) -> None:
    link, _rover = make_pair()
    session = VehicleSession(link, SessionConfig(heartbeat_timeout_s=10, arm_timeout_s=5))
    session.start()
    assert session.state == SessionState.ACTIVE
    wait_until(lambda: link.snapshot().armed and link.snapshot().mode_name == "GUIDED", 2.5)
    # the rover boots facing map +x (east); command forward 0.4 m/s in the body frame
    n0 = local_ned(link)

    def commanding_moved() -> bool:  # the controller keeps commanding, as at 20 Hz
        session.set_command(Velocity(0.4, 0.0, 0.0))
        return bool(local_ned(link).y - n0.y > 0.45)

    wait_until(commanding_moved, 5.0, step_s=0.05)
    lp = local_ned(link)
    assert lp.y - n0.y > 0.4 and abs(lp.x - n0.x) < 0.1  # moved east
    odo = session.odometry(Pose2D(0.0, 0.0, 0.0))
    assert odo is not None and odo.pose.x > 0.4 and odo.velocity.vx > 0.3
    # a stale command becomes zero, and the rover stops
    wait_until(lambda: abs(local_ned(link).vy) < 0.02, 3.0)
    assert link.stats().setpoints_sent >= 20
    assert session.shutdown() == []
    wait_until(lambda: not link.snapshot().armed and link.snapshot().mode_name == "HOLD", 2.5)


def test_commands_report_vehicle_reason(make_pair: MakePair) -> None:
    link, _rover = make_pair()
    link.wait_heartbeat(10)
    with pytest.raises(CommandRejected, match="MAV_RESULT_UNSUPPORTED"):
        link.command_long(31337, operation="bogus")
    link.wait_message({"GPS_GLOBAL_ORIGIN", "LOCAL_POSITION_NED"}, 5)
    with pytest.raises(CommandRejected, match="No Mission"):
        link.set_mode("AUTO")
    rejected = link.snapshot().rejected_commands
    assert [r.operation for r in rejected] == ["bogus", "set mode AUTO"]


def test_mission_upload_download(make_pair: MakePair) -> None:
    link, _rover = make_pair()
    link.wait_heartbeat(10)
    link.wait_message({"GPS_GLOBAL_ORIGIN"}, 5)
    items = [MissionItem(x=-35.363261, y=149.165230),
             MissionItem(x=-35.3632, y=149.1653), MissionItem(x=-35.3631, y=149.1652)]
    link.upload_mission(items)
    back = link.download_mission()
    assert len(back) == 3
    assert (back[2].x, back[2].y) == pytest.approx((-35.3631, 149.1652), abs=1e-7)
    link.set_mode("AUTO")


def test_arm_refusal_is_a_clear_error(make_pair: MakePair) -> None:
    link, _rover = make_pair("--arm-refusal", "Hardware safety switch")
    session = VehicleSession(
        link, SessionConfig(arm_timeout_s=1.5, arm_backoff_initial_s=0.2, arm_backoff_max_s=0.4)
    )
    t0 = time.monotonic()
    with pytest.raises(ArmingFailed, match="PreArm: Hardware safety switch") as info:
        session.start()
    assert time.monotonic() - t0 < 8.0
    assert info.value.attempts >= 3 and session.state == SessionState.FAILED


def test_garbage_and_truncated_frames_counted_and_dropped(make_pair: MakePair) -> None:
    link, _rover = make_pair()
    link.wait_heartbeat(10)
    port = link.local_port
    assert port is not None
    good = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav.MAVLink(None, 42, 1))
    junk = [os.urandom(40), b"\xfd\x09\x00", good[:-3], bytes([0xFD]) + os.urandom(30),
            b"\xfe\x05" + os.urandom(4), good[:5] + b"\x00" * 10]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(20):
            for j in junk:
                s.sendto(j, ("127.0.0.1", port))
    wait_until(lambda: link.bad_frames >= 100, 3.0)
    hb_before = link.latest_age_s("HEARTBEAT")
    assert hb_before is not None
    wait_until(lambda: (link.latest_age_s("HEARTBEAT") or 9) < 0.5, 2.0)
    link.set_mode("HOLD")  # the link still works
    assert link.link_ok and link._thread is not None and link._thread.is_alive()


def test_sigstop_link_lost_then_recovered(make_pair: MakePair) -> None:
    link, rover = make_pair()
    session = VehicleSession(link, SessionConfig(arm_timeout_s=5))
    session.start()
    states: list[SessionState] = []
    link.add_link_listener(lambda ok: states.append(session.state))
    rover.signal(signal.SIGSTOP)
    t_stop = time.monotonic()
    lost_after = wait_until(lambda: not link.link_ok, 3.5)
    assert lost_after <= 3.5
    assert session.state == SessionState.LINK_LOST
    sent = link.stats().setpoints_sent

    def held_4_s_without_setpoints() -> bool:  # keep it stopped ~4 s, checking meanwhile
        assert link.stats().setpoints_sent == sent  # no setpoints into a lost link
        assert not link.link_ok
        return time.monotonic() - t_stop >= 4.0

    wait_until(held_4_s_without_setpoints, 5.0)
    rover.signal(signal.SIGCONT)
    wait_until(lambda: link.link_ok, 2.0)
    assert state_of(session) == SessionState.LINK_RECOVERED
    assert link.stats().link_losses == 1
    session.rearm()
    assert state_of(session) == SessionState.ACTIVE
    session.shutdown()


def test_signing_accepts_key_and_rejects_wrong_key(make_pair: MakePair) -> None:
    key = signing_key_from_text("antfield test key")
    link, _ = make_pair("--signing-key", "antfield test key", signing_key=key)
    link.wait_heartbeat(10)
    link.set_mode("HOLD")
    bad, _ = make_pair("--signing-key", "antfield test key",
                       signing_key=signing_key_from_text("wrong"))
    # the rover process may take seconds to start under load: wait for its frames
    wait_until(lambda: bad.stats().bad_signature_dropped >= 1, 15.0)
    with pytest.raises(VehicleError, match="no HEARTBEAT"):
        bad.wait_heartbeat(2.0)
    assert bad.bad_frames >= 1


def test_mavlink2_without_environment_side_effects(make_pair: MakePair) -> None:
    env_before = os.environ.get("MAVLINK20")
    link, _ = make_pair()
    frames: list[tuple[str, bytes]] = []
    link.add_raw_hook(lambda d, b, _t: frames.append((d, b)))
    link.wait_heartbeat(10)
    link.set_mode("HOLD")
    assert {d for d, _ in frames} == {"rx", "tx"}
    assert all(b[0] == 0xFD for _, b in frames)  # every frame MAVLink 2, both directions
    assert os.environ.get("MAVLINK20") == env_before


def test_setpoint_is_the_body_command_and_zero_when_stale() -> None:
    from stack.vehicle.convert import BodyNedSetpoint
    from stack.vehicle.session import setpoint_body

    assert setpoint_body(Velocity(0.5, 0.0, 0.2), 0.1, 0.5) == BodyNedSetpoint(0.5, 0.0, -0.2)
    assert setpoint_body(Velocity(-0.3), 0.1, 0.5).vx == -0.3  # reverse goes out as is
    assert setpoint_body(Velocity(0.5), 0.6, 0.5) == BodyNedSetpoint()  # stale
    assert setpoint_body(None, 0.0, 0.5) == BodyNedSetpoint()


def test_setpoint_messages_frames_and_masks() -> None:
    from stack.vehicle.convert import BodyNedSetpoint
    from stack.vehicle.mavlink_link import velocity_body_message, velocity_ned_message

    m = velocity_body_message(BodyNedSetpoint(-0.3, 0.0, 0.25), 7, (1, 2))
    assert (m.coordinate_frame, m.type_mask) == (mav.MAV_FRAME_BODY_NED, 1479)
    assert (m.vx, m.vy, m.yaw_rate, m.target_system, m.target_component) == (
        -0.3, 0.0, 0.25, 1, 2)
    m = velocity_ned_message(0.1, -0.2)
    assert (m.coordinate_frame, m.type_mask, m.vx, m.vy) == (
        mav.MAV_FRAME_LOCAL_NED, 3527, 0.1, -0.2)
    with pytest.raises(VehicleError, match="not finite"):
        velocity_body_message(BodyNedSetpoint(float("nan"), 0.0, 0.0))


def test_session_drives_forward_and_reverses_facing_south(make_pair: MakePair) -> None:
    """Regression: velocity + yaw rate went out in LOCAL_NED, where Rover takes the sign
    of the north component as forward/reverse; facing south, "forward" reversed."""
    link, _rover = make_pair("--start", "0,0,-1.5707963267948966")
    frames: list[Any] = []
    parser = mav.MAVLink(None)

    def sent(direction: str, frame: bytes, _t: float) -> None:  # the setpoints on the wire
        if direction == "tx" and frame[7:10] == bytes([84, 0, 0]):
            frames.append(parser.decode(bytearray(frame)))

    link.add_raw_hook(sent)
    session = VehicleSession(link, SessionConfig(heartbeat_timeout_s=10, arm_timeout_s=5))
    session.start()
    wait_until(lambda: link.latest("LOCAL_POSITION_NED") is not None, 2.5)
    n0 = local_ned(link).x

    def commanding(cmd: Velocity, done: Callable[[float], bool]) -> Callable[[], bool]:
        def step() -> bool:
            session.set_command(cmd)
            return done(local_ned(link).x)
        return step

    wait_until(commanding(Velocity(0.4), lambda n: n < n0 - 0.4), 5.0, step_s=0.05)
    att = link.latest("ATTITUDE")
    assert att is not None and abs(abs(att.yaw) - 3.14159) < 0.1  # still facing south
    n1 = local_ned(link).x
    wait_until(commanding(Velocity(-0.3), lambda n: n > n1 + 0.3), 5.0, step_s=0.05)
    att = link.latest("ATTITUDE")
    assert att is not None and abs(abs(att.yaw) - 3.14159) < 0.1  # backed up, not turned
    assert frames and {(f.coordinate_frame, f.type_mask) for f in frames} == {
        (mav.MAV_FRAME_BODY_NED, 1479)}
    assert session.shutdown() == []


def test_shutdown_is_bounded_when_the_vehicle_stops_answering(make_pair: MakePair) -> None:
    link, rover = make_pair()
    session = VehicleSession(link, SessionConfig(arm_timeout_s=5, shutdown_ack_timeout_s=0.3,
                                                 shutdown_budget_s=0.8))
    session.start()
    rover.signal(signal.SIGSTOP)  # the link still looks fine: heartbeats are recent
    stat = Path(f"/proc/{rover.proc.pid}/stat")
    wait_until(lambda: stat.read_text().rsplit(")", 1)[1].split()[0] == "T", 2.0)
    assert link.link_ok
    t0 = time.monotonic()
    errors = session.shutdown()
    elapsed = time.monotonic() - t0
    assert elapsed < 0.9  # inside a launcher's 1 s SIGINT window
    assert all("no COMMAND_ACK" in str(e) for e in errors)
    assert sorted(str(e).split(":")[0] for e in errors) == ["disarm", "set mode HOLD"]
    assert session.state == SessionState.STOPPED
    rover.signal(signal.SIGCONT)


def test_shutdown_of_a_live_vehicle_takes_milliseconds(make_pair: MakePair) -> None:
    link, _rover = make_pair()
    session = VehicleSession(link, SessionConfig(arm_timeout_s=5))
    session.start()
    t0 = time.monotonic()
    assert session.shutdown() == []
    assert time.monotonic() - t0 < 0.6  # no wait for the vehicle's next 1 Hz HEARTBEAT
    # the HEARTBEAT asked for at the end already says so: no waiting for the next 1 Hz one
    assert not link.snapshot().armed and link.snapshot().mode_name == "HOLD"


def test_stray_senders_do_not_kill_the_setpoint_streamer(make_pair: MakePair) -> None:
    """Regression: each new sender joins pymavlink's udpin client set in the receive
    thread while the streamer's write iterates it ("Set changed size during iteration")."""
    link, _rover = make_pair()
    session = VehicleSession(link, SessionConfig(arm_timeout_s=5, setpoint_rate_hz=200))
    session.start()
    port = link.local_port
    assert port is not None
    for _ in range(300):
        session.set_command(Velocity(0.2), send_now=True)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a new address each
            s.sendto(b"\x00", ("127.0.0.1", port))
    sent = link.stats().setpoints_sent
    wait_until(lambda: link.stats().setpoints_sent > sent + 20, 2.0)
    assert session._streamer is not None and session._streamer.is_alive()
    session.shutdown()


def test_session_over_tcp_arms_and_reports_heartbeats() -> None:
    """The same start-up over a TCP link (``tcp:`` client to a ``tcpin:`` vehicle)."""
    port = free_port()
    rover = subprocess.Popen(
        [sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
         "--url", f"tcpin:127.0.0.1:{port}", "--estimate-delay-s", "0.5"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        link = _connect_tcp(port, rover)
        with link:
            session = VehicleSession(link, SessionConfig(heartbeat_timeout_s=10, arm_timeout_s=5))
            session.start()
            assert session.state == SessionState.ACTIVE
            wait_until(lambda: link.snapshot().armed, 2.5)
            session.shutdown()
    finally:
        if rover.poll() is None:
            rover.terminate()
            try:
                rover.wait(timeout=5)
            except subprocess.TimeoutExpired:
                rover.kill()
                rover.wait(timeout=5)


def _connect_tcp(port: int, rover: subprocess.Popen[bytes]) -> MavlinkLink:
    """A ``tcp:`` link once the vehicle listens (it needs a moment to start)."""
    deadline = time.monotonic() + 15
    while True:
        assert rover.poll() is None, "the rover process exited"
        with socket.socket() as probe:
            if probe.connect_ex(("127.0.0.1", port)) == 0:
                break
        if time.monotonic() > deadline:
            raise AssertionError("the rover never listened on TCP")
        time.sleep(0.05)
    return MavlinkLink(LinkConfig(url=f"tcp:127.0.0.1:{port}")).start()
