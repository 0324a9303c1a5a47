"""An ArduPilot Rover's parameters -> VehicleLimits (stack/vehicle/limits.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from stack.messages import antfield as af
from stack.vehicle.limits import (
    PARAM_NAMES,
    default_limits,
    describe,
    estimated_speed_max,
    has_skid_steering,
    limits_from_params,
)

ROOT = Path(__file__).resolve().parents[2]

# ArduPilot's stock SITL defaults, as the `rover` SITL (Ackermann model, rover.parm)
# answered PARAM_REQUEST_READ: the firmware's own defaults plus the parm file's
# CRUISE_SPEED 5, CRUISE_THROTTLE 30, WP_SPEED 5
STOCK_ROVER: dict[str, float] = {
    "FRAME_CLASS": 1.0, "FRAME_TYPE": 0.0, "PILOT_STEER_TYPE": 0.0,
    "CRUISE_SPEED": 5.0, "CRUISE_THROTTLE": 30.0, "SPEED_MAX": 0.0, "WP_SPEED": 5.0,
    "ATC_ACCEL_MAX": 1.0, "ATC_DECEL_MAX": 0.0, "ATC_STR_RAT_MAX": 120.0,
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
