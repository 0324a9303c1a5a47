"""An ArduPilot Rover's parameters -> what it can do (a ``VehicleLimits`` message).

Pure: numbers in, a message out. The vehicle bridge reads :data:`PARAM_NAMES` over
MAVLink (PARAM_REQUEST_READ by name) once connected and publishes
:func:`limits_from_params` of the answers on ``vehicle/limits`` (latched).

The parameters (ArduPilot Rover, ``Rover/Parameters.cpp``, ``AR_AttitudeControl``,
``AR_WPNav``, ``AP_MotorsUGV``):

- ``FRAME_CLASS`` (1 Rover, 2 Boat, 3 BalanceBot) and ``FRAME_TYPE`` (0 undefined, 1-4
  omni frames): what the vehicle is. Kept in ``params``; an omni frame pivots.
- Steering kind. ArduPilot has no one parameter for it: it has *skid steering* when some
  output is assigned throttle-left and another throttle-right
  (``SERVOn_FUNCTION`` = 73 and 74; ``AP_MotorsUGV::have_skid_steering``), else it steers
  with a steering output (function 26, ground steering) like a car.
  ``PILOT_STEER_TYPE`` is read too, but it only says how the pilot's RC sticks are
  interpreted (0 default, 1 two paddles, 2/3 reversing behaviour); it does not change
  how the vehicle turns.
- ``CRUISE_SPEED`` (m/s) and ``CRUISE_THROTTLE`` (%): the cruise point; ``SPEED_MAX``
  (m/s, 0 = estimated): the maximum speed, which ArduPilot estimates as
  ``CRUISE_SPEED / (CRUISE_THROTTLE / 100)`` when it is 0 (``Mode::calc_speed_max``,
  cruise speed itself when the throttle is outside 5-100%). ``WP_SPEED`` (m/s, 0 = use
  CRUISE_SPEED): the speed of its own waypoint navigation.
- ``ATC_ACCEL_MAX`` / ``ATC_DECEL_MAX`` (m/s^2, 0 = no limit / as accel): the speed
  controller's limits. ``ATC_STR_RAT_MAX`` (deg/s, 0 = no limit): the yaw rate limit of
  the steering rate controller; ``ATC_STR_ACC_MAX`` (deg/s^2, 0 = no limit): how fast
  that controller ramps its turn-rate target; ``ATC_TURN_MAX_G`` (g): the lateral
  acceleration limit.
- ``SCHED_LOOP_RATE`` (Hz): the main loop's rate. A setpoint shows in the vehicle's
  motion three loops after it arrives (60 ms at the default 50 Hz, measured on SITL:
  docs/mavlink.md#measured-response), so ``latency_s`` is ``3 / SCHED_LOOP_RATE``.
- ``TURN_RADIUS`` (m): the turn radius at low speed (a car's minimum turn radius; the
  SITL ``rover`` model turns on a 1.8 m circle). ArduPilot's navigation treats a vehicle
  that can pivot as having radius 0.
- ``WP_PIVOT_ANGLE`` (deg, 0 = never), ``WP_PIVOT_RATE`` (deg/s): when and how fast a
  skid-steered vehicle pivots in its own waypoint navigation (AUTO, GUIDED to a
  position). Kept in ``params``: the velocity + yaw rate setpoints the bridge streams in
  GUIDED go to the turn rate controller, which pivots a skid-steered vehicle standing
  still whatever WP_PIVOT_ANGLE says, and cannot turn a car that stands still.

The mapping: skid steering (or an omni frame) gives ``steering="skid"``,
``can_pivot=True``, ``min_turn_radius_m=0``; else ``steering="ackermann"``,
``can_pivot=False``, ``min_turn_radius_m=TURN_RADIUS``. A vehicle that answered no
servo function is taken for a car (it is the conservative reading: a skid-steered rover
driven as a car still arrives). ``max_speed_m_s`` is SPEED_MAX or its estimate,
``cruise_speed_m_s`` CRUISE_SPEED, ``max_accel_m_s2`` ATC_ACCEL_MAX, ``max_yaw_rate_rad_s``
ATC_STR_RAT_MAX in rad/s, ``max_yaw_accel_rad_s2`` ATC_STR_ACC_MAX in rad/s^2; a limit
the vehicle did not report, or reported as 0 (no limit), is None. ``params`` keeps every value read.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from stack.messages import antfield as af

SERVO_OUTPUTS = 16
"""SERVO1_FUNCTION .. SERVO16_FUNCTION: the outputs whose functions are read."""
THROTTLE_LEFT = 73
THROTTLE_RIGHT = 74
GROUND_STEERING = 26
OMNI_FRAME_TYPES = frozenset({1, 2, 3, 4})
SETPOINT_LOOPS = 3
"""Main loops from a setpoint's arrival to its first effect on the motion (module doc)."""

PARAM_NAMES: tuple[str, ...] = (
    "FRAME_CLASS",
    "FRAME_TYPE",
    "PILOT_STEER_TYPE",
    "CRUISE_SPEED",
    "CRUISE_THROTTLE",
    "SPEED_MAX",
    "WP_SPEED",
    "ATC_ACCEL_MAX",
    "ATC_DECEL_MAX",
    "ATC_STR_RAT_MAX",
    "ATC_STR_ACC_MAX",
    "SCHED_LOOP_RATE",
    "ATC_TURN_MAX_G",
    "TURN_RADIUS",
    "WP_PIVOT_ANGLE",
    "WP_PIVOT_RATE",
    *(f"SERVO{i}_FUNCTION" for i in range(1, SERVO_OUTPUTS + 1)),
)
"""What the bridge asks the vehicle for (module doc)."""


def servo_functions(params: Mapping[str, float]) -> dict[int, int]:
    """Output number -> its SERVOn_FUNCTION, for the outputs the vehicle reported."""
    out = {}
    for i in range(1, SERVO_OUTPUTS + 1):
        v = params.get(f"SERVO{i}_FUNCTION")
        if v is not None and math.isfinite(v):
            out[i] = round(v)
    return out


def has_skid_steering(params: Mapping[str, float]) -> bool:
    """ArduPilot's rule: some output is throttle-left (73) and some throttle-right (74),
    or the frame is an omni frame (FRAME_TYPE 1-4)."""
    functions = set(servo_functions(params).values())
    if THROTTLE_LEFT in functions and THROTTLE_RIGHT in functions:
        return True
    frame_type = params.get("FRAME_TYPE")
    return frame_type is not None and round(frame_type) in OMNI_FRAME_TYPES


def estimated_speed_max(params: Mapping[str, float]) -> float | None:
    """SPEED_MAX, or ArduPilot's estimate from the cruise point when it is 0
    (``Mode::calc_speed_max``); None without the cruise speed."""
    cruise = _positive(params.get("CRUISE_SPEED"))
    throttle = params.get("CRUISE_THROTTLE")
    speed_max = _positive(params.get("SPEED_MAX"))
    if cruise is None:
        return speed_max
    if throttle is None or not 0.05 <= throttle / 100.0 <= 1.0:
        return cruise
    if speed_max is not None:
        return speed_max
    return min(cruise / (throttle / 100.0), 100.0)


def _positive(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) and v > 0.0 else None


def limits_from_params(params: Mapping[str, float], stamp_ns: int = 0) -> af.VehicleLimits:
    """The vehicle's limits from the parameters it reported (module doc), ``source``
    ``vehicle``; :func:`default_limits` when it reported none."""
    if not params:
        return default_limits(stamp_ns)
    skid = has_skid_steering(params)
    yaw_rate = _positive(params.get("ATC_STR_RAT_MAX"))
    yaw_accel = _positive(params.get("ATC_STR_ACC_MAX"))
    loop_rate = _positive(params.get("SCHED_LOOP_RATE"))
    radius = params.get("TURN_RADIUS")
    return af.VehicleLimits(
        stamp_ns=stamp_ns,
        steering="skid" if skid else "ackermann",
        can_pivot=skid,
        max_speed_m_s=estimated_speed_max(params),
        cruise_speed_m_s=_positive(params.get("CRUISE_SPEED")),
        max_accel_m_s2=_positive(params.get("ATC_ACCEL_MAX")),
        max_yaw_rate_rad_s=None if yaw_rate is None else math.radians(yaw_rate),
        max_yaw_accel_rad_s2=None if yaw_accel is None else math.radians(yaw_accel),
        latency_s=None if loop_rate is None else SETPOINT_LOOPS / loop_rate,
        min_turn_radius_m=0.0 if skid else (
            radius if radius is not None and math.isfinite(radius) and radius >= 0.0 else None
        ),
        source="vehicle",
        params={k: float(v) for k, v in params.items() if math.isfinite(v)},
    )


def default_limits(stamp_ns: int = 0) -> af.VehicleLimits:
    """What the stack assumes of a vehicle that did not say: an ideal differential drive
    (it pivots, no limit known), ``source`` ``default``: commands go out as the planner
    gives them, as they did before the vehicle's limits were read."""
    return af.VehicleLimits(stamp_ns=stamp_ns, steering="unicycle", can_pivot=True,
                            source="default")


def describe(limits: af.VehicleLimits) -> str:
    """One line for the log: steering, pivot, radius, speed."""
    parts = [f"{limits.steering} ({limits.source})",
             "pivots" if limits.can_pivot else "cannot pivot"]
    if limits.min_turn_radius_m is not None and not limits.can_pivot:
        parts.append(f"turn radius {limits.min_turn_radius_m:.2f} m")
    if limits.max_speed_m_s is not None:
        parts.append(f"max speed {limits.max_speed_m_s:.2f} m/s")
    if limits.max_yaw_rate_rad_s is not None:
        parts.append(f"max yaw rate {limits.max_yaw_rate_rad_s:.2f} rad/s")
    return ", ".join(parts)
