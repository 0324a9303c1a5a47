"""Rover kinematics: analytic straight and arc motion, limits, holonomic mode, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from robot_sim.rover import Rover, RoverLimits, RoverState, limit_command, step_state
from stack.errors import ConfigError, ControlError
from stack.nav.interfaces import Pose2D, Velocity

FREE = RoverLimits(max_accel_m_s2=math.inf, max_yaw_accel_rad_s2=math.inf, max_yaw_rate_rad_s=5.0)


def _run(state: RoverState, cmd: Velocity, dt: float, n: int, limits: RoverLimits) -> RoverState:
    for _ in range(n):
        state = step_state(state, cmd, dt, limits)
    return state


def test_defaults() -> None:
    lim = RoverLimits()
    assert (lim.max_speed_m_s, lim.radius_m, lim.holonomic) == (0.5, 0.2, False)


def test_straight_line_is_exact() -> None:
    s = _run(RoverState(Pose2D(1.0, 2.0, 0.7), Velocity()), Velocity(0.5), 0.1, 40, FREE)
    assert s.pose.x == pytest.approx(1.0 + 2.0 * math.cos(0.7), abs=1e-12)
    assert s.pose.y == pytest.approx(2.0 + 2.0 * math.sin(0.7), abs=1e-12)
    assert s.pose.yaw == pytest.approx(0.7) and s.t == pytest.approx(4.0)


@pytest.mark.parametrize("dt", [0.01, 0.1, 0.375, 3.0])
def test_arc_is_exact_for_any_step(dt: float) -> None:
    v, w, th0, duration = 0.4, 0.8, -0.3, 3.0
    start = RoverState(Pose2D(0.5, -1.0, th0), Velocity(v, 0.0, w))
    s = _run(start, Velocity(v, 0.0, w), dt, round(duration / dt), FREE)
    th = th0 + w * duration
    assert s.pose.x == pytest.approx(0.5 + v / w * (math.sin(th) - math.sin(th0)), abs=1e-9)
    assert s.pose.y == pytest.approx(-1.0 - v / w * (math.cos(th) - math.cos(th0)), abs=1e-9)
    assert s.pose.yaw == pytest.approx(math.remainder(th, 2 * math.pi), abs=1e-9)


def test_tiny_yaw_rate_uses_the_series_without_loss() -> None:
    s = step_state(RoverState(Pose2D(0, 0, 0), Velocity(0.5, 0, 1e-9)), Velocity(0.5, 0, 1e-9),
                   1.0, FREE)
    assert s.pose.x == pytest.approx(0.5, abs=1e-15)
    assert s.pose.y == pytest.approx(0.25e-9, rel=1e-6)


def test_acceleration_ramp() -> None:
    lim = RoverLimits(max_accel_m_s2=1.0)
    s = RoverState(Pose2D(0, 0, 0), Velocity())
    speeds, xs = [], []
    for _ in range(8):
        s = step_state(s, Velocity(2.0), 0.1, lim)
        speeds.append(s.velocity.vx)
        xs.append(s.pose.x)
    np.testing.assert_allclose(speeds, [0.1, 0.2, 0.3, 0.4, 0.5, 0.5, 0.5, 0.5], atol=1e-12)
    assert xs[4] == pytest.approx(0.015 * 10) and xs[7] == pytest.approx(0.15 + 3 * 0.05)


def test_limits_respected_under_random_commands() -> None:
    rng = np.random.default_rng(3)
    for holonomic in (False, True):
        lim = RoverLimits(max_speed_m_s=0.5, max_accel_m_s2=0.8, max_yaw_rate_rad_s=1.2,
                          max_yaw_accel_rad_s2=2.0, holonomic=holonomic)
        s = RoverState(Pose2D(0, 0, 0), Velocity())
        dt = 0.05
        for cmd in rng.uniform(-3, 3, size=(400, 3)):
            n = step_state(s, Velocity(*cmd), dt, lim)
            v0, v1 = s.velocity, n.velocity
            assert math.hypot(v1.vx, v1.vy) <= 0.5 + 1e-12
            assert math.hypot(v1.vx - v0.vx, v1.vy - v0.vy) <= 0.8 * dt + 1e-12
            assert abs(v1.wz) <= 1.2 + 1e-12
            assert abs(v1.wz - v0.wz) <= 2.0 * dt + 1e-12
            assert -math.pi <= n.pose.yaw < math.pi
            moved = math.hypot(n.pose.x - s.pose.x, n.pose.y - s.pose.y)
            assert moved <= math.hypot(v1.vx, v1.vy) * dt + 1e-12
            if not holonomic:
                assert v1.vy == 0.0
            s = n


def test_unicycle_ignores_lateral_command() -> None:
    s = step_state(RoverState(Pose2D(0, 0, 0), Velocity()), Velocity(0.0, 0.5, 0.0), 1.0, FREE)
    assert (s.pose.x, s.pose.y, s.velocity.vy) == (0.0, 0.0, 0.0)


def test_holonomic_body_frame_motion() -> None:
    lim = FREE.model_copy(update={"holonomic": True})
    s = step_state(RoverState(Pose2D(1, 1, math.pi / 2), Velocity()), Velocity(0.0, 0.3), 2.0, lim)
    assert s.pose.x == pytest.approx(0.4) and s.pose.y == pytest.approx(1.0)
    capped = limit_command(Velocity(0.4, 0.4, 0.0), lim)
    assert math.hypot(capped.vx, capped.vy) == pytest.approx(0.5) and capped.vx == capped.vy
    # rotating while translating: one big exact step equals many small ones
    cmd = Velocity(0.3, -0.2, 1.1)
    start = RoverState(Pose2D(0, 0, 0.2), cmd)
    big = step_state(start, cmd, 2.0, lim)
    small = _run(start, cmd, 0.01, 200, lim)
    assert big.pose.x == pytest.approx(small.pose.x, abs=1e-9)
    assert big.pose.y == pytest.approx(small.pose.y, abs=1e-9)


def test_rover_wrapper_is_deterministic() -> None:
    cmds = [Velocity(0.5, 0, 0.3), Velocity(0.2, 0, -1.0), Velocity(-0.4, 0, 0)]
    a, b = Rover(), Rover()
    for c in cmds * 10:
        sa = a.step(c, 0.1)
        assert sa == b.step(c, 0.1)
    ref = RoverState(Pose2D(0.0, 0.0), Velocity())
    for c in cmds * 10:
        ref = step_state(ref, c, 0.1, RoverLimits())
    assert a.state == ref


def test_invalid_inputs() -> None:
    with pytest.raises(ValidationError, match=r"max_speed_m_s must be > 0"):
        RoverLimits(max_speed_m_s=-0.5)
    with pytest.raises(ValidationError, match=r"max_yaw_rate_rad_s must be > 0"):
        RoverLimits(max_yaw_rate_rad_s=0.0)
    with pytest.raises(ValidationError, match=r"radius_m must be a positive"):
        RoverLimits(radius_m=0.0)
    with pytest.raises(ValidationError, match="Extra inputs are not permitted"):
        RoverLimits(wheel_base_m=0.3)  # type: ignore[call-arg]
    state = RoverState(Pose2D(0, 0, 0), Velocity())
    with pytest.raises(ConfigError, match="dt must be positive"):
        step_state(state, Velocity(0.1), 0.0, RoverLimits())
    with pytest.raises(ControlError, match="wz must be finite"):
        step_state(state, Velocity(0.1, 0.0, math.nan), 0.1, RoverLimits())
