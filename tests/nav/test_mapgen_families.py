"""The map families of ``bench families``: seeded, reproducible, pure, and their start/goal
pairs far apart and connected under the strict corner rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import ConfigError
from stack.nav.grid import GridMap
from stack.nav.mapgen import (
    FAMILIES,
    components,
    connected,
    family_map,
    family_problems,
    far_pairs,
    largest_component,
    maze_map,
    random_obstacles,
    room_map,
    warehouse_map,
)


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("size", [32, 128])
def test_same_seed_same_map_other_seed_other_map(family: str, size: int) -> None:
    a, b = family_map(family, size, 3), family_map(family, size, 3)
    assert a.occupancy.shape == (size, size)
    assert np.array_equal(a.occupancy, b.occupancy) and a.name == b.name
    assert not np.array_equal(a.occupancy, family_map(family, size, 4).occupancy)
    assert 0.05 < a.density < 0.6


@pytest.mark.parametrize("family", FAMILIES)
def test_pairs_are_reproducible_far_free_and_connected(family: str) -> None:
    grid = family_map(family, 32, 1)
    pairs = far_pairs(grid, 6, seed=1)
    assert pairs == far_pairs(grid, 6, seed=1) and pairs != far_pairs(grid, 6, seed=2)
    assert pairs[:3] == far_pairs(grid, 3, seed=1)  # pair i depends on (seed, i) only
    half = 0.5 * math.hypot(31, 31)
    for s, g in pairs:
        assert grid.is_free(s) and grid.is_free(g) and s != g
        assert math.hypot(s[0] - g[0], s[1] - g[1]) >= half
        assert connected(grid, s, g)


def test_random_obstacles_has_the_exact_count() -> None:
    g = random_obstacles(40, 30, 0.25, 9)
    assert int(g.occupancy.sum()) == round(0.25 * 1200)
    with pytest.raises(ConfigError):
        random_obstacles(10, 10, 1.0, 0)


def test_rooms_are_all_reachable() -> None:
    g = room_map(32, 32, 5, extra_doors=0.0)
    assert int(components(g).max()) == 0  # one component: the spanning tree's doors
    assert g.occupancy[7, :].sum() >= 32 - 4 * 2  # a wall row, cut only by doors


def test_a_perfect_maze_is_one_component_with_walls_between_corridors() -> None:
    g = maze_map(32, 32, 2, corridor=2, loops=0.0)
    assert int(components(g).max()) == 0
    assert g.occupancy[0, :].all() and g.occupancy[:, 0].all()
    free_before = int((~g.occupancy).sum())
    braided = maze_map(32, 32, 2, corridor=2, loops=0.3)
    assert int((~braided.occupancy).sum()) > free_before
    with pytest.raises(ConfigError):
        maze_map(32, 32, 0, corridor=0)


def test_warehouse_racks_are_two_deep_with_a_free_margin() -> None:
    g = warehouse_map(64, 64, 0, pallets=0.0)
    occ = g.occupancy
    assert not occ[:2, :].any() and not occ[-2:, :].any()
    assert not occ[:, :2].any() and not occ[:, -2:].any()
    runs = occ if occ[2:-2, 2:-2].any(axis=1).sum() < occ[2:-2, 2:-2].any(axis=0).sum() \
        else occ.T  # racks along rows: few blocked rows; along columns: transpose
    rack_rows = np.flatnonzero(runs.any(axis=1))
    assert len(rack_rows) % 2 == 0 and np.all(rack_rows[1::2] - rack_rows[::2] == 1)


def test_components_follow_the_strict_rule() -> None:
    occ = np.zeros((3, 3), dtype=bool)
    occ[0, 1] = occ[1, 0] = True  # (0, 0) reaches (1, 1) only by a squeezed diagonal
    g = GridMap(occ)
    lab = components(g)
    assert lab[0, 0] != lab[1, 1] and lab[0, 1] == -1
    assert not connected(g, (0, 0), (1, 1))
    assert largest_component(g)[2, 2] and not largest_component(g)[0, 0]


def test_unknown_family_and_unpairable_map_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="unknown map family"):
        family_map("caves", 32, 0)
    tiny = GridMap(np.array([[False, False]]))
    with pytest.raises(ConfigError):
        far_pairs(tiny, 1, 0, min_fraction=2.0, max_attempts=5)


def test_family_problems_replace_a_map_without_far_pairs_and_record_its_seed() -> None:
    probs = family_problems("random40", 32, 4, 2, 11)
    seeds = [p[0] for p in probs]
    assert len(probs) == 4 and seeds == sorted(seeds)
    assert set(seeds) <= {11 + j + 2 * t for j in range(2) for t in range(10)}
    for seed, k, grid, s, g in probs:
        assert np.array_equal(grid.occupancy, family_map("random40", 32, seed).occupancy)
        assert far_pairs(grid, k + 1, seed)[k] == (s, g)
    again = family_problems("random40", 32, 4, 2, 11)
    assert [p[:2] + p[3:] for p in again] == [p[:2] + p[3:] for p in probs]
    assert 12 not in seeds  # seed 12's map holds no far, connected pair: replaced by 14
