"""The one-process simulator's vehicle models: the default is the scenario's kinematics
step for step, and ArduPilot Rover's measured response (``ArduRoverVehicle``) answers a
command as the autopilot does: a skid-steered rover pivots, a car does not turn standing
still, and either lags its command."""

from __future__ import annotations

import math

import pytest

from robot_sim.mavlink_rover import ArduRoverVehicle
from robot_sim.rover import RoverLimits, RoverState, step_state
from robot_sim.sim import Kinematic
from stack.nav.interfaces import Pose2D, Velocity


def _drive(model: object, cmd: Velocity, seconds: float, dt: float = 0.1) -> list[RoverState]:
    state = RoverState(Pose2D(0.0, 0.0, 0.0), Velocity(), 0.0)
    out = [state]
    for _ in range(round(seconds / dt)):
        state = model.step(state, cmd, dt)  # type: ignore[attr-defined]
        out.append(state)
    return out


def test_the_default_model_is_the_kinematics_step() -> None:
    limits = RoverLimits()
    cmd = Velocity(0.4, 0.0, 0.7)
    a = RoverState(Pose2D(1.0, 2.0, 0.3), Velocity(0.1, 0.0, 0.0), 0.0)
    assert Kinematic(limits).step(a, cmd, 0.1) == step_state(a, cmd, 0.1, limits)


def test_skid_rover_pivots_and_reaches_the_commanded_rates_late() -> None:
    states = _drive(ArduRoverVehicle("rover-skid"), Velocity(0.0, 0.0, 1.0), 3.0)
    # standing still it turns at the asked 1 rad/s (counter-clockwise) ...
    assert states[-1].velocity.wz == pytest.approx(1.0, abs=0.05)
    assert math.hypot(states[-1].pose.x, states[-1].pose.y) < 0.05
    # ... but not at once: the autopilot's rate ramp and the link's latency
    assert abs(states[1].velocity.wz) < 0.5


def test_a_car_does_not_turn_standing_still_and_turns_when_moving() -> None:
    car = ArduRoverVehicle("rover")
    still = _drive(car, Velocity(0.0, 0.0, 1.0), 2.0)
    assert abs(still[-1].pose.yaw) < math.radians(1.0)
    moving = _drive(ArduRoverVehicle("rover"), Velocity(0.5, 0.0, 0.5), 6.0)
    assert moving[-1].velocity.vx == pytest.approx(0.5, abs=0.05)
    assert moving[-1].pose.yaw > 0.3  # counter-clockwise, as asked
