"""stack.nav.controllers.scan_memory and .escape: the bounded scan memory, the escape plan
on it (pure), and the sub-goal manager's trap escape before any stall."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.escape import EscapeParams, plan_escape
from stack.nav.controllers.scan_memory import MemoryParams, ScanMemory
from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams
from stack.nav.interfaces import Pose2D
from tests.helpers.nav import circle, scan_of, wall

U = np.vstack([wall(3.0, 3.0, 8.0, 3.0), wall(8.0, 3.0, 8.0, -3.0), wall(8.0, -3.0, 3.0, -3.0)])
"""A U opening toward -x, its back between (0, 0) and the goal at (11, 0)."""


def _seen(points: np.ndarray, at: tuple[float, float]) -> np.ndarray:
    """The scan points of ``points`` a 360-beam, 8 m LiDAR at ``at`` returns."""
    pose = Pose2D(at[0], at[1], 0.0)
    return scan_of(points, pose).points(pose)


def _near(points: np.ndarray, xy: tuple[float, float], r: float) -> bool:
    return bool(points.size) and bool((np.hypot(*(points - xy).T) <= r).any())


def test_memory_keeps_a_wall_out_of_view_and_clears_where_a_disc_was() -> None:
    mem = ScanMemory()
    mem.update(np.zeros(2), _seen(wall(4.0, -2.0, 4.0, 2.0), (0.0, 0.0)))
    assert _near(mem.occupied_points(), (4.0, 0.0), 0.2)
    mem.update(np.zeros(2), np.zeros((0, 2)))  # nothing returned: nothing forgotten
    assert _near(mem.occupied_points(), (4.0, 0.0), 0.2)
    disc = circle(2.0, 0.0, 0.3)
    mem.update(np.zeros(2), _seen(np.vstack([disc, wall(6.0, -3.0, 6.0, 3.0)]), (0.0, 0.0)))
    assert _near(mem.occupied_points(), (1.7, 0.0), 0.2)
    for _ in range(3):  # the disc has gone: the beams to the wall behind it pass its place
        mem.update(np.zeros(2), _seen(wall(6.0, -3.0, 6.0, 3.0), (0.0, 0.0)))
    assert not _near(mem.occupied_points(), (1.7, 0.0), 0.25)
    assert _near(mem.occupied_points(), (6.0, 0.0), 0.2)


def test_memory_is_bounded_and_keeps_world_positions_when_it_moves() -> None:
    params = MemoryParams(window_m=16.0, recentre_m=4.0)
    mem = ScanMemory(params)
    mem.update(np.zeros(2), _seen(wall(3.0, -1.0, 3.0, 1.0), (0.0, 0.0)))
    size = mem.occupied().shape
    mem.update(np.array([5.0, 0.0]), np.zeros((0, 2)))  # the window follows the robot
    assert _near(mem.occupied_points(), (3.0, 0.0), 0.2)
    for x in np.arange(10.0, 200.0, 10.0):
        mem.update(np.array([x, 0.0]), _seen(wall(x + 3.0, -1.0, x + 3.0, 1.0), (x, 0.0)))
        assert mem.occupied().shape == size
    pts = mem.occupied_points()
    assert not _near(pts, (3.0, 0.0), 1.0) and _near(pts, (193.0, 0.0), 0.2)
    assert np.abs(pts - (190.0, 0.0)).max() <= params.window_m


def _u_memory() -> ScanMemory:
    mem = ScanMemory()
    for x in (0.0, 1.0, 2.0, 3.0):
        mem.update(np.array([x, 0.0]), _seen(U, (x, 0.0)))
    return mem


def test_escape_plan_leads_out_round_an_arm_and_is_pure() -> None:
    mem = _u_memory()
    occ = mem.occupied()
    before = occ.copy()
    p, goal = np.array([3.0, 0.0]), np.array([11.0, 0.0])
    plan = plan_escape(occ, mem.corner, mem.params.cell_m, p, goal, EscapeParams())
    again = plan_escape(occ, mem.corner, mem.params.cell_m, p, goal, EscapeParams())
    assert np.array_equal(occ, before)  # the memory is read, never written
    assert plan is not None and again is not None
    assert np.array_equal(plan.route, again.route) and plan.length_m == again.length_m
    assert plan.ratio > 1.3
    assert abs(plan.route[:, 1]).max() > 3.0  # round an arm, not through the back
    assert plan.waypoint[0] < p[0] + 1.0  # first back out toward the mouth
    free = plan_escape(np.zeros_like(occ), mem.corner, mem.params.cell_m, p, goal,
                       EscapeParams())
    assert free is not None and free.ratio < 1.1 and free.straight_clear
    walled = np.vstack([circle(11.0, 0.0, 0.2), wall(10.0, -1.0, 10.0, 1.0)])
    box = ScanMemory()
    box.update(np.array([9.0, 0.0]), _seen(walled, (9.0, 0.0)))
    assert plan_escape(box.occupied(), box.corner, box.params.cell_m, p, goal,
                       EscapeParams()) is None  # goal inside an obstacle: no plan


def test_trap_seen_in_the_scan_starts_an_escape_before_any_stall() -> None:
    sg = SubgoalManager(SubgoalParams())
    sg.set_path(np.array([[0.0, 0.0], [11.0, 0.0]]))
    t = 0.0
    for x in np.arange(0.0, 3.01, 0.05):  # driving into the U, never stalled
        sg.update(np.array([x, 0.0]), t, _seen(U, (x, 0.0)))
        t += 0.1
    assert sg.replanning and sg.escape_point is not None and sg.escapes == 1
    assert sg.escape_point[0] < 4.0
    with_path = SubgoalManager(SubgoalParams())  # trigger auto: a global path leads
    with_path.set_path(np.array([[0.0, 0.0], [0.0, 5.0], [11.0, 5.0], [11.0, 0.0]]))
    for k, x in enumerate(np.arange(0.0, 3.01, 0.05)):
        with_path.update(np.array([x, 0.0]), 0.1 * k, _seen(U, (x, 0.0)))
    assert not with_path.replanning


@pytest.mark.parametrize("trigger", ["always", "stall"])
def test_trap_trigger_is_a_named_choice(trigger: str) -> None:
    sg = SubgoalManager(SubgoalParams(trap=EscapeParams(trigger=trigger)))  # type: ignore[arg-type]
    sg.set_path(np.array([[0.0, 0.0], [11.0, 0.0]]))
    for k, x in enumerate(np.arange(0.0, 3.01, 0.05)):
        sg.update(np.array([x, 0.0]), 0.1 * k, _seen(U, (x, 0.0)))
    assert sg.replanning == (trigger == "always")
    assert math.isfinite(sg.memory.params.cell_m)
