"""stack.nav.controllers.subgoals: switching, skipping, blocked nodes, escapes and holds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams, line_of_sight_blocked
from tests.helpers.nav import wall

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
