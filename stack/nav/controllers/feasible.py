"""Shape a desired (v, w) command into one the vehicle can follow (pure;
docs/method.md#feasible-commands).

The local planners command a unicycle: any forward speed ``v`` with any yaw rate ``w``,
including ``v = 0`` (a turn in place). A car-like (Ackermann) vehicle follows the
bicycle model: it turns about a point on its rear axle line, at the curvature its
steering sets, so

    w = v / R,   R >= R_min   (the vehicle's minimum turn radius)

and it cannot turn at all without forward or backward speed. For a vehicle that cannot
pivot, :func:`shape_command` maps the desired command to the nearest one that obeys
that law:

1. the speed and yaw rate are clipped to the vehicle's own maxima (when it gave any);
2. a straight command (``w = 0``, a stop included) is left as it is;
3. with ``|v| >= creep``: ``|w| <= |v| / R_min`` (the turn is made as tight as the
   vehicle can, never tighter);
4. with ``|v| < creep`` (a turn asked with little or no speed): drive at ``creep`` in
   the direction that makes progress, forward unless the controller asked to reverse
   (``v < 0``), with ``|w| <= creep / R_min``. The sign of ``w`` is kept: backing up,
   the vehicle steers the other way to turn the same way. Hysteresis: with
   ``|v| < creep / 2`` the direction is the previous command's (``last_vx``), so a
   planner whose speed wavers about zero (a force about square to the heading) does not
   make the vehicle shuttle back and forth;
5. three-point turns (``three_point_turns``): when the caller gives the point the
   vehicle must reach (``goal``, body frame; the final goal) and it lies inside the
   tightest circle on its side (centre ``(0, +-R_min)``) by more than
   ``reach_margin_m``, no arc of radius >= R_min, forward or backward, passes within
   that margin of it: a car turning toward it circles it for ever. The command then
   backs up at ``creep``, yaw rate toward the goal: the vehicle moves onto the circle on
   the other side, away from the goal, while its heading turns toward it, until the
   goal is outside the circle and a forward arc reaches it.

``yaw_rate_cap="asked"`` keeps rules 1, 2, 4 and 5 (the speed a turn needs) but sends
the yaw rate as the controller asked it (within the vehicle's maximum) instead of
capping it at ``|v| / R_min``: for an autopilot whose yaw rate controller under-steers
a car at low speed, so that asking for more than the car can do is what makes it steer
at full lock. ArduPilot Rover is one (its steering is ``FF * w + P * error + I`` with
the feed-forward tuned at cruise speed): on the stock ``rover`` SITL a setpoint of
exactly ``v / R_min`` at 0.2 m/s turned the car on a 4.8 m circle, 2 rad/s at the same
speed on a 1.05 m one (its TURN_RADIUS is 0.9 m).

A lateral speed (``vy``, holonomic commands) is dropped: a car does not move sideways.
A vehicle that can pivot gets the command back unchanged (the same object).

:func:`cap_yaw_rate` applies rule 3 alone (it never raises the speed): a controller that
shaped its command and then slowed it for an obstacle (braking, yielding) re-applies the
radius with it, so a slower command turns less instead of turning in place.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field

from stack.nav.interfaces import Params, Velocity

Steering = Literal["ackermann", "skid", "unicycle"]

EPS_YAW_RATE = 1e-9
"""A yaw rate at or below this (rad/s) is a straight command."""


class SteeringLimits(Params):
    """How the vehicle can turn: the numbers of a ``VehicleLimits`` message that the
    feasibility rule needs (module doc). The defaults are an ideal differential drive
    (it pivots): commands pass unchanged."""

    steering: Steering = "unicycle"
    can_pivot: bool = True
    min_turn_radius_m: float = Field(default=0.0, ge=0.0, description="R_min")
    max_speed_mps: float | None = Field(default=None, gt=0.0)
    max_yaw_rate_rps: float | None = Field(default=None, gt=0.0)
    creep_speed_mps: float = Field(
        default=0.2, gt=0.0, description="the speed a turn asked with less is driven at"
    )
    three_point_turns: bool = Field(
        default=True, description="back up, turning toward it, from a goal inside the "
        "turning circle (rule 5)"
    )
    reach_margin_m: float = Field(
        default=0.25, ge=0.0, description="an arc passing this close to the goal reaches it "
        "(the goal tolerance)"
    )
    yaw_rate_cap: Literal["radius", "asked"] = Field(
        default="radius", description="radius: |w| <= |v| / R_min; asked: the yaw rate as "
        "asked, for an autopilot that under-steers at low speed (module doc)"
    )
    max_yaw_accel_rps2: float | None = Field(
        default=None, gt=0.0, description="how fast the autopilot ramps a turn-rate target"
    )
    latency_s: float = Field(
        default=0.0, ge=0.0, description="how long a setpoint takes to show in the motion"
    )

    @property
    def shapes(self) -> bool:
        """True when the rule changes anything: the vehicle cannot pivot."""
        return not self.can_pivot


def heading_lead_s(limits: SteeringLimits, max_yaw_rate_rps: float) -> float:
    """How far behind the command the vehicle's turning is, in seconds: the heading lead
    of the local planners' heading law (docs/method.md#heading-lead).

    An autopilot ramps its turn-rate target at ``max_yaw_accel_rps2`` and acts
    ``latency_s`` after a setpoint arrives. A step of ``w`` through a ramp at ``a`` lags
    the step by ``w / (2 a)`` on average (the ramp's centroid), so a turn of the
    planner's largest rate, capped by the vehicle's, lags by
    ``latency_s + min(w_planner, w_vehicle) / (2 a)``. A vehicle that reported neither
    (the simulator's kinematic rover, whose rate model the controller's own command
    limits already match) gets 0: the plain heading law."""
    if limits.max_yaw_accel_rps2 is None:
        return limits.latency_s
    w = max_yaw_rate_rps
    if limits.max_yaw_rate_rps is not None:
        w = min(w, limits.max_yaw_rate_rps)
    return limits.latency_s + w / (2.0 * limits.max_yaw_accel_rps2)


def yaw_rate_limit(speed_mps: float, limits: SteeringLimits) -> float:
    """The largest |w| the vehicle can turn at with forward speed ``speed_mps``:
    ``|v| / R_min`` for a vehicle that cannot pivot (infinite when R_min is 0), capped by
    its maximum yaw rate; the maximum yaw rate alone (or infinity) for one that can."""
    cap = limits.max_yaw_rate_rps if limits.max_yaw_rate_rps is not None else math.inf
    if limits.can_pivot or limits.min_turn_radius_m <= 0.0:
        return cap
    return min(cap, abs(speed_mps) / limits.min_turn_radius_m)


def _yaw_cap(speed_mps: float, limits: SteeringLimits) -> float:
    """The cap the rule applies: :func:`yaw_rate_limit`, or with ``yaw_rate_cap="asked"``
    the maximum yaw rate alone while the vehicle moves (none at all standing still)."""
    if limits.yaw_rate_cap == "asked" and not limits.can_pivot:
        if speed_mps == 0.0:
            return 0.0
        return limits.max_yaw_rate_rps if limits.max_yaw_rate_rps is not None else math.inf
    return yaw_rate_limit(speed_mps, limits)


def _clip(x: float, bound: float) -> float:
    return max(-bound, min(bound, x))


def inside_turning_circle(
    point: tuple[float, float], radius_m: float, margin_m: float = 0.0
) -> bool:
    """True when the body-frame ``point`` lies inside the circle of radius ``radius_m``
    tangent to the heading at the vehicle on the point's side (centre ``(0, +-R)``) by
    more than ``margin_m``. Every arc of radius >= R, forward or backward, stays further
    than ``margin_m`` from such a point."""
    tx, ty = point
    return math.hypot(tx, abs(ty) - radius_m) < radius_m - margin_m


def shape_command(
    cmd: Velocity, limits: SteeringLimits, goal: tuple[float, float] | None = None,
    last_vx: float = 0.0,
) -> Velocity:
    """The command the vehicle can follow nearest to ``cmd`` (module doc, rules 1-5);
    ``cmd`` itself when the vehicle can pivot. ``goal``: the point the vehicle must reach,
    in the body frame (x forward, y left), for rule 5; ``last_vx``: the forward speed of
    the previous shaped command, for rule 4's hysteresis."""
    if limits.can_pivot:
        return cmd
    vx, wz = cmd.vx, cmd.wz
    if limits.max_speed_mps is not None:
        vx = _clip(vx, limits.max_speed_mps)
    if limits.max_yaw_rate_rps is not None:
        wz = _clip(wz, limits.max_yaw_rate_rps)
    if abs(wz) <= EPS_YAW_RATE:
        wz = 0.0
    elif abs(vx) < limits.creep_speed_mps:
        creep = limits.creep_speed_mps
        if limits.max_speed_mps is not None:
            creep = min(creep, limits.max_speed_mps)
        backward = vx < 0.0 if abs(vx) >= 0.5 * creep else last_vx < 0.0
        vx = -creep if backward else creep
    if wz and goal is not None and vx > 0.0 and limits.three_point_turns and (
        limits.min_turn_radius_m > 0.0
        and inside_turning_circle(goal, limits.min_turn_radius_m, limits.reach_margin_m)
    ):
        vx = -limits.creep_speed_mps
        if limits.max_speed_mps is not None:
            vx = max(vx, -limits.max_speed_mps)
        wz = math.copysign(wz, goal[1])
    if wz:
        wz = _clip(wz, _yaw_cap(vx, limits))
    if (vx, 0.0, wz) == (cmd.vx, cmd.vy, cmd.wz):
        return cmd
    return Velocity(vx=vx, vy=0.0, wz=wz)


def cap_yaw_rate(cmd: Velocity, limits: SteeringLimits) -> Velocity:
    """Rule 3 alone: ``|w| <= |v| / R_min`` (with ``yaw_rate_cap="asked"``: no turn while
    standing still) and no lateral speed, for a vehicle that cannot pivot; the speed is
    never raised. ``cmd`` itself when nothing changes."""
    if limits.can_pivot:
        return cmd
    wz = _clip(cmd.wz, _yaw_cap(cmd.vx, limits))
    if wz == cmd.wz and cmd.vy == 0.0:
        return cmd
    return Velocity(vx=cmd.vx, vy=0.0, wz=wz)


def is_feasible(cmd: Velocity, limits: SteeringLimits, *, tol: float = 1e-9) -> bool:
    """True when the vehicle can follow ``cmd`` as it is: it pivots, or the command is
    straight, or ``|w| <= |v| / R_min`` (and the maxima, when given, hold). The bicycle
    model's test, whatever ``yaw_rate_cap`` says."""
    if limits.max_speed_mps is not None and abs(cmd.vx) > limits.max_speed_mps + tol:
        return False
    if limits.max_yaw_rate_rps is not None and abs(cmd.wz) > limits.max_yaw_rate_rps + tol:
        return False
    if limits.can_pivot:
        return True
    return abs(cmd.vy) <= tol and abs(cmd.wz) <= yaw_rate_limit(cmd.vx, limits) + tol
