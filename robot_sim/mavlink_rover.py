"""A simulated ArduPilot-like Rover autopilot (PURE: no sockets, no clocks of its own).

:class:`RoverAutopilot` is driven by two calls: ``handle(msg, now)`` for every decoded
MAVLink message and ``tick(now, dt)`` once per simulation step; both return the
pymavlink messages to send. The process runner (``robot_sim.nodes.mavlink_rover``) owns
the socket, the clock and the signing. Kinematics come from :mod:`robot_sim.rover`;
frames from :mod:`stack.vehicle.convert`. Behaviour follows docs/mavlink.md#the-simulated-rover:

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.rover import RoverLimits, RoverState, step_state
from stack.nav.interfaces import Pose2D, Velocity, wrap_angle
from stack.vehicle import convert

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
            self.state = step_state(self.state, cmd, dt, self.config.limits)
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

    def message_interval_s(self, msg_id: int) -> float | None:
        return self._intervals.get(msg_id)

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
