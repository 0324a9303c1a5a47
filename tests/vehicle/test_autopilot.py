"""The pure simulated ArduPilot Rover autopilot, driven message by message."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.mavlink_rover import (
    TEXT_ACC_IGNORE,
    TEXT_NO_ESTIMATE,
    TEXT_TIMEOUT,
    AutopilotConfig,
    RoverAutopilot,
    RoverMode,
)
from stack.nav.interfaces import Velocity
from stack.vehicle import convert
from stack.vehicle.mavlink_link import ROVER_MODES, velocity_body_message, velocity_ned_message

DT = 0.02
_GCS = mav.MAVLink(None, srcSystem=255, srcComponent=190)


def gcs(msg: Any) -> Any:
    """The message as the autopilot receives it: encoded by a GCS (255/190) and decoded."""
    return _GCS.decode(bytearray(msg.pack(_GCS)))


def cmd(command: int, *params: float) -> Any:
    p = [*params, *[0.0] * (7 - len(params))]
    return gcs(mav.MAVLink_command_long_message(1, 1, command, 0, *p))


def velocity(
    vn: float, ve: float, mask: int = 3527, t_ms: int = 0, frame: int = mav.MAV_FRAME_LOCAL_NED,
    yaw_rate: float = 0.0,
) -> Any:
    return gcs(
        mav.MAVLink_set_position_target_local_ned_message(
            t_ms, 1, 1, frame, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, yaw_rate
        )
    )


def bridge(command: Velocity) -> Any:
    """The setpoint the vehicle bridge sends for a body command (BODY_NED, 1479)."""
    return gcs(velocity_body_message(convert.body_command_to_body_ned(command)))


SOUTH = (0.0, 0.0, -math.pi / 2)
"""Start pose facing map -y: NED yaw pi, facing south."""


class Sim:
    """An autopilot with its own simulated clock."""

    def __init__(self, **cfg: Any) -> None:
        self.ap = RoverAutopilot(AutopilotConfig(**cfg))
        self.now = 100.0
        self.out: list[Any] = []

    def send(self, msg: Any) -> list[Any]:
        replies = self.ap.handle(msg, self.now)
        self.out += replies
        return replies

    def run(self, seconds: float) -> list[Any]:
        got: list[Any] = []
        for _ in range(round(seconds / DT)):
            got += self.ap.tick(self.now, DT)
            self.now += DT
        self.out += got
        return got

    def ready(self) -> None:
        self.run(self.ap.config.estimate_delay_s + 0.1)
        assert self.ap.has_estimate

    def guided_armed(self) -> None:
        self.ready()
        assert ack_result(self.send(cmd(176, 1, 15))) == mav.MAV_RESULT_ACCEPTED
        assert ack_result(self.send(cmd(400, 1))) == mav.MAV_RESULT_ACCEPTED


def of_type(msgs: list[Any], t: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == t]


def ack_result(msgs: list[Any]) -> int:
    acks = of_type(msgs, "COMMAND_ACK")
    assert len(acks) == 1
    return int(acks[0].result)


def texts(msgs: list[Any]) -> list[str]:
    return [m.text.decode() if isinstance(m.text, bytes) else m.text
            for m in of_type(msgs, "STATUSTEXT")]


def test_mode_numbers_match_pymavlink() -> None:
    for mode in RoverMode:
        assert ROVER_MODES[mode.name] == mode.value


def test_heartbeat_identity_and_start_up() -> None:
    s = Sim(estimate_delay_s=1.0)
    first = s.run(0.5)
    hb = of_type(first, "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot, hb.custom_mode) == (10, 3, RoverMode.INITIALISING)
    assert not hb.base_mode & 128
    assert of_type(first, "LOCAL_POSITION_NED") == []
    later = s.run(1.0)
    assert len(of_type(later, "GPS_GLOBAL_ORIGIN")) == 1
    assert of_type(later, "HEARTBEAT")[-1].custom_mode == RoverMode.HOLD
    assert of_type(later, "LOCAL_POSITION_NED")
    # heartbeats at 1 Hz
    assert len(of_type(s.run(10.0), "HEARTBEAT")) in (10, 11)


def test_arming_refused_before_estimate_then_accepted() -> None:
    s = Sim(estimate_delay_s=2.0)
    s.run(0.5)
    replies = s.send(cmd(400, 1))
    assert ack_result(replies) == mav.MAV_RESULT_FAILED
    assert TEXT_NO_ESTIMATE in texts(replies)
    assert texts(replies).index(TEXT_NO_ESTIMATE) < [m.get_type() for m in replies].index(
        "COMMAND_ACK"
    )  # the reason comes before the ACK, as ArduPilot sends it
    assert not s.ap.armed
    s.run(2.0)
    assert ack_result(s.send(cmd(400, 1))) == mav.MAV_RESULT_ACCEPTED
    assert s.ap.armed
    assert of_type(s.run(1.1), "HEARTBEAT")[-1].base_mode & 128
    assert ack_result(s.send(cmd(400, 0))) == mav.MAV_RESULT_ACCEPTED
    assert not s.ap.armed


def test_arm_refusal_reason_and_force() -> None:
    s = Sim(estimate_delay_s=0.0, arm_refusal="Battery 1 below minimum arming voltage")
    s.ready()
    replies = s.send(cmd(400, 1))
    assert ack_result(replies) == mav.MAV_RESULT_FAILED
    assert texts(replies) == ["PreArm: Battery 1 below minimum arming voltage"]
    assert ack_result(s.send(cmd(400, 1, 21196))) == mav.MAV_RESULT_ACCEPTED


def test_every_command_long_is_acked_unknown_is_unsupported() -> None:
    s = Sim()
    assert ack_result(s.send(cmd(31337))) == mav.MAV_RESULT_UNSUPPORTED
    ack = of_type(s.send(cmd(31337)), "COMMAND_ACK")[0]
    assert (ack.command, ack.target_system, ack.target_component) == (31337, 255, 190)
    # GUIDED before the estimate: failed with the reason
    replies = s.send(cmd(176, 1, 15))
    assert ack_result(replies) == mav.MAV_RESULT_FAILED
    assert "requires position" in texts(replies)[0]


def test_set_mode_message_and_do_set_mode() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.ready()
    replies = s.send(gcs(mav.MAVLink_set_mode_message(1, 1, 15)))
    assert ack_result(replies) == mav.MAV_RESULT_ACCEPTED
    assert s.ap.mode == RoverMode.GUIDED
    assert ack_result(s.send(cmd(176, 1, 4))) == mav.MAV_RESULT_ACCEPTED
    assert RoverMode(s.ap.mode) == RoverMode.HOLD
    assert ack_result(s.send(cmd(176, 1, 99))) == mav.MAV_RESULT_FAILED


def test_request_message_answers_version_and_home() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.ready()
    replies = s.send(cmd(512, 148))
    assert ack_result(replies) == mav.MAV_RESULT_ACCEPTED
    av = of_type(replies, "AUTOPILOT_VERSION")[0]
    assert av.capabilities & mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    home = of_type(s.send(cmd(512, 242)), "HOME_POSITION")
    assert len(home) == 1 and home[0].latitude == round(-35.363261 * 1e7)


def test_type_mask_without_acc_bits_is_ignored_with_statustext() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.guided_armed()
    replies = s.send(velocity(0.5, 0.0, mask=3527 & ~448))  # velocity only, ACC bits clear
    assert texts(replies) == [TEXT_ACC_IGNORE]
    n0 = s.ap.local()[0]
    s.run(2.0)
    assert abs(s.ap.local()[0] - n0) < 1e-9


def test_guided_velocity_drives_in_commanded_direction() -> None:
    # start heading north (map yaw pi/2); command east: the rover turns and goes east
    s = Sim(estimate_delay_s=0.0, start=(0.0, 0.0, math.pi / 2))
    s.guided_armed()
    for _ in range(50):  # 5 s at 10 Hz
        s.send(velocity(0.0, 0.4))
        s.run(0.1)
    n, e, psi = s.ap.local()
    assert e > 1.0 and abs(n) < 0.5 * e
    assert math.cos(psi - math.pi / 2) > 0.99  # heading east
    lp = of_type(s.out, "LOCAL_POSITION_NED")[-1]
    assert lp.vy == pytest.approx(0.4, abs=0.05) and lp.y == pytest.approx(e, abs=0.15)


def drive(s: Sim, msg: Any, seconds: float) -> None:
    """Re-send ``msg`` at 10 Hz for ``seconds``, as the bridge's streamer does."""
    for _ in range(round(seconds * 10)):
        s.send(msg)
        s.run(0.1)


def facing_south(psi: float) -> bool:
    return math.cos(psi - math.pi) > 0.99


@pytest.mark.parametrize("frame", [mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_LOCAL_OFFSET_NED])
def test_local_ned_velocity_and_yaw_rate_reverses_when_vx_is_negative(frame: int) -> None:
    """ArduPilot's quirk, which the bridge must avoid: with velocity + yaw rate, Rover
    drives sign(packet.vx) * |v| even in LOCAL_NED, where vx is north. A rover facing
    south told to go south (vn < 0) backs away north instead."""
    s = Sim(estimate_delay_s=0.0, start=SOUTH)
    s.guided_armed()
    assert facing_south(s.ap.local()[2])
    drive(s, velocity(-0.4, 0.0, mask=1479, frame=frame), 3.0)
    n, e, psi = s.ap.local()
    assert n > 0.8 and abs(e) < 0.05  # moved north: backwards
    assert facing_south(psi)  # without turning round
    assert s.ap.state.velocity.vx == pytest.approx(-0.4, abs=0.02)


def test_bridge_setpoint_drives_forward_south() -> None:
    """The same intent through the bridge's conversion (BODY_NED, vx = forward speed)."""
    s = Sim(estimate_delay_s=0.0, start=SOUTH)
    s.guided_armed()
    drive(s, bridge(Velocity(0.4)), 3.0)
    n, e, psi = s.ap.local()
    assert n < -0.8 and abs(e) < 0.05 and facing_south(psi)
    assert s.ap.state.velocity.vx == pytest.approx(0.4, abs=0.02)
    lp = of_type(s.out, "LOCAL_POSITION_NED")[-1]
    assert lp.vx == pytest.approx(-0.4, abs=0.03)  # telemetry: moving south


@pytest.mark.parametrize("start", [SOUTH, (0.0, 0.0, 0.0), (0.0, 0.0, 2.0)])
def test_negative_body_vx_reverses(start: tuple[float, float, float]) -> None:
    s = Sim(estimate_delay_s=0.0, start=start)
    s.guided_armed()
    n0, e0, psi0 = s.ap.local()
    drive(s, bridge(Velocity(-0.3)), 3.0)
    n, e, psi = s.ap.local()
    back = (n - n0) * math.cos(psi0) + (e - e0) * math.sin(psi0)  # along the heading
    assert back < -0.6 and math.cos(psi - psi0) > 0.99
    assert s.ap.state.velocity.vx == pytest.approx(-0.3, abs=0.02)


def test_body_offset_ned_velocity_and_yaw_rate_also_reverses_on_negative_vx() -> None:
    s = Sim(estimate_delay_s=0.0, start=SOUTH)
    s.guided_armed()
    drive(s, velocity(-0.3, 0.0, mask=1479, frame=mav.MAV_FRAME_BODY_OFFSET_NED), 2.0)
    assert s.ap.local()[0] > 0.4  # facing south, backed north


def test_bridge_turn_in_place_and_yaw_rate_sign() -> None:
    # a counter-clockwise body command (map frame) is a clockwise-negative NED rate:
    # facing south (NED yaw pi), 0.5 rad/s for 2 s ends near NED yaw pi - 1 (south-east)
    s = Sim(estimate_delay_s=0.0, start=SOUTH)
    s.guided_armed()
    drive(s, bridge(Velocity(0.0, 0.0, 0.5)), 2.0)
    n, e, psi = s.ap.local()
    assert math.hypot(n, e) < 0.01  # turned in place
    assert math.cos(psi - (math.pi - 1.0)) > 0.98
    assert of_type(s.out, "ATTITUDE")[-1].yawspeed == pytest.approx(-0.5, abs=0.05)


def test_velocity_only_body_ned_turns_toward_the_rotated_direction() -> None:
    # facing east (NED yaw pi/2); body (vx 0, vy 0.4) is "to the right": the heading
    # target is yaw + atan2(vy, vx) at receipt, south. Sent once (the target holds 3 s)
    s = Sim(estimate_delay_s=0.0, start=(0.0, 0.0, 0.0))
    s.guided_armed()
    s.send(velocity(0.0, 0.4, mask=3527, frame=mav.MAV_FRAME_BODY_NED))
    s.run(2.9)
    n, _, psi = s.ap.local()
    assert facing_south(psi)
    assert n < -0.3 and s.ap.state.velocity.vx > 0.3  # driving south, forward
    assert TEXT_TIMEOUT not in texts(s.out)


def test_velocity_only_never_reverses() -> None:
    """Velocity only (3527) is set_desired_heading_and_speed with speed_dir +1: a
    direction behind the rover makes it turn round, never back up."""
    s = Sim(estimate_delay_s=0.0, start=SOUTH)
    s.guided_armed()
    drive(s, gcs(velocity_ned_message(0.4, 0.0)), 6.0)  # north, behind it
    _, _, psi = s.ap.local()
    assert math.cos(psi) > 0.9  # now facing north
    assert min(m.vx for m in of_type(s.out, "LOCAL_POSITION_NED")) > -0.05
    assert s.ap.state.velocity.vx >= 0.0
    # and velocity-only south while facing south: forward
    s2 = Sim(estimate_delay_s=0.0, start=SOUTH)
    s2.guided_armed()
    drive(s2, gcs(velocity_ned_message(-0.4, 0.0)), 3.0)
    assert s2.ap.local()[0] < -0.8 and s2.ap.state.velocity.vx > 0.3


def test_setpoint_timeout_stops_after_3_s() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.guided_armed()
    s.send(velocity(0.5, 0.0))
    moving = s.run(2.9)
    assert TEXT_TIMEOUT not in texts(moving)
    assert s.ap.state.velocity.vx > 0.4
    later = s.run(0.3)
    assert texts(later) == [TEXT_TIMEOUT]
    s.run(1.0)
    assert s.ap.state.velocity.vx == pytest.approx(0.0)
    assert s.ap.mode == RoverMode.GUIDED
    assert TEXT_TIMEOUT not in texts(s.run(5.0))  # reported once


def test_hold_stops_and_ignores_setpoints() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.guided_armed()
    s.send(velocity(0.5, 0.0))
    s.run(1.0)
    s.send(cmd(176, 1, 4))
    s.send(velocity(0.5, 0.0))
    s.run(1.0)
    assert s.ap.state.velocity.vx == pytest.approx(0.0)


def test_message_intervals_respected() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.ready()
    assert ack_result(s.send(cmd(511, 32, 1e6 / 20))) == mav.MAV_RESULT_ACCEPTED  # 20 Hz
    assert ack_result(s.send(cmd(511, 30, 1e6 / 5))) == mav.MAV_RESULT_ACCEPTED  # 5 Hz
    assert ack_result(s.send(cmd(511, 33, -1))) == mav.MAV_RESULT_ACCEPTED  # off
    assert ack_result(s.send(cmd(511, 9999, 1e5))) == mav.MAV_RESULT_FAILED
    got = s.run(4.0)
    assert len(of_type(got, "LOCAL_POSITION_NED")) == pytest.approx(80, abs=2)
    assert len(of_type(got, "ATTITUDE")) == pytest.approx(20, abs=1)
    assert of_type(got, "GLOBAL_POSITION_INT") == []
    assert len(of_type(got, "SYS_STATUS")) == pytest.approx(4, abs=1)


def _upload(s: Sim, items: list[Any]) -> list[Any]:
    replies = s.send(gcs(mav.MAVLink_mission_count_message(1, 1, len(items), 0)))
    for _ in range(len(items) + 1):
        req = [m for m in replies if m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT")]
        if not req:
            return replies
        replies = s.send(gcs(items[req[0].seq]))
    return replies


def _wp(seq: int, north: float, east: float) -> Any:
    return mav.MAVLink_mission_item_int_message(
        1, 1, seq, mav.MAV_FRAME_LOCAL_NED, 16, 0, 1, 0, 0, 0, 0,
        round(north * 1e4), round(east * 1e4), 0.0, 0,
    )


def test_mission_upload_download_and_auto() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.ready()
    items = [_wp(0, 0, 0), _wp(1, 2.0, 0.0), _wp(2, 2.0, 2.0)]
    replies = _upload(s, items)
    acks = of_type(replies, "MISSION_ACK")
    assert len(acks) == 1 and acks[0].type == mav.MAV_MISSION_ACCEPTED
    assert len(s.ap.mission) == 3
    # download
    count = of_type(s.send(gcs(mav.MAVLink_mission_request_list_message(1, 1, 0))),
                    "MISSION_COUNT")[0]
    assert count.count == 3
    it2 = of_type(s.send(gcs(mav.MAVLink_mission_request_int_message(1, 1, 2, 0))),
                  "MISSION_ITEM_INT")[0]
    assert (it2.x, it2.y, it2.command) == (20000, 20000, 16)
    # AUTO follows the items
    assert ack_result(s.send(cmd(400, 1))) == mav.MAV_RESULT_ACCEPTED
    assert ack_result(s.send(cmd(176, 1, 10))) == mav.MAV_RESULT_ACCEPTED
    got = s.run(30.0)
    assert [m.seq for m in of_type(got, "MISSION_ITEM_REACHED")] == [1, 2]
    n, e, _ = s.ap.local()
    assert math.hypot(n - 2.0, e - 2.0) < 0.6
    assert s.ap.mission_complete


def test_auto_without_mission_refused() -> None:
    s = Sim(estimate_delay_s=0.0)
    s.ready()
    replies = s.send(cmd(176, 1, 10))
    assert ack_result(replies) == mav.MAV_RESULT_FAILED
    assert texts(replies) == ["No Mission. Can't set AUTO."]
