"""Ant-colony planners (aco, iaco, iaco_tac), their shared kernels and node optimisation."""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stack.errors import GoalOccupied, NoPathFound, OutOfBounds, PlannerTimedOut, StartOccupied
from stack.nav.grid import GridMap
from stack.nav.interfaces import path_length_cells
from stack.nav.mapgen import random_map
from stack.nav.path_opt import optimise_nodes
from stack.nav.planners import _ants, aco, iaco, iaco_tac, run_planner
from stack.nav.planners.iaco import IacoParams, goal_quadrant, move_in_quadrant, move_set

ANT_PLANNERS = ("aco", "iaco", "iaco_tac")
SMALL: dict[str, Any] = {"iterations": 15, "ants": 15}
# classic ACO (eta = 1/d_ij) has no sense of the goal: small runs use the goal heuristic
SMALL_FOR: dict[str, dict[str, Any]] = {
    "aco": {**SMALL, "heuristic": "goal_distance"},
    "iaco": SMALL,
    "iaco_tac": SMALL,
}


def _map1(seed: int = 63) -> GridMap:
    return random_map(20, 20, 0.25, seed, start=(19, 0), goal=(0, 19))


# --- reproducibility and results -----------------------------------------------------------


@pytest.mark.parametrize("name", ANT_PLANNERS)
def test_same_seed_same_result(name: str) -> None:
    grid = _map1()
    a = run_planner(name, grid, (19, 0), (0, 19), params=SMALL_FOR[name], seed=7)
    b = run_planner(name, grid, (19, 0), (0, 19), params=SMALL_FOR[name], seed=7)
    assert a.cells == b.cells and a.raw_cells == b.raw_cells
    assert a.length_m == b.length_m and a.convergence == b.convergence
    assert a.seed == 7 and a.extra["kernel_seed"] == b.extra["kernel_seed"]
    c = run_planner(name, grid, (19, 0), (0, 19), params=SMALL_FOR[name], seed=8)
    assert c.extra["kernel_seed"] != a.extra["kernel_seed"]


@pytest.mark.parametrize("name", ANT_PLANNERS)
def test_convergence_and_iterations(name: str) -> None:
    r = run_planner(name, _map1(), (19, 0), (0, 19), params=SMALL_FOR[name], seed=3)
    curve = np.array(r.convergence)
    assert len(curve) == SMALL["iterations"]
    assert np.all(np.diff(curve[np.isfinite(curve)]) <= 0)
    assert r.iterations is not None and 1 <= r.iterations <= SMALL["iterations"]
    assert curve[r.iterations - 1] == curve[-1]
    assert r.iterations == 1 or curve[r.iterations - 2] > curve[-1]
    assert r.raw_length_m is not None and r.length_m <= r.raw_length_m + 1e-9


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    density=st.sampled_from([0.1, 0.2, 0.3]),
    name=st.sampled_from(ANT_PLANNERS),
    rule=st.sampled_from(["strict", "no_squeeze", "cut_corners"]),
)
def test_paths_are_legal_and_join_the_endpoints(
    seed: int, density: float, name: str, rule: str
) -> None:
    grid = random_map(12, 15, density, seed, start=(11, 0), goal=(0, 14))
    try:
        r = run_planner(
            name, grid, (11, 0), (0, 14), params={**SMALL_FOR[name], "corner_rule": rule},
            seed=seed,
        )
    except NoPathFound:
        return
    for path in (r.cells, r.raw_cells):
        assert path[0] == (11, 0) and path[-1] == (0, 14)
        assert grid.path_free(path, rule)  # type: ignore[arg-type]
    assert r.corner_rule == rule
    assert math.isclose(r.length_m, path_length_cells(r.cells) * grid.cell_m)


def test_classic_aco_full_run_arrives() -> None:
    r = run_planner("aco", _map1(), (19, 0), (0, 19), seed=0)
    assert r.cells == r.raw_cells and _map1().path_free(r.cells)
    assert r.extra["node_optimisation"] == "none"


def test_start_equals_goal() -> None:
    r = run_planner("iaco", _map1(), (19, 0), (19, 0), seed=1)
    assert r.cells == ((19, 0),) and r.length_m == 0.0


# --- typed errors and cancellation ---------------------------------------------------------


@pytest.mark.parametrize("name", ANT_PLANNERS)
def test_typed_errors(name: str) -> None:
    occ = np.zeros((6, 6), dtype=bool)
    occ[0, 0] = True
    occ[4:, 4] = True
    occ[4, 4:] = True
    grid = GridMap(occ)
    with pytest.raises(StartOccupied, match="start 0,0"):
        run_planner(name, grid, (0, 0), (2, 2), seed=0)
    with pytest.raises(GoalOccupied):
        run_planner(name, grid, (2, 2), (0, 0), seed=0)
    with pytest.raises(OutOfBounds):
        run_planner(name, grid, (2, 2), (6, 1), seed=0)
    with pytest.raises(NoPathFound, match="no ant reached"):
        run_planner(name, grid, (1, 1), (5, 5), params=SMALL_FOR[name], seed=0)


@pytest.mark.parametrize("name", ANT_PLANNERS)
def test_cancel_raises_timed_out(name: str) -> None:
    stop = threading.Event()
    stop.set()
    with pytest.raises(PlannerTimedOut):
        run_planner(name, _map1(), (19, 0), (0, 19), seed=0, cancel=stop)


# --- the paper's goal quadrant R_s ---------------------------------------------------------

S = (10, 10)  # (row, col); the paper's y grows upward, so "E_y > S_y" is a smaller row


@pytest.mark.parametrize(
    ("goal", "quadrant"),
    [
        ((5, 15), 1),  # E_x > S_x and E_y > S_y
        ((10, 15), 1),  # E_x > S_x and E_y = S_y
        ((5, 5), 2),  # E_x < S_x and E_y > S_y
        ((5, 10), 2),  # E_x = S_x and E_y > S_y
        ((15, 5), 3),  # E_x < S_x and E_y < S_y
        ((10, 5), 3),  # E_x < S_x and E_y = S_y
        ((15, 15), 4),  # E_x > S_x and E_y < S_y
        ((15, 10), 4),  # E_x = S_x and E_y < S_y
        ((10, 10), 0),
    ],
)
def test_goal_quadrant_cases(goal: tuple[int, int], quadrant: int) -> None:
    assert goal_quadrant(S, goal) == quadrant


def test_long_moves_only_towards_goal_quadrant() -> None:
    moves, mask = move_set((19, 0), (0, 19), extended=True, include_axes=True)
    assert len(moves) == 24 and mask[:8].all()
    offered = {m for m, ok in zip(moves[8:], mask[8:], strict=True) if ok}
    assert offered == {(-2, 0), (-2, 1), (-2, 2), (-1, 2), (0, 2)}
    _, half = move_set((19, 0), (0, 19), extended=True, include_axes=False)
    assert {m for m, ok in zip(moves[8:], half[8:], strict=True) if ok} == {
        (-2, 1), (-2, 2), (-1, 2), (0, 2)
    }
    assert move_in_quadrant((2, -2), 3) and not move_in_quadrant((2, -2), 1)
    lengths = sorted({round(x, 9) for x in _ants.move_lengths(_ants.move_table(moves)[1])})
    assert lengths == [round(x, 9) for x in (1, math.sqrt(2), 2, math.sqrt(5), 2 * math.sqrt(2))]


# --- reward-penalty deposit ----------------------------------------------------------------


def test_reward_penalty_cases_by_hand() -> None:
    lengths = np.array([10.0, 12.0, 14.0, 20.0, math.inf])
    # L_b = 10, L_w = 20, L_m = 14, L_c = 4, Q = 2
    d = _ants.reward_penalty_deposit(lengths, 2.0)
    assert d[0] == pytest.approx(2 / 10 * (20 + 10) / (3 * 14) * 4)
    assert d[1] == pytest.approx(2 / 12)
    assert d[2] == pytest.approx(2 / (0.5 * 14 * 4))  # L_k = L_m falls in L_m <= L_k < L_w
    assert d[3] == pytest.approx(2 / (20 * 4))
    assert d[4] == 0.0


def test_reward_penalty_ties_and_deadlocks() -> None:
    same = _ants.reward_penalty_deposit(np.array([5.0, 5.0, math.inf]), 1.0)
    assert same[0] == same[1] == pytest.approx(1 / 5 * 10 / 15 * 2)
    assert same[2] == 0.0
    assert not _ants.reward_penalty_deposit(np.array([math.inf, math.inf]), 1.0).any()


# --- node optimisation ---------------------------------------------------------------------


def test_optimise_straight_and_blocked() -> None:
    grid = GridMap(np.zeros((5, 5), dtype=bool))
    assert optimise_nodes(grid, [(0, 0), (0, 1), (0, 2), (1, 3), (2, 4)]) == ((0, 0), (2, 4))
    occ = np.zeros((3, 3), dtype=bool)
    occ[1, 1] = True
    corner = [(0, 0), (0, 1), (0, 2), (1, 2), (2, 2)]
    for method in ("greedy", "visibility"):
        assert optimise_nodes(GridMap(occ), corner, method=method) == ((0, 0), (0, 2), (2, 2))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), method=st.sampled_from(["greedy", "visibility"]))
def test_optimisation_shortens_and_stays_legal(seed: int, method: str) -> None:
    grid = random_map(15, 15, 0.25, seed, start=(14, 0), goal=(0, 14))
    raw = run_planner("aco", grid, (14, 0), (0, 14), params=SMALL_FOR["aco"], seed=seed).cells
    out = optimise_nodes(grid, raw, method=method)  # type: ignore[arg-type]
    assert out[0] == raw[0] and out[-1] == raw[-1]
    assert grid.path_free(out)
    assert path_length_cells(out) <= path_length_cells(raw) + 1e-9
    if method == "visibility":
        greedy = optimise_nodes(grid, raw)
        assert path_length_cells(out) <= path_length_cells(greedy) + 1e-9


# --- ablation switches ---------------------------------------------------------------------


def _steps(cells: tuple[tuple[int, int], ...]) -> set[int]:
    a = np.asarray(cells)
    return {int(max(abs(dr), abs(dc))) for dr, dc in a[1:] - a[:-1]}


def test_ablation_switches_change_behaviour() -> None:
    grid = _map1()
    base = run_planner("iaco", grid, (19, 0), (0, 19), params=SMALL, seed=5)
    assert 2 in _steps(base.raw_cells)
    unit = run_planner(
        "iaco", grid, (19, 0), (0, 19), params={**SMALL, "extended_moves": False}, seed=5
    )
    assert _steps(unit.raw_cells) == {1}
    raw = run_planner(
        "iaco", grid, (19, 0), (0, 19), params={**SMALL, "node_optimisation": False}, seed=5
    )
    assert raw.cells == raw.raw_cells == base.raw_cells
    assert base.length_m < raw.length_m
    for switch in ("distance_pheromone_init", "reward_penalty", "adaptive_heuristic"):
        off = run_planner("iaco", grid, (19, 0), (0, 19), params={**SMALL, switch: False}, seed=5)
        assert (off.raw_cells, off.convergence, off.extra["arrivals"]) != (
            base.raw_cells, base.convergence, base.extra["arrivals"]
        ), switch


def test_select_optimised_option() -> None:
    grid = _map1(3)
    p = {**SMALL, "select_optimised": True, "optimisation_method": "visibility",
         "exact_candidate": "none"}  # convergence records the ants alone
    r = run_planner("iaco", grid, (19, 0), (0, 19), params=p, seed=2)
    assert r.convergence[-1] == pytest.approx(r.length_m)
    assert grid.path_free(r.cells)


def test_params_are_frozen_and_registered() -> None:
    p = IacoParams()
    assert (p.iterations, p.ants, p.q, p.alpha, p.beta, p.rho) == (100, 50, 1.0, 0.9, 9.0, 0.3)
    with pytest.raises(ValueError):
        IacoParams(unknown=1)  # type: ignore[call-arg]
    assert aco.SPEC.stochastic and iaco.SPEC.stochastic and iaco_tac.SPEC.stochastic


def test_backtracking_ants_all_arrive_on_a_connected_map() -> None:
    grid = random_map(40, 40, 0.3, 4, start=(39, 0), goal=(0, 39))
    p = {**SMALL, "deadlock_backtrack": True}
    r = run_planner("iaco", grid, (39, 0), (0, 39), params=p, seed=1)
    assert r.extra["arrivals"] == SMALL["iterations"] * SMALL["ants"]
    assert grid.path_free(r.raw_cells) and grid.path_free(r.cells)
    assert len(set(r.raw_cells)) == len(r.raw_cells)
