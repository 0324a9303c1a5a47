"""``antfield bench graph``: the same seed in one process, through the process graph and
through MAVLink, side by side.

For every seed of the scenario:

1. the one-process run (:func:`robot_sim.run.run_scenario`), the baseline;
2. ``scenarios/launch/demo.yaml``: sensor simulator, direct-mode rover, planner and
   controller, each its own process on Zenoh, on the simulation clock at ``--speed``;
3. ``scenarios/launch/demo_mavlink.yaml``: the same with the simulated ArduPilot-style
   rover behind the vehicle bridge, driven by MAVLink setpoints.

All three run the scenario's own controller parameters: the MAVLink graph is given
``scenarios/params/none.yaml`` (no parameter file of its own), so any difference is the
graph's (timing, the link, the vehicle's conventions), never a retuned controller. Each
graph is launched in its own process group, bounded in wall time, and stopped by PID.
The table gives outcome, length and time of each run and the graphs' ratios to the
one-process run; the verdict checks the goal: the same outcome on every seed, length
and time within 5% of the one-process run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from stack.errors import AntfieldError
from stack.maps.scenario import load_scenario
from tools.argtypes import at_least, non_negative_int
from tools.bench import _report as report
from tools.bench._graphrun import (
    add_zenoh_config_argument,
    launched,
    one_process,
    ratio,
    zenoh_config_of,
)

GRAPHS: dict[str, tuple[str, dict[str, object]]] = {
    "graph": ("scenarios/launch/demo.yaml", {}),
    "mavlink": ("scenarios/launch/demo_mavlink.yaml",
                {"controller_params": "scenarios/params/none.yaml"}),
}
GOAL_RATIO = 0.05


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "graph",
        help="one seed in one process, through the process graph and through MAVLink",
        description="Runs each seed of the scenario in one process, through demo.yaml "
        "(the process graph on Zenoh) and through demo_mavlink.yaml (the simulated "
        "ArduPilot-style rover behind the vehicle bridge), all with the scenario's own "
        "controller parameters, and prints outcome, length and time side by side with the "
        "graphs' ratios to the one-process run and a verdict (same outcome on every seed, "
        "length and time within 5%).",
    )
    p.add_argument("--scenario", type=Path, default=Path("scenarios/dynamic.yaml"),
                   help="scenario to drive (default scenarios/dynamic.yaml)")
    p.add_argument("--seeds", type=at_least(1, int), default=10, metavar="N",
                   help="seeds (default 10)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="first seed (default 0)")
    p.add_argument("--speed", type=at_least(0.1, float), default=4.0,
                   help="real-time factor of the graphs' clock (default 4, the demo's)")
    p.add_argument("--only", choices=list(GRAPHS), action="append",
                   help="only this graph (repeatable; default both)")
    p.add_argument("--keep", type=Path, metavar="DIR",
                   help="keep each graph run's recording, summary and picture in DIR/GRAPH-SEED")
    p.add_argument("--json", type=Path, metavar="FILE", help="write every run's figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_zenoh_config_argument(p)
    report.add_markdown_option(p, "graph")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    seeds = list(range(args.seed, args.seed + args.seeds))
    graphs = args.only or list(GRAPHS)
    scenario = args.scenario.resolve()
    try:
        spec = load_scenario(scenario).spec
        max_time_s = float(spec.sim.max_time_s) if spec is not None else 200.0
        zenoh_config = zenoh_config_of(args)
    except (AntfieldError, OSError) as err:
        print(f"antfield bench graph: {err}", file=sys.stderr)
        return 2
    timeout_s = max_time_s / args.speed * 3.0 + 60.0
    headers = ["seed", "one-process", "m", "s"]
    widths = [4, -12, 6, 6]
    for g in graphs:
        headers += [g, "m", "s", "m ratio", "s ratio"]
        widths += [-12, 6, 6, 7, 7]
    table = report.Table(headers, widths)
    log = None if args.quiet else sys.stderr
    rows: list[dict[str, Any]] = []
    print(table.header())
    t0 = time.monotonic()
    for k, seed in enumerate(seeds):
        if log is not None:
            print(f"  seed {seed} ({k + 1}/{len(seeds)}, {time.monotonic() - t0:.0f} s so far)",
                  file=log)
        base = one_process(scenario, seed)
        row: dict[str, Any] = {"seed": seed, "one_process": asdict(base)}
        cells: list[object] = [seed, base.outcome, f"{base.length_m:.2f}", f"{base.time_s:.1f}"]
        for g in graphs:
            launch, extra = GRAPHS[g]
            r = launched(launch, {"seed": seed, "scenario": scenario, "speed": args.speed,
                                  **extra},
                         timeout_s=timeout_s, zenoh_config=zenoh_config,
                         keep=None if args.keep is None else args.keep / f"{g}-{seed}")
            row[g] = asdict(r)
            cells += [r.outcome, f"{r.length_m:.2f}", f"{r.time_s:.1f}", ratio(r, base),
                      ratio(r, base, "time_s")]
            if log is not None and r.outcome != base.outcome:
                print(f"    {g}: {r.message}", file=log)
        rows.append(row)
        print(table.add(*cells))
    verdicts = [verdict(g, rows) for g in graphs]
    for v in verdicts:
        print(v)
    if args.json:
        args.json.write_text(json.dumps({"seeds": seeds, "speed": args.speed, "runs": rows},
                                        default=float, indent=1))
    body = "\n".join([
        f"Scenario `{args.scenario}`, each seed in one process, through `demo.yaml` (graph) "
        f"and through `demo_mavlink.yaml` (MAVLink, with `controller_params:="
        f"scenarios/params/none.yaml`: the scenario's own controller parameters in all "
        f"three), the graphs at speed {args.speed:g}. Lengths in metres, times in mission "
        "seconds; ratios over the one-process run.",
        "",
        table.markdown(),
        "",
        *[f"- {v}" for v in verdicts],
    ])
    report.write(args, body, seeds=f"{seeds[0]}..{seeds[-1]} (planner, obstacle timing, "
                 "LiDAR noise)")
    return 0


def verdict(graph: str, rows: list[dict[str, Any]]) -> str:
    """The goal's check for one graph: the one-process run's outcome on every seed, and
    length and time within 5% of it on every seed both reached."""
    same = sum(1 for r in rows if r[graph]["outcome"] == r["one_process"]["outcome"])
    worst = {"length_m": 0.0, "time_s": 0.0}
    for r in rows:
        a, b = r[graph], r["one_process"]
        if a["outcome"] == b["outcome"] == "reached":
            for key in worst:
                if b[key] > 0 and math.isfinite(a[key]):
                    worst[key] = max(worst[key], abs(a[key] / b[key] - 1.0))
    met = same == len(rows) and max(worst.values()) <= GOAL_RATIO
    return (f"{graph}: same outcome on {same}/{len(rows)} seeds, worst length "
            f"{worst['length_m']:.1%} and time {worst['time_s']:.1%} off the one-process "
            f"run (goal: every seed, within {GOAL_RATIO:.0%}): "
            f"{'meets the goal' if met else 'misses the goal'}")

