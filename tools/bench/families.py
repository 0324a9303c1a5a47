"""``antfield bench families``: planners on seeded map families they were not tuned on.

Families (:data:`stack.nav.mapgen.FAMILIES`): random obstacles at 10, 20, 30 and 40%,
rooms, mazes and warehouse aisles, each at 32x32 and 128x128. Per family and size,
``--maps`` seeded maps carry ``--pairs`` seeded start/goal pairs between them, far
apart and connected (:func:`stack.nav.mapgen.far_pairs`). Every length is divided by
the exact best path through cell centres (``centre_visibility``) on the same problem,
under the same corner rule for every planner. Goal for ``iaco`` (issue 13 §5): mean
at most 1.01, worst at most 1.03, solved everywhere, never longer than A*.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from stack.errors import ConfigError, PlanningError
from stack.nav.grid import CORNER_RULES, Cell, GridMap
from stack.nav.interfaces import PlanResult
from stack.nav.mapgen import FAMILIES, family_problems
from stack.nav.planners import get_planner, run_planner
from tools.bench import _report as report

REFERENCE = "centre_visibility"
PLANNERS = ("astar", "theta_star", "iaco", "iaco_paper")
GOAL_PLANNER = "iaco"
GOAL_MEAN = 1.01
GOAL_WORST = 1.03
TOL = 1e-9


@dataclass(frozen=True)
class Problem:
    """One start/goal pair on one generated map, with the seeds that made it."""

    family: str
    size: int
    index: int
    map_seed: int
    pair: int
    grid: GridMap
    start: Cell
    goal: Cell


def problems(family: str, size: int, pairs: int, maps: int, base_seed: int) -> list[Problem]:
    """``pairs`` problems over ``maps`` maps (:func:`stack.nav.mapgen.family_problems`:
    map j seeded ``base_seed + j``, or ``+ maps``, ``+ 2 maps``, ... when that map holds
    no far, connected pairs; its pairs drawn with the map's seed)."""
    return [Problem(family, size, i, seed, k, grid, s, g) for i, (seed, k, grid, s, g)
            in enumerate(family_problems(family, size, pairs, maps, base_seed))]


@dataclass
class Tally:
    """One planner's results over the problems of one family and size."""

    ratios: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    failures: int = 0
    longer_than_astar: int = 0
    from_ants: int = 0

    def mean_worst(self, n: int) -> str:
        if not self.ratios:
            return f"— (0/{n})"
        text = f"{statistics.fmean(self.ratios):.4f} / {max(self.ratios):.4f}"
        return text if len(self.ratios) == n else f"{text} ({len(self.ratios)}/{n})"


def _plan(name: str, p: Problem, params: dict[str, Any], seed: int) -> PlanResult | None:
    try:
        return run_planner(name, p.grid, p.start, p.goal, params=params, seed=seed)
    except PlanningError:
        return None


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "families",
        help="planners on seeded map families (random, rooms, mazes, warehouses) against "
        "the exact centre-visibility length",
        description="Generate seeded maps of every family at every size, draw far, connected "
        "start/goal pairs on them, run every planner and print per family and size the mean "
        "and worst ratio of each planner's length to centre_visibility (the exact best path "
        "through cell centres) under one corner rule, and how often each is longer than A*. "
        f"Exit status 1 when {GOAL_PLANNER} misses its goal (mean <= {GOAL_MEAN}, worst <= "
        f"{GOAL_WORST}, never longer than A*, every problem solved) on some family.",
    )
    p.add_argument("--families", default=",".join(FAMILIES),
                   help=f"comma-separated (default all: {', '.join(FAMILIES)})")
    p.add_argument("--sizes", default="32,128", help="map sizes, comma-separated (default 32,128)")
    p.add_argument("--pairs", type=int, default=20, help="start/goal pairs per family and size "
                   "(default 20)")
    p.add_argument("--maps", type=int, default=4, help="maps the pairs are spread over "
                   "(default 4)")
    p.add_argument("--planners", default=",".join(PLANNERS),
                   help=f"comma-separated (default {','.join(PLANNERS)})")
    p.add_argument("--corner-rule", default="strict", choices=CORNER_RULES,
                   help="for every planner and the reference (default strict)")
    p.add_argument("--seed", type=int, default=0, help="first map seed; problem i of a family "
                   "plans with seed SEED + i (default 0)")
    p.add_argument("--json", action="store_true", help="one JSON line per problem and planner")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--plot", type=Path, metavar="PNG", help="draw problem 0 of every family at "
                   "the first size with every planner's path and the reference")
    report.add_markdown_option(p, "families")
    p.set_defaults(func=run)


def _list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def run(args: argparse.Namespace) -> int:
    families = _list(args.families)
    for f in families:
        if f not in FAMILIES:
            raise ConfigError(f"unknown family {f!r}; use one of {', '.join(FAMILIES)}")
    try:
        sizes = [int(s) for s in _list(args.sizes)]
    except ValueError:
        raise ConfigError(f"--sizes: integers, comma-separated, got {args.sizes!r}") from None
    if args.pairs < 1 or args.maps < 1 or any(s < 8 for s in sizes):
        raise ConfigError("--pairs and --maps must be at least 1, every size at least 8")
    names = _list(args.planners)
    for n in names:
        get_planner(n)
    rule = args.corner_rule
    params = {"corner_rule": rule}
    stochastic = {n for n in names if get_planner(n).stochastic}

    headers = ["family", "size", "pairs"]
    widths = [-10, 5, 6]
    for n in names:
        headers.append(f"{n} mean / worst")
        widths.append(max(len(headers[-1]), 16))
        if n != "astar" and "astar" in names:
            headers.append(f"{n} >A*")
            widths.append(len(headers[-1]))
        if n in stochastic:
            headers.append(f"{n} ms")
            widths.append(len(headers[-1]))
    track_goal = GOAL_PLANNER in names and "astar" in names
    if track_goal:
        headers += [f"{GOAL_PLANNER} from ants", "goal"]
        widths += [len(headers[-2]), -6]
    table = report.Table(headers, widths)
    if not args.json:
        print(f"lengths / {REFERENCE}, corner rule {rule}")
        print(table.header(), flush=True)

    missed = 0
    seeds_text: list[str] = []
    panels: list[tuple[str, Problem, dict[str, PlanResult]]] = []
    todo = [(f, s) for s in sizes for f in families]
    with tqdm(total=len(todo) * args.pairs, disable=args.quiet or args.json, file=sys.stderr,
              desc="families") as bar:
        for family, size in todo:
            probs = problems(family, size, args.pairs, args.maps, args.seed)
            used = sorted({p.map_seed for p in probs})
            if used != list(range(args.seed, args.seed + len(used))):
                seeds_text.append(f"{family} {size}x{size} used map seeds "
                                  + ", ".join(map(str, used)))
            tally = {n: Tally() for n in names}
            for prob in probs:
                bar.set_postfix_str(f"{family} {size} #{prob.index}", refresh=False)
                plan_seed = args.seed + prob.index
                ref = run_planner(REFERENCE, prob.grid, prob.start, prob.goal, params=params)
                results = {n: _plan(n, prob, params, plan_seed) for n in names}
                if args.plot and prob.index == 0 and size == sizes[0]:
                    shown = {n: r for n, r in results.items() if r is not None}
                    panels.append((f"{family} {size}x{size}, map seed {prob.map_seed}", prob,
                                   {**shown, REFERENCE: ref}))
                a = results.get("astar")
                for n, r in results.items():
                    c = tally[n]
                    if r is None:
                        c.failures += 1
                    else:
                        c.ratios.append(r.length_m / ref.length_m)
                        c.times.append(r.elapsed_s)
                        if a is not None and r.length_m > a.length_m + TOL:
                            c.longer_than_astar += 1
                        if r.extra.get("final_source", "ants") == "ants":
                            c.from_ants += 1
                    if args.json:
                        print(json.dumps({
                            "family": family, "size": size, "index": prob.index,
                            "map": prob.grid.name, "map_seed": prob.map_seed,
                            "pair_seed": [prob.map_seed, prob.pair],
                            "start": [prob.start[1], prob.start[0]],
                            "goal": [prob.goal[1], prob.goal[0]], "planner": n,
                            "plan_seed": plan_seed if n in stochastic else None,
                            "corner_rule": rule,
                            "length_m": None if r is None else r.length_m,
                            "reference_m": ref.length_m,
                            "ratio": None if r is None else r.length_m / ref.length_m,
                            "elapsed_s": None if r is None else r.elapsed_s,
                            "final_source": None if r is None else r.extra.get("final_source"),
                        }))
                bar.update()
            n_p = len(probs)
            row: list[str] = [family, str(size), str(n_p)]
            for n in names:
                c = tally[n]
                row.append(c.mean_worst(n_p))
                if n != "astar" and "astar" in names:
                    row.append(f"{c.longer_than_astar}/{n_p}")
                if n in stochastic:
                    row.append(f"{statistics.median(c.times) * 1e3:.0f}" if c.times else "—")
            if track_goal:
                g = tally[GOAL_PLANNER]
                ok = (not g.failures and statistics.fmean(g.ratios) <= GOAL_MEAN + TOL
                      and max(g.ratios) <= GOAL_WORST + TOL and g.longer_than_astar == 0)
                missed += not ok
                row += [f"{g.from_ants}/{n_p}", "met" if ok else "MISSED"]
            line = table.add(*row)
            if not args.json:
                tqdm.write(line, file=sys.stdout)
    if args.plot:
        _plot(args.plot, panels)
    sizes_txt = ", ".join(f"{s}x{s}" for s in sizes)
    body = (
        f"Seeded map families at {sizes_txt}, {args.pairs} start/goal pairs per family and "
        f"size over {args.maps} maps; start and goal connected and at least half the map "
        f"diagonal apart. Each cell is the mean / worst ratio of the planner's length to "
        f"`{REFERENCE}` (the exact shortest path through free cell centres), corner rule "
        f"`{rule}` for every planner. `>A*`: problems where the planner's path is longer "
        f"than A*'s. `{GOAL_PLANNER} from ants`: problems where the reported path is the "
        f"ants' own, not the competing exact search's (docs/method.md#iaco-as-shipped). Goal "
        f"for `{GOAL_PLANNER}`: mean <= {GOAL_MEAN}, worst <= {GOAL_WORST}, never longer "
        f"than A*, every problem solved. Times are medians of one plan in ms.\n\n"
        + table.markdown()
    )
    report.write(args, body, seeds=(
        f"map j (0..{args.maps - 1}) of every family and size is generated with seed "
        f"{args.seed} + j (the next of {args.seed} + j + t {args.maps} when that map holds "
        f"no far, connected pairs) and carries pairs drawn by `far_pairs(grid, n, seed)` with "
        f"the map's seed; problem i (0..{args.pairs - 1}) of a family plans with seed "
        f"{args.seed} + i (only the ant planners draw from it). Generators: "
        f"`stack.nav.mapgen.family_problems`."
        + ("" if not seeds_text else " Replaced maps: " + "; ".join(seeds_text) + ".")
    ))
    return 1 if missed else 0


EXTRA_COLOURS = {"iaco_paper": "#ff7f0e"}


def _plot(path: Path, panels: list[tuple[str, Problem, dict[str, PlanResult]]]) -> None:
    """Problem 0 of each family: the map, every planner's path and the reference."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.plotting import PLANNER_COLOURS, draw_endpoints, draw_grid, draw_path

    cols = min(4, len(panels))
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 5.4 * rows), squeeze=False)
    for ax in axes.flat[len(panels):]:
        ax.axis("off")
    for ax, (title, prob, results) in zip(axes.flat, panels, strict=False):
        draw_grid(ax, prob.grid)
        for name, r in results.items():
            colour = PLANNER_COLOURS.get(name) or EXTRA_COLOURS.get(name)
            draw_path(ax, r, name, color=colour, alpha=0.6 if name == REFERENCE else 0.9)
        draw_endpoints(ax, prob.grid, prob.start, prob.goal)
        ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    print(f"antfield bench families: wrote {path}", file=sys.stderr)

