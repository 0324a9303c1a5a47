"""``antfield bench planners``: planner speed, medians over repeated runs after a warm-up.

Each timing is printed beside its goal and beside Dijkstra on the same map, measured
in the same run, so a slower or faster machine moves both.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import time
from collections.abc import Iterator
from functools import partial
from typing import Any

from stack.errors import NoPathFound, PlanningError
from stack.maps.loader import load_map
from stack.nav.grid import Cell, GridMap
from stack.nav.mapgen import random_map
from stack.nav.planners import run_planner

CASES: list[tuple[str, str, str | tuple[int, float, int], float, dict[str, Any]]] = [
    # (label, planner, scenario file or (size, density, map seed), goal in ms, parameters)
    ("iaco map1 20x20 25%", "iaco", "scenarios/maps/map1.yaml", 30.0, {}),
    ("aco map1 20x20 25%", "aco", "scenarios/maps/map1.yaml", 30.0, {}),
    ("iaco map2 30x30 30%", "iaco", "scenarios/maps/map2.yaml", 60.0, {}),
    ("aco map2 30x30 30%", "aco", "scenarios/maps/map2.yaml", 60.0, {}),
    ("aco goal-heuristic map2", "aco", "scenarios/maps/map2.yaml", 60.0,
     {"heuristic": "goal_distance"}),
    # The deadlock rule of docs/method.md#deadlock (a stuck ant stops) leaves no ant at the
    # goal of a 256x256 map; the planner's backtracking option is the large-map setting.
    ("iaco 256x256 20% backtrack", "iaco", (256, 0.20, 3), 2000.0,
     {"deadlock_backtrack": True}),
    ("astar 512x512 20%", "astar", (512, 0.20, 4), 300.0, {}),
]


def _problem(source: str | tuple[int, float, int]) -> tuple[GridMap, Cell, Cell]:
    if isinstance(source, str):
        loaded = load_map(source)
        assert loaded.start is not None and loaded.goal is not None
        return loaded.grid, loaded.start, loaded.goal
    size, density, seed = source
    start, goal = (size - 1, 0), (0, size - 1)
    return random_map(size, size, density, seed, start, goal), start, goal


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "planners",
        help="time the planners against their speed goals",
        description="Median wall time of one full plan (K=100, M=50 for the ant planners), after "
        "a warm-up run that compiles the kernels; maps are seeded random maps, start and goal at "
        "opposite corners. The baseline column is Dijkstra on the same map in the same run. "
        "Run i uses seed 7 + i; the warm-up uses seed 7.",
    )
    p.add_argument("--runs", type=int, default=10, help="timed runs per case (default 10)")
    p.add_argument("--only", help="substring of the case labels to run")
    p.add_argument("--json", action="store_true", help="one JSON line per case")
    p.set_defaults(func=run)


def _median_ms(fn: Any, runs: int) -> tuple[float, int]:
    """Median wall time of ``runs`` calls after one warm-up, and how many found a path.

    A run that ends in NoPathFound did its full K x M ant walks, so it is timed too."""
    with contextlib.suppress(NoPathFound):
        fn()
    times, solved = [], 0
    for _ in range(runs):
        t0 = time.perf_counter()
        try:
            fn()
            solved += 1
        except NoPathFound:
            pass
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3, solved


def run(args: argparse.Namespace) -> int:
    failed = 0
    if not args.json:
        print(f"{'case':<30} {'median ms':>10} {'goal ms':>8} {'/goal':>6} "
              f"{'dijkstra ms':>12} {'/dijkstra':>10}")
    for label, planner, source, goal_ms, params in CASES:
        if args.only and args.only not in label:
            continue
        grid, start, goal = _problem(source)
        seeds = iter(range(7, 7 + args.runs + 1))

        def one(planner: str = planner, grid: GridMap = grid, start: Cell = start,
                goal: Cell = goal, params: dict[str, Any] = params,
                seeds: Iterator[int] = seeds) -> None:
            run_planner(planner, grid, start, goal, params=params, seed=next(seeds))

        try:
            ms, solved = _median_ms(one, args.runs)
        except PlanningError as err:
            failed += 1
            print(f"{label:<30} FAILED: {err}")
            continue
        base, _ = _median_ms(partial(run_planner, "dijkstra", grid, start, goal), args.runs)
        ok = ms <= goal_ms
        failed += not ok
        if args.json:
            print(json.dumps({"case": label, "planner": planner, "params": params,
                              "median_ms": ms,
                              "goal_ms": goal_ms, "dijkstra_ms": base, "map": grid.name,
                              "plan_seeds": [7, 7 + args.runs], "runs": args.runs,
                              "solved": solved, "met": ok}))
        else:
            print(f"{label:<30} {ms:>10.2f} {goal_ms:>8.0f} {ms / goal_ms:>6.2f} {base:>12.2f} "
                  f"{ms / base:>10.2f}  {'met' if ok else 'MISSED'}"
                  + (f"  (path found in {solved}/{args.runs})" if solved < args.runs else ""))
    return 1 if failed else 0
