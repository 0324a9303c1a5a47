"""An ArduPilot Rover's parameters -> VehicleLimits (stack/vehicle/limits.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from stack.messages import antfield as af
from stack.messages.topics import VEHICLE_LIMITS
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.transport.memory import InMemoryBus
from stack.vehicle.limits import (
    PARAM_NAMES,
    default_limits,
    describe,
    estimated_speed_max,
    has_skid_steering,
    limits_from_params,
)
from stack.vehicle.mavlink_link import LinkConfig, LinkTimeout, MavlinkLink, ParamsMissing
from tests.helpers.procs import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(60)

# ArduPilot's stock SITL defaults, as the `rover` SITL (Ackermann model, rover.parm)
# answered PARAM_REQUEST_READ: the firmware's own defaults plus the parm file's
# CRUISE_SPEED 5, CRUISE_THROTTLE 30, WP_SPEED 5
STOCK_ROVER: dict[str, float] = {
    "FRAME_CLASS": 1.0, "FRAME_TYPE": 0.0, "PILOT_STEER_TYPE": 0.0,
    "CRUISE_SPEED": 5.0, "CRUISE_THROTTLE": 30.0, "SPEED_MAX": 0.0, "WP_SPEED": 5.0,
    "ATC_ACCEL_MAX": 1.0, "ATC_DECEL_MAX": 0.0, "ATC_STR_RAT_MAX": 120.0,
    "ATC_STR_ACC_MAX": 120.0, "SCHED_LOOP_RATE": 50.0,
    "ATC_TURN_MAX_G": 0.6000000238418579, "TURN_RADIUS": 0.8999999761581421,
    "WP_PIVOT_ANGLE": 60.0, "WP_PIVOT_RATE": 60.0,
    "SERVO1_FUNCTION": 26.0, "SERVO2_FUNCTION": 0.0, "SERVO3_FUNCTION": 70.0,
    **{f"SERVO{i}_FUNCTION": 0.0 for i in range(4, 17)},
}
# ... and the `rover-skid` SITL (rover.parm + rover-skid.parm): throttle left/right on
# outputs 1 and 3, CRUISE_SPEED 3, CRUISE_THROTTLE 75, WP_SPEED 3
STOCK_SKID: dict[str, float] = {
    **STOCK_ROVER, "CRUISE_SPEED": 3.0, "CRUISE_THROTTLE": 75.0, "WP_SPEED": 3.0,
    "SERVO1_FUNCTION": 73.0, "SERVO3_FUNCTION": 74.0,
}


def test_the_stock_rover_is_a_car_that_cannot_pivot() -> None:
    lim = limits_from_params(STOCK_ROVER, stamp_ns=7)
    assert (lim.steering, lim.can_pivot, lim.source, lim.stamp_ns) == (
        "ackermann", False, "vehicle", 7)
    assert lim.min_turn_radius_m == pytest.approx(0.9)
    assert lim.cruise_speed_m_s == 5.0
    assert lim.max_speed_m_s == pytest.approx(5.0 / 0.30)  # SPEED_MAX 0: ArduPilot's estimate
    assert lim.max_accel_m_s2 == 1.0
    assert lim.max_yaw_rate_rad_s == pytest.approx(math.radians(120.0))
    assert lim.params == STOCK_ROVER  # exactly what the vehicle said
    af.VehicleLimits.model_validate_json(lim.model_dump_json())  # a valid message


def test_the_turning_lag_is_read_from_the_rate_ramp_and_the_loop_rate() -> None:
    """ATC_STR_ACC_MAX in rad/s^2; three loops of SCHED_LOOP_RATE before a setpoint shows
    (docs/mavlink.md#measured-response); none of either when not reported."""
    lim = limits_from_params(STOCK_ROVER)
    assert lim.max_yaw_accel_rad_s2 == pytest.approx(math.radians(120.0))
    assert lim.latency_s == pytest.approx(3 / 50.0)
    bare = limits_from_params({k: v for k, v in STOCK_ROVER.items()
                               if k not in ("ATC_STR_ACC_MAX", "SCHED_LOOP_RATE")})
    assert (bare.max_yaw_accel_rad_s2, bare.latency_s) == (None, None)


def test_the_stock_skid_rover_pivots() -> None:
    lim = limits_from_params(STOCK_SKID)
    assert (lim.steering, lim.can_pivot, lim.min_turn_radius_m) == ("skid", True, 0.0)
    assert lim.max_speed_m_s == pytest.approx(3.0 / 0.75)
    assert "pivots" in describe(lim)


def test_skid_steering_needs_both_throttle_outputs_on_any_output() -> None:
    assert not has_skid_steering({"SERVO1_FUNCTION": 73.0})
    assert has_skid_steering({"SERVO5_FUNCTION": 74.0, "SERVO12_FUNCTION": 73.0})
    assert has_skid_steering({"FRAME_TYPE": 2.0})  # an omni frame
    assert not has_skid_steering({})


def test_speed_max_follows_ardupilots_estimate() -> None:
    assert estimated_speed_max({"CRUISE_SPEED": 2.0, "CRUISE_THROTTLE": 50.0,
                                "SPEED_MAX": 3.5}) == 3.5
    assert estimated_speed_max({"CRUISE_SPEED": 2.0, "CRUISE_THROTTLE": 50.0}) == 4.0
    assert estimated_speed_max({"CRUISE_SPEED": 2.0, "CRUISE_THROTTLE": 2.0}) == 2.0
    assert estimated_speed_max({"SPEED_MAX": 1.5}) == 1.5
    assert estimated_speed_max({}) is None


def test_limits_the_vehicle_did_not_report_or_set_to_zero_are_none() -> None:
    lim = limits_from_params({"FRAME_CLASS": 1.0, "ATC_STR_RAT_MAX": 0.0, "ATC_ACCEL_MAX": 0.0})
    assert lim.steering == "ackermann" and not lim.can_pivot  # no servo functions: a car
    assert (lim.max_yaw_rate_rad_s, lim.max_accel_m_s2, lim.min_turn_radius_m) == (
        None, None, None)
    assert lim.max_speed_m_s is None and lim.cruise_speed_m_s is None


def test_no_answer_gives_the_default_limits() -> None:
    lim = limits_from_params({}, stamp_ns=3)
    assert lim == default_limits(3)
    assert (lim.steering, lim.can_pivot, lim.source) == ("unicycle", True, "default")


def test_the_names_read_cover_the_issue_list() -> None:
    for name in ("FRAME_CLASS", "PILOT_STEER_TYPE", "CRUISE_SPEED", "CRUISE_THROTTLE",
                 "SPEED_MAX", "ATC_ACCEL_MAX", "ATC_STR_RAT_MAX", "TURN_RADIUS",
                 "WP_PIVOT_ANGLE", "WP_PIVOT_RATE", "SERVO1_FUNCTION", "SERVO16_FUNCTION"):
        assert name in PARAM_NAMES
    assert all(len(n) <= 16 for n in PARAM_NAMES)  # MAVLink's param_id is 16 characters
    assert len(set(PARAM_NAMES)) == len(PARAM_NAMES)


def test_the_module_is_pure() -> None:
    code = ("import json, sys, stack.vehicle.limits\n"
            "print(json.dumps(sorted(k for k in sys.modules if k.split('.')[0] in "
            "('pymavlink', 'zenoh', 'mcap', 'matplotlib'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


# --- reading them over MAVLink: MavlinkLink.read_params and the bridge's vehicle/limits ----


class ParamVehicle:
    """A MAVLink peer that sends HEARTBEAT and answers PARAM_REQUEST_READ by name from
    ``params``, as ArduPilot does (silence for a name it does not have)."""

    def __init__(self, port: int, params: dict[str, float]) -> None:
        from pymavlink import mavutil

        self.params = params
        self.requests = 0
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1,
            dialect="ardupilotmega")
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mav

        next_hb = 0.0
        while not self.stop.is_set():
            if time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(mav.MAV_TYPE_GROUND_ROVER,
                                             mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3)
                next_hb = time.monotonic() + 0.2
            m = self.conn.recv_match(type=["PARAM_REQUEST_READ", "PARAM_SET"], blocking=True,
                                     timeout=0.05)
            if m is None:
                continue
            self.requests += 1
            name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            name = name.split("\x00", 1)[0]
            if m.get_type() == "PARAM_SET" and name in self.params:
                self.params[name] = float(m.param_value)
            if name in self.params:
                self.conn.mav.param_value_send(name.encode(), self.params[name],
                                               mav.MAV_PARAM_TYPE_REAL32, 1000, 0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.conn.close()


@pytest.fixture
def link() -> Iterator[MavlinkLink]:
    with MavlinkLink(LinkConfig(url="udpin:127.0.0.1:0", command_timeout_s=0.3)) as lk:
        yield lk


def test_read_params_by_name(link: MavlinkLink) -> None:
    port = link.local_port
    assert port is not None
    vehicle = ParamVehicle(port, STOCK_ROVER)
    try:
        link.wait_heartbeat(5.0)
        t0 = time.monotonic()
        values = link.read_params(PARAM_NAMES, 5.0)
        assert time.monotonic() - t0 < 3.0
        assert values == pytest.approx(STOCK_ROVER)
        assert limits_from_params(values).steering == "ackermann"
    finally:
        vehicle.close()


def test_set_param_returns_the_value_the_vehicle_reports(link: MavlinkLink) -> None:
    port = link.local_port
    assert port is not None
    vehicle = ParamVehicle(port, {"WP_RADIUS": 3.0})
    try:
        link.wait_heartbeat(5.0)
        assert link.set_param("WP_RADIUS", 0.5) == pytest.approx(0.5)
        assert vehicle.params["WP_RADIUS"] == pytest.approx(0.5)
        assert link.read_params(["WP_RADIUS"], 2.0) == pytest.approx({"WP_RADIUS": 0.5})
        t0 = time.monotonic()
        with pytest.raises(LinkTimeout, match="NO_SUCH_PARAM"):
            link.set_param("NO_SUCH_PARAM", 1.0, timeout_s=0.6)
        assert time.monotonic() - t0 < 1.2
    finally:
        vehicle.close()


def test_params_the_vehicle_lacks_are_named_and_the_rest_kept(link: MavlinkLink) -> None:
    port = link.local_port
    assert port is not None
    vehicle = ParamVehicle(port, {"TURN_RADIUS": 0.9})
    try:
        link.wait_heartbeat(5.0)
        t0 = time.monotonic()
        with pytest.raises(ParamsMissing) as err:
            link.read_params(["TURN_RADIUS", "NO_SUCH_PARAM"], 1.0)
        assert 0.9 <= time.monotonic() - t0 < 1.5  # bounded by the timeout
        assert err.value.missing == ("NO_SUCH_PARAM",)
        assert err.value.values == pytest.approx({"TURN_RADIUS": 0.9})
        assert "NO_SUCH_PARAM" in str(err.value)
        assert vehicle.requests >= 3  # the unanswered name was asked again
    finally:
        vehicle.close()


def _bridge_limits(vehicle_params: dict[str, float] | None) -> af.VehicleLimits:
    """What a vehicle bridge publishes on vehicle/limits against a peer answering
    ``vehicle_params`` (None: a peer that only sends HEARTBEAT)."""
    bus = InMemoryBus("t", synchronous=False)
    probe = InMemoryBus("t", network=bus.network, synchronous=False)
    got: list[af.VehicleLimits] = []
    probe.subscribe(VEHICLE_LIMITS, lambda s: got.append(s.msg))
    node = VehicleBridgeNode(bus, VehicleBridgeParams(
        url="udpin:127.0.0.1:0", connect_timeout_s=5.0, params_timeout_s=1.0,
        estimate_timeout_s=30.0))
    node.start()
    port = node.link.local_port
    assert port is not None
    vehicle = ParamVehicle(port, vehicle_params or {})
    thread = threading.Thread(target=node.spin, daemon=True)
    thread.start()
    try:
        wait_until(lambda: bool(got), 10.0)
        return got[0]
    finally:
        node.request_stop()
        thread.join(timeout=10)
        node.close()
        vehicle.close()
        probe.close()


def test_the_bridge_publishes_the_vehicles_limits() -> None:
    lim = _bridge_limits(STOCK_SKID)
    assert (lim.source, lim.steering, lim.can_pivot) == ("vehicle", "skid", True)
    assert lim.params["SERVO1_FUNCTION"] == 73.0


def test_a_silent_vehicle_gets_the_default_limits() -> None:
    lim = _bridge_limits(None)
    assert (lim.source, lim.steering, lim.can_pivot) == ("default", "unicycle", True)
