"""The feasibility rule for a vehicle that cannot pivot (docs/method.md#feasible-commands)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from stack.nav.controllers.feasible import (
    SteeringLimits,
    cap_yaw_rate,
    inside_turning_circle,
    is_feasible,
    shape_command,
    yaw_rate_limit,
)
from stack.nav.interfaces import Velocity

# ArduPilot's stock `rover` SITL: TURN_RADIUS 0.9 m, ATC_STR_RAT_MAX 120 deg/s
CAR = SteeringLimits(steering="ackermann", can_pivot=False, min_turn_radius_m=0.9,
                     max_yaw_rate_rps=math.radians(120.0), creep_speed_mps=0.2)
SKID = SteeringLimits(steering="skid", can_pivot=True, min_turn_radius_m=0.0)


def test_a_pivoting_vehicle_gets_the_same_command_back() -> None:
    for cmd in (Velocity(0.0, 0.0, 1.5), Velocity(-0.3, 0.1, -2.0), Velocity()):
        assert shape_command(cmd, SKID) is cmd
        assert shape_command(cmd, SteeringLimits()) is cmd
        assert cap_yaw_rate(cmd, SKID) is cmd


def test_a_turn_in_place_becomes_a_forward_creep_on_the_tightest_circle() -> None:
    out = shape_command(Velocity(0.0, 0.0, 1.5), CAR)
    assert out.vx == pytest.approx(0.2)
    assert out.wz == pytest.approx(0.2 / 0.9)  # w = v / R_min: the bicycle model's tightest
    out = shape_command(Velocity(0.0, 0.0, -1.5), CAR)
    assert (out.vx, out.wz) == pytest.approx((0.2, -0.2 / 0.9))


def test_a_slow_reverse_turn_creeps_backwards_and_keeps_the_turn_direction() -> None:
    out = shape_command(Velocity(-0.15, 0.0, 1.0), CAR)
    assert out.vx == pytest.approx(-0.2)
    assert out.wz == pytest.approx(0.2 / 0.9)  # still turns left: steers right, backing up


def test_a_goal_inside_the_turning_circle_is_reached_by_a_three_point_turn() -> None:
    # 0.5 m to the left: 0.4 m from the left circle's centre, inside its 0.9 m radius by
    # 0.5 m, more than the 0.25 m margin: no arc of radius 0.9 m passes within 0.25 m of it
    assert inside_turning_circle((0.0, 0.5), 0.9, 0.25)
    assert not inside_turning_circle((0.0, 0.5), 0.9, 0.55)
    assert not inside_turning_circle((0.0, 2.0), 0.9)
    assert not inside_turning_circle((1.0, 0.5), 0.9)  # far enough ahead: an arc gets there
    assert not inside_turning_circle((-2.0, 0.1), 0.9)  # behind: a U-turn gets there
    for turn in (Velocity(0.0, 0.0, 1.5), Velocity(0.4, 0.0, 1.5)):
        out = shape_command(turn, CAR, goal=(0.0, 0.5))
        assert (out.vx, out.wz) == pytest.approx((-0.2, 0.2 / 0.9))  # backs up, turning left
        assert shape_command(out, CAR, goal=(0.0, 0.5)) == out
    out = shape_command(Velocity(0.0, 0.0, 1.5), CAR, goal=(0.0, -0.5))
    assert (out.vx, out.wz) == pytest.approx((-0.2, -0.2 / 0.9))  # toward the goal: right
    assert shape_command(Velocity(0.0, 0.0, 1.5), CAR, goal=(0.0, 2.0)).vx == pytest.approx(0.2)
    no_reverse = CAR.model_copy(update={"three_point_turns": False})
    assert shape_command(Velocity(0.0, 0.0, 1.5), no_reverse, goal=(0.0, 0.5)).vx == (
        pytest.approx(0.2))


def test_a_speed_wavering_about_zero_keeps_the_creep_direction() -> None:
    for vx in (0.05, -0.05, 0.0):
        assert shape_command(Velocity(vx, 0.0, 1.0), CAR, last_vx=-0.2).vx == -0.2
        assert shape_command(Velocity(vx, 0.0, 1.0), CAR, last_vx=0.2).vx == 0.2
    assert shape_command(Velocity(-0.15, 0.0, 1.0), CAR, last_vx=0.2).vx == -0.2  # clear
    assert shape_command(Velocity(0.15, 0.0, 1.0), CAR, last_vx=-0.2).vx == 0.2


def test_a_fast_turn_is_capped_by_the_radius() -> None:
    out = shape_command(Velocity(0.45, 0.0, 1.5), CAR)
    assert out.vx == 0.45
    assert out.wz == pytest.approx(0.5)
    gentle = Velocity(0.45, 0.0, 0.3)  # within the radius: as it is
    assert shape_command(gentle, CAR) is gentle


def test_straight_commands_and_stops_are_left_alone() -> None:
    for cmd in (Velocity(), Velocity(0.05, 0.0, 0.0), Velocity(-0.4, 0.0, 0.0)):
        assert shape_command(cmd, CAR) is cmd


def test_the_vehicle_maxima_clip_and_a_car_does_not_move_sideways() -> None:
    limits = CAR.model_copy(update={"max_speed_mps": 0.3, "max_yaw_rate_rps": 0.2})
    out = shape_command(Velocity(0.8, 0.2, 0.9), limits)
    assert (out.vx, out.vy, out.wz) == pytest.approx((0.3, 0.0, 0.2))
    assert shape_command(Velocity(0.5, 0.3, 0.0), CAR) == Velocity(0.5, 0.0, 0.0)


def test_cap_never_raises_the_speed() -> None:
    braked = Velocity(0.0, 0.0, 1.2)  # a shaped creep the brake stopped
    assert cap_yaw_rate(braked, CAR) == Velocity(0.0, 0.0, 0.0)
    slow = Velocity(0.09, 0.0, 0.5)
    out = cap_yaw_rate(slow, CAR)
    assert (out.vx, out.vy, out.wz) == pytest.approx((0.09, 0.0, 0.1))


def test_asked_yaw_rates_keep_the_speed_rules_for_an_autopilot_that_under_steers() -> None:
    asked = CAR.model_copy(update={"yaw_rate_cap": "asked"})
    out = shape_command(Velocity(0.0, 0.0, 1.5), asked)
    assert (out.vx, out.wz) == pytest.approx((0.2, 1.5))  # creeps, full-lock setpoint
    assert not is_feasible(out, asked)  # more than the bicycle model gives: on purpose
    out = shape_command(Velocity(0.0, 0.0, 1.5), asked, goal=(0.0, 0.5))
    assert (out.vx, out.wz) == pytest.approx((-0.2, 1.5))
    fast = Velocity(0.45, 0.0, 1.5)
    assert shape_command(fast, asked) is fast
    assert shape_command(Velocity(0.4, 0.0, 3.0), asked).wz == pytest.approx(math.radians(120))
    assert cap_yaw_rate(Velocity(0.0, 0.0, 1.2), asked) == Velocity(0.0, 0.0, 0.0)


def test_yaw_rate_limit() -> None:
    assert yaw_rate_limit(0.45, CAR) == pytest.approx(0.5)
    assert yaw_rate_limit(-0.45, CAR) == pytest.approx(0.5)
    assert yaw_rate_limit(10.0, CAR) == pytest.approx(math.radians(120.0))
    assert yaw_rate_limit(0.0, SKID) == math.inf


finite = st.floats(-3.0, 3.0, allow_nan=False)


@given(finite, finite, finite)
def test_every_shaped_command_is_feasible_and_shaping_it_again_changes_nothing(
    vx: float, vy: float, wz: float
) -> None:
    out = shape_command(Velocity(vx, vy, wz), CAR)
    assert is_feasible(out, CAR)
    assert shape_command(out, CAR) == out
    if abs(out.wz) > 0.0:  # a turn is made with at least the creep speed
        assert abs(out.vx) >= CAR.creep_speed_mps - 1e-12
        assert math.copysign(1.0, out.wz) == math.copysign(1.0, wz)
    if vx <= -0.5 * CAR.creep_speed_mps and abs(wz) > 1e-9:
        assert out.vx < 0.0  # asked to reverse: it reverses
