"""stack.nav.controllers.dwa: DWA safety in a corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.dwa import DwaController, DwaParams, rollout
from stack.nav.interfaces import Pose2D, Velocity
from tests.helpers.nav import corridor_scan


@pytest.mark.parametrize("yaw", [-0.8, -0.3, 0.0, 0.4, 0.9])
@pytest.mark.parametrize("y", [-0.1, 0.0, 0.1])
@pytest.mark.parametrize("vx", [0.0, 0.25, 0.5])
def test_dwa_never_chooses_a_colliding_trajectory_in_a_corridor(
    yaw: float, y: float, vx: float
) -> None:
    """The chosen arc, held one period and then braked to a stop, touches no wall."""
    params = DwaParams(robot_radius_m=0.25)
    dwa = DwaController(params)
    dwa.set_path(np.array([[0.0, 0.0], [3.0, 5.0]]))  # goal beyond the wall pulls sideways
    pose = Pose2D(0.0, y, yaw)
    cmd = dwa.compute_command(pose, Velocity(vx=vx), corridor_scan(pose))
    assert not dwa.state.stalled or cmd.vx < params.stall_speed_ratio * params.max_speed_mps
    assert abs(cmd.vx - vx) <= params.max_accel_mps2 * params.control_period_s + 1e-9
    if cmd.vx > 0:
        stop_s = cmd.vx * params.control_period_s + cmd.vx**2 / (2 * params.max_accel_mps2)
        times = np.linspace(0.0, stop_s / cmd.vx, 200)
        _, ys, _ = rollout(pose, np.array([cmd.vx]), np.array([cmd.wz]), times)
        assert np.abs(ys).max() < 0.6 - params.robot_radius_m


def test_dwa_drives_down_a_corridor_without_touching_the_walls() -> None:
    params = DwaParams()
    dwa = DwaController(params)
    dwa.set_path(np.array([[0.0, 0.0], [10.0, 0.3]]))
    pose, vel = Pose2D(0.0, -0.2, 0.8), Velocity()
    for _ in range(300):
        cmd = dwa.compute_command(pose, vel, corridor_scan(pose))
        th = pose.yaw + cmd.wz * 0.1
        pose = Pose2D(
            pose.x + cmd.vx * 0.1 * math.cos(th), pose.y + cmd.vx * 0.1 * math.sin(th), th
        )
        vel = cmd
        assert abs(pose.y) < 0.6 - params.robot_radius_m
        if pose.x > 9.5:
            break
    assert pose.x > 9.5
