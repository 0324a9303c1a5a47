"""A simulated ArduPilot-like Rover autopilot (PURE: no sockets, no clocks of its own).

:class:`RoverAutopilot` is driven by two calls: ``handle(msg, now)`` for every decoded
MAVLink message and ``tick(now, dt)`` once per simulation step; both return the
pymavlink messages to send. The process runner (``robot_sim.nodes.mavlink_rover``) owns
the socket, the clock and the signing. How the vehicle moves is its ``frame``: the
default ``unicycle`` moves with the kinematics of :mod:`robot_sim.rover` (the demo's
rover); ``rover`` (a car: Ackermann steering) and ``rover-skid`` (skid steering: it
pivots) answer their setpoints as ArduPilot Rover SITL's models of the same names were
measured to (:class:`ArduRoverDynamics`, docs/mavlink.md#measured-response), with
ArduPilot's parameters, by their names, choosing the steering and tuning the response.
Frames come from :mod:`stack.vehicle.convert`. Behaviour follows
docs/mavlink.md#the-simulated-rover:

- HEARTBEAT at 1 Hz, type GROUND_ROVER (10), autopilot ARDUPILOTMEGA (3), ``base_mode``
  bit 128 = armed, ``custom_mode`` = Rover mode number.
- INITIALISING (16) until a position estimate exists (``estimate_delay_s`` after boot),
  then GPS_GLOBAL_ORIGIN and HOME_POSITION are sent and the initial mode is entered.
  Arming and position modes are refused with a STATUSTEXT before that.
- COMMAND_ACK for every COMMAND_LONG / COMMAND_INT: accepted, denied/failed with a
  STATUSTEXT reason, or UNSUPPORTED for commands it does not know.
- SET_POSITION_TARGET_LOCAL_NED in GUIDED: messages without the acceleration-ignore
  bits are ignored with "set ACC_IGNORE in mask"; velocity targets stop after 3 s
  without a new one ("target not received last 3secs, stopping"). Velocity only
  (3527): the rover steers toward atan2(vy, vx) (plus its yaw in the BODY frames) at
  the vector's length, forward. Velocity + yaw rate (1479): it turns at the yaw rate
  at the vector's length, reversing when the message's vx is negative, in any frame
  (ArduPilot's handle_set_position_target_local_ned): in LOCAL_NED that vx is north.
- Telemetry LOCAL_POSITION_NED, ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS at rates set
  by SET_MESSAGE_INTERVAL; REQUEST_MESSAGE answers AUTOPILOT_VERSION, HOME_POSITION,
  GPS_GLOBAL_ORIGIN and the telemetry messages.
- Mission protocol upload (MISSION_COUNT -> MISSION_REQUEST -> MISSION_ITEM_INT ->
  MISSION_ACK) and download; AUTO drives the NAV_WAYPOINT items (item 0 is home).
- PARAM_REQUEST_READ (by name or index), PARAM_REQUEST_LIST and PARAM_SET answered with
  PARAM_VALUE from the frame's parameter table (:func:`frame_params`); the unicycle has
  no table unless ``params`` gives one, and unknown names get no answer, as from
  ArduPilot.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.rover import RoverLimits, RoverState, step_state
from stack.errors import ConfigError
from stack.nav.interfaces import Pose2D, Velocity, wrap_angle
from stack.vehicle import convert
from stack.vehicle.limits import has_skid_steering

Msg = Any
"""A pymavlink message object (pymavlink ships no type information)."""


class RoverMode(IntEnum):
    """ArduPilot Rover custom modes (pymavlink ``mode_mapping_byname(10)``)."""

    MANUAL = 0
    ACRO = 1
    STEERING = 3
    HOLD = 4
    LOITER = 5
    FOLLOW = 6
    SIMPLE = 7
    DOCK = 8
    CIRCLE = 9
    AUTO = 10
    RTL = 11
    SMART_RTL = 12
    GUIDED = 15
    INITIALISING = 16


POSITION_MODES = frozenset(
    {RoverMode.GUIDED, RoverMode.AUTO, RoverMode.RTL, RoverMode.SMART_RTL, RoverMode.LOITER}
)
SUPPORTED_MODES = frozenset(
    {
        RoverMode.MANUAL, RoverMode.ACRO, RoverMode.STEERING, RoverMode.HOLD,
        RoverMode.LOITER, RoverMode.AUTO, RoverMode.RTL, RoverMode.SMART_RTL,
        RoverMode.GUIDED,
    }
)

MASK_POS_IGNORE = 0b111
MASK_VEL_IGNORE = 0b111000
MASK_ACC_IGNORE = 0b111000000
MASK_YAW_IGNORE = 1024
MASK_YAW_RATE_IGNORE = 2048
LOCAL_FRAMES = frozenset(
    {
        mav.MAV_FRAME_LOCAL_NED,
        mav.MAV_FRAME_LOCAL_OFFSET_NED,
        mav.MAV_FRAME_BODY_NED,
        mav.MAV_FRAME_BODY_OFFSET_NED,
    }
)
GLOBAL_FRAMES = frozenset(
    {
        mav.MAV_FRAME_GLOBAL,
        mav.MAV_FRAME_GLOBAL_INT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
TELEMETRY = (
    mav.MAVLINK_MSG_ID_SYS_STATUS,
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mav.MAVLINK_MSG_ID_MISSION_CURRENT,
)
ARM_FORCE_MAGIC = 21196
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 0  # 4.7.0, FIRMWARE_VERSION_TYPE_DEV

TEXT_ACC_IGNORE = "set ACC_IGNORE in mask"
TEXT_TIMEOUT = "target not received last 3secs, stopping"
TEXT_NO_ESTIMATE = "PreArm: AHRS: waiting for position estimate"


# -- ArduPilot Rover's response (the "rover" and "rover-skid" frames) ---------------------

Frame = Literal["unicycle", "rover", "rover-skid"]
"""``unicycle``: the rate-limited kinematics of :mod:`robot_sim.rover` (:class:`RoverLimits`),
the demo's vehicle. ``rover`` / ``rover-skid``: ArduPilot Rover's GUIDED response as its
SITL models of the same names give it (:class:`ArduRoverDynamics`), with the stock
defaults files' values (:data:`STOCK_PARAMS`)."""

ARDUPILOT_DEFAULTS: dict[str, float] = {
    "FRAME_CLASS": 1.0, "FRAME_TYPE": 0.0, "PILOT_STEER_TYPE": 0.0,
    "CRUISE_SPEED": 2.0, "CRUISE_THROTTLE": 50.0, "SPEED_MAX": 0.0, "WP_SPEED": 2.0,
    "WP_RADIUS": 2.0, "WP_PIVOT_ANGLE": 60.0, "WP_PIVOT_RATE": 60.0, "TURN_RADIUS": 0.9,
    "ATC_ACCEL_MAX": 1.0, "ATC_DECEL_MAX": 0.0, "ATC_BRAKE": 1.0, "ATC_STOP_SPEED": 0.1,
    "ATC_SPEED_P": 0.2, "ATC_SPEED_I": 0.2, "ATC_SPEED_IMAX": 1.0, "ATC_SPEED_FF": 0.0,
    "ATC_SPEED_FLTE": 10.0,
    "ATC_STR_RAT_P": 0.2, "ATC_STR_RAT_I": 0.2, "ATC_STR_RAT_IMAX": 1.0,
    "ATC_STR_RAT_FF": 0.2, "ATC_STR_RAT_FLTE": 10.0, "ATC_STR_RAT_MAX": 120.0,
    "ATC_STR_ACC_MAX": 120.0, "ATC_STR_ANG_P": 2.0, "ATC_TURN_MAX_G": 0.6,
    "MOT_SPD_SCA_BASE": 1.0, "SCHED_LOOP_RATE": 50.0,
    **{f"SERVO{i}_FUNCTION": 0.0 for i in range(1, 17)},
    "SERVO1_FUNCTION": 26.0, "SERVO3_FUNCTION": 70.0,
}
"""The firmware defaults (ArduPilot Rover 4.7, as its SITL reports them) of the parameters
the model reads or the bridge asks for."""

STOCK_PARAMS: dict[str, dict[str, float]] = {
    "rover": {"ATC_SPEED_P": 0.1, "ATC_STR_RAT_FF": 0.75, "CRUISE_SPEED": 5.0,
              "CRUISE_THROTTLE": 30.0, "WP_SPEED": 5.0, "WP_RADIUS": 3.0},
    "rover-skid": {"ATC_SPEED_P": 0.1, "ATC_STR_RAT_FF": 0.2, "CRUISE_SPEED": 3.0,
                   "CRUISE_THROTTLE": 75.0, "WP_SPEED": 3.0, "WP_RADIUS": 3.0,
                   "SERVO1_FUNCTION": 73.0, "SERVO3_FUNCTION": 74.0},
}
"""What ArduPilot's stock SITL defaults files set among those parameters: ``rover.parm``
for ``rover``, ``rover.parm`` then ``rover-skid.parm`` for ``rover-skid`` (throttle-left
and throttle-right outputs: skid steering)."""


class RoverPhysics(BaseModel):
    """The vehicle under the autopilot, as ArduPilot's SITL simulates it (``SIM_Rover``):
    throttle ``u`` in [-1, 1] drives the speed toward ``u * max_speed`` at
    ``max_accel * (u * max_speed - v) / max_speed`` (a first-order lag with time constant
    ``max_speed / max_accel``). A car (``skid = False``) turns at ``2 v / d`` on a circle
    of diameter ``d = turning_circle * sin(max_wheel_turn) / sin(s * max_wheel_turn)`` for
    steering ``s`` in [-1, 1] (so not at all standing still, and on a circle of
    ``turning_circle`` at full steering); a skid-steered one at ``skid_turn_rate`` times
    the difference of its left and right motor outputs ``u + s`` and ``u - s``. Yaw rates
    are capped at ``max_yaw_rate``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    skid: bool = False
    max_speed_m_s: float = Field(20.0, gt=0)
    max_accel_m_s2: float = Field(10.0, gt=0)
    turning_circle_m: float = Field(1.8, gt=0)
    max_wheel_turn_deg: float = Field(35.0, gt=0, lt=90)
    skid_turn_rate_deg_s: float = Field(140.0, gt=0)
    max_yaw_rate_deg_s: float = Field(360.0, gt=0)


SITL_PHYSICS: dict[str, RoverPhysics] = {
    "rover": RoverPhysics(),
    "rover-skid": RoverPhysics(skid=True, max_speed_m_s=4.0, max_accel_m_s2=14.0),
}
"""SITL's ``rover`` (a car) and ``rover-skid`` (a 6 V Wild Thumper with skid steering)."""

SETPOINT_LATENCY_S = 0.06
"""Measured: SITL answers a setpoint change 60 ms (three 50 Hz loops) after it was sent,
on top of its controllers' own lag (docs/mavlink.md#measured-response)."""

_UNLIMITED = RoverLimits(max_speed_m_s=math.inf, max_accel_m_s2=math.inf,
                         max_yaw_rate_rad_s=math.inf, max_yaw_accel_rad_s2=math.inf)
GRAVITY_M_S2 = 9.80665


def frame_params(frame: Frame, overrides: Mapping[str, float] | None = None) -> dict[str, float]:
    """The parameter table of a frame: the firmware defaults, the stock defaults files' values,
    then ``overrides``. The unicycle has none of its own: only ``overrides``."""
    table: dict[str, float] = {}
    if frame != "unicycle":
        table.update(ARDUPILOT_DEFAULTS)
        table.update(STOCK_PARAMS[frame])
    table.update({str(k): float(v) for k, v in (overrides or {}).items()})
    return table


def read_parm(text: str) -> dict[str, float]:
    """Parameters from the text of an ArduPilot ``.parm`` / defaults file (``NAME VALUE`` or
    ``NAME,VALUE`` a line; ``#`` starts a comment)."""
    out: dict[str, float] = {}
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].replace(",", " ").split()
        if not line:
            continue
        if len(line) < 2:
            raise ConfigError(f"parameter file line {n}: want NAME VALUE, got {raw.strip()!r}")
        try:
            out[line[0].upper()] = float(line[1])
        except ValueError:
            raise ConfigError(f"parameter file line {n}: {line[1]!r} is not a number") from None
    return out


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        raw = bytes(raw).decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0].strip().upper()


class ArduRoverDynamics:
    """ArduPilot Rover's GUIDED speed and turn-rate control on SITL's rover physics (pure).

    Each ``step(state, command, dt)`` runs the autopilot loop at ``SCHED_LOOP_RATE``
    (50 Hz) and the physics at ten substeps a loop; ``command`` is the target
    ``(speed m/s, NED yaw rate rad/s clockwise)``, applied :data:`SETPOINT_LATENCY_S`
    after it is given, or None for motors off (disarmed). The loop, after
    ``AR_AttitudeControl`` and ``AP_MotorsUGV``, with the parameters by their ArduPilot
    names (read live from ``params``, so a PARAM_SET takes effect):

    - speed: the target is ramped at ``ATC_ACCEL_MAX`` (``ATC_DECEL_MAX`` slowing down,
      0 = the same); throttle = the cruise feed-forward ``CRUISE_THROTTLE / CRUISE_SPEED *
      v_target`` + ``ATC_SPEED_P`` e + ``ATC_SPEED_I`` integral, the error ``e`` low-passed
      at ``ATC_SPEED_FLTE``. A zero target below ``ATC_STOP_SPEED`` cuts the throttle.
    - yaw rate: the target is ramped at ``ATC_STR_ACC_MAX``, clipped to ``ATC_STR_RAT_MAX``
      and to ``ATC_TURN_MAX_G`` g / speed; steering = ``ATC_STR_RAT_FF`` target +
      ``ATC_STR_RAT_P`` e + ``ATC_STR_RAT_I`` integral (error low-passed at
      ``ATC_STR_RAT_FLTE``), within [-1, 1]. A car's integrator is held below
      ``MOT_SPD_SCA_BASE`` (so it reaches only part of the rate at low speed), its
      steering is scaled by ``MOT_SPD_SCA_BASE / speed`` above it and reversed when
      backing up.
    - skid steering when some ``SERVOn_FUNCTION`` is throttle-left (73) and another
      throttle-right (74) (:func:`stack.vehicle.limits.has_skid_steering`), else a car.
    """

    def __init__(self, params: Mapping[str, float], physics: RoverPhysics, *,
                 latency_s: float = SETPOINT_LATENCY_S, substeps: int = 10) -> None:
        self.params = params
        self.physics = physics
        self.latency_s = latency_s
        self.substeps = substeps
        self.t = 0.0
        self.throttle = 0.0
        self.steering = 0.0
        self._pending: deque[tuple[float, float, float]] = deque()
        self._target: tuple[float, float] = (0.0, 0.0)
        self._active = False
        self._reset()

    def param(self, name: str) -> float:
        v = self.params.get(name)
        return float(ARDUPILOT_DEFAULTS[name] if v is None else v)

    @property
    def skid_steering(self) -> bool:
        return has_skid_steering(self.params)

    def _reset(self) -> None:
        self._speed_target = 0.0
        self._speed_err = 0.0
        self._speed_i = 0.0
        self._rate_target = 0.0
        self._rate_err = 0.0
        self._rate_i = 0.0

    def heading_rate(self, error_rad: float) -> float:
        """The NED turn rate ArduPilot asks for to turn through ``error_rad``
        (``get_turn_rate_from_heading``: ``ATC_STR_ANG_P`` x error, at most what
        ``ATC_STR_ACC_MAX`` can stop in time and ``ATC_STR_RAT_MAX``)."""
        rate = self.param("ATC_STR_ANG_P") * error_rad
        acc = math.radians(self.param("ATC_STR_ACC_MAX"))
        if acc > 0:
            cap = math.sqrt(2.0 * abs(error_rad) * acc)
            rate = _clip(rate, -cap, cap)
        rmax = math.radians(self.param("ATC_STR_RAT_MAX"))
        return _clip(rate, -rmax, rmax) if rmax > 0 else rate

    def step(self, state: RoverState, command: tuple[float, float] | None,
             dt: float) -> RoverState:
        """The state ``dt`` later (module doc); ``state.velocity`` is the body twist."""
        loop = 1.0 / max(self.param("SCHED_LOOP_RATE"), 1.0)
        n = max(1, math.ceil(dt / loop - 1e-9))
        h = dt / n
        for _ in range(n):
            self.t += h
            if command is None:
                self._pending.clear()
                self._target = (0.0, 0.0)
                self.throttle = self.steering = 0.0
                self._active = False
                self._reset()
            else:
                self._pending.append((self.t + self.latency_s, *command))
                while self._pending and self._pending[0][0] <= self.t + 1e-9:
                    _, speed, rate = self._pending.popleft()
                    self._target = (speed, rate)
                self._control(state, h)
            for _ in range(self.substeps):
                state = self._physics(state, h / self.substeps)
        return state

    def _control(self, state: RoverState, dt: float) -> None:
        p = self.param
        v = state.velocity.vx
        rate = -state.velocity.wz  # NED, clockwise
        speed, rate_cmd = self._target
        if not self._active:
            self._active = True
            self._reset()
            self._speed_target = v
            self._rate_target = rate
        # speed
        accel = p("ATC_ACCEL_MAX")
        decel = p("ATC_DECEL_MAX") or accel
        cur = self._speed_target
        if accel > 0:
            slowing = (cur > 0 and speed < cur) or (cur < 0 and speed > cur)
            step = (decel if slowing else accel) * dt
            self._speed_target = _clip(speed, cur - step, cur + step)
        else:
            self._speed_target = speed
        target = self._speed_target
        if speed == 0.0 and abs(target) < 1e-9 and abs(v) <= p("ATC_STOP_SPEED"):
            self.throttle = 0.0
            self._speed_target = self._speed_err = self._speed_i = 0.0
        else:
            self._speed_err += self._alpha(p("ATC_SPEED_FLTE"), dt) * (
                (target - v) - self._speed_err)
            e = self._speed_err
            base = 0.0
            cruise, cruise_thr = p("CRUISE_SPEED"), p("CRUISE_THROTTLE") / 100.0
            if cruise > 0 and cruise_thr > 0:
                base = target * cruise_thr / cruise
            out = base + p("ATC_SPEED_FF") * target + p("ATC_SPEED_P") * e
            i = _clip(self._speed_i + p("ATC_SPEED_I") * e * dt, -p("ATC_SPEED_IMAX"),
                      p("ATC_SPEED_IMAX"))
            if abs(out + i) < 1.0 or abs(i) < abs(self._speed_i):
                self._speed_i = i
            thr = _clip(out + self._speed_i, -1.0, 1.0)
            if p("ATC_BRAKE") < 0.5 and ((target >= 0 and thr < 0) or (target <= 0 and thr > 0)):
                thr = 0.0
            self.throttle = thr
        # turn rate
        cur = self._rate_target
        acc = math.radians(p("ATC_STR_ACC_MAX")) * dt
        desired = _clip(rate_cmd, cur - acc, cur + acc) if acc > 0 else rate_cmd
        rmax = math.radians(p("ATC_STR_RAT_MAX"))
        if rmax > 0:
            desired = _clip(desired, -rmax, rmax)
        gmax = p("ATC_TURN_MAX_G")
        if gmax > 0:
            cap = max(gmax * GRAVITY_M_S2 / max(abs(v), 1e-6), math.radians(1.0))
            desired = _clip(desired, -cap, cap)
        self._rate_target = desired
        self._rate_err += self._alpha(p("ATC_STR_RAT_FLTE"), dt) * (
            (desired - rate) - self._rate_err)
        e = self._rate_err
        skid = self.skid_steering
        base_speed = p("MOT_SPD_SCA_BASE")
        out = p("ATC_STR_RAT_FF") * desired + p("ATC_STR_RAT_P") * e
        held = not skid and base_speed > 0 and abs(v) <= base_speed
        if not held:
            i = _clip(self._rate_i + p("ATC_STR_RAT_I") * e * dt, -p("ATC_STR_RAT_IMAX"),
                      p("ATC_STR_RAT_IMAX"))
            if abs(out + i) < 1.0 or abs(i) < abs(self._rate_i):
                self._rate_i = i
        steering = _clip(out + self._rate_i, -1.0, 1.0)
        if not skid:
            if base_speed > 0 and abs(v) > base_speed:
                steering *= base_speed / abs(v)
            if v < 0:
                steering = -steering
        self.steering = steering

    @staticmethod
    def _alpha(cutoff_hz: float, dt: float) -> float:
        if cutoff_hz <= 0:
            return 1.0
        return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))

    def _physics(self, state: RoverState, dt: float) -> RoverState:
        ph = self.physics
        v = state.velocity.vx
        if ph.skid:
            left = _clip(self.throttle + self.steering, -1.0, 1.0)
            right = _clip(self.throttle - self.steering, -1.0, 1.0)
            throttle = 0.5 * (left + right)
            rate_deg = (left - right) * ph.skid_turn_rate_deg_s
        else:
            throttle, s = self.throttle, self.steering
            if abs(s) < 1e-6 or abs(v) < 1e-6:
                rate_deg = 0.0
            else:
                wheel = math.radians(ph.max_wheel_turn_deg)
                diameter = ph.turning_circle_m * math.sin(wheel) / math.sin(s * wheel)
                rate_deg = math.degrees(2.0 * v / diameter)
        rate = math.radians(_clip(rate_deg, -ph.max_yaw_rate_deg_s, ph.max_yaw_rate_deg_s))
        vmax = ph.max_speed_m_s
        v_new = v + ph.max_accel_m_s2 * (throttle * vmax - v) / vmax * dt
        return step_state(state, Velocity(v_new, 0.0, -rate), dt, _UNLIMITED)


class ArduRoverVehicle:
    """ArduPilot Rover's GUIDED response as the one-process simulator's vehicle model
    (:class:`robot_sim.sim.VehicleModel`): the body command ``(vx, wz)`` goes to
    :class:`ArduRoverDynamics` as the bridge sends it (speed, NED yaw rate = -wz), so a
    run of ``antfield sim --vehicle rover-skid`` drives SITL's measured dynamics in one
    process, without the autopilot's protocol."""

    def __init__(self, frame: Literal["rover", "rover-skid"],
                 params: Mapping[str, float] | None = None) -> None:
        self.params = frame_params(frame, params)
        self.dynamics = ArduRoverDynamics(self.params, SITL_PHYSICS[frame])

    def step(self, state: RoverState, command: Velocity, dt: float) -> RoverState:
        return self.dynamics.step(state, (command.vx, -command.wz), dt)


class AutopilotConfig(BaseModel):
    """Identity, start-up, geometry and behaviour of the simulated autopilot."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    system_id: int = Field(1, ge=1, le=255)
    component_id: int = Field(1, ge=1, le=255)
    estimate_delay_s: float = Field(2.0, ge=0)
    initial_mode: RoverMode = RoverMode.HOLD
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Map pose (x, y, yaw) of the rover at boot."""
    origin: tuple[float, float, float] | None = None
    """Map pose of the EKF origin; default: the start position with yaw 0 (map +y north)."""
    origin_lat_deg: float = -35.363261
    origin_lon_deg: float = 149.165230
    origin_alt_m: float = 584.0
    limits: RoverLimits = RoverLimits()
    """The unicycle's kinematics (``frame`` unicycle only)."""
    frame: Frame = "unicycle"
    """How the vehicle answers its setpoints (:data:`Frame`): ``unicycle`` (``limits``, the
    default), ``rover`` or ``rover-skid`` (ArduPilot SITL's measured response)."""
    params: dict[str, float] = Field(default_factory=dict)
    """ArduPilot parameters over the frame's own table (:func:`frame_params`): they choose the
    steering (servo functions 73 + 74: skid) and tune the response; the vehicle answers
    PARAM_REQUEST_READ / PARAM_REQUEST_LIST from the table and takes PARAM_SET."""
    physics: RoverPhysics | None = None
    """The simulated vehicle under a rover frame (default: SITL's, skid or car as the
    parameters steer)."""
    setpoint_latency_s: float = Field(SETPOINT_LATENCY_S, ge=0)
    """A rover frame's delay from a setpoint to its effect."""
    setpoint_timeout_s: float = Field(3.0, gt=0)
    cruise_speed_m_s: float = Field(0.5, gt=0)
    wp_radius_m: float = Field(0.5, gt=0)
    heading_gain: float = Field(2.5, gt=0)
    heartbeat_hz: float = Field(1.0, gt=0)
    default_rates_hz: dict[int, float] = Field(
        default_factory=lambda: {
            mav.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            mav.MAVLINK_MSG_ID_ATTITUDE: 4.0,
            mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
            mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 4.0,
            mav.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
        }
    )
    arm_refusal: str | None = None
    """When set, every non-forced arm is denied with this PreArm text (fault injection)."""
    mission_request_timeout_s: float = Field(1.0, gt=0)
    mission_request_retries: int = Field(5, ge=1)


@dataclass(frozen=True)
class StoredItem:
    """One mission item as stored (MISSION_ITEM_INT fields)."""

    frame: int
    command: int
    x: int
    y: int
    z: float
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    autocontinue: int = 1


@dataclass
class _Upload:
    peer: tuple[int, int]
    count: int
    items: list[StoredItem]
    last_request: float
    tries: int = 1


@dataclass(frozen=True)
class _Target:
    """What GUIDED drives toward, as ArduPilot's mode_guided keeps it.

    - ``position``: the NED point (``north``, ``east``).
    - ``velocity`` (set_desired_heading_and_speed): the NED direction (``north``,
      ``east``) at its length, always forward.
    - ``turn`` (set_desired_turn_rate_and_speed): ``speed`` (signed, negative = reverse)
      and the NED ``yaw_rate`` (clockwise positive).
    """

    kind: str  # "velocity" | "turn" | "position"
    north: float = 0.0
    east: float = 0.0
    yaw_rate: float = 0.0
    t: float = 0.0
    speed: float = 0.0


class RoverAutopilot:
    """ArduPilot-like Rover: ``handle(msg, now)`` and ``tick(now, dt)`` return replies."""

    def __init__(self, config: AutopilotConfig | None = None) -> None:
        self.config = config if config is not None else AutopilotConfig()
        c = self.config
        sx, sy, syaw = c.start
        self.state = RoverState(Pose2D(sx, sy, syaw), Velocity(), 0.0)
        ox, oy, oyaw = c.origin if c.origin is not None else (sx, sy, 0.0)
        self.origin = Pose2D(ox, oy, oyaw)
        self.params = frame_params(c.frame, c.params)
        self.param_names = sorted(self.params)
        self.dynamics: ArduRoverDynamics | None = None
        if c.frame != "unicycle":
            physics = c.physics or SITL_PHYSICS[
                "rover-skid" if has_skid_steering(self.params) else "rover"]
            self.dynamics = ArduRoverDynamics(self.params, physics,
                                              latency_s=c.setpoint_latency_s)
        self.mode = RoverMode.INITIALISING
        self.armed = False
        self.has_estimate = False
        self.home_ned: tuple[float, float] = (0.0, 0.0)
        self.mission: list[StoredItem] = []
        self.mission_current = 1
        self.mission_complete = False
        self.speed_m_s = c.cruise_speed_m_s
        self.statustexts: list[str] = []
        self._boot: float | None = None
        self._target: _Target | None = None
        self._timeout_reported = False
        self._last_mask_text = -math.inf
        self._intervals: dict[int, float] = {
            k: 1.0 / v for k, v in c.default_rates_hz.items() if v > 0
        }
        self._next_due: dict[int, float] = {}
        self._next_hb = -math.inf
        self._upload: _Upload | None = None

    # -- helpers -------------------------------------------------------------------------

    def _boot_ms(self, now: float) -> int:
        if self._boot is None:
            self._boot = now
        return int((now - self._boot) * 1000) & 0xFFFFFFFF

    def local(self) -> tuple[float, float, float]:
        """(north, east, NED yaw) of the rover in its local frame."""
        return convert.pose_to_local(self.state.pose, self.origin)

    def _text(self, severity: int, text: str) -> Msg:
        self.statustexts.append(text)
        return mav.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)

    def _ack(self, msg: Msg, command: int, result: int) -> Msg:
        return mav.MAVLink_command_ack_message(
            command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _for_me(self, msg: Msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.config.system_id) and tc in (0, self.config.component_id)

    # -- the two entry points ------------------------------------------------------------

    def handle(self, msg: Msg, now: float) -> list[Msg]:
        """React to one received message; returns the replies."""
        self._boot_ms(now)
        t = msg.get_type()
        if t in ("HEARTBEAT", "BAD_DATA") or not self._for_me(msg):
            return []
        if t == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                 msg.param7)
            return self._command(msg, int(msg.command), p, now)
        if t == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            return self._command(msg, int(msg.command), p, now)
        if t == "SET_MODE":
            if not msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return [self._ack(msg, mav.MAVLINK_MSG_ID_SET_MODE, mav.MAV_RESULT_UNSUPPORTED)]
            out: list[Msg] = []
            result = self._set_mode(int(msg.custom_mode), out)
            return [*out, self._ack(msg, mav.MAVLINK_MSG_ID_SET_MODE, result)]
        if t == "SET_POSITION_TARGET_LOCAL_NED":
            return self._setpoint(msg, now)
        if t.startswith("PARAM_"):
            return self._param(msg, t)
        if t.startswith("MISSION_"):
            return self._mission(msg, t, now)
        return []

    def tick(self, now: float, dt: float) -> list[Msg]:
        """Advance the autopilot and the kinematics by ``dt``; returns telemetry and events."""
        out: list[Msg] = []
        boot = self._boot_ms(now)
        assert self._boot is not None
        if not self.has_estimate and now - self._boot >= self.config.estimate_delay_s:
            out += self._estimate_ready(now)
        self._check_setpoint_timeout(now, out)
        self._check_upload_timeout(now, out)
        if dt > 0:
            cmd = self._drive_command(out)
            if self.dynamics is None:
                self.state = step_state(self.state, cmd, dt, self.config.limits)
            else:  # motors off while disarmed; else speed and NED (clockwise) yaw rate
                target = (cmd.vx, -cmd.wz) if self.armed else None
                self.state = self.dynamics.step(self.state, target, dt)
        if now >= self._next_hb:
            out.append(self._heartbeat())
            self._next_hb = now + 1.0 / self.config.heartbeat_hz
        for msg_id, interval in self._intervals.items():
            due = self._next_due.get(msg_id, now)
            if now >= due:
                m = self._telemetry(msg_id, boot)
                if m is not None:
                    out.append(m)
                self._next_due[msg_id] = max(due + interval, now)
        return out

    # -- start-up ------------------------------------------------------------------------

    def _estimate_ready(self, now: float) -> list[Msg]:
        self.has_estimate = True
        n, e, _ = self.local()
        self.home_ned = (n, e)
        self.mode = self.config.initial_mode
        return [
            self._gps_global_origin(),
            self._home_position(),
            self._text(mav.MAV_SEVERITY_INFO, "EKF3 IMU0 origin set"),
            self._heartbeat(),
        ]

    # -- commands ------------------------------------------------------------------------

    def _command(self, msg: Msg, command: int, p: tuple[float, ...], now: float) -> list[Msg]:
        out: list[Msg] = []
        result = mav.MAV_RESULT_ACCEPTED
        boot = self._boot_ms(now)
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = self._arm_disarm(p[0] > 0.5, int(round(p[1])) == ARM_FORCE_MAGIC, out)
        elif command == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = mav.MAV_RESULT_UNSUPPORTED
            else:
                result = self._set_mode(int(p[1]), out)
        elif command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(int(p[0]), p[1], now)
        elif command == mav.MAV_CMD_REQUEST_MESSAGE:
            m = self._requested(int(p[0]), boot)
            if m is None:
                result = mav.MAV_RESULT_FAILED
            else:
                return [self._ack(msg, command, result), m]
        elif command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return [self._ack(msg, command, result), self._autopilot_version()]
        elif command == mav.MAV_CMD_GET_HOME_POSITION:
            if not self.has_estimate:
                result = mav.MAV_RESULT_FAILED
            else:
                return [self._ack(msg, command, result), self._home_position()]
        elif command == mav.MAV_CMD_MISSION_START:
            result = self._set_mode(RoverMode.AUTO, out)
        elif command == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0])
            if 0 < seq < len(self.mission):
                self.mission_current = seq
                self.mission_complete = False
                out.append(self._mission_current())
            else:
                result = mav.MAV_RESULT_DENIED
        elif command == mav.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                self.speed_m_s = min(float(p[1]), self.config.limits.max_speed_m_s)
        elif command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = self._set_mode(RoverMode.RTL, out)
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        return [*out, self._ack(msg, command, result)]

    def _arm_disarm(self, arm: bool, force: bool, out: list[Msg]) -> int:
        if not arm:
            self.armed = False
            self._target = None
            return int(mav.MAV_RESULT_ACCEPTED)
        if self.armed:
            return int(mav.MAV_RESULT_ACCEPTED)
        if not self.has_estimate or self.mode == RoverMode.INITIALISING:
            out.append(self._text(mav.MAV_SEVERITY_CRITICAL, TEXT_NO_ESTIMATE))
            return int(mav.MAV_RESULT_FAILED)
        if self.config.arm_refusal and not force:
            out.append(self._text(mav.MAV_SEVERITY_CRITICAL, f"PreArm: {self.config.arm_refusal}"))
            return int(mav.MAV_RESULT_FAILED)
        self.armed = True
        self.home_ned = self.local()[:2]
        out.append(self._text(mav.MAV_SEVERITY_INFO, "Arming motors"))
        return int(mav.MAV_RESULT_ACCEPTED)

    def _set_mode(self, number: int, out: list[Msg]) -> int:
        try:
            mode = RoverMode(number)
        except ValueError:
            out.append(self._text(mav.MAV_SEVERITY_WARNING, f"Unknown mode {number}"))
            return int(mav.MAV_RESULT_FAILED)
        if mode not in SUPPORTED_MODES:
            out.append(self._text(mav.MAV_SEVERITY_WARNING, f"Mode change to {mode.name} failed"))
            return int(mav.MAV_RESULT_FAILED)
        if mode in POSITION_MODES and not self.has_estimate:
            text = f"Mode change to {mode.name} failed: requires position"
            out.append(self._text(mav.MAV_SEVERITY_WARNING, text))
            return int(mav.MAV_RESULT_FAILED)
        if mode == RoverMode.AUTO and len(self.mission) < 2:
            out.append(self._text(mav.MAV_SEVERITY_WARNING, "No Mission. Can't set AUTO."))
            return int(mav.MAV_RESULT_FAILED)
        if mode != self.mode:
            self._target = None
            self._timeout_reported = False
            if mode == RoverMode.AUTO:
                if self.mission_complete or not 0 < self.mission_current < len(self.mission):
                    self.mission_current = 1
                self.mission_complete = False
                out.append(self._mission_current())
        self.mode = mode
        return int(mav.MAV_RESULT_ACCEPTED)

    def _set_interval(self, msg_id: int, interval_us: float, now: float) -> int:
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return int(mav.MAV_RESULT_ACCEPTED)
        if msg_id not in TELEMETRY:
            return int(mav.MAV_RESULT_FAILED)
        if interval_us < 0:
            self._intervals.pop(msg_id, None)
        elif interval_us == 0:
            rate = self.config.default_rates_hz.get(msg_id, 0.0)
            if rate > 0:
                self._intervals[msg_id] = 1.0 / rate
            else:
                self._intervals.pop(msg_id, None)
        else:
            self._intervals[msg_id] = interval_us * 1e-6
        self._next_due[msg_id] = now
        return int(mav.MAV_RESULT_ACCEPTED)

    # -- setpoints -----------------------------------------------------------------------

    def _setpoint(self, msg: Msg, now: float) -> list[Msg]:
        if self.mode != RoverMode.GUIDED or not self.has_estimate:
            return []
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if frame not in LOCAL_FRAMES:
            return []
        if mask & MASK_ACC_IGNORE != MASK_ACC_IGNORE:
            if now - self._last_mask_text >= 1.0:
                self._last_mask_text = now
                return [self._text(mav.MAV_SEVERITY_WARNING, TEXT_ACC_IGNORE)]
            return []
        pos_ignore = mask & MASK_POS_IGNORE == MASK_POS_IGNORE
        vel_ignore = mask & MASK_VEL_IGNORE == MASK_VEL_IGNORE
        yaw_rate_ignore = bool(mask & MASK_YAW_RATE_IGNORE)
        n0, e0, psi = self.local()
        body = frame in (mav.MAV_FRAME_BODY_NED, mav.MAV_FRAME_BODY_OFFSET_NED)
        if not pos_ignore and vel_ignore:
            dn, de = float(msg.x), float(msg.y)
            if body:
                dn, de = (dn * math.cos(psi) - de * math.sin(psi),
                          dn * math.sin(psi) + de * math.cos(psi))
            if frame != mav.MAV_FRAME_LOCAL_NED:
                dn, de = dn + n0, de + e0
            self._target = _Target("position", dn, de, 0.0, now)
        elif pos_ignore and not vel_ignore and yaw_rate_ignore:
            # velocity only: drive at the vector's length toward its direction (the
            # direction turned by the vehicle's yaw in the BODY frames), always forward
            vn, ve = float(msg.vx), float(msg.vy)
            if body:
                vn, ve = (vn * math.cos(psi) - ve * math.sin(psi),
                          vn * math.sin(psi) + ve * math.cos(psi))
            self._target = _Target("velocity", vn, ve, 0.0, now)
        elif pos_ignore and not vel_ignore:
            # velocity + yaw rate: the turn rate, and the vector's length as speed with
            # the sign of the message's own vx, in whatever frame it came. In LOCAL_NED
            # that is the north component, not the vehicle's forward speed: a rover
            # heading south told to go south (vx < 0) reverses, as ArduPilot's does
            speed = math.hypot(float(msg.vx), float(msg.vy))
            if float(msg.vx) < 0:
                speed = -speed
            self._target = _Target("turn", yaw_rate=float(msg.yaw_rate), t=now, speed=speed)
        else:
            return []
        self._timeout_reported = False
        return []

    def _check_setpoint_timeout(self, now: float, out: list[Msg]) -> None:
        tg = self._target
        if (
            self.mode == RoverMode.GUIDED
            and tg is not None
            and tg.kind in ("velocity", "turn")
            and now - tg.t > self.config.setpoint_timeout_s
        ):
            self._target = None
            if not self._timeout_reported:
                self._timeout_reported = True
                out.append(self._text(mav.MAV_SEVERITY_WARNING, TEXT_TIMEOUT))

    # -- driving -------------------------------------------------------------------------

    def _steer(self, vn: float, ve: float) -> Velocity:
        """Body command that turns toward NED direction (vn, ve) at its length."""
        speed = math.hypot(vn, ve)
        if speed < 1e-3:
            return Velocity()
        _, _, psi = self.local()
        err = wrap_angle(math.atan2(ve, vn) - psi)
        if self.dynamics is not None:  # ArduPilot's heading control, at full speed
            return Velocity(speed, 0.0, -self.dynamics.heading_rate(err))
        rate_ned = self.config.heading_gain * err
        forward = speed * max(0.0, math.cos(err))
        return Velocity(forward, 0.0, -rate_ned)

    def _goto(self, north: float, east: float) -> tuple[Velocity, bool]:
        n, e, _ = self.local()
        dn, de = north - n, east - e
        dist = math.hypot(dn, de)
        if dist <= self.config.wp_radius_m:
            return Velocity(), True
        speed = min(self.speed_m_s, dist)
        return self._steer(dn / dist * speed, de / dist * speed), False

    def _drive_command(self, out: list[Msg]) -> Velocity:
        if not self.armed:
            return Velocity()
        if self.mode == RoverMode.GUIDED:
            tg = self._target
            if tg is None:
                return Velocity()
            if tg.kind == "velocity":
                return self._steer(tg.north, tg.east)
            if tg.kind == "turn":
                return Velocity(tg.speed, 0.0, -tg.yaw_rate)
            cmd, _ = self._goto(tg.north, tg.east)
            return cmd
        if self.mode in (RoverMode.RTL, RoverMode.SMART_RTL):
            cmd, done = self._goto(*self.home_ned)
            if done:
                self.mode = RoverMode.HOLD
                out.append(self._text(mav.MAV_SEVERITY_INFO, "Reached destination"))
            return cmd
        if self.mode == RoverMode.AUTO:
            return self._auto(out)
        return Velocity()

    def _item_ned(self, it: StoredItem) -> tuple[float, float] | None:
        if it.frame in GLOBAL_FRAMES:
            c = self.config
            return convert.global_to_ned(c.origin_lat_deg, c.origin_lon_deg, it.x / 1e7, it.y / 1e7)
        if it.frame == mav.MAV_FRAME_LOCAL_NED:
            return it.x / 1e4, it.y / 1e4
        return None

    def _auto(self, out: list[Msg]) -> Velocity:
        for _ in range(len(self.mission) + 1):
            if self.mission_complete or self.mission_current >= len(self.mission):
                if not self.mission_complete:
                    self.mission_complete = True
                    out.append(self._text(mav.MAV_SEVERITY_INFO, "Mission Complete"))
                    out.append(self._mission_current())
                return Velocity()
            it = self.mission[self.mission_current]
            if it.command == mav.MAV_CMD_DO_CHANGE_SPEED:
                if it.params[1] > 0:
                    self.speed_m_s = min(it.params[1], self.config.limits.max_speed_m_s)
                self._advance(out, reached=False)
                continue
            if it.command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                goal: tuple[float, float] | None = self.home_ned
            elif it.command == mav.MAV_CMD_NAV_WAYPOINT:
                goal = self._item_ned(it)
            else:
                goal = None
            if goal is None:
                self._advance(out, reached=False)
                continue
            cmd, done = self._goto(*goal)
            if not done:
                return cmd
            self._advance(out, reached=True)
        return Velocity()

    def _advance(self, out: list[Msg], reached: bool) -> None:
        if reached:
            out.append(mav.MAVLink_mission_item_reached_message(self.mission_current))
        self.mission_current += 1
        if self.mission_current < len(self.mission):
            out.append(self._mission_current())

    # -- parameters ----------------------------------------------------------------------

    def _param(self, msg: Msg, t: str) -> list[Msg]:
        """PARAM_REQUEST_READ (by name, or by index when ``param_index`` >= 0),
        PARAM_REQUEST_LIST and PARAM_SET, answered with PARAM_VALUE; unknown names get no
        answer, as from ArduPilot."""
        if t == "PARAM_REQUEST_LIST":
            return [self._param_value(name) for name in self.param_names]
        name = _param_name(getattr(msg, "param_id", ""))
        if t == "PARAM_REQUEST_READ":
            index = int(msg.param_index)
            if index >= 0:
                if index >= len(self.param_names):
                    return []
                name = self.param_names[index]
            return [self._param_value(name)] if name in self.params else []
        if t == "PARAM_SET" and name in self.params:
            value = float(msg.param_value)
            if math.isfinite(value):
                self.params[name] = value
            return [self._param_value(name)]
        return []

    def _param_value(self, name: str) -> Msg:
        return mav.MAVLink_param_value_message(
            name.encode()[:16], self.params[name], mav.MAV_PARAM_TYPE_REAL32,
            len(self.param_names), self.param_names.index(name),
        )

    # -- mission protocol ----------------------------------------------------------------

    def _mission(self, msg: Msg, t: str, now: float) -> list[Msg]:
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if t == "MISSION_COUNT":
            if mtype != mav.MAV_MISSION_TYPE_MISSION:
                return [self._mission_ack(peer, mav.MAV_MISSION_UNSUPPORTED, mtype)]
            if msg.count == 0:
                self.mission = []
                self._upload = None
                return [self._mission_ack(peer, mav.MAV_MISSION_ACCEPTED)]
            self._upload = _Upload(peer, int(msg.count), [], now)
            return [self._mission_request(peer, 0)]
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if up is None or mtype != mav.MAV_MISSION_TYPE_MISSION:
                return []
            seq = int(msg.seq)
            if seq != len(up.items):
                return [self._mission_request(up.peer, len(up.items))]
            if t == "MISSION_ITEM_INT":
                x, y = int(msg.x), int(msg.y)
            else:
                scale = 1e7 if int(msg.frame) in GLOBAL_FRAMES else 1e4
                x, y = round(msg.x * scale), round(msg.y * scale)
            up.items.append(
                StoredItem(
                    int(msg.frame), int(msg.command), x, y, float(msg.z),
                    (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
                    int(msg.autocontinue),
                )
            )
            if len(up.items) < up.count:
                up.last_request, up.tries = now, 1
                return [self._mission_request(up.peer, len(up.items))]
            self.mission = up.items
            self._upload = None
            self.mission_current = 1
            self.mission_complete = False
            return [self._mission_ack(peer, mav.MAV_MISSION_ACCEPTED)]
        if t == "MISSION_REQUEST_LIST":
            if mtype != mav.MAV_MISSION_TYPE_MISSION:
                return [mav.MAVLink_mission_count_message(peer[0], peer[1], 0, mtype)]
            return [mav.MAVLink_mission_count_message(peer[0], peer[1], self._stored_count(), 0)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = int(msg.seq)
            if mtype != mav.MAV_MISSION_TYPE_MISSION or not 0 <= seq < self._stored_count():
                return [self._mission_ack(peer, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)]
            return [self._item_message(peer, seq, as_int=t == "MISSION_REQUEST_INT")]
        if t == "MISSION_CLEAR_ALL":
            self.mission = []
            return [self._mission_ack(peer, mav.MAV_MISSION_ACCEPTED, mtype)]
        if t == "MISSION_SET_CURRENT":
            seq = int(msg.seq)
            if 0 < seq < len(self.mission):
                self.mission_current = seq
                self.mission_complete = False
            return [self._mission_current()]
        return []

    def _stored_count(self) -> int:
        return max(1, len(self.mission)) if self.has_estimate else len(self.mission)

    def _home_item(self) -> StoredItem:
        c = self.config
        lat, lon = convert.ned_to_global(c.origin_lat_deg, c.origin_lon_deg, *self.home_ned)
        return StoredItem(mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT,
                          round(lat * 1e7), round(lon * 1e7), c.origin_alt_m)

    def _item_message(self, peer: tuple[int, int], seq: int, as_int: bool) -> Msg:
        it = self._home_item() if seq == 0 else self.mission[seq]
        current = int(seq == self.mission_current)
        if as_int:
            return mav.MAVLink_mission_item_int_message(
                peer[0], peer[1], seq, it.frame, it.command, current, it.autocontinue,
                *it.params, it.x, it.y, it.z, 0,
            )
        scale = 1e7 if it.frame in GLOBAL_FRAMES else 1e4
        return mav.MAVLink_mission_item_message(
            peer[0], peer[1], seq, it.frame, it.command, current, it.autocontinue,
            *it.params, it.x / scale, it.y / scale, it.z, 0,
        )

    def _mission_request(self, peer: tuple[int, int], seq: int) -> Msg:
        return mav.MAVLink_mission_request_message(peer[0], peer[1], seq, 0)

    def _mission_ack(self, peer: tuple[int, int], result: int, mtype: int = 0) -> Msg:
        return mav.MAVLink_mission_ack_message(peer[0], peer[1], result, mtype)

    def _check_upload_timeout(self, now: float, out: list[Msg]) -> None:
        up = self._upload
        if up is None or now - up.last_request < self.config.mission_request_timeout_s:
            return
        if up.tries >= self.config.mission_request_retries:
            self._upload = None
            out.append(self._mission_ack(up.peer, mav.MAV_MISSION_OPERATION_CANCELLED))
            out.append(self._text(mav.MAV_SEVERITY_WARNING, "Mission upload timeout"))
            return
        up.tries += 1
        up.last_request = now
        out.append(self._mission_request(up.peer, len(up.items)))

    # -- telemetry -----------------------------------------------------------------------

    def _heartbeat(self) -> Msg:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.mode in (RoverMode.GUIDED, RoverMode.AUTO, RoverMode.RTL, RoverMode.SMART_RTL):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode == RoverMode.AUTO:
            base |= mav.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode == RoverMode.INITIALISING:
            status = mav.MAV_STATE_BOOT
        else:
            status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        return mav.MAVLink_heartbeat_message(
            mav.MAV_TYPE_GROUND_ROVER, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(self.mode),
            status, 3,
        )

    def _requested(self, msg_id: int, boot: int) -> Msg | None:
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self._heartbeat()
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return self._home_position() if self.has_estimate else None
        if msg_id == mav.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN:
            return self._gps_global_origin() if self.has_estimate else None
        if msg_id in TELEMETRY:
            return self._telemetry(msg_id, boot)
        return None

    def _telemetry(self, msg_id: int, boot: int) -> Msg | None:
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mav.MAV_SYS_STATUS_SENSOR_GPS)
            return mav.MAVLink_sys_status_message(
                sensors, sensors, sensors if self.has_estimate else 0, 100, 12600, 100, 100,
                0, 0, 0, 0, 0, 0,
            )
        n, e, psi = self.local()
        vn, ve, rate = convert.body_to_ned_velocity(self.state.velocity, psi)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            return mav.MAVLink_attitude_message(boot, 0.0, 0.0, psi, 0.0, 0.0, rate)
        if not self.has_estimate:
            return None
        if msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return mav.MAVLink_local_position_ned_message(boot, n, e, 0.0, vn, ve, 0.0)
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            c = self.config
            lat, lon = convert.ned_to_global(c.origin_lat_deg, c.origin_lon_deg, n, e)
            hdg = round(math.degrees(psi) * 100) % 36000
            return mav.MAVLink_global_position_int_message(
                boot, round(lat * 1e7), round(lon * 1e7), round(c.origin_alt_m * 1000), 0,
                round(vn * 100), round(ve * 100), 0, hdg,
            )
        if msg_id == mav.MAVLINK_MSG_ID_MISSION_CURRENT:
            return self._mission_current()
        return None

    def _mission_current(self) -> Msg:
        if len(self.mission) < 2:
            state = mav.MISSION_STATE_NO_MISSION
        elif self.mission_complete:
            state = mav.MISSION_STATE_COMPLETE
        elif self.mode == RoverMode.AUTO:
            state = mav.MISSION_STATE_ACTIVE
        else:
            state = mav.MISSION_STATE_NOT_STARTED
        return mav.MAVLink_mission_current_message(
            self.mission_current, len(self.mission), state, 0
        )

    def _gps_global_origin(self) -> Msg:
        c = self.config
        return mav.MAVLink_gps_global_origin_message(
            round(c.origin_lat_deg * 1e7), round(c.origin_lon_deg * 1e7),
            round(c.origin_alt_m * 1000), 0,
        )

    def _home_position(self) -> Msg:
        it = self._home_item()
        n, e = self.home_ned
        return mav.MAVLink_home_position_message(
            it.x, it.y, round(it.z * 1000), n, e, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0,
        )

    def _autopilot_version(self) -> Msg:
        caps = (
            mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
            | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        )
        return mav.MAVLink_autopilot_version_message(
            caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            self.config.system_id,
        )

    # -- introspection -------------------------------------------------------------------

    def truth(self) -> RoverState:
        """The true state in the map frame (for ``sim/truth``, never the bridge)."""
        return self.state
