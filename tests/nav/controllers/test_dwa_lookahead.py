"""stack.nav.controllers.dwa: the look-ahead point on the global path (A*-DWA) and a
robot inside its safety margin."""

from __future__ import annotations

import math

import numpy as np

from stack.nav.controllers.dwa import DwaController, DwaParams
from stack.nav.interfaces import Pose2D, Velocity
from tests.helpers.nav import corridor_scan

PATH = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [6.0, 0.0]])


def wall_across(x: float, half: float = 0.6, n: int = 25) -> np.ndarray:
    return np.stack([np.full(n, x), np.linspace(-half, half, n)], axis=1)


def dwa(**kw: object) -> DwaController:
    c = DwaController(DwaParams(mode="subgoals", **kw))  # type: ignore[arg-type]
    c.set_path(PATH)
    return c


def test_the_carrot_is_lookahead_beyond_the_progress_on_a_free_path() -> None:
    c = dwa(lookahead_m=1.5)
    carrot = c.carrot(np.array([1.0, 0.3]), np.zeros((0, 2)))
    assert np.allclose(carrot, [2.5, 0.0], atol=0.06)


def test_the_carrot_stops_in_front_of_an_obstacle_on_the_path() -> None:
    c = dwa(lookahead_m=3.0)
    p = np.array([1.0, 0.0])
    carrot = c.carrot(p, wall_across(2.5, half=0.3))
    assert carrot[0] < 2.5 - c.params.robot_radius_m
    assert carrot[0] > 1.5  # but it still leads up to it


def test_the_carrot_never_cuts_a_corner_it_cannot_see_past() -> None:
    c = DwaController(DwaParams(mode="subgoals", lookahead_m=2.0))
    c.set_path(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]]))  # a left turn at (1, 0)
    corner = np.stack([np.linspace(0.5, 0.5, 10), np.linspace(0.5, 1.5, 10)], axis=1)
    p = np.array([0.2, 0.0])
    carrot = c.carrot(p, corner)
    assert carrot[1] < 0.5  # short of the corner's far side: segment p -> carrot is clear
    d = np.hypot(*(corner - p).T)
    assert d.min() > c.params.robot_radius_m


def test_progress_never_goes_back() -> None:
    c = dwa()
    c.carrot(np.array([3.0, 0.0]), np.zeros((0, 2)))
    ahead = c.progress_m
    c.carrot(np.array([1.0, 0.0]), np.zeros((0, 2)))
    assert ahead > 1.9 and c.progress_m >= ahead  # within progress_window_m per call


def test_node_target_is_still_available() -> None:
    c = dwa(target="node")
    pose = Pose2D(0.0, 0.0, 0.0)
    c.compute_command(pose, Velocity(), corridor_scan(pose, half_width=2.0))
    assert c.state.target == (2.0, 0.0)


def test_a_robot_inside_its_margin_drives_on_instead_of_freezing() -> None:
    """Regression: 0.23 m from a wall with a 0.25 m margin, every arc used to count as
    a hit, and the robot stood still for good (LocalMinimum in Table 3)."""
    params = DwaParams(mode="subgoals", robot_radius_m=0.25)
    c = DwaController(params)
    c.set_path(np.array([[0.0, 0.22], [8.0, 0.22]]))
    pose, vel = Pose2D(0.0, 0.22, 0.0), Velocity()
    for _ in range(20):
        cmd = c.compute_command(pose, vel, corridor_scan(pose, half_width=0.45))
        th = pose.yaw + cmd.wz * 0.1
        pose = Pose2D(pose.x + cmd.vx * 0.1 * math.cos(th), pose.y + cmd.vx * 0.1 * math.sin(th),
                      th)
        vel = cmd
        assert 0.45 - abs(pose.y) > 0.2  # never nearer the wall than the rover's radius
    assert pose.x > 0.3
