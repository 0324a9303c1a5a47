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
from tools.bench import _report as report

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
    report.add_markdown_option(p, "planners")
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
    table = report.Table(["case", "median ms", "goal ms", "/goal", "dijkstra ms", "/dijkstra",
                          "result", "path found"], [-30, 10, 8, 6, 12, 10, -6, 10])
    if not args.json:
        print(table.header())
    map_seeds = []
    for label, planner, source, goal_ms, params in CASES:
        if args.only and args.only not in label:
            continue
        grid, start, goal = _problem(source)
        if not isinstance(source, str):
            map_seeds.append(f"{source[0]}x{source[0]} map seed {source[2]}")
        seeds = iter(range(7, 7 + args.runs + 1))

        def one(planner: str = planner, grid: GridMap = grid, start: Cell = start,
                goal: Cell = goal, params: dict[str, Any] = params,
                seeds: Iterator[int] = seeds) -> None:
            run_planner(planner, grid, start, goal, params=params, seed=next(seeds))

        try:
            ms, solved = _median_ms(one, args.runs)
        except PlanningError as err:
            failed += 1
            line = table.add(label, "—", f"{goal_ms:.0f}", "—", "—", "—", f"FAILED: {err}", "—")
            if not args.json:
                print(line)
            continue
        base, _ = _median_ms(partial(run_planner, "dijkstra", grid, start, goal), args.runs)
        ok = ms <= goal_ms
        failed += not ok
        line = table.add(label, f"{ms:.2f}", f"{goal_ms:.0f}", f"{ms / goal_ms:.2f}",
                         f"{base:.2f}", f"{ms / base:.2f}", "met" if ok else "MISSED",
                         f"{solved}/{args.runs}")
        if args.json:
            print(json.dumps({"case": label, "planner": planner, "params": params,
                              "median_ms": ms,
                              "goal_ms": goal_ms, "dijkstra_ms": base, "map": grid.name,
                              "plan_seeds": [7, 7 + args.runs], "runs": args.runs,
                              "solved": solved, "met": ok}))
        else:
            print(line)
    report.write(args, f"Median wall time of one full plan over {args.runs} runs after a "
                 "warm-up; the baseline is Dijkstra on the same map in the same run.\n\n"
                 + table.markdown(),
                 seeds=f"timed run i (1..{args.runs}) of each case uses plan seed 7 + i, the "
                 "warm-up seed 7 (A* and Dijkstra use none)"
                 + "".join(f"; {m}" for m in map_seeds) + ".")
    return 1 if failed else 0
