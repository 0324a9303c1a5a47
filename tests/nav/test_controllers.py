"""Local planners: the paper's force formulas, sub-goals, checkers, DWA safety, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import ConfigError, ControlError, UnknownName
from stack.nav.controllers import (
    Controller,
    controllers,
    get_controller,
    make_controller,
    make_params,
)
from stack.nav.controllers.apf import ApfParams, attractive_force, classic_repulsive_force
from stack.nav.controllers.checkers import (
    GoalChecker,
    GoalCheckerParams,
    ProgressChecker,
    ProgressCheckerParams,
)
from stack.nav.controllers.dwa import DwaController, DwaParams, rollout
from stack.nav.controllers.iapf import IapfParams, improved_repulsive_forces
from stack.nav.controllers.outcomes import (
    OUTCOMES,
    Collision,
    LocalMinimum,
    NoProgress,
    Timeout,
)
from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams
from stack.nav.interfaces import Pose2D, ScanData, Velocity

D0, ETA, OMEGA, M = 1.2, 5.0, 15.0, 2.0
ORIGIN = np.zeros(2)


def scan_of(points: np.ndarray, pose: Pose2D, beams: int = 360, range_max: float = 8.0) -> ScanData:
    """A scan whose returns are the given world points (one per beam, nearest kept)."""
    inc = 2.0 * math.pi / beams
    ranges = np.full(beams, np.inf)
    rel = np.asarray(points, dtype=np.float64).reshape(-1, 2) - (pose.x, pose.y)
    r = np.hypot(rel[:, 0], rel[:, 1])
    ang = np.arctan2(rel[:, 1], rel[:, 0]) - pose.yaw
    idx = np.round(((ang + math.pi) % (2 * math.pi)) / inc).astype(int) % beams
    for i, ri in zip(idx, r, strict=True):
        ranges[i] = min(ranges[i], ri)
    return ScanData(ranges.astype(np.float32), -math.pi, inc, range_max)


def u_rep_improved(p: np.ndarray, obs: np.ndarray, goal: np.ndarray) -> float:
    d = float(np.hypot(*(p - obs)))
    if d > D0:
        return 0.0
    return float(0.5 * OMEGA * (1 / d - 1 / D0) ** 2 * float(np.hypot(*(p - goal))) ** M)


# --- forces against hand-computed values -------------------------------------------------------


def test_attractive_force_is_eta_times_distance_toward_target() -> None:
    f = attractive_force(ORIGIN, np.array([3.0, 4.0]), ETA)
    assert f == pytest.approx([15.0, 20.0])
    assert math.hypot(*f) == pytest.approx(ETA * 5.0)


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


# --- sub-goals ---------------------------------------------------------------------------------

PATH = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
NONE = np.zeros((0, 2))


def test_subgoal_advances_within_switch_radius_only() -> None:
    sg = SubgoalManager(SubgoalParams(skip_visible=False))
    sg.set_path(PATH)
    assert sg.update(np.array([0.0, 0.0]), 0.0, NONE) == pytest.approx([2.0, 0.0])
    assert sg.update(np.array([1.7, 0.0]), 0.1, NONE) == pytest.approx([2.0, 0.0])
    assert sg.update(np.array([1.81, 0.0]), 0.2, NONE) == pytest.approx([4.0, 0.0])
    assert sg.index == 2


def test_subgoal_skips_to_visible_closer_node_but_not_through_a_wall() -> None:
    sg = SubgoalManager(SubgoalParams())
    sg.set_path(PATH * [1.0, -1.0])
    # past node 1 along the path and node 2 in view: skip to node 2, not beyond
    assert sg.update(np.array([2.5, 0.8]), 0.0, NONE) == pytest.approx([4.0, 0.0])
    sg.set_path(PATH)
    # no wall: nodes 2 and then 3 (projection past node 2) are skipped to
    assert sg.update(np.array([2.5, 0.8]), 0.0, NONE) == pytest.approx([4.0, 3.0])
    sg.reset()
    wall = np.array([[3.0, y] for y in np.linspace(-1.0, 1.5, 26)])
    assert sg.update(np.array([2.5, 0.8]), 0.0, wall) == pytest.approx([2.0, 0.0])


def test_subgoal_on_an_obstacle_is_skipped_but_the_goal_never_is() -> None:
    sg = SubgoalManager(SubgoalParams(skip_visible=False))
    sg.set_path(PATH)
    on_node = np.array([[2.1, 0.0], [4.0, 3.1]])
    assert sg.update(np.array([0.0, 0.0]), 0.0, on_node) == pytest.approx([4.0, 0.0])
    for _ in range(3):
        target = sg.update(np.array([4.0, 0.1]), 0.1, on_node)
    assert target == pytest.approx([4.0, 3.0]) and sg.index == 3


def test_stall_inserts_a_bounded_number_of_escape_subgoals() -> None:
    # the global-path escape; with escape_source auto a [start, goal] path would
    # follow the boundary from the scan instead (tested below)
    params = SubgoalParams(
        stall_time_s=2.0, max_escapes=2, escape_hold_s=1.0, escape_source="path"
    )
    sg = SubgoalManager(params)
    sg.set_path(np.array([[0.5, 0.0], [6.0, 0.0]]))
    block = np.array([[1.0, y] for y in np.linspace(-0.5, 0.5, 11)])
    p = np.array([0.5, 0.0])
    targets = [sg.update(p, 0.1 * k, block).copy() for k in range(200)]
    assert sg.escapes == 2
    escapes = [t for t in targets if not np.allclose(t, [6.0, 0.0])]
    assert escapes, "an escape sub-goal was inserted"
    assert all(abs(t[1]) >= params.escape_offset_m - 1e-9 for t in escapes)
    assert not np.allclose(targets[10], targets[25])  # inserted after 2 s of stall


def test_escape_is_off_in_classic_apf() -> None:
    assert ApfParams().subgoals.escape is False
    assert IapfParams().subgoals.escape is True
    assert ApfParams().mode == "final_goal" and IapfParams().mode == "subgoals"


# --- checkers ----------------------------------------------------------------------------------


def test_progress_checker_triggers_after_time_allowance() -> None:
    pc = ProgressChecker(ProgressCheckerParams(required_movement_m=0.5, time_allowance_s=5.0))
    for k in range(50):
        pc.check(0.01 * (k % 2), 0.0, 0.1 * k)
    with pytest.raises(NoProgress) as err:
        pc.check(0.0, 0.0, 5.0)
    assert err.value.where == (0.0, 0.0) and err.value.when == 5.0


def test_progress_checker_reports_local_minimum_when_the_controller_stalled() -> None:
    pc = ProgressChecker(ProgressCheckerParams(time_allowance_s=2.0))
    with pytest.raises(LocalMinimum, match="local minimum"):
        for k in range(100):
            pc.check(1.0, 2.0, 0.1 * k, stalled=True)


def test_progress_checker_never_triggers_while_moving() -> None:
    pc = ProgressChecker(ProgressCheckerParams(required_movement_m=0.5, time_allowance_s=2.0))
    for k in range(1000):
        pc.check(0.06 * k, 0.0, 0.1 * k, stalled=True)


def test_goal_checker_tolerance() -> None:
    gc = GoalChecker(GoalCheckerParams(tolerance_m=0.25))
    assert gc.reached(1.0, 1.2, (1.0, 1.0))
    assert not gc.reached(1.0, 1.3, (1.0, 1.0))


def test_outcomes_are_control_errors_with_place_and_time() -> None:
    for cls in OUTCOMES:
        e = cls("x", (1.0, 2.0), 3.5)
        assert isinstance(e, ControlError) and e.where == (1.0, 2.0) and e.when == 3.5
    assert {c.__name__ for c in OUTCOMES} == {"LocalMinimum", "NoProgress", "Collision", "Timeout"}
    assert len(set(OUTCOMES)) == 4 and Collision in OUTCOMES and Timeout in OUTCOMES


# --- DWA ---------------------------------------------------------------------------------------


def corridor_scan(pose: Pose2D, half_width: float = 0.6) -> ScanData:
    """A scan inside an endless corridor |y| <= half_width along x."""
    inc = 2 * math.pi / 360
    ang = pose.yaw - math.pi + inc * np.arange(360)
    s = np.sin(ang)
    with np.errstate(divide="ignore"):
        r = np.where(s > 0, (half_width - pose.y) / s, (-half_width - pose.y) / s)
    r = np.where(np.abs(s) < 1e-9, np.inf, r)
    r = np.where(r > 8.0, np.inf, r)
    return ScanData(r.astype(np.float32), -math.pi, inc, 8.0)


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


# --- registry ----------------------------------------------------------------------------------


def test_registry_lists_the_three_controllers() -> None:
    assert {"apf", "iapf", "dwa"} <= set(controllers())
    for name in ("apf", "iapf", "dwa"):
        c = make_controller(name)
        assert callable(c.compute_command) and get_controller(name).name == name


def test_unknown_controller_name() -> None:
    with pytest.raises(UnknownName, match="unknown controller 'bug2'"):
        get_controller("bug2")
    with pytest.raises(UnknownName):
        make_controller("bug2")


def test_bad_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="influence_range_m"):
        make_params("iapf", {"influence_range_m": -1.0})
    with pytest.raises(ConfigError, match="known:"):
        make_params("apf", {"repulsive_gian": 3.0})
    with pytest.raises(ConfigError, match="takes DwaParams"):
        make_controller("dwa", IapfParams())
    p = make_params("iapf", {"goal_distance_exponent": 3, "subgoals": {"switch_radius_m": 0.4}})
    assert isinstance(p, IapfParams) and p.subgoals.switch_radius_m == 0.4
    with pytest.raises(ValueError):
        p.influence_range_m = 2.0  # type: ignore[misc]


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


# --- regressions of the IAPF fixes (seeded, pure, fast) -----------------------------------------

from stack.nav.controllers.apf import nearest_per_obstacle  # noqa: E402
from stack.nav.controllers.subgoals import line_of_sight_blocked  # noqa: E402


def wall(x0: float, y0: float, x1: float, y1: float, step: float = 0.02) -> np.ndarray:
    n = max(2, int(math.hypot(x1 - x0, y1 - y0) / step) + 1)
    return np.stack([np.linspace(x0, x1, n), np.linspace(y0, y1, n)], axis=1)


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


def test_nearest_per_obstacle_keeps_one_point_per_surface() -> None:
    """Regression: summing every beam multiplied the repulsion by the beam density."""
    left, right = wall(-2.0, 0.5, 2.0, 0.5), wall(2.0, -0.5, -2.0, -0.5)
    pts = np.vstack([left, right])
    near = nearest_per_obstacle(ORIGIN, pts, D0, 0.3)
    assert len(near) == 2
    assert sorted(round(float(q[1]), 2) for q in near) == [-0.5, 0.5]
    assert nearest_per_obstacle(ORIGIN, wall(5, 0, 5, 1), D0, 0.3).shape == (0, 2)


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


def test_node_inside_a_newly_blocked_cell_is_skipped_from_the_scan() -> None:
    """Regression: the 0.35 m point test never saw a cell's faces, 0.5 m from its centre."""
    cell = np.vstack([wall(3.5, -0.5, 3.5, 0.5), wall(3.5, 0.5, 4.5, 0.5),
                      wall(3.5, -0.5, 4.5, -0.5)])
    assert line_of_sight_blocked(np.zeros(2), np.array([4.0, 0.0]), cell, 0.8, 0.1)
    sg = SubgoalManager(SubgoalParams(skip_visible=False))
    sg.set_path(np.array([[0.0, 0.0], [4.0, 0.0], [6.0, 3.0], [9.0, 3.0]]))
    p = np.array([2.0, 0.0])
    sg.update(np.zeros(2), 0.0, NONE)
    assert sg.update(p, 0.1, cell) == pytest.approx([6.0, 3.0])


def test_blocked_node_is_kept_when_the_bypass_crosses_another_obstacle() -> None:
    """Regression (dynamic, seed 8): a disc on a node made it 'blocked' and the straight
    line to the next node ran through a static corner; the rover stalled there."""
    disc = np.array([[4.0 + 0.35 * math.cos(a), 0.35 * math.sin(a)]
                     for a in np.linspace(math.pi / 2, 3 * math.pi / 2, 20)])
    corner = wall(3.0, 1.2, 6.0, 1.2)
    sg = SubgoalManager(SubgoalParams(skip_visible=False))
    sg.set_path(np.array([[0.0, 0.0], [4.0, 0.0], [5.0, 3.0]]))
    sg.update(np.zeros(2), 0.0, NONE)
    assert sg.update(np.array([2.5, 0.0]), 0.1, np.vstack([disc, corner])) == pytest.approx(
        [4.0, 0.0]
    )
    assert sg.update(np.array([2.5, 0.0]), 0.2, disc) == pytest.approx([5.0, 3.0])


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


def test_iapf_step_is_fast_on_a_360_beam_scan() -> None:
    import time

    ctl = make_controller("iapf")
    ctl.set_path(np.array([[0.0, 0.0], [4.0, 0.0], [8.0, 3.0]]))
    pose = Pose2D(1.0, 0.2, 0.1)
    scan = scan_of(np.vstack([wall(0.0, 1.0, 8.0, 1.0), wall(0.0, -0.8, 8.0, -0.8)]), pose)
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(200):
            ctl.compute_command(pose, Velocity(0.4), scan)
        best = min(best, (time.perf_counter() - t0) / 200)
    assert best < 0.4e-3  # goal 0.2 ms on the bench; slack for a loaded test machine


# --- moving obstacles: tracking, speed choice, bounded waits ----------------------------------
def circle(cx: float, cy: float, r: float = 0.35, n: int = 720) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def test_tracker_follows_a_disc_and_ignores_walls_and_corners() -> None:
    from stack.nav.controllers.tracking import ObstacleTracker

    tr = ObstacleTracker()
    pose = Pose2D(0.0, 0.0, 0.3)
    statics = np.vstack([wall(-1.0, 2.5, 6.0, 2.5), wall(3.0, -2.5, 3.0, -1.5),
                         wall(3.0, -1.5, 4.0, -1.5), wall(-2.0, -1.0, -2.0, 1.0)])
    assert tr.detect(scan_of(statics, pose), pose).shape == (0, 5)
    for k in range(12):
        t = 0.1 * k
        tr.update(scan_of(np.vstack([statics, circle(2.0, -0.6 + 0.3 * t)]), pose), pose, t)
    mov = tr.moving()
    assert mov.shape == (1, 5)
    x, y, vx, vy, r = mov[0]
    assert math.hypot(x - 2.0, y - (-0.6 + 0.3 * 1.1)) < 0.06
    assert abs(vx) < 0.05 and abs(vy - 0.3) < 0.05 and abs(r - 0.35) < 0.04


def test_tracker_keeps_a_disc_that_touches_a_wall() -> None:
    """The cluster of a disc against a wall fails the circle tests: the track is refit
    from the returns on its predicted circle instead of coasting on (or being lost)."""
    from stack.nav.controllers.tracking import ObstacleTracker

    tr = ObstacleTracker()
    pose = Pose2D(0.0, 0.0, 0.0)
    side = wall(1.0, 0.37, 4.0, 0.37)
    for k in range(40):
        c = (2.5, min(-0.8 + 0.03 * k, 0.0))  # stops against the wall after 2.7 s
        scan = scan_of(np.vstack([side, circle(*c)]), pose)
        tr.update(scan, pose, 0.1 * k, scan.points(pose))
    assert tr.detect(scan, pose).shape[0] == 0  # merged with the wall
    tracks = tr.tracks
    assert tracks.shape[0] == 1 and math.hypot(tracks[0, 0] - 2.5, tracks[0, 1]) < 0.05


def test_speed_choice_yields_to_a_crossing_disc_only() -> None:
    from stack.nav.controllers.tracking import TrackingParams, choose_speed

    pose, pr = Pose2D(0.0, 0.0, 0.0), TrackingParams()

    def pick(track: tuple[float, float, float, float]) -> tuple[float, float, bool]:
        c = choose_speed(pose, 0.5, 0.0, 0.0, 0.5, 1.5, np.array([[*track, 0.35]]),
                         np.zeros((0, 2)), 0.2, pr)
        return c.speed_mps, c.offset_rad, c.safe

    assert pick((1.5, 1.0, 0.0, 0.4)) == (0.5, 0.0, True)  # moving away from the path
    assert pick((-1.5, 0.0, 0.3, 0.0)) == (0.5, 0.0, True)  # slower, behind
    v, off, safe = pick((1.6, -1.2, 0.0, 0.4))  # crosses the path ahead in ~3 s
    assert safe and (v < 0.5 or off != 0.0)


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
    assert waited > 0 and worst > 0.4


def test_progress_window_pauses_while_waiting_but_every_wait_is_bounded() -> None:
    chk = ProgressChecker(ProgressCheckerParams(time_allowance_s=10.0, max_wait_s=5.0))
    for k in range(150):
        chk.check(0.0, 0.0, 0.1 * k, waiting=True)  # 5 s of the 15 s are credited
    with pytest.raises(NoProgress):
        for k in range(150, 170):
            chk.check(0.0, 0.0, 0.1 * k, waiting=True)
    plain = ProgressChecker(ProgressCheckerParams(time_allowance_s=10.0))
    with pytest.raises(NoProgress):
        for k in range(102):
            plain.check(0.0, 0.0, 0.1 * k)


def test_stall_hold_delays_escapes_for_at_most_max_hold() -> None:
    sg = SubgoalManager(SubgoalParams(stall_time_s=4.0, max_hold_s=6.0))
    sg.set_path(np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]]))
    p, none = np.array([0.5, 0.0]), np.zeros((0, 2))
    for k in range(99):
        sg.update(p, 0.1 * k, none, hold=True)
    assert sg.escapes == 0  # 9.8 s held in place: 6 s credited, under 4 s of stall
    for k in range(99, 110):
        sg.update(p, 0.1 * k, none, hold=True)
    assert sg.escapes == 1


def test_moving_obstacle_options_are_named() -> None:
    assert make_params("iapf", {"moving_obstacles": "ignore"})
    with pytest.raises(ConfigError, match="moving_obstacles"):
        make_params("iapf", {"moving_obstacles": "dodge"})
    with pytest.raises(ConfigError, match="tracking"):
        make_params("iapf", {"tracking": {"horizon": 3}})


def test_compiled_nearest_per_obstacle_matches_the_numpy_statement() -> None:
    from stack.nav.controllers.apf import nearest_per_obstacle, nearest_per_obstacle_reference

    rng = np.random.default_rng(0)
    for _ in range(300):
        pts = rng.normal(size=(int(rng.integers(0, 40)), 2))
        p = rng.normal(size=2)
        a = nearest_per_obstacle(p, pts, 1.0, 0.5)
        b = nearest_per_obstacle_reference(p, pts, 1.0, 0.5)
        assert a.shape == b.shape and np.array_equal(a, b)
    ring = circle(0.0, 0.0, 1.0)  # one obstacle across the scan's seam
    assert nearest_per_obstacle(np.zeros(2), ring, 1.2, 0.3).shape == (1, 2)


# --- time and place of a scan (a controller in a graph ticks faster than its LiDAR) --------


def test_scan_clock_counts_unstamped_scans_and_follows_stamps() -> None:
    from stack.nav.interfaces import ScanClock

    r = np.full(8, np.inf, dtype=np.float32)
    clock = ScanClock(0.1)
    unstamped = ScanData(r, -math.pi, math.pi / 4, 8.0)
    assert [clock.tick(unstamped) for _ in range(3)] == pytest.approx([0.0, 0.1, 0.2])
    assert clock.new
    clock.reset()
    times, new = [], []
    for stamp in (12.0, 12.0, 12.1, 12.1, 12.25):
        times.append(clock.tick(ScanData(r, -math.pi, math.pi / 4, 8.0, stamp_s=stamp)))
        new.append(clock.new)
    assert times == pytest.approx([0.0, 0.0, 0.1, 0.1, 0.25])
    assert new == [True, False, True, False, True]


def test_a_scan_with_an_origin_is_projected_from_where_it_was_taken() -> None:
    """One return 2 m ahead of a sensor at (1, 0) facing +x: at (3, 0) whatever pose the
    controller has moved to since, and from the given pose without an origin."""
    r = np.full(4, np.inf, dtype=np.float32)
    r[0] = 2.0
    scan = ScanData(r, 0.0, math.pi / 2, 8.0, origin=Pose2D(1.0, 0.0, 0.0))
    later = Pose2D(1.5, 0.2, 0.3)
    assert scan.points(later) == pytest.approx(np.array([[3.0, 0.0]]))
    from stack.nav.controllers import ScanProjector

    assert ScanProjector()(scan, later) == pytest.approx(np.array([[3.0, 0.0]]))
    plain = ScanData(r, 0.0, math.pi / 2, 8.0)
    assert ScanProjector()(plain, later)[0] == pytest.approx(
        [1.5 + 2 * math.cos(0.3), 0.2 + 2 * math.sin(0.3)])


def test_iapf_tracks_a_repeated_scan_once() -> None:
    """At 20 Hz on 10 Hz scans every scan comes twice: the tracker must see it once, or a
    moving disc looks half as fast (two observations at different times, one place)."""
    from stack.nav.controllers.iapf import IapfController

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
