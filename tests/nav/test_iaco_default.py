"""IACO with the three decisions beyond the paper (the default ``iaco``, alias
``iaco_general``, docs/method.md#iaco-as-shipped): on small generated maps of every
family, with fixed seeds, it is never longer than A* and within the bench's bound of
centre_visibility; ``iaco_paper`` is it with the three decisions turned off."""

from __future__ import annotations

import math
import statistics

import pytest

from stack.nav.interfaces import path_length_cells
from stack.nav.mapgen import FAMILIES, family_map, family_problems, far_pairs
from stack.nav.planners import get_planner, run_planner
from stack.nav.planners.iaco import IacoGeneralParams, IacoPaperParams, IacoParams

WORST, MEAN = 1.03, 1.01
OFF = {"deadlock_backtrack": False, "optimisation_method": "greedy", "exact_candidate": "none"}


@pytest.mark.parametrize("family", FAMILIES)
def test_general_is_never_longer_than_astar_and_near_centre_visibility(family: str) -> None:
    ratios = []
    for i, (_, _, grid, start, goal) in enumerate(family_problems(family, 32, 4, 2, 11)):
        r = run_planner("iaco", grid, start, goal, seed=100 + i)
        a = run_planner("astar", grid, start, goal)
        cv = run_planner("centre_visibility", grid, start, goal)
        assert grid.path_free(list(r.cells), "strict")
        assert (r.cells[0], r.cells[-1]) == (start, goal)
        assert r.length_m <= a.length_m + 1e-9, (grid.name, start, goal)
        assert r.length_m >= cv.length_m - 1e-9
        ratios.append(r.length_m / cv.length_m)
        lengths = r.extra["candidate_lengths_m"]
        assert r.length_m == pytest.approx(min(lengths.values()), abs=1e-9)
        assert r.extra["final_source"] in ("ants", "astar32")
        assert r.raw_length_m is not None and lengths["ants"] <= r.raw_length_m + 1e-9
    assert max(ratios) <= WORST and statistics.fmean(ratios) <= MEAN


def test_iaco_is_the_general_variant_and_iaco_paper_has_the_three_decisions_off() -> None:
    assert {k: getattr(IacoPaperParams(), k) for k in OFF} == OFF
    for general in (IacoParams(), IacoGeneralParams()):
        assert general.deadlock_backtrack and general.exact_candidate == "astar32"
        assert general.optimisation_method == "corridor"
    same = set(IacoParams.model_fields) - set(OFF)
    assert all(getattr(IacoParams(), k) == getattr(IacoPaperParams(), k) for k in same)
    grid = family_map("random20", 24, 3)
    (start, goal), = far_pairs(grid, 1, 3)
    paper = run_planner("iaco_paper", grid, start, goal, seed=4)
    off = run_planner("iaco", grid, start, goal, params=OFF, seed=4)
    assert paper.planner == "iaco_paper" and off.planner == "iaco"
    assert paper.cells == off.cells and paper.convergence == off.convergence
    assert "final_source" not in paper.extra
    assert get_planner("iaco_paper").stochastic
    alias = run_planner("iaco_general", grid, start, goal, seed=4)
    assert alias.cells == run_planner("iaco", grid, start, goal, seed=4).cells


@pytest.mark.parametrize("exact", ["astar", "astar16", "astar32"])
def test_the_ants_win_ties_and_the_options_work_on_either_name(exact: str) -> None:
    grid = family_map("random10", 24, 2)
    (start, goal), = far_pairs(grid, 1, 2)
    r = run_planner("iaco_paper", grid, start, goal, seed=1,
                    params={"exact_candidate": exact, "optimisation_method": "corridor"})
    lengths = r.extra["candidate_lengths_m"]
    assert set(lengths) == {"ants", exact}
    if abs(lengths["ants"] - lengths[exact]) <= 1e-9:
        assert r.extra["final_source"] == "ants"
    a = run_planner("astar", grid, start, goal)
    assert r.length_m <= a.length_m + 1e-9
    assert r.length_m <= path_length_cells(r.raw_cells) * grid.cell_m + 1e-9


@pytest.mark.parametrize("family", ["random30", "rooms", "maze"])
@pytest.mark.parametrize("rule", ["strict", "no_squeeze", "cut_corners"])
def test_larger_neighbourhoods_are_exact_legal_and_never_longer_than_astar(
    family: str, rule: str
) -> None:
    from stack.nav.planners.astar import neighbourhood, neighbourhood_astar

    assert [len(neighbourhood(n)) for n in (8, 16, 32)] == [8, 16, 32]
    grid = family_map(family, 24, 7)
    for start, goal in far_pairs(grid, 2, 7):
        a = run_planner("astar", grid, start, goal, params={"corner_rule": rule})
        prev = math.inf
        for n in (8, 16, 32):
            r = neighbourhood_astar(grid, start, goal, moves=n, corner_rule=rule)
            assert grid.path_free(list(r.cells), rule)
            assert r.length_m <= prev + 1e-9
            prev = r.length_m
            if n == 8:
                assert r.length_m == pytest.approx(a.length_m, abs=1e-9)
        assert prev <= a.length_m + 1e-9


def test_large_maps_need_no_backtracking_option_any_more() -> None:
    grid = family_map("maze", 64, 0)
    (start, goal), = far_pairs(grid, 1, 0)
    r = run_planner("iaco_general", grid, start, goal, params={"iterations": 10, "ants": 10},
                    seed=0)
    a = run_planner("astar", grid, start, goal)
    assert r.length_m <= a.length_m + 1e-9 and r.extra["arrivals"] > 0
