"""Frame conversions between MAVLink's local NED frame and the antfield map frame.

PURE: no I/O, no pymavlink. This is the one tested place where frames meet
(docs/mavlink.md#frames-ned-and-enu: mixing frames is the most common reason a rover
"ignores" setpoints).

Frames
------
- map: x east, y north (m); yaw counter-clockwise from +x (rad). Body velocity
  ``Velocity(vx, vy, wz)`` is forward, left, counter-clockwise (FLU).
- local NED (the vehicle's EKF frame): x north, y east, z down (m); yaw clockwise
  from north (rad); yaw rate positive clockwise seen from above.
- body NED (MAV_FRAME_BODY_NED, for setpoints): x forward, y right, z down; yaw rate
  positive clockwise seen from above, as in local NED.
- origin: the map pose of the vehicle's local origin. ``origin.x, origin.y`` is where
  the EKF origin lies in the map and ``origin.yaw`` is the map angle of the local
  frame's *east* axis (0 when the map's +y is true north). A local point with east
  ``e`` and north ``n`` lies at ``origin + R(origin.yaw) @ (e, n)`` in the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stack.nav.interfaces import Pose2D, Velocity, wrap_angle

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, as ArduPilot's flat-earth location offsets use."""

MAP_ORIGIN = Pose2D(0.0, 0.0, 0.0)


@dataclass(frozen=True)
class LocalNed:
    """A LOCAL_POSITION_NED sample: position (m) and velocity (m/s), x north, z down."""

    x: float
    y: float
    z: float = 0.0
    vx: float = 0.0
    vy: float = 0.0
    vz: float = 0.0


@dataclass(frozen=True)
class NedAttitude:
    """The parts of ATTITUDE a ground rover needs: yaw clockwise from north, its rate."""

    yaw: float
    yawspeed: float = 0.0


@dataclass(frozen=True)
class MapOdometry:
    """Vehicle odometry in the map frame: pose, body-frame twist and map-frame velocity."""

    pose: Pose2D
    velocity: Velocity
    map_vx: float
    map_vy: float


def _rotate(x: float, y: float, angle: float) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    return c * x - s * y, s * x + c * y


# --- positions --------------------------------------------------------------------------


def ned_to_map(north: float, east: float, origin: Pose2D = MAP_ORIGIN) -> tuple[float, float]:
    """Local NED (north, east) -> map (x, y)."""
    dx, dy = _rotate(east, north, origin.yaw)
    return origin.x + dx, origin.y + dy


def map_to_ned(x: float, y: float, origin: Pose2D = MAP_ORIGIN) -> tuple[float, float]:
    """Map (x, y) -> local NED (north, east)."""
    east, north = _rotate(x - origin.x, y - origin.y, -origin.yaw)
    return north, east


# --- headings ---------------------------------------------------------------------------


def ned_yaw_to_map(yaw_ned: float, origin: Pose2D = MAP_ORIGIN) -> float:
    """NED yaw (clockwise from north) -> map yaw (counter-clockwise from +x), in [-pi, pi)."""
    return wrap_angle(origin.yaw + math.pi / 2.0 - yaw_ned)


def map_yaw_to_ned(yaw_map: float, origin: Pose2D = MAP_ORIGIN) -> float:
    """Map yaw -> NED yaw (clockwise from north), in [-pi, pi)."""
    return wrap_angle(origin.yaw + math.pi / 2.0 - yaw_map)


# --- velocities -------------------------------------------------------------------------


def ned_velocity_to_map(
    vn: float, ve: float, origin: Pose2D = MAP_ORIGIN
) -> tuple[float, float]:
    """Local NED velocity (north, east) -> map velocity (vx, vy)."""
    return _rotate(ve, vn, origin.yaw)


def map_velocity_to_ned(
    vx: float, vy: float, origin: Pose2D = MAP_ORIGIN
) -> tuple[float, float]:
    """Map velocity (vx, vy) -> local NED velocity (north, east)."""
    ve, vn = _rotate(vx, vy, -origin.yaw)
    return vn, ve


def body_to_ned_velocity(cmd: Velocity, yaw_ned: float) -> tuple[float, float, float]:
    """Body FLU command at NED heading ``yaw_ned`` -> (vn, ve, yaw_rate_ned).

    Forward is (cos yaw, sin yaw) in (north, east); left is (sin yaw, -cos yaw);
    a counter-clockwise body rate is a negative NED yaw rate.
    """
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return cmd.vx * c + cmd.vy * s, cmd.vx * s - cmd.vy * c, -cmd.wz


@dataclass(frozen=True)
class BodyNedSetpoint:
    """A velocity + yaw rate setpoint in MAV_FRAME_BODY_NED (m/s, rad/s).

    ``vx`` forward (negative = reverse), ``vy`` right, ``yaw_rate`` clockwise positive.
    ArduPilot Rover drives it as set_desired_turn_rate_and_speed(yaw_rate,
    sign(vx) * |(vx, vy)|): the sign of ``vx`` alone chooses forward or reverse.
    """

    vx: float = 0.0
    vy: float = 0.0
    yaw_rate: float = 0.0


def body_command_to_body_ned(cmd: Velocity) -> BodyNedSetpoint:
    """Body FLU command -> BODY_NED velocity + yaw rate setpoint.

    Forward stays forward (signed), a counter-clockwise rate becomes a negative
    (clockwise-positive) yaw rate. The lateral part is dropped: a ground rover cannot
    strafe, and Rover would add it to the speed's length instead of moving sideways.
    """
    return BodyNedSetpoint(vx=cmd.vx, vy=0.0, yaw_rate=-cmd.wz)


def ned_to_body_velocity(
    vn: float, ve: float, yaw_ned: float, yaw_rate_ned: float = 0.0
) -> Velocity:
    """Local NED velocity at NED heading ``yaw_ned`` -> body FLU velocity."""
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return Velocity(vx=vn * c + ve * s, vy=vn * s - ve * c, wz=-yaw_rate_ned)


# --- whole telemetry --------------------------------------------------------------------


def odometry_from_telemetry(
    local: LocalNed, attitude: NedAttitude, origin: Pose2D = MAP_ORIGIN
) -> MapOdometry:
    """LOCAL_POSITION_NED + ATTITUDE -> map pose, body twist and map velocity."""
    x, y = ned_to_map(local.x, local.y, origin)
    yaw = ned_yaw_to_map(attitude.yaw, origin)
    mvx, mvy = ned_velocity_to_map(local.vx, local.vy, origin)
    body = ned_to_body_velocity(local.vx, local.vy, attitude.yaw, attitude.yawspeed)
    return MapOdometry(pose=Pose2D(x, y, yaw), velocity=body, map_vx=mvx, map_vy=mvy)


def pose_to_local(pose: Pose2D, origin: Pose2D = MAP_ORIGIN) -> tuple[float, float, float]:
    """Map pose -> (north, east, NED yaw): where a vehicle at ``pose`` sits in its local frame."""
    north, east = map_to_ned(pose.x, pose.y, origin)
    return north, east, map_yaw_to_ned(pose.yaw, origin)


# --- geodetic (flat earth, as ArduPilot's Location::offset) ------------------------------


def ned_to_global(
    lat0_deg: float, lon0_deg: float, north: float, east: float
) -> tuple[float, float]:
    """Offset (north, east) metres from (lat0, lon0) -> (lat, lon) degrees, flat earth."""
    lat = lat0_deg + math.degrees(north / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon


def global_to_ned(
    lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float
) -> tuple[float, float]:
    """(lat, lon) degrees -> (north, east) metres from (lat0, lon0), flat earth."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))
    return north, east
