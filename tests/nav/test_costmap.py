"""stack.nav.costmap: the scan's returns marked onto the planner's grid."""

from __future__ import annotations

import numpy as np

from robot_sim.lidar import Lidar
from robot_sim.world import World
from stack.nav.costmap import mark_scan
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D


def test_a_block_seen_by_the_scan_is_marked_and_nothing_else() -> None:
    static = np.zeros((10, 10), dtype=bool)
    truth = static.copy()
    truth[4, 6] = True  # one added cell, x in [6, 7], y in [5, 6]
    world = World(GridMap(truth, 1.0))
    pose = Pose2D(4.5, 5.5, 0.0)
    points = Lidar(beams=360, range_max_m=8.0).scan(world, pose, 0.0).points(pose)
    occ = static.copy()
    new = mark_scan(GridMap(static, 1.0), occ, points, (pose.x, pose.y), max_range_m=3.0)
    assert new == 1
    assert occ[4, 6] and np.count_nonzero(occ) == 1


def test_far_and_stray_returns_are_not_marked() -> None:
    grid = GridMap(np.zeros((10, 10), dtype=bool), 1.0)
    occ = np.zeros((10, 10), dtype=bool)
    stray = np.array([[6.3, 5.5], [6.4, 5.5]])  # two returns in one cell: below min_hits
    far = np.array([[9.5, 5.5]] * 5)  # five returns, 5 m away
    assert mark_scan(grid, occ, np.vstack([stray, far]), (4.5, 5.5), max_range_m=3.0) == 0
    assert mark_scan(grid, occ, np.vstack([stray, stray]), (4.5, 5.5), max_range_m=3.0) == 1
    assert occ[4, 6]


def test_returns_off_the_map_are_ignored() -> None:
    grid = GridMap(np.zeros((4, 4), dtype=bool), 1.0)
    occ = np.zeros((4, 4), dtype=bool)
    pts = np.array([[-0.01, 1.5]] * 4 + [[1.5, 4.0]] * 4)  # on the border, nudged out
    assert mark_scan(grid, occ, pts, (1.5, 1.5)) == 0
    assert not occ.any()
