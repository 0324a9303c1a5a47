"""The corridor node optimisation (docs/method.md#path-node-optimisation): never longer,
always legal, exact inside its corridor, and equal to centre_visibility when the corridor
holds the whole map; the visibility kernel's bound only drops paths not shorter."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stack.nav.grid import GridMap
from stack.nav.interfaces import path_length_cells
from stack.nav.mapgen import family_map, far_pairs
from stack.nav.path_opt import corridor_mask, corridor_optimise, optimise_nodes
from stack.nav.planners import run_planner

CASES = [(f, s) for f in ("random20", "random40", "rooms", "maze", "warehouse") for s in (0, 1)]


@pytest.mark.parametrize(("family", "seed"), CASES)
def test_corridor_never_lengthens_stays_legal_and_beats_greedy(family: str, seed: int) -> None:
    grid = family_map(family, 32, seed)
    for start, goal in far_pairs(grid, 2, seed):
        a = run_planner("astar", grid, start, goal)
        for rule in ("strict", "no_squeeze", "cut_corners"):
            base = run_planner("astar", grid, start, goal, params={"corner_rule": rule}).cells
            out = optimise_nodes(grid, base, rule, "corridor")
            assert out[0] == start and out[-1] == goal
            assert grid.path_free(list(out), rule)
            greedy = optimise_nodes(grid, base, rule, "greedy")
            assert path_length_cells(out) <= path_length_cells(greedy) + 1e-9
        cv = run_planner("centre_visibility", grid, start, goal).length_m
        assert path_length_cells(corridor_optimise(grid, a.cells)) >= cv - 1e-9


def test_a_corridor_over_the_whole_map_is_centre_visibility() -> None:
    grid = family_map("random30", 24, 5)
    (start, goal), = far_pairs(grid, 1, 5)
    a = run_planner("astar", grid, start, goal)
    whole = corridor_optimise(grid, a.cells, radius=24, passes=1)
    cv = run_planner("centre_visibility", grid, start, goal)
    assert path_length_cells(whole) == pytest.approx(cv.length_m, abs=1e-9)


def test_mask_covers_every_cell_a_segment_touches() -> None:
    grid = GridMap(np.zeros((12, 12), dtype=bool))
    p = np.array([[0, 0], [11, 7], [3, 11]], dtype=np.int64)
    m = corridor_mask(grid.blocked_u8, p, 1)
    for (r0, c0), (r1, c1) in itertools.pairwise(p):
        for t in np.linspace(0.0, 1.0, 200):
            assert m[round(r0 + (r1 - r0) * t), round(c0 + (c1 - c0) * t)]
    assert corridor_mask(grid.blocked_u8, p, 0).sum() < m.sum()


def test_a_straight_free_path_stays_two_nodes() -> None:
    grid = GridMap(np.zeros((5, 9), dtype=bool))
    cells = [(2, c) for c in range(9)]
    assert corridor_optimise(grid, cells) == ((2, 0), (2, 8))
    assert corridor_optimise(grid, [(2, 0)]) == ((2, 0),)
