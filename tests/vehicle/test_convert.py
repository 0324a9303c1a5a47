"""Frame conversions: hand cases from MAVLINK_NOTES and round trips."""

from __future__ import annotations

import math

import pytest

from stack.nav.interfaces import Pose2D, Velocity
from stack.vehicle import convert as cv

ORIGINS = [Pose2D(0, 0, 0), Pose2D(3.0, -2.0, 0.0), Pose2D(10.0, 5.0, 0.7), Pose2D(-4, 1, -2.5)]


def test_heading_north_is_map_yaw_half_pi() -> None:
    assert cv.ned_yaw_to_map(0.0) == pytest.approx(math.pi / 2)
    assert cv.ned_yaw_to_map(math.pi / 2) == pytest.approx(0.0)  # east = +x
    assert abs(cv.ned_yaw_to_map(math.pi)) == pytest.approx(math.pi / 2)  # south
    assert cv.ned_yaw_to_map(math.pi) == pytest.approx(-math.pi / 2)
    assert cv.map_yaw_to_ned(0.0) == pytest.approx(math.pi / 2)


def test_positions_north_is_map_y() -> None:
    assert cv.ned_to_map(2.0, 0.0) == pytest.approx((0.0, 2.0))
    assert cv.ned_to_map(0.0, 3.0) == pytest.approx((3.0, 0.0))
    assert cv.ned_to_map(1.0, 1.0, Pose2D(10.0, 20.0, 0.0)) == pytest.approx((11.0, 21.0))
    # a local frame whose east axis points along map +y: north becomes map -x
    assert cv.ned_to_map(1.0, 0.0, Pose2D(0, 0, math.pi / 2)) == pytest.approx((-1.0, 0.0))


def test_body_command_to_ned_at_yaw() -> None:
    # heading north, forward 1 m/s -> north 1
    assert cv.body_to_ned_velocity(Velocity(1.0), 0.0) == pytest.approx((1.0, 0.0, -0.0))
    # heading east, forward 1 -> east 1; left 1 -> north 1; CCW rate -> negative NED rate
    vn, ve, r = cv.body_to_ned_velocity(Velocity(1.0, 0.0, 0.5), math.pi / 2)
    assert (vn, ve, r) == pytest.approx((0.0, 1.0, -0.5), abs=1e-12)
    vn, ve, _ = cv.body_to_ned_velocity(Velocity(0.0, 1.0), math.pi / 2)
    assert (vn, ve) == pytest.approx((1.0, 0.0), abs=1e-12)
    # heading north-east at 45 deg
    vn, ve, _ = cv.body_to_ned_velocity(Velocity(math.sqrt(2)), math.pi / 4)
    assert (vn, ve) == pytest.approx((1.0, 1.0))


def test_body_command_to_body_ned_setpoint() -> None:
    # forward stays forward and keeps its sign: reversing is a negative vx
    assert cv.body_command_to_body_ned(Velocity(0.4)) == cv.BodyNedSetpoint(0.4, 0.0, -0.0)
    assert cv.body_command_to_body_ned(Velocity(-0.3)).vx == -0.3
    # counter-clockwise (map, FLU) is a negative NED / body yaw rate (clockwise positive)
    sp = cv.body_command_to_body_ned(Velocity(0.0, 0.0, 0.5))
    assert (sp.vx, sp.vy, sp.yaw_rate) == (0.0, 0.0, -0.5)
    # the lateral part is dropped: Rover would add it to the speed, not strafe
    assert cv.body_command_to_body_ned(Velocity(0.2, 0.3, 0.0)).vy == 0.0
    # the rate agrees with what odometry reads back from ATTITUDE.yawspeed
    for yaw in (-2.0, 0.0, 1.0, math.pi):
        assert cv.ned_to_body_velocity(0.0, 0.0, yaw, sp.yaw_rate).wz == pytest.approx(0.5)


@pytest.mark.parametrize("origin", ORIGINS)
def test_round_trips(origin: Pose2D) -> None:
    for x, y in [(0.0, 0.0), (1.5, -2.0), (-7.0, 3.3)]:
        n, e = cv.map_to_ned(x, y, origin)
        assert cv.ned_to_map(n, e, origin) == pytest.approx((x, y))
        vn, ve = cv.map_velocity_to_ned(x, y, origin)
        assert cv.ned_velocity_to_map(vn, ve, origin) == pytest.approx((x, y))
    for yaw in [-3.0, -1.0, 0.0, 0.5, 2.9]:
        back = cv.ned_yaw_to_map(cv.map_yaw_to_ned(yaw, origin), origin)
        assert math.isclose(math.cos(back - yaw), 1.0, abs_tol=1e-12)
        cmd = Velocity(0.4, -0.1, 0.3)
        vn, ve, r = cv.body_to_ned_velocity(cmd, yaw)
        b = cv.ned_to_body_velocity(vn, ve, yaw, r)
        assert (b.vx, b.vy, b.wz) == pytest.approx((cmd.vx, cmd.vy, cmd.wz))


@pytest.mark.parametrize("origin", ORIGINS)
def test_odometry_matches_pose_to_local(origin: Pose2D) -> None:
    pose = Pose2D(4.0, -1.0, 1.2)
    n, e, psi = cv.pose_to_local(pose, origin)
    # moving forward at 0.5 m/s in the map: map velocity along the map heading
    vmx, vmy = 0.5 * math.cos(pose.yaw), 0.5 * math.sin(pose.yaw)
    vn, ve = cv.map_velocity_to_ned(vmx, vmy, origin)
    odo = cv.odometry_from_telemetry(
        cv.LocalNed(n, e, 0.0, vn, ve), cv.NedAttitude(psi, 0.2), origin
    )
    assert (odo.pose.x, odo.pose.y) == pytest.approx((pose.x, pose.y))
    assert math.cos(odo.pose.yaw - pose.yaw) == pytest.approx(1.0)
    assert (odo.velocity.vx, odo.velocity.vy, odo.velocity.wz) == pytest.approx(
        (0.5, 0.0, -0.2), abs=1e-12
    )
    assert (odo.map_vx, odo.map_vy) == pytest.approx((vmx, vmy))


def test_global_offsets_round_trip() -> None:
    lat0, lon0 = -35.363261, 149.165230
    lat, lon = cv.ned_to_global(lat0, lon0, 100.0, -50.0)
    assert lat > lat0 and lon < lon0
    assert cv.global_to_ned(lat0, lon0, lat, lon) == pytest.approx((100.0, -50.0), abs=1e-6)
