"""stack.nav.controllers.apf: obstacle points per convex piece (``nearest_per_surface``),
classic APF's default, and ACO-APF's sub-goal machinery."""

from __future__ import annotations

import numpy as np

from robot_sim.lidar import Lidar
from robot_sim.world import World
from stack.nav.controllers import ScanProjector
from stack.nav.controllers.apf import (
    ApfParams,
    classic_repulsive_force,
    nearest_per_obstacle,
    nearest_per_surface,
)
from stack.nav.controllers.subgoals import SubgoalParams
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D
from tests.helpers.nav import circle, wall


def pocket_points(noise: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """The scan at the centre of a 1 m pocket open to the north: the map's border west
    and south, a blocked cell east (ACO-APF's start on map1)."""
    occ = np.zeros((5, 5), dtype=bool)
    occ[4, 1] = True  # x in [1, 2], y in [0, 1]
    pose = Pose2D(0.5, 0.5, np.pi / 2)
    scan = Lidar(beams=360, range_max_m=8.0, noise_std_m=noise, seed=0).scan(
        World(GridMap(occ, 1.0)), pose, 0.0)
    return np.array([pose.x, pose.y]), ScanProjector()(scan, pose)


def test_a_pocket_repels_from_each_of_its_walls() -> None:
    """Regression: the pocket's three walls meet at its corners and were one obstacle,
    whose one nearest point pushed the rover sideways by ~80 (attraction: 5)."""
    p, pts = pocket_points()
    assert len(nearest_per_obstacle(p, pts, 1.2, 0.3)) == 1
    near = nearest_per_surface(p, pts, 1.2, 0.3, 0.1)
    assert len(near) == 3
    west = near[np.argmin(near[:, 0])]
    east = near[np.argmax(near[:, 0])]
    south = near[np.argmin(near[:, 1])]
    assert abs(west[0]) < 0.05 and abs(east[0] - 1.0) < 0.05 and abs(south[1]) < 0.05
    assert np.allclose(np.hypot(*(near - p).T), 0.5, atol=0.05)
    f = classic_repulsive_force(p, near, 15.0, 1.2)
    assert f[1] > 4.0 * abs(f[0])  # out of the pocket, not into a side wall


def test_a_convex_obstacle_keeps_one_point_even_with_noise() -> None:
    rng = np.random.default_rng(3)
    ang = np.linspace(0.5 * np.pi, 1.5 * np.pi, 180)  # the side a sensor at 0 sees
    disc = np.stack([1.0 + 0.35 * np.cos(ang), 0.35 * np.sin(ang)], axis=1)[::-1]
    disc += rng.normal(scale=0.01, size=disc.shape)
    flat = wall(-1.0, 0.6, 1.0, 0.6) + rng.normal(scale=0.01, size=(101, 2))
    for pts in (disc, flat):
        assert len(nearest_per_surface(np.zeros(2), pts, 1.2, 0.3, 0.1)) == 1
    ring = circle(0.0, 0.0, 1.0)  # one piece across the scan's seam
    assert nearest_per_surface(np.zeros(2), ring, 1.2, 0.3, 0.1).shape == (1, 2)


def test_the_nearest_point_is_always_kept() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        pts = np.cumsum(rng.normal(scale=0.1, size=(int(rng.integers(1, 60)), 2)), axis=0)
        p = rng.normal(size=2)
        near = nearest_per_surface(p, pts, 1.5, 0.3, 0.1)
        base = nearest_per_obstacle(p, pts, 1.5, 0.3)
        assert len(near) >= len(base)
        for q in base:  # every obstacle's nearest point is one of its pieces' minima
            assert np.min(np.hypot(*(near - q).T)) < 1e-12


def test_aco_apf_has_iapfs_escapes_and_plain_apf_none() -> None:
    assert ApfParams().subgoals.escape is False
    assert ApfParams(mode="subgoals").subgoals.escape is True
    given = ApfParams(mode="subgoals", subgoals=SubgoalParams(escape=False))
    assert given.subgoals.escape is False
    assert ApfParams().repulsion_points == "nearest_per_surface"
