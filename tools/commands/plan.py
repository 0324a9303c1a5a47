"""``antfield plan MAP``: one global plan on a map file, as text, JSON or a picture."""

from __future__ import annotations

import argparse
import contextlib
from typing import Any

import numpy as np

from stack.errors import ConfigError, PlanningError
from stack.maps.loader import load_map
from stack.nav.grid import GridMap
from stack.nav.planners import get_planner, planners, run_planner
from tools.argtypes import non_negative_int
from tools.common import cell_text, parse_cell, parse_sets, plan_json, print_json


def register(sub: Any) -> None:
    names = ", ".join(sorted(planners()))
    p: argparse.ArgumentParser = sub.add_parser(
        "plan",
        help="plan one global path on a map",
        description="Plan a global path on MAP (MovingAI .map, ROS map.yaml or antfield "
        "scenario .yaml). Cells are COL,ROW with row 0 at the top, as in MovingAI files and "
        "images; scenario files carry their own start and goal.",
        epilog=f"planners: {names}. Example: antfield plan scenarios/maps/map1.yaml "
        "--planner iaco --seed 1 --plot map1.png",
    )
    p.add_argument("map", help="map file (.map, map.yaml, scenario .yaml)")
    p.add_argument("--planner", default="iaco", help="planner name (default: iaco)")
    p.add_argument("--start", help="start cell COL,ROW (default: the scenario's)")
    p.add_argument("--goal", help="goal cell COL,ROW (default: the scenario's)")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of a stochastic planner (default 0)")
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="planner parameter, repeatable"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", help="draw map, path, start and goal to PNG")
    p.set_defaults(func=run)


def warm_up(name: str, params: dict[str, Any]) -> None:
    """Plan once on a tiny empty map, so the reported time excludes loading the compiled
    kernels (what a long-running planner node pays once at start-up). A failure here
    (parameters that cannot plan on three cells, such as a tiny ``max_ant_steps``) is
    not the user's run failing: the run itself follows with the same parameters and
    reports its own error."""
    tiny = GridMap(np.zeros((3, 3), dtype=bool), name="warm-up")
    with contextlib.suppress(PlanningError):
        run_planner(name, tiny, (2, 0), (0, 2), params=params, seed=0)


def run(args: argparse.Namespace) -> int:
    loaded = load_map(args.map)
    start = parse_cell(args.start, "start") if args.start else loaded.start
    goal = parse_cell(args.goal, "goal") if args.goal else loaded.goal
    if start is None or goal is None:
        raise ConfigError(f"{args.map}: the map has no start/goal; give --start and --goal COL,ROW")
    spec = get_planner(args.planner)
    params = parse_sets(args.set)
    warm_up(args.planner, params)
    result = run_planner(
        args.planner,
        loaded.grid,
        start,
        goal,
        params=params,
        seed=args.seed if spec.stochastic else None,
    )
    if args.plot:
        from tools.plotting import save_plan_png

        save_plan_png(args.plot, loaded.grid, [result], start, goal, title=loaded.grid.name)
    if args.json:
        print_json(plan_json(result, str(args.map), start, goal))
    else:
        seed = f" seed {result.seed}" if result.seed is not None else ""
        iters = f", converged at iteration {result.iterations}" if result.iterations else ""
        print(
            f"{result.planner}{seed}: {cell_text(start)} -> {cell_text(goal)} on "
            f"{loaded.grid.name}: {result.length_m:.3f} m, {result.turning_points} turning "
            f"points, {len(result.cells)} nodes{iters}, {result.elapsed_s * 1e3:.1f} ms "
            f"({result.corner_rule} corner rule)"
        )
        if args.plot:
            print(f"wrote {args.plot}")
    return 0
