"""``antfield bench planners``: planner speed, medians over repeated runs after a warm-up.

Each timing is printed beside its goal and beside Dijkstra on the same map, measured
in the same run, so a slower or faster machine moves both.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from functools import partial
from typing import Any

from stack.errors import PlanningError
from stack.maps.loader import load_map
from stack.nav.grid import Cell, GridMap
from stack.nav.mapgen import random_map
from stack.nav.planners import run_planner

CASES: list[tuple[str, str, str | tuple[int, float, int], float]] = [
    # (label, planner, scenario file or (size, density, map seed), goal in ms)
    ("iaco map1 20x20 25%", "iaco", "scenarios/maps/map1.yaml", 30.0),
    ("aco map1 20x20 25%", "aco", "scenarios/maps/map1.yaml", 30.0),
    ("iaco map2 30x30 30%", "iaco", "scenarios/maps/map2.yaml", 60.0),
    ("aco map2 30x30 30%", "aco", "scenarios/maps/map2.yaml", 60.0),
    ("iaco 256x256 20%", "iaco", (256, 0.20, 3), 2000.0),
    ("astar 512x512 20%", "astar", (512, 0.20, 4), 300.0),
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
        "opposite corners. The baseline column is Dijkstra on the same map in the same run.",
    )
    p.add_argument("--runs", type=int, default=10, help="timed runs per case (default 10)")
    p.add_argument("--only", help="substring of the case labels to run")
    p.add_argument("--json", action="store_true", help="one JSON line per case")
    p.set_defaults(func=run)


def _median_ms(fn: Any, runs: int) -> float:
    fn()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def run(args: argparse.Namespace) -> int:
    failed = 0
    if not args.json:
        print(f"{'case':<24} {'median ms':>10} {'goal ms':>8} {'/goal':>6} "
              f"{'dijkstra ms':>12} {'/dijkstra':>10}")
    for label, planner, source, goal_ms in CASES:
        if args.only and args.only not in label:
            continue
        grid, start, goal = _problem(source)
        try:
            ms = _median_ms(partial(run_planner, planner, grid, start, goal, seed=7), args.runs)
        except PlanningError as err:
            failed += 1
            print(f"{label:<24} FAILED: {err}")
            continue
        base = _median_ms(partial(run_planner, "dijkstra", grid, start, goal), args.runs)
        ok = ms <= goal_ms
        failed += not ok
        if args.json:
            print(json.dumps({"case": label, "planner": planner, "median_ms": ms,
                              "goal_ms": goal_ms, "dijkstra_ms": base, "map": grid.name,
                              "plan_seed": 7, "runs": args.runs, "met": ok}))
        else:
            print(f"{label:<24} {ms:>10.2f} {goal_ms:>8.0f} {ms / goal_ms:>6.2f} {base:>12.2f} "
                  f"{ms / base:>10.2f}  {'met' if ok else 'MISSED'}")
    return 1 if failed else 0
