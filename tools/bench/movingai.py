"""``antfield bench movingai SCEN``: planners on every problem of a MovingAI scenario file.

The ``.scen`` optimal lengths are octile lengths under the strict corner rule
(a diagonal needs both orthogonal cells free); A* and Dijkstra must match them to 1e-6.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from stack.errors import ConfigError, PlanningError
from stack.maps.movingai import check_problems, load_movingai_map, load_scen
from stack.nav.planners import get_planner, run_planner
from tools.bench import _report as report


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "movingai",
        help="run planners on every problem of a MovingAI .scen file",
        description="Run every problem of a MovingAI .scen file (bucket, map, width, height, "
        "start x, start y, goal x, goal y, optimal length) and print, per planner, the number "
        "solved, the mean and worst ratio to the file's optimal length, and the time.",
    )
    p.add_argument("scen", type=Path, help="the .scen file")
    p.add_argument("--map", type=Path, help="the .map file (default: the map the .scen names, "
                   "beside the .scen file)")
    p.add_argument("--planner", default="astar", help="planner name(s), comma-separated")
    p.add_argument("--seed", type=int, default=0, help="seed of stochastic planners")
    p.add_argument("--limit", type=int, help="only the first N problems")
    p.add_argument("--json", action="store_true", help="one JSON line per problem and planner")
    report.add_markdown_option(p, "movingai")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    problems = load_scen(args.scen)
    if not problems:
        raise ConfigError(f"{args.scen}: no problems in the file")
    map_path = args.map or args.scen.parent / Path(problems[0].map_name).name
    grid = load_movingai_map(map_path)
    check_problems(grid, problems, args.scen)
    if args.limit:
        problems = problems[: args.limit]
    names = [n.strip() for n in args.planner.split(",") if n.strip()]
    for n in names:
        get_planner(n)
    summary = []
    with tqdm(total=len(names) * len(problems), disable=args.json, file=sys.stderr,
              desc="movingai") as bar:
        for name in names:
            ratios, times, solved, failures = [], [], 0, 0
            for i, prob in enumerate(problems):
                t0 = time.perf_counter()
                try:
                    r = run_planner(name, grid, prob.start, prob.goal, seed=args.seed + i)
                    length: float | None = r.length_m
                except PlanningError:
                    length = None
                    failures += 1
                dt = time.perf_counter() - t0
                times.append(dt)
                bar.update()
                if length is not None:
                    solved += 1
                    if prob.optimal > 0:
                        ratios.append(length / prob.optimal)
                if args.json:
                    print(json.dumps({"index": i, "planner": name, "length_m": length,
                                      "optimal": prob.optimal, "elapsed_s": dt,
                                      "bucket": prob.bucket, "seed": args.seed + i}))
            summary.append((name, solved, ratios, times))
    title = f"{map_path.name}: {len(problems)} problems, {grid.cols}x{grid.rows}"
    table = report.Table(["planner", "solved", "mean ratio", "worst ratio", "median ms",
                          "total s"], [-18, 8, 11, 12, 10, 8])
    for name, solved, ratios, times in summary:
        mean = statistics.fmean(ratios) if ratios else float("nan")
        worst = max(ratios) if ratios else float("nan")
        table.add(name, f"{solved}/{len(problems)}", f"{mean:.6f}", f"{worst:.6f}",
                  f"{statistics.median(times) * 1e3:.2f}", f"{sum(times):.2f}")
    if not args.json:
        print(title)
        print(table.text())
    report.write(args, f"{title}; ratios to the `.scen` file's optimal lengths.\n\n"
                 + table.markdown(),
                 seeds=f"problem i (0..{len(problems) - 1}) uses seed {args.seed} + i "
                 "(only stochastic planners draw from it).")
    return 0
