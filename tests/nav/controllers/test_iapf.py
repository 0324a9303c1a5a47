"""stack.nav.controllers.iapf: the paper's improved forces (against hand values and the
gradient of U_rep', with classic APF as the baseline), the command, the defaults, and the
seeded closed-loop regressions of the IAPF fixes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import ConfigError
from stack.nav.controllers import (
    Controller,
    make_controller,
    make_params,
)
from stack.nav.controllers.apf import (
    classic_repulsive_force,
)
from stack.nav.controllers.iapf import IapfController, IapfParams, improved_repulsive_forces
from stack.nav.controllers.velocity_obstacle import VelocityObstacleParams
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from tests.helpers.nav import D0, OMEGA, ORIGIN, M, circle, scan_of, wall


def u_rep_improved(p: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> float:
    d = float(np.hypot(*(p - obs)))
    if d > D0:
        return 0.0
    return float(0.5 * OMEGA * (1 / d - 1 / D0) ** 2 * float(np.hypot(*(p - goal))) ** M)


def test_single_point_forces_match_the_paper() -> None:
    obs = np.array([[0.5, 0.0]])
    goal = np.array([0.0, 2.0])
    k = 1 / 0.5 - 1 / 1.2  # 7/6
    # classic F_rep = omega (1/d - 1/d0) / d^2, away from the point (-x)
    assert classic_repulsive_force(ORIGIN, obs, OMEGA, D0) == pytest.approx([-15 * k / 0.25, 0])
    assert 15 * k / 0.25 == pytest.approx(70.0)
    rep1, rep2 = improved_repulsive_forces(ORIGIN, obs, goal, OMEGA, D0, M)
    # F_rep1 = omega k / d^2 * d_stp^m = 70 * 4 = 280, away from the point
    assert rep1 == pytest.approx([-280.0, 0.0])
    # F_rep2 = m/2 omega k^2 d_stp^(m-1) = 15 * (49/36) * 2, toward the sub-goal (+y)
    assert rep2 == pytest.approx([0.0, 15 * 49 / 36 * 2])


def test_improved_forces_are_the_negative_gradient_of_u_rep_prime() -> None:
    p = np.array([0.3, -0.2])
    obs = np.array([0.9, 0.4])
    goal = np.array([-1.0, 2.5])
    rep1, rep2 = improved_repulsive_forces(p, obs[None, :], goal, OMEGA, D0, M)
    h = 1e-6
    grad = np.array(
        [
            (u_rep_improved(p + e, obs, goal) - u_rep_improved(p - e, obs, goal)) / (2 * h)
            for e in (np.array([h, 0.0]), np.array([0.0, h]))
        ]
    )
    assert rep1 + rep2 == pytest.approx(-grad, rel=1e-5)
    assert float(rep1 @ (p - obs)) > 0 and float(rep2 @ (goal - p)) > 0


def test_forces_sum_over_points() -> None:
    obs = np.array([[0.5, 0.0], [0.0, 0.8], [-0.7, -0.1]])
    goal = np.array([3.0, 1.0])
    each = [improved_repulsive_forces(ORIGIN, o[None], goal, OMEGA, D0, M) for o in obs]
    rep1, rep2 = improved_repulsive_forces(ORIGIN, obs, goal, OMEGA, D0, M)
    assert rep1 == pytest.approx(sum(e[0] for e in each))
    assert rep2 == pytest.approx(sum(e[1] for e in each))


@pytest.mark.parametrize("dist", [1.2, 1.2000001, 1.5, 7.0])
def test_no_repulsion_beyond_influence_range(dist: float) -> None:
    obs = np.array([[dist, 0.0]])
    assert classic_repulsive_force(ORIGIN, obs, OMEGA, D0) == pytest.approx([0, 0])
    rep1, rep2 = improved_repulsive_forces(ORIGIN, obs, np.array([0, 3.0]), OMEGA, D0, M)
    assert rep1 == pytest.approx([0, 0]) and rep2 == pytest.approx([0, 0])


def test_no_points_no_repulsion() -> None:
    empty = np.zeros((0, 2))
    assert classic_repulsive_force(ORIGIN, empty, OMEGA, D0) == pytest.approx([0, 0])
    rep1, rep2 = improved_repulsive_forces(ORIGIN, empty, np.ones(2), OMEGA, D0, M)
    assert not rep1.any() and not rep2.any()


def test_near_goal_iapf_attraction_dominates_where_classic_apf_pushes_away() -> None:
    """Target inaccessibility: goal 0.1 m ahead, obstacle 0.2 m behind the goal."""
    pose = Pose2D(0.0, 0.0, 0.0)
    goal = np.array([0.1, 0.0])
    wall = np.array([[0.3, y] for y in np.linspace(-0.3, 0.3, 13)])
    scan = scan_of(wall, pose)
    apf = make_controller("apf")
    iapf = make_controller("iapf")
    path = np.array([[0.0, 0.0], goal])
    for c in (apf, iapf):
        c.set_path(path)
    cmd_apf = apf.compute_command(pose, Velocity(), scan)
    cmd_iapf = iapf.compute_command(pose, Velocity(), scan)
    assert float(apf.last_force @ goal) < 0  # type: ignore[attr-defined]
    assert float(iapf.last_force @ goal) > 0  # type: ignore[attr-defined]
    assert cmd_apf.vx <= 0.0 and cmd_iapf.vx > 0.0  # APF backs away (reverse on)


def test_command_follows_force_direction_with_limits() -> None:
    c = make_controller("iapf", {"subgoals": {"skip_visible": False}})
    c.set_path(np.array([[0.0, 0.0], [0.0, 5.0]]))
    empty = ScanData(np.full(360, np.inf, dtype=np.float32), -math.pi, 2 * math.pi / 360, 8.0)
    ahead = c.compute_command(Pose2D(0, 0, math.pi / 2), Velocity(), empty)
    assert ahead.vx == pytest.approx(0.5) and ahead.wz == pytest.approx(0.0)
    side = c.compute_command(Pose2D(0, 0, 0.0), Velocity(), empty)
    assert side.vx == pytest.approx(0.5 * math.cos(math.pi / 2), abs=1e-9)
    assert side.wz == pytest.approx(1.5)  # gain 2 * pi/2 clipped to the yaw-rate limit
    behind = c.compute_command(Pose2D(0, 0, -math.pi / 2), Velocity(), empty)
    assert behind.vx == pytest.approx(-0.5)  # reverse (default): backs along the force
    holo = make_controller("iapf", {"holonomic": True, "subgoals": {"skip_visible": False}})
    holo.set_path(np.array([[0.0, 0.0], [0.0, 5.0]]))
    cmd = holo.compute_command(Pose2D(0, 0, 0.0), Velocity(), empty)
    assert (cmd.vx, cmd.vy) == pytest.approx((0.0, 0.5), abs=1e-9)


def test_paper_defaults() -> None:
    p = IapfParams()
    assert (p.influence_range_m, p.step_m, p.attractive_gain, p.repulsive_gain) == (
        1.2,
        0.1,
        5.0,
        15.0,
    )
    assert p.goal_distance_exponent == 2.0 and p.max_speed_mps == 0.5
    assert p.subgoals.switch_radius_m == pytest.approx(2 * p.step_m)


def drive(
    ctl: Controller, path: np.ndarray, obstacles: np.ndarray, pose: Pose2D, steps: int = 400
) -> list[Pose2D]:
    """Unicycle integration of the controller among fixed points; returns the poses."""
    ctl.set_path(path)
    vel, poses = Velocity(), [pose]
    for _ in range(steps):
        cmd = ctl.compute_command(pose, vel, scan_of(obstacles, pose))
        th = pose.yaw + max(-1.5, min(1.5, cmd.wz)) * 0.1
        v = max(-0.5, min(0.5, cmd.vx))
        pose = Pose2D(pose.x + v * 0.1 * math.cos(th), pose.y + v * 0.1 * math.sin(th), th)
        vel = Velocity(vx=v, wz=cmd.wz)
        poses.append(pose)
        if math.hypot(pose.x - path[-1][0], pose.y - path[-1][1]) <= 0.25:
            break
    return poses


def test_iapf_passes_a_one_metre_gap_at_the_end_of_a_long_leg() -> None:
    """Regression (map1, gap near (2.5, 3.5)): with P_stp a node 10 m away F_rep1 ~ d_stp^2
    held the rover in front of a 1 m gap; the look-ahead P_stp lets F_rep2 and F_att win."""
    obstacles = np.vstack([wall(3.0, 0.5, 3.0, 4.0), wall(4.0, 0.5, 4.0, 4.0),
                           wall(3.0, -0.5, 3.0, -4.0), wall(4.0, -0.5, 4.0, -4.0),
                           wall(3.0, 0.5, 4.0, 0.5), wall(3.0, -0.5, 4.0, -0.5)])
    path = np.array([[0.0, 0.0], [12.0, 0.0]])
    poses = drive(make_controller("iapf"), path, obstacles, Pose2D(0.0, 0.0, 0.0), steps=300)
    assert poses[-1].x > 11.7
    gap = [p for p in poses if 2.8 < p.x < 4.2]
    assert gap and max(abs(p.y) for p in gap) < 0.5 - 0.2


def test_goal_half_a_metre_from_two_walls_is_reached() -> None:
    """Regression: the rover stalled ~0.9 m short of a goal 0.5 m from two walls; with the
    goal as P_stp, F_rep1 ~ d_stp^2 vanishes faster than F_att and F_rep2 (target
    inaccessibility, the paper's claim) once each wall enters once."""
    obstacles = np.vstack([wall(0.0, 5.0, 5.0, 5.0), wall(5.0, 5.0, 5.0, 0.0)])
    goal = np.array([4.5, 4.5])
    poses = drive(make_controller("iapf"), np.array([[1.0, 1.0], goal]), obstacles,
                  Pose2D(1.0, 1.0, 0.7))
    assert math.hypot(poses[-1].x - 4.5, poses[-1].y - 4.5) <= 0.25
    ctl = make_controller("iapf")
    ctl.set_path(np.array([[1.0, 1.0], goal]))
    pose = Pose2D(4.2, 4.2, math.pi / 4)
    ctl.compute_command(pose, Velocity(), scan_of(obstacles, pose))
    assert float(ctl.last_force @ (goal - [4.2, 4.2])) > 0  # type: ignore[attr-defined]


def test_unicycle_backs_away_when_the_force_points_behind() -> None:
    """Regression (dynamic, seed 10): turning in place for ~2 s in front of a disc driving
    at the rover ended in a collision; the command now reverses along the force."""
    ctl = make_controller("iapf")
    ctl.set_path(np.array([[0.0, 0.0], [5.0, 0.0]]))
    pose = Pose2D(0.0, 0.0, 0.0)
    cmd = ctl.compute_command(pose, Velocity(), scan_of(wall(0.45, -0.3, 0.45, 0.3), pose))
    assert cmd.vx < 0.0
    old = make_controller("iapf", {"reverse": False})
    old.set_path(np.array([[0.0, 0.0], [5.0, 0.0]]))
    assert old.compute_command(pose, Velocity(), scan_of(wall(0.45, -0.3, 0.45, 0.3), pose)).vx == 0


def test_scan_escape_follows_the_boundary_out_of_a_u() -> None:
    """Regression (Table 2): with only [start, goal] the escape comes from the scan."""
    u = np.vstack([wall(2.0, 2.0, 6.0, 2.0), wall(6.0, 2.0, 6.0, -2.0), wall(6.0, -2.0, 2.0, -2.0)])
    poses = drive(make_controller("iapf", {"subgoals": {"stall_time_s": 2.0}}),
                  np.array([[0.0, 0.0], [9.0, 0.0]]), u, Pose2D(0.0, 0.0, 0.0), steps=900)
    assert math.hypot(poses[-1].x - 9.0, poses[-1].y) <= 0.25


def test_iapf_waits_for_a_disc_crossing_its_corridor() -> None:
    """Regression (dynamic): the rover drove into a disc's lane and met the disc there."""
    ctl = make_controller("iapf")
    ctl.set_path(np.array([[0.0, 0.0], [7.0, 0.0]]))
    pose, vel = Pose2D(0.0, 0.0, 0.0), Velocity()
    walls = np.vstack([wall(-1.0, 2.6, 8.0, 2.6), wall(-1.0, -2.6, 8.0, -2.6)])
    worst, waited = math.inf, 0
    for k in range(400):
        c = (3.0, min(-1.6 + 0.03 * k, 2.2))
        cmd = ctl.compute_command(pose, vel, scan_of(np.vstack([walls, circle(*c)]), pose))
        waited += ctl.state.waiting
        th = pose.yaw + max(-1.5, min(1.5, cmd.wz)) * 0.1
        v = max(-0.5, min(0.5, cmd.vx))
        pose = Pose2D(pose.x + v * 0.1 * math.cos(th), pose.y + v * 0.1 * math.sin(th), th)
        vel = Velocity(vx=v, wz=cmd.wz)
        worst = min(worst, math.hypot(pose.x - c[0], pose.y - c[1]) - 0.55)
        if math.hypot(pose.x - 7.0, pose.y) <= 0.25:
            break
    assert math.hypot(pose.x - 7.0, pose.y) <= 0.25
    assert waited > 0 and worst > VelocityObstacleParams().margin_m  # the margin held


def test_moving_obstacle_options_are_named() -> None:
    assert make_params("iapf", {"moving_obstacles": "ignore"})
    with pytest.raises(ConfigError, match="moving_obstacles"):
        make_params("iapf", {"moving_obstacles": "dodge"})
    with pytest.raises(ConfigError, match="tracking"):
        make_params("iapf", {"tracking": {"horizon": 3}})


def test_iapf_tracks_a_repeated_scan_once() -> None:
    """At 20 Hz on 10 Hz scans every scan comes twice: the tracker must see it once, or a
    moving disc looks half as fast (two observations at different times, one place)."""

    ctl = IapfController(IapfParams(control_period_s=0.05))
    ctl.set_path(np.array([[0.0, 0.0], [10.0, 0.0]]))
    seen: list[float] = []
    real = ctl.tracker.update
    ctl.tracker.update = lambda *a, **k: (seen.append(a[2]), real(*a, **k))[1]  # type: ignore[method-assign]
    r = np.full(360, np.inf, dtype=np.float32)
    for k in range(6):
        scan = ScanData(r, -math.pi, 2 * math.pi / 360, 8.0, stamp_s=5.0 + 0.1 * (k // 2))
        ctl.compute_command(Pose2D(0.0, 0.0, 0.0), Velocity(), scan)
    assert seen == pytest.approx([0.0, 0.1, 0.2])
