"""stack.nav.controllers.velocity_obstacle and IAPF among moving discs: the chosen
velocity lies outside the discs' velocity obstacles, and in closed loop the rover
yields to or passes a crossing or oncoming disc without circling it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.iapf import IapfController, IapfParams
from stack.nav.controllers.velocity_obstacle import (
    BACK,
    HEADING,
    ROUTE,
    VelocityObstacleChooser,
    VelocityObstacleParams,
)
from stack.nav.interfaces import Pose2D, Velocity
from stack.nav.trajectory import count_loops
from tests.helpers.nav import circle, scan_of, wall

ROBOT_R, DISC_R = 0.2, 0.35


def time_to_collision(p: np.ndarray, v: np.ndarray, c: np.ndarray, u: np.ndarray,
                      r: float) -> float:
    """The analytic t_c of the module doc: first t >= 0 with |p + v t - (c + u t)| = r."""
    d, w = c - p, v - u
    ww, dw, dd = float(w @ w), float(d @ w), float(d @ d)
    if dd < r * r:
        return 0.0
    disc = dw * dw - ww * (dd - r * r)
    if ww == 0.0 or disc < 0.0 or dw <= 0.0:
        return math.inf
    return (dw - math.sqrt(disc)) / ww


def chooser(**kw: object) -> VelocityObstacleChooser:
    return VelocityObstacleChooser(VelocityObstacleParams(**kw), 0.5, 1.5, 2.0, ROBOT_R)


def velocity_of(choice_kind: int, speed: float, offset: float, heading: float,
                yaw: float) -> np.ndarray:
    th = yaw if choice_kind == BACK else heading + offset
    return speed * np.array([math.cos(th), math.sin(th)])


@pytest.mark.parametrize(("disc", "vel"), [((2.0, -1.6), (0.0, 0.4)),
                                           ((1.8, 1.4), (0.0, -0.4)),
                                           ((2.2, -1.2), (-0.15, 0.4))])
def test_crossing_disc_chosen_velocity_is_outside_the_velocity_obstacle(
    disc: tuple[float, float], vel: tuple[float, float]
) -> None:
    """The field's own velocity (0.5 m/s east) meets the crossing disc; the choice, held
    as a constant velocity, does not come within the two radii over the horizon."""
    pose, p = Pose2D(0.0, 0.0, 0.0), np.zeros(2)
    c, u = np.array(disc), np.array(vel)
    reach = ROBOT_R + DISC_R
    horizon = VelocityObstacleParams().horizon_s
    assert time_to_collision(p, np.array([0.5, 0.0]), c, u, reach) < horizon
    track = np.array([[*disc, *vel, DISC_R]])
    ch = chooser()(pose, 0.5, 0.5, 0.0, track, np.zeros((0, 2)), None)
    assert ch.free
    assert (ch.kind, ch.speed_mps, ch.offset_rad) != (ROUTE, 0.5, 0.0)
    v = velocity_of(ch.kind, ch.speed_mps, ch.offset_rad, 0.0, pose.yaw)
    assert time_to_collision(p, v, c, u, reach) > horizon


def test_a_disc_moving_off_the_path_leaves_the_field_command_alone() -> None:
    track = np.array([[1.5, 1.0, 0.0, 0.4, DISC_R]])
    ch = chooser()(Pose2D(0.0, 0.0, 0.0), 0.5, 0.5, 0.0, track, np.zeros((0, 2)), None)
    assert (ch.kind, ch.speed_mps, ch.offset_rad, ch.free) == (ROUTE, 0.5, 0.0, True)


def test_turned_candidates_stay_off_static_points() -> None:
    """A disc crossing ahead from the right, a wall close on the left: slowing down
    is the only free answer; a left turn would reach the wall."""
    track = np.array([[2.0, -1.6, 0.0, 0.4, DISC_R]])
    left = wall(-1.0, 0.45, 4.0, 0.45)
    ch = chooser(heading_speed_fractions=(1.0,))(
        Pose2D(0.0, 0.0, 0.0), 0.5, 0.5, 0.0, track, left, None)
    assert ch.free
    assert not (ch.kind == HEADING and ch.offset_rad > 0.0)


def test_every_candidate_stays_within_a_right_angle_of_the_field() -> None:
    """What keeps the rover from circling: no forward sample turns more than pi/2 off
    the field's direction, whatever the disc does."""
    rng = np.random.default_rng(3)
    vo = chooser()
    for _ in range(200):
        x, y = rng.uniform(-2.0, 2.0, 2)
        vx, vy = rng.uniform(-0.5, 0.5, 2)
        if math.hypot(x, y) < 0.6:
            continue
        heading = rng.uniform(-math.pi, math.pi)
        ch = vo(Pose2D(0.0, 0.0, heading), 0.3, 0.5, heading,
                np.array([[x, y, vx, vy, DISC_R]]), np.zeros((0, 2)), None)
        if ch.kind != BACK:
            assert abs(ch.offset_rad) <= math.pi / 2 + 1e-12


def drive(disc_at: object, goal_x: float = 8.0, steps: int = 600,
          walls: np.ndarray | None = None) -> tuple[np.ndarray, float, bool]:
    """IAPF on a straight path along y = 0 among a moving disc (position a function of
    time), simulated as a unicycle at 10 Hz; returns the driven (N, 2) path, the least
    clearance to the disc, and whether the goal was reached."""
    ctl = IapfController(IapfParams())
    ctl.set_path(np.array([[0.0, 0.0], [goal_x, 0.0]]))
    pose, vel = Pose2D(0.0, 0.0, 0.0), Velocity()
    statics = walls if walls is not None else np.zeros((0, 2))
    xy, worst = [(0.0, 0.0)], math.inf
    for k in range(steps):
        c = disc_at(0.1 * k)  # type: ignore[operator]
        scan = scan_of(np.vstack([statics, circle(*c)]), pose)
        cmd = ctl.compute_command(pose, vel, scan)
        v = max(-0.5, min(0.5, cmd.vx))
        th = pose.yaw + max(-1.5, min(1.5, cmd.wz)) * 0.1
        pose = Pose2D(pose.x + v * 0.1 * math.cos(th), pose.y + v * 0.1 * math.sin(th), th)
        vel = Velocity(vx=v, wz=cmd.wz)
        xy.append((pose.x, pose.y))
        c = disc_at(0.1 * (k + 1))  # type: ignore[operator]
        worst = min(worst, math.hypot(pose.x - c[0], pose.y - c[1]) - ROBOT_R - DISC_R)
        if math.hypot(pose.x - goal_x, pose.y) <= 0.25:
            return np.array(xy), worst, True
    return np.array(xy), worst, False


def test_head_on_disc_rover_yields_or_passes_never_circles() -> None:
    """A disc drives down the rover's path toward it at 0.3 m/s: the rover steps aside
    or backs off and goes on, without a collision and without a loop."""
    path, worst, reached = drive(lambda t: (7.0 - 0.3 * t, 0.0), goal_x=8.0,
                                 walls=np.vstack([wall(-1.0, 2.0, 9.0, 2.0),
                                                  wall(-1.0, -2.0, 9.0, -2.0)]))
    assert reached and worst > 0.0
    assert count_loops(path) == 0


def test_crossing_disc_rover_passes_behind_or_waits_without_a_loop() -> None:
    """A disc shuttles across the path at 0.3 m/s: no collision, no loop, and the rover
    never heads back the way it came (x never falls far behind its best)."""
    def shuttle(t: float) -> tuple[float, float]:
        s = (0.3 * t) % 12.0
        return 3.5, -3.0 + (s if s <= 6.0 else 12.0 - s)

    path, worst, reached = drive(shuttle, goal_x=7.0)
    assert reached and worst > 0.0
    assert count_loops(path) == 0
    best = np.maximum.accumulate(path[:, 0])
    assert float(np.max(best - path[:, 0])) < 0.7


def test_a_car_s_candidates_curve_as_the_car_can() -> None:
    """A wall a metre ahead and a disc coming head-on behind it: a rover that pivots
    turns left sharply, clear of the wall; a car with a 2 m turning radius cannot turn
    that tightly (|w| <= |v| / R_min), so its left turns would reach the wall and it
    chooses otherwise."""
    ahead = wall(1.0, -3.0, 1.0, 3.0)
    track = np.array([[2.0, 0.0, -0.4, 0.0, DISC_R]])
    pose, heading = Pose2D(0.0, 0.0, 0.0), 0.0
    params = VelocityObstacleParams(heading_speed_fractions=(1.0,))
    pivots = VelocityObstacleChooser(params, 0.5, 1.5, 2.0, ROBOT_R)
    car = VelocityObstacleChooser(params, 0.5, 1.5, 2.0, ROBOT_R, min_turn_radius_m=2.0)
    a = pivots(pose, 0.5, 0.5, heading, track, ahead, None)
    b = car(pose, 0.5, 0.5, heading, track, ahead, None)
    assert a.kind == HEADING and a.free
    assert (b.kind, b.speed_mps, b.offset_rad) != (a.kind, a.speed_mps, a.offset_rad)
