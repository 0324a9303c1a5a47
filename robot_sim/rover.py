"""Rover kinematics: a rate-limited unicycle (or holonomic base) at a fixed step (pure).

Frames follow :mod:`stack.nav.interfaces`: pose in the map frame (x east, y north, yaw
CCW from +x), velocity in the body frame (vx forward, vy left, wz CCW).

One step of length dt:

1. The command is clipped to the speed limits: ``|vx| <= max_speed`` for the unicycle
   (``vy`` is ignored), ``hypot(vx, vy) <= max_speed`` (direction kept) when holonomic,
   and ``|wz| <= max_yaw_rate``.
2. The velocity moves toward it by at most ``max_accel * dt`` (the change vector's norm,
   when holonomic) and ``max_yaw_accel * dt``.
3. The new velocity is held over the step (zero-order hold, as a motor controller
   applies it) and the pose is integrated exactly along the resulting arc:
   ``p' = p + R(yaw) M(wz dt) [vx, vy] dt`` with
   ``M(phi) = [[sin phi / phi, -(1 - cos phi) / phi], [(1 - cos phi) / phi, sin phi / phi]]``
   (series form for small phi), ``yaw' = wrap(yaw + wz dt)``.

A constant command from a state already at that velocity therefore lands on the analytic
straight line or circle for any dt. Defaults: ``max_speed_m_s = 0.5`` (docs/method.md#rover-model:
the paper's travel times imply about 0.45 m/s); ``radius_m = 0.2``, below 0.5/sqrt(5) cell
(0.224 m at 1 m cells), the closest a strict-corner-rule move with |dx|, |dy| <= 2 comes
to a grid vertex, so a disc following any such move of the global planners stays clear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, ValidationInfo, field_validator

from stack.errors import ConfigError, ControlError
from stack.nav.interfaces import Pose2D, Velocity, wrap_angle


class RoverLimits(BaseModel):
    """Speed and acceleration limits and footprint of the simulated rover."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_speed_m_s: float = 0.5
    max_accel_m_s2: float = 1.0
    max_yaw_rate_rad_s: float = 1.5
    max_yaw_accel_rad_s2: float = 3.0
    radius_m: float = 0.2
    holonomic: bool = False

    @field_validator(
        "max_speed_m_s", "max_accel_m_s2", "max_yaw_rate_rad_s", "max_yaw_accel_rad_s2"
    )
    @classmethod
    def _positive_limit(cls, v: float, info: ValidationInfo) -> float:
        if math.isnan(v) or v <= 0:
            raise ValueError(f"{info.field_name} must be > 0 (inf for no limit), got {v}")
        return v

    @field_validator("radius_m")
    @classmethod
    def _radius_positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"radius_m must be a positive finite number of metres, got {v}")
        return v


@dataclass(frozen=True)
class RoverState:
    """Pose (map frame), body velocity and simulation time (s)."""

    pose: Pose2D
    velocity: Velocity
    t: float = 0.0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def limit_command(command: Velocity, limits: RoverLimits) -> Velocity:
    """The command clipped to the speed and yaw-rate limits (step 1 of the module doc)."""
    for name, value in (("vx", command.vx), ("vy", command.vy), ("wz", command.wz)):
        if not math.isfinite(value):
            raise ControlError(f"velocity command {name} must be finite, got {value}")
    vmax, wmax = limits.max_speed_m_s, limits.max_yaw_rate_rad_s
    wz = _clip(command.wz, -wmax, wmax)
    if not limits.holonomic:
        return Velocity(_clip(command.vx, -vmax, vmax), 0.0, wz)
    speed = math.hypot(command.vx, command.vy)
    k = vmax / speed if speed > vmax else 1.0
    return Velocity(command.vx * k, command.vy * k, wz)


def _arc_factors(phi: float) -> tuple[float, float]:
    """(sin phi / phi, (1 - cos phi) / phi), by series near zero."""
    if abs(phi) < 1e-4:
        p2 = phi * phi
        return 1.0 - p2 / 6.0, phi / 2.0 - phi * p2 / 24.0
    return math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi


def step_state(
    state: RoverState, command: Velocity, dt: float, limits: RoverLimits
) -> RoverState:
    """The state dt seconds later under command (the module doc's three steps)."""
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"rover step dt must be positive and finite, got {dt}")
    target = limit_command(command, limits)
    v0 = state.velocity
    dv = limits.max_accel_m_s2 * dt
    dw = limits.max_yaw_accel_rad_s2 * dt
    wz = v0.wz + _clip(target.wz - v0.wz, -dw, dw)
    if limits.holonomic:
        ex, ey = target.vx - v0.vx, target.vy - v0.vy
        norm = math.hypot(ex, ey)
        k = dv / norm if norm > dv else 1.0
        vx, vy = v0.vx + ex * k, v0.vy + ey * k
    else:
        vx, vy = v0.vx + _clip(target.vx - v0.vx, -dv, dv), 0.0
    s, c1 = _arc_factors(wz * dt)
    bx = (s * vx - c1 * vy) * dt
    by = (c1 * vx + s * vy) * dt
    yaw = state.pose.yaw
    cy, sy = math.cos(yaw), math.sin(yaw)
    pose = Pose2D(
        state.pose.x + cy * bx - sy * by,
        state.pose.y + sy * bx + cy * by,
        wrap_angle(yaw + wz * dt),
    )
    return RoverState(pose, Velocity(vx, vy, wz), state.t + dt)


class Rover:
    """A rover holding its state; ``step`` advances it with :func:`step_state`."""

    def __init__(self, limits: RoverLimits | None = None, state: RoverState | None = None) -> None:
        self.limits = limits if limits is not None else RoverLimits()
        self.state = state if state is not None else RoverState(Pose2D(0.0, 0.0), Velocity())

    def step(self, command: Velocity, dt: float) -> RoverState:
        """Advance by dt under command and return the new state."""
        self.state = step_state(self.state, command, dt, self.limits)
        return self.state
