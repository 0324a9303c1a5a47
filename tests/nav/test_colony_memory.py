"""The ant colonies' memory is bounded by the map (issue 14 §4): whatever the ants, the
iterations or the walks' lengths, a run holds at most ``_ants.colony_bytes`` of the
map's cell count, a map over ``max_memory_mb`` is refused before anything is allocated,
and ``max_ant_steps`` bounds a run's work with a clear outcome.

Allocations are measured with tracemalloc (numpy reports its buffers to it; the tables
the compiled kernels fill are allocated in Python for that reason)."""

from __future__ import annotations

import math
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from stack.errors import ColonyTooLarge, NoPathFound, PlannerTimedOut, PlanningError
from stack.nav.grid import GridMap
from stack.nav.mapgen import random_map
from stack.nav.planners import _ants, run_planner
from stack.nav.planners._search import SearchState
from stack.nav.planners.astar import neighbourhood_astar
from stack.nav.planners.iaco import move_set

SIDE = 1000
"""A moderately large map: 10^6 cells, where the old walk arrays (ants x free cells)
already dominated."""


def _open_map(side: int, density: float = 0.2, seed: int = 1) -> GridMap:
    """A random map without the connectivity guarantee (quick to build at this size);
    the corners are free."""
    occ = np.random.default_rng(seed).random((side, side)) < density
    occ[0, 0] = occ[-1, -1] = occ[0, -1] = occ[-1, 0] = False
    return GridMap(occ, name=f"open{side}")


@pytest.fixture(scope="module")
def big() -> GridMap:
    return _open_map(SIDE)


def _peak(fn: Callable[[], object]) -> int:
    """Peak traced bytes of one call (planning errors are outcomes here, not failures)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        try:
            fn()
        except PlanningError:
            pass
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def _iaco_moves(grid: GridMap) -> int:
    start, goal = (grid.rows - 1, 0), (0, grid.cols - 1)
    moves, mask = move_set(start, goal, extended=True, include_axes=True)
    return len(_ants.offered(moves, mask))


def _plan(name: str, grid: GridMap, **params: Any) -> Callable[[], object]:
    start, goal = (grid.rows - 1, 0), (0, grid.cols - 1)
    return lambda: run_planner(name, grid, start, goal, params=params, seed=0)


@pytest.mark.parametrize("name", ["iaco_paper", "iaco"])
def test_a_colony_on_a_million_cells_stays_within_its_bound_of_the_map(
    big: GridMap, name: str
) -> None:
    n = big.rows * big.cols
    m = _iaco_moves(big)
    # the exact candidate and the corridor search come after the colony (the colony's
    # tables are freed first); this is the colony's part
    params: dict[str, Any] = {"iterations": 1, "ants": 10, "node_optimisation": False}
    peak = _peak(_plan(name, big, **params))
    bound = _ants.colony_bytes(n, m, 10)
    assert peak <= bound * 1.02 + 2**20, (peak / n, bound / n)
    # a small constant multiple of the cell count: the (n, m) tables and a few bytes a cell
    per_cell = m * _ants.PER_EDGE_BYTES + _ants.PER_CELL_BYTES
    assert bound <= n * per_cell + 2 * _ants.WALK_STORE_MIN_STEPS


def test_memory_does_not_grow_with_ants_or_iterations(big: GridMap) -> None:
    # the paper's ants (they stop when stuck) keep the run short; what is allocated does
    # not depend on how far they walk
    few = _peak(_plan("iaco_paper", big, iterations=1, ants=2, node_optimisation=False))
    many = _peak(_plan("iaco_paper", big, iterations=3, ants=400, node_optimisation=False))
    n = big.rows * big.cols
    # the old walk arrays alone grew by 8 bytes a free cell for every ant (2.5 GB here);
    # now only the shared walk store differs, and it is bounded by the map
    store_max = max(_ants.WALK_STORE_STEPS_PER_CELL * n, _ants.WALK_STORE_MIN_STEPS)
    assert many - few <= store_max + 2**20, (few, many)


def test_the_exact_candidate_search_holds_one_search_state_of_the_map(big: GridMap) -> None:
    n = big.rows * big.cols
    state_bytes = sum(a.nbytes for a in vars(SearchState.new(1)).values()) * n
    peak = _peak(lambda: neighbourhood_astar(big, (big.rows - 1, 0), (0, big.cols - 1),
                                             moves=32))
    assert peak <= state_bytes + 16 * n + 2**20, (peak / n, state_bytes / n)


def test_small_maps_pay_the_same_per_cell_and_the_walk_store_floor() -> None:
    grid = random_map(20, 20, 0.25, 63, start=(19, 0), goal=(0, 19))
    n = grid.rows * grid.cols
    peak = _peak(_plan("iaco", grid))
    assert peak <= _ants.colony_bytes(n, _iaco_moves(grid), 50) * 1.02 + 2**20


def test_walk_store_capacity_is_a_formula_of_the_map() -> None:
    n = 4096 * 4096
    assert _ants.walk_store_steps(n, n, 10_000) == _ants.WALK_STORE_STEPS_PER_CELL * n
    assert _ants.walk_store_steps(400, 300, 50) == 50 * 300  # what the ants could use
    assert _ants.walk_store_steps(400, 300, 10_000) == 10_000 * 300  # under the floor
    assert _ants.walk_store_steps(10**6, 10**6, 10_000) == _ants.WALK_STORE_MIN_STEPS


def test_a_map_over_max_memory_mb_is_refused_before_allocating() -> None:
    grid = _open_map(300)
    need = _ants.colony_bytes(300 * 300, _iaco_moves(grid), 50)
    with pytest.raises(ColonyTooLarge, match=r"300x300 map .* over max_memory_mb=1;"):
        run_planner("iaco", grid, (299, 0), (0, 299), params={"max_memory_mb": 1}, seed=0)
    peak = _peak(_plan("iaco", grid, max_memory_mb=1))
    assert peak < need / 20  # refused up front: nothing of the colony was allocated
    ok = math.ceil(need / 2**20)
    run_planner("iaco", grid, (299, 0), (0, 299), params={"max_memory_mb": ok, "iterations": 1,
                                                           "ants": 2, "deadlock_backtrack": True},
                seed=0)


def test_the_step_budget_stops_a_run_with_a_clear_outcome() -> None:
    grid = random_map(64, 64, 0.2, 3, start=(63, 0), goal=(0, 63))
    with pytest.raises(PlannerTimedOut, match=r"no ant reached .* before max_ant_steps=10 ran "
                                              r"out in iteration 1 of 100 .* raise max_ant_steps"):
        run_planner("iaco_general", grid, (63, 0), (0, 63), params={"max_ant_steps": 10}, seed=0)
    full = run_planner("iaco", grid, (63, 0), (0, 63),
                       params={"deadlock_backtrack": True, "iterations": 20}, seed=0)
    per_iteration = full.extra["ant_steps"] / 20
    cut = run_planner("iaco", grid, (63, 0), (0, 63),
                      params={"deadlock_backtrack": True, "iterations": 20,
                              "max_ant_steps": int(per_iteration * 5.5)}, seed=0)
    assert cut.extra["stopped"].startswith(f"max_ant_steps={int(per_iteration * 5.5)} ran out")
    assert len(cut.convergence) < 20 and cut.extra["ant_steps"] <= int(per_iteration * 5.5)
    assert "stopped" not in full.extra and full.extra["walk_store_cutoffs"] == 0
    # out of steps inside the first iteration: the ants that had arrived by then count
    early = run_planner("iaco", grid, (63, 0), (0, 63),
                        params={"deadlock_backtrack": True, "iterations": 20,
                                "max_ant_steps": int(per_iteration / 2)}, seed=0)
    assert early.extra["stopped"].endswith("in iteration 1 of 20")
    assert early.extra["arrivals"] >= 1 and len(early.convergence) == 1
    assert early.cells[0] == (63, 0) and early.cells[-1] == (0, 63)


def test_an_ant_that_would_overrun_the_walk_store_stops_as_deadlocked() -> None:
    """The kernel on caller-owned arrays with a 30-step store: ants fill it in order, the
    one that reaches its end is cut off (counted), later ones cannot move."""
    grid = random_map(20, 20, 0.25, 63, start=(19, 0), goal=(0, 19))
    moves = _ants.UNIT_MOVES
    offsets, terms = _ants.move_table(moves)
    nbr = _ants.neighbour_table(grid.blocked_u8, offsets, np.ones(len(moves), np.uint8), 0)
    n = grid.rows * grid.cols
    ants = 6
    tau = np.ones(nbr.shape)
    eta = np.ones(n)
    eta[19] = -1.0  # the goal (0, 19)
    store = np.zeros(30, dtype=np.uint8)
    first = np.zeros(ants, dtype=np.int64)
    steps = np.zeros(ants, dtype=np.int32)
    lengths = np.zeros(ants)
    counters = np.array([0, 10**9, 0], dtype=np.int64)
    _ants.colony_iteration(
        nbr, terms, _ants.flat_offsets(offsets, grid.cols), tau, tau.copy(), np.ones(1), eta,
        np.ones(len(moves)), _ants.unit_turn_table(len(moves)), 19 * 20, 19, 1.0, 0.3, 1.0,
        1.0, _ants.DEPOSIT_ANT_SYSTEM, 0.0, 5, store, first, steps, lengths,
        np.zeros(n, np.uint8), np.empty(n, np.int32), True, counters)
    assert counters[2] >= 1
    assert int(steps.sum()) <= store.size
    assert np.all(first + steps <= store.size)
    cut = np.flatnonzero(first + steps == store.size)
    assert cut.size >= 1 and not np.isfinite(lengths[cut[0]])


def test_no_path_is_still_no_path_found(big: GridMap) -> None:
    walled = big.occupancy.copy()
    walled[:, SIDE // 2] = True
    grid = GridMap(walled, name="walled")
    with pytest.raises(NoPathFound, match="no ant reached"):
        _plan("iaco", grid, iterations=1, ants=3)()
