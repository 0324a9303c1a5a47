"""The simulated MAVLink rover's ``rover`` and ``rover-skid`` frames answer as ArduPilot
Rover SITL was measured to (docs/mavlink.md#measured-response), and against SITL itself
(skipped with one line where ARDUPILOT_SITL names none) they drive the same 20 s setpoint
sequence to the same place."""

from __future__ import annotations

import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.mavlink_rover import (
    SITL_PHYSICS,
    AutopilotConfig,
    RoverAutopilot,
    frame_params,
    read_parm,
)
from stack.errors import ConfigError
from stack.vehicle.limits import PARAM_NAMES, limits_from_params
from tests.helpers.sitl import start_sitl
from tools.bench.ardupilot_response import (
    SEQUENCES,
    Segment,
    compare,
    figures,
    measure,
    simulate,
)

_GCS = mav.MAVLink(None, srcSystem=255, srcComponent=190)


def gcs(msg: Any) -> Any:
    return _GCS.decode(bytearray(msg.pack(_GCS)))


def _hold(frame: str, vx: float, yaw_rate: float, seconds: float) -> Any:
    return simulate(frame, (Segment(seconds, vx, yaw_rate),))  # type: ignore[arg-type]


def test_the_steering_follows_the_servo_functions_as_on_ardupilot() -> None:
    car = RoverAutopilot(AutopilotConfig(frame="rover"))
    skid = RoverAutopilot(AutopilotConfig(frame="rover-skid"))
    assert car.dynamics is not None and not car.dynamics.skid_steering
    assert skid.dynamics is not None and skid.dynamics.skid_steering
    assert car.dynamics.physics == SITL_PHYSICS["rover"]
    assert skid.dynamics.physics == SITL_PHYSICS["rover-skid"]
    # throttle-left and throttle-right outputs make any frame skid-steered
    swapped = RoverAutopilot(AutopilotConfig(
        frame="rover", params={"SERVO1_FUNCTION": 73, "SERVO3_FUNCTION": 74}))
    assert swapped.dynamics is not None and swapped.dynamics.skid_steering
    assert swapped.dynamics.physics.skid
    assert RoverAutopilot().dynamics is None  # the default stays the unicycle


def test_a_car_cannot_turn_standing_still_and_a_skid_rover_pivots() -> None:
    car = _hold("rover", 0.0, 1.0, 4.0)
    skid = _hold("rover-skid", 0.0, 1.0, 4.0)
    assert abs(car.yaw[-1] - car.yaw[0]) < 1e-9
    assert car.path_length() < 1e-9
    # 1 rad/s, ramped at ATC_STR_ACC_MAX (2.09 rad/s^2), after the 60 ms latency
    assert skid.yaw[-1] - skid.yaw[0] == pytest.approx(4.0 - 0.06 - 0.24, abs=0.05)
    assert skid.path_length() < 0.01


def test_a_car_turns_no_tighter_than_its_circle_and_half_as_fast_when_slow() -> None:
    """At 0.5 m/s the Ackermann SITL reaches 0.255 rad/s of 0.5 asked (no integrator
    below MOT_SPD_SCA_BASE) and turns on a 0.9 m radius at most (its 1.8 m circle)."""
    tight = figures("turns", simulate("rover", SEQUENCES["turns"]))
    radii = {what: value for what, value, _ in tight}
    assert radii["turn 0.5 m/s, 2 rad/s asked: radius"] == pytest.approx(0.9, abs=0.02)
    assert radii["turn 1 m/s, 2 rad/s asked: radius"] == pytest.approx(0.9, abs=0.02)
    assert radii["turn 0.5 m/s, 0.5 rad/s asked: radius"] == pytest.approx(1.99, rel=0.05)
    slow = figures("yaw_steps_moving", simulate("rover", SEQUENCES["yaw_steps_moving"]))
    assert slow[0][1] == pytest.approx(0.255, abs=0.02)
    skid = figures("turns", simulate("rover-skid", SEQUENCES["turns"]))
    assert dict((w, v) for w, v, _ in skid)["turn 0.25 m/s, 2 rad/s asked: radius"] == \
        pytest.approx(0.125, abs=0.01)


def test_speed_steps_overshoot_as_measured() -> None:
    car = dict((w, v) for w, v, _ in figures("speed_steps", simulate(
        "rover", SEQUENCES["speed_steps"])))
    skid = dict((w, v) for w, v, _ in figures("speed_steps", simulate(
        "rover-skid", SEQUENCES["speed_steps"])))
    assert car["0 -> 0.5 m/s: overshoot"] == pytest.approx(31.4, abs=3)
    assert car["0 -> 0.5 m/s: time to 90 %"] == pytest.approx(0.98, abs=0.1)
    assert skid["0 -> 0.5 m/s: overshoot"] == pytest.approx(7.2, abs=3)
    assert skid["1 -> 0 m/s: largest deceleration"] == pytest.approx(1.09, abs=0.1)


def test_reverse_turns_the_way_it_is_told() -> None:
    """A yaw rate while reversing (negative vx, mask 1479) turns the vehicle the way the
    yaw rate says, on both frames, as on SITL."""
    for frame in ("rover", "rover-skid"):
        tr = _hold(frame, -0.5, 0.5, 5.0)
        assert tr.speed[-1] == pytest.approx(-0.5, abs=0.05)
        assert tr.yaw[-1] - tr.yaw[0] > 0.5


def test_parameters_are_answered_set_and_used() -> None:
    ap = RoverAutopilot(AutopilotConfig(frame="rover-skid", estimate_delay_s=0.0))
    got = ap.handle(gcs(mav.MAVLink_param_request_read_message(1, 1, b"ATC_STR_RAT_MAX", -1)),
                    0.0)
    assert [m.get_type() for m in got] == ["PARAM_VALUE"]
    assert got[0].param_id == "ATC_STR_RAT_MAX" and got[0].param_value == 120.0
    assert ap.handle(gcs(mav.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1)), 0) == []
    every = ap.handle(gcs(mav.MAVLink_param_request_list_message(1, 1)), 0.0)
    assert len(every) == every[0].param_count == len(ap.params)
    answered = {m.param_id: m.param_value for m in every}
    assert set(PARAM_NAMES) <= set(answered)
    limits = limits_from_params(answered)
    assert limits.steering == "skid" and limits.can_pivot
    car = limits_from_params(frame_params("rover"))
    assert car.steering == "ackermann" and car.min_turn_radius_m == pytest.approx(0.9)
    set_ = ap.handle(gcs(mav.MAVLink_param_set_message(
        1, 1, b"ATC_STR_RAT_MAX", 30.0, mav.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert set_[0].param_value == 30.0
    assert ap.dynamics is not None and ap.dynamics.heading_rate(math.pi) == pytest.approx(
        math.radians(30.0))
    # the unicycle has no parameters of its own: the bridge falls back to its defaults
    assert RoverAutopilot().handle(gcs(mav.MAVLink_param_request_list_message(1, 1)), 0) == []


def test_parameter_files_read_as_sitl_defaults() -> None:
    text = "# skid\nSERVO1_FUNCTION 73\nSERVO3_FUNCTION,74\n\nCRUISE_SPEED 3 # m/s\n"
    assert read_parm(text) == {"SERVO1_FUNCTION": 73.0, "SERVO3_FUNCTION": 74.0,
                               "CRUISE_SPEED": 3.0}
    with pytest.raises(ConfigError):
        read_parm("CRUISE_SPEED fast\n")


@pytest.mark.integration
@pytest.mark.timeout(180)
@pytest.mark.parametrize("model", ["rover", "rover-skid"])
def test_the_20s_sequence_ends_where_sitl_ends(model: str) -> None:
    """``mixed_20s`` (straights, turns both ways, a turn standing still, a short reverse:
    a controller's kind of output, BODY_NED velocity + yaw rate at 10 Hz) on SITL of
    ``model`` at speedup 5 and on the simulated rover of the same frame, fed the same
    setpoints at the same vehicle times, both from rest. The errors, each at the end of
    the sequence and in the frame of each run's own start pose
    (:func:`tools.bench.ardupilot_response.compare`):

    - distance: the gap between the two end points, over SITL's path length, and the
      difference of the two path lengths, over SITL's: each under 10 %;
    - heading: the difference of the two heading changes, over the heading SITL turned
      through in all (every turn counted): under 10 %.

    (SITL's own EKF position and velocity disagree by up to 4 % of a path's length.)"""
    with start_sitl(model, speedup=5) as vehicle:  # type: ignore[arg-type]
        frame, traces = measure(vehicle.url, ["mixed_20s"])
    assert frame == model
    sitl = traces["mixed_20s"]
    sim = simulate(frame, SEQUENCES["mixed_20s"], sitl.sends)
    err = compare(sitl, sim)
    assert sitl.path_length() > 5.0 and sitl.turned() > math.radians(45)
    assert err["position_error"] < 0.10, err
    assert err["distance_error"] < 0.10, err
    assert err["heading_error"] < 0.10, err
