"""``antfield bench traps``: every local planner in every trap, against the shortest path.

The traps are the scenario files of ``scenarios/traps/`` and Table 2's U
(``scenarios/u_trap.yaml``): U traps mirrored, turned, deeper and off their axis,
L-shaped pockets, a bottle, a wedge and a dead-end corridor, none with a global planner,
so each local planner's only sub-goal is the goal and it sees the trap only through the
LiDAR. Each controller of the registry drives each trap once (the runs are
deterministic: nothing moves, no LiDAR noise); the driven length is divided by the
any-angle shortest path on the same map (the ``visibility`` planner, the lower bound of
every length) and by the length of a baseline measured in the same run: IAPF with its
scan-memory escape off, which escapes by following the wall from the scan
(docs/method.md#escapes). Goal for ``iapf`` (issue 13 §2): every trap reached without a
collision, driven length at most 1.35 times the shortest path.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from robot_sim.run import SimRun, run_scenario
from stack.errors import ConfigError
from stack.maps.scenario import Scenario, load_scenario
from stack.nav.controllers import controllers, get_controller
from stack.nav.interfaces import PlanResult
from stack.nav.planners import run_planner
from tools.bench import _report as report

TRAPS = ("scenarios/traps", "scenarios/u_trap.yaml")
REFERENCE = "visibility"
GOAL_PLANNER = "iapf"
GOAL_RATIO = 1.35
BASELINE = "iapf-follow"
BASELINE_PARAMS: dict[str, Any] = {"subgoals": {"trap": {"enabled": False}}}
"""The baseline: IAPF with the scan-memory escape off (boundary following from the scan)."""


@dataclass(frozen=True)
class Trap:
    """One trap scenario and its any-angle shortest path."""

    path: Path
    scenario: Scenario
    shortest: PlanResult

    @property
    def label(self) -> str:
        return self.path.stem


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "traps",
        help="every local planner in every trap scenario, length against the any-angle "
        "shortest path",
        description="Drive every local planner (and the baseline, IAPF without its "
        "scan-memory escape) once through every trap scenario with no global planner and "
        "print per trap the outcome, collisions, driven length, the any-angle shortest path "
        "(visibility planner, same map), their ratio and the ratio to the baseline's "
        f"length. Exit status 1 when {GOAL_PLANNER} misses its goal (reached, no collision, "
        f"length <= {GOAL_RATIO} x shortest) on some trap.",
    )
    p.add_argument("scenarios", nargs="*", type=Path, metavar="SCENARIO",
                   help="trap scenario files or folders (default: scenarios/traps/ and "
                   "scenarios/u_trap.yaml)")
    p.add_argument("--local", default=None,
                   help="local planners, comma-separated (default every registered one: "
                   f"{', '.join(controllers())})")
    p.add_argument("--seed", type=int, default=None,
                   help="run seed (default each scenario's sim.seed)")
    p.add_argument("--json", action="store_true", help="one JSON line per run")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--plot", type=Path, metavar="PNG",
                   help=f"draw every trap's {GOAL_PLANNER} run on its map beside the shortest "
                   "path")
    report.add_markdown_option(p, "traps")
    p.set_defaults(func=run)


def trap_files(given: list[Path]) -> list[Path]:
    """The scenario files named, folders expanded to their ``*.yaml`` (sorted)."""
    out: list[Path] = []
    for entry in given or [report.ROOT / t for t in TRAPS]:
        if entry.is_dir():
            out += sorted(entry.glob("*.yaml"))
        elif entry.exists():
            out.append(entry)
        else:
            raise ConfigError(f"{entry}: no such scenario file or folder")
    if not out:
        raise ConfigError("no trap scenarios found")
    return out


def load_trap(path: Path) -> Trap:
    sc = load_scenario(path)
    return Trap(path, sc, run_planner(REFERENCE, sc.grid, sc.start, sc.goal))


def _shown(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(report.ROOT))
    except ValueError:
        return str(path)


def run(args: argparse.Namespace) -> int:
    names = [n.strip() for n in (args.local or ",".join(controllers())).split(",") if n.strip()]
    for n in names:
        get_controller(n)
    traps = [load_trap(f) for f in trap_files(args.scenarios)]
    cases = [*names, BASELINE]
    table = report.Table(
        ["trap", "planner", "outcome", "coll", "length m", "shortest m", "ratio",
         f"/ {BASELINE}", "goal"],
        [-22, -12, -13, 4, 8, 10, 6, 13, -6],
    )
    if not args.json:
        print(f"driven length / {REFERENCE} shortest path; baseline {BASELINE} = {GOAL_PLANNER} "
              "without the scan-memory escape")
        print(table.header(), flush=True)
    ratios: list[float] = []
    missed: list[str] = []
    pictures: list[tuple[Trap, SimRun]] = []
    with tqdm(total=len(traps) * len(cases), disable=args.quiet or args.json, file=sys.stderr,
              desc="traps") as bar:
        for trap in traps:
            runs: dict[str, SimRun] = {}
            for case in cases:
                bar.set_postfix_str(f"{trap.label} {case}", refresh=False)
                local = GOAL_PLANNER if case == BASELINE else case
                runs[case] = run_scenario(trap.scenario, local_planner=local, seed=args.seed,
                                          controller_params=BASELINE_PARAMS
                                          if case == BASELINE else None)
                bar.update()
            base = runs[BASELINE].result
            for case, sim in runs.items():
                r = sim.result
                ratio = r.path_length_m / trap.shortest.length_m
                vs = (f"{r.path_length_m / base.path_length_m:.3f}"
                      if r.reached and base.reached else "—")
                goal = ""
                if case == GOAL_PLANNER:
                    ok = r.reached and not r.collisions and ratio <= GOAL_RATIO
                    goal = "met" if ok else "MISSED"
                    ratios.append(ratio)
                    if not ok:
                        missed.append(trap.label)
                    pictures.append((trap, sim))
                line = table.add(trap.label, case, r.outcome, len(r.collisions),
                                 f"{r.path_length_m:.2f}", f"{trap.shortest.length_m:.2f}",
                                 f"{ratio:.3f}" if r.reached else "—", vs, goal)
                if args.json:
                    print(json.dumps({
                        "trap": _shown(trap.path), "planner": case, "seed": sim.seed,
                        "outcome": r.outcome, "reached": r.reached,
                        "collisions": len(r.collisions), "length_m": r.path_length_m,
                        "travel_time_s": r.travel_time_s, "min_clearance_m": r.min_clearance_m,
                        "shortest_m": trap.shortest.length_m, "ratio": ratio,
                        "baseline_ratio": (r.path_length_m / base.path_length_m
                                           if r.reached and base.reached else None),
                    }))
                else:
                    tqdm.write(line, file=sys.stdout)
    summary = (f"{GOAL_PLANNER}: goal met on {len(traps) - len(missed)} of {len(traps)} traps; "
               f"ratio mean {statistics.fmean(ratios):.3f}, worst {max(ratios):.3f}"
               + (f"; missed: {', '.join(missed)}" if missed else "")) if ratios else ""
    if summary and not args.json:
        print(summary)
    if args.plot:
        _plot(args.plot, pictures)
    body = (
        f"Every local planner once through every trap (no global planner: the goal is the "
        f"only sub-goal), and the baseline `{BASELINE}`: `{GOAL_PLANNER}` with the "
        f"scan-memory escape off (`subgoals.trap.enabled=false`, the wall-following escape "
        f"of docs/method.md#escapes). `ratio`: driven length / the `{REFERENCE}` planner's "
        f"any-angle shortest path on the same map; `/ {BASELINE}`: driven length / the "
        f"baseline's on the same trap (both reached). Goal for `{GOAL_PLANNER}`: reached, no "
        f"collision, ratio <= {GOAL_RATIO}. Traps: "
        + ", ".join(f"`{_shown(t.path)}`" for t in traps) + ".\n\n"
        + table.markdown() + (f"\n\n{summary}." if summary else "")
    )
    md_path: Path | None = getattr(args, "markdown", None)
    if args.plot and md_path is not None:
        picture = os.path.relpath(args.plot.resolve(), md_path.resolve().parent)
        body += f"\n\n![every trap's {GOAL_PLANNER} run beside the shortest path]({picture})"
    report.write(args, body, seeds=("each scenario's `sim.seed`" if args.seed is None
                                    else str(args.seed))
                 + " (the runs are deterministic: nothing moves, no LiDAR noise).")
    return 1 if missed else 0


def _plot(path: Path, pictures: list[tuple[Trap, SimRun]]) -> None:
    """Every trap: the map, the run and the any-angle shortest path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tools.sim_plot import draw_run

    cols = min(4, len(pictures))
    rows = -(-len(pictures) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 5.0 * rows), squeeze=False)
    for ax in axes.flat[len(pictures):]:
        ax.axis("off")
    for ax, (trap, sim) in zip(axes.flat, pictures, strict=False):
        r = sim.result
        draw_run(ax, sim, title=f"{trap.label}: {sim.label} {r.outcome}, "
                 f"{r.path_length_m:.2f} m ({r.path_length_m / trap.shortest.length_m:.2f}x)")
        xy = trap.shortest.path_m
        ax.plot(xy[:, 0], xy[:, 1], "--", color="#7f7f7f", linewidth=1.4, zorder=4,
                label=f"shortest {trap.shortest.length_m:.2f} m")
        ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    print(f"antfield bench traps: wrote {path}", file=sys.stderr)
