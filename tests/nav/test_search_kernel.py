"""The one A* kernel over a move table (8-, 16- and 32-neighbourhoods): each move's kind
picks a legality test that agrees with the exact segment test, and the searches stay
exact and deterministic."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stack.nav.grid import GridMap
from stack.nav.mapgen import random_map
from stack.nav.planners._search import (
    MOVE_DIAGONAL,
    MOVE_LONG,
    MOVE_ORTHOGONAL,
    UNIT_MOVES,
    MoveTable,
    diagonal_ok,
)
from stack.nav.planners.astar import astar, neighbourhood, neighbourhood_astar
from stack.nav.segment import segment_free_kernel


def test_move_kinds_and_costs() -> None:
    table = MoveTable.of(neighbourhood(32))
    for dr, dc, cost, kind in zip(table.dr, table.dc, table.cost, table.kind, strict=True):
        assert cost == pytest.approx(np.hypot(dr, dc), abs=0.0)
        if max(abs(dr), abs(dc)) > 1:
            assert kind == MOVE_LONG
        else:
            assert kind == (MOVE_DIAGONAL if dr and dc else MOVE_ORTHOGONAL)
    assert list(zip(UNIT_MOVES.dr, UNIT_MOVES.dc, strict=True)) == [
        (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]


@pytest.mark.parametrize("rule", [0, 1, 2])
def test_unit_move_tests_agree_with_the_segment_test(rule: int) -> None:
    """What lets the larger neighbourhoods take the 8-neighbour kernel's cheap tests for
    their unit moves."""
    occ = np.random.default_rng(rule).random((12, 12)) < 0.4
    blocked = GridMap(occ).blocked_u8
    for r, c in itertools.product(range(1, 11), repeat=2):
        if blocked[r, c]:
            continue
        for dr, dc in itertools.product((-1, 0, 1), repeat=2):
            nr, nc = r + dr, c + dc
            if (dr, dc) == (0, 0) or blocked[nr, nc]:
                continue
            fast = diagonal_ok(blocked, r, c, nr, nc, rule) if dr and dc else True
            assert fast == segment_free_kernel(blocked, r, c, nr, nc, rule), (r, c, dr, dc)


@pytest.mark.parametrize("seed", range(5))
def test_larger_neighbourhoods_are_never_longer_and_repeat_exactly(seed: int) -> None:
    grid = random_map(48, 48, 0.3, seed, start=(47, 0), goal=(0, 47))
    a8 = astar(grid, (47, 0), (0, 47))
    a16 = neighbourhood_astar(grid, (47, 0), (0, 47), moves=16)
    a32 = neighbourhood_astar(grid, (47, 0), (0, 47), moves=32)
    assert a32.length_m <= a16.length_m + 1e-9 <= a8.length_m + 2e-9
    again = neighbourhood_astar(grid, (47, 0), (0, 47), moves=32)
    assert again.cells == a32.cells and again.extra == a32.extra
