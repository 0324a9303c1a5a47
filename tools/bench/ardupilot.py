"""``antfield bench ardupilot``: the mission on real ArduPilot Rover (its SITL), seed by
seed, beside the one-process simulation of the same seed.

For every frame (``rover``: the stock Ackermann car of ``rover.parm``; ``rover-skid``:
``rover.parm`` + ``rover-skid.parm``, skid steering) and every seed:

1. the one-process run (:func:`robot_sim.run.run_scenario`) on the scenario's own
   kinematics: the baseline the goal compares the vehicle's driven length with;
2. the one-process run on ArduPilot's measured GUIDED response of the frame
   (``antfield sim --vehicle FRAME``, :mod:`tools.vehicles`): what the dynamics alone
   cost, without the link, the autopilot's protocol and the process graph;
3. the whole graph (``scenarios/launch/external_vehicle.yaml``: sensor simulator,
   planner, controller and the vehicle bridge) against a fresh SITL vehicle of the frame
   (:mod:`tools.bench._sitl`), the graph on the vehicle's clock (``vehicle_clock:=true``)
   so a SITL at ``--speedup N`` runs it N times faster than wall time, the same seed
   (obstacle timing, LiDAR noise, ant colony). ``--mission`` runs it in AUTO instead
   (``mission:=true``: the bridge uploads the path).

Each SITL vehicle is started for its run and stopped by PID afterwards, as is the
launcher's process group. The table gives outcome, driven length, mission time and
collisions of each run, and SITL's length over the one-process run's; the verdict line
per frame checks the goal (reached without collision on at least 9 of 10 seeds, length
within 10% of the one-process run).
"""

from __future__ import annotations

import argparse
import json
import math
import os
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
    Run,
    add_zenoh_config_argument,
    launched,
    one_process,
    ratio,
    zenoh_config_of,
)
from tools.bench._sitl import MODELS, SITL_ENV, Model, start_sitl

LAUNCH = "scenarios/launch/external_vehicle.yaml"
BOOT_S = 60.0
"""Vehicle seconds from SITL's boot to armed (its EKF uses GPS after about 41 s)."""
GOAL_REACHED = 9
GOAL_LENGTH = 0.10


def on_sitl(scenario: Path, seed: int, frame: Model, *, speedup: float, mission: bool,
            max_time_s: float, keep: Path | None, zenoh_config: Path | None = None) -> Run:
    """The run of ``seed`` through the graph against a fresh SITL vehicle of ``frame``."""
    wall_timeout = (BOOT_S + max_time_s) / speedup * 3.0 + 30.0
    with start_sitl(frame, speedup) as vehicle:
        return launched(LAUNCH, {
            "vehicle_url": vehicle.url, "vehicle_clock": "true", "seed": seed,
            "scenario": scenario, "mission": "true" if mission else "false",
        }, timeout_s=wall_timeout, keep=None if keep is None else keep / f"{frame}-{seed}",
            zenoh_config=zenoh_config)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "ardupilot",
        help="the mission on ArduPilot Rover SITL beside the one-process run, seed by seed",
        description="Runs the scenario's mission through the whole graph against a fresh "
        "ArduPilot Rover SITL vehicle per seed and frame (the stock Ackermann 'rover' and "
        "the skid-steered 'rover-skid'), and the same seeds in one process: on the "
        "scenario's kinematics (the baseline) and on ArduPilot's measured response. "
        f"Prints outcome, length, time and collisions per seed and a verdict per frame. "
        f"Needs ${SITL_ENV} (docs/mavlink.md#building-sitl).",
    )
    p.add_argument("--scenario", type=Path, default=Path("scenarios/dynamic.yaml"),
                   help="scenario to drive (default scenarios/dynamic.yaml)")
    p.add_argument("--seeds", type=at_least(1, int), default=10, metavar="N",
                   help="seeds per frame (default 10)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="first seed (default 0)")
    p.add_argument("--frame", choices=[*MODELS, "both"], default="both",
                   help="SITL frames to run (default both)")
    p.add_argument("--speedup", type=at_least(0.1, float), default=3.0,
                   help="SITL --speedup: the graph runs this much faster than wall time "
                   "(default 3; a loaded host delays scans and commands in vehicle time "
                   "by this factor)")
    p.add_argument("--mission", action="store_true",
                   help="AUTO: upload the path and let the vehicle fly it (mission:=true)")
    p.add_argument("--keep", type=Path, metavar="DIR",
                   help="keep each SITL run's recording, summary and picture in DIR/FRAME-SEED")
    p.add_argument("--json", type=Path, metavar="FILE", help="write every run's figures")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    add_zenoh_config_argument(p)
    report.add_markdown_option(p, "ardupilot")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    frames: tuple[Model, ...] = MODELS if args.frame == "both" else (args.frame,)
    seeds = list(range(args.seed, args.seed + args.seeds))
    scenario = args.scenario.resolve()
    try:
        spec = load_scenario(scenario).spec
        max_time_s = float(spec.sim.max_time_s) if spec is not None else 200.0
        zenoh_config = zenoh_config_of(args)
    except (AntfieldError, OSError) as err:
        print(f"antfield bench ardupilot: {err}", file=sys.stderr)
        return 2
    table = report.Table(
        ["frame", "seed", "one-process", "m", "s", "coll", "on its dynamics", "m",
         "SITL", "m", "s", "coll", "SITL / one-process"],
        [-10, 4, -12, 6, 6, 4, -15, 6, -13, 6, 6, 4, 18])
    log = None if args.quiet else sys.stderr
    results: dict[str, list[dict[str, Any]]] = {}
    verdicts: list[str] = []
    print(table.header())
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    for frame in frames:
        rows: list[dict[str, Any]] = []
        for k, seed in enumerate(seeds):
            if log is not None:
                print(f"  {frame} seed {seed} ({k + 1}/{len(seeds)}, "
                      f"{time.monotonic() - t0:.0f} s so far)", file=log)
            base = one_process(scenario, seed, "unicycle")
            model = one_process(scenario, seed, frame)
            try:
                sitl = on_sitl(scenario, seed, frame, speedup=args.speedup,
                               mission=args.mission, max_time_s=max_time_s, keep=args.keep,
                               zenoh_config=zenoh_config)
            except AntfieldError as err:
                print(f"antfield bench ardupilot: {err}", file=sys.stderr)
                return 1
            rows.append({"seed": seed, "one_process": asdict(base), "model": asdict(model),
                         "sitl": asdict(sitl)})
            print(table.add(frame, seed, *base.cells(), model.outcome, f"{model.length_m:.2f}",
                            *sitl.cells(), ratio(sitl, base)))
            if log is not None and not sitl.ok:
                print(f"    SITL: {sitl.message}", file=log)
        results[frame] = rows
        verdicts.append(verdict(frame, rows))
        print(verdicts[-1])
    load = f"{load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    print(f"host load average (1 min): {load}")
    if args.json:
        args.json.write_text(json.dumps({"seeds": seeds, "speedup": args.speedup,
                                         "load_average": [load0, os.getloadavg()[0]],
                                         "mission": args.mission, "runs": results},
                                        default=float, indent=1))
    body = "\n".join([
        f"Scenario `{args.scenario}`{' in AUTO (mission:=true)' if args.mission else ''}: "
        f"the whole graph against ArduPilot Rover SITL at speedup {args.speedup:g} (the "
        "graph on the vehicle's clock), beside the one-process run of the same seed on "
        "the scenario's kinematics and on ArduPilot's measured response of the frame "
        "(`antfield sim --vehicle FRAME`). Lengths in metres, times in mission seconds. "
        "At speedup N a host that delays a process by d delays it by N d of vehicle "
        f"time: the host's load average (1 min) was {load}.",
        "",
        table.markdown(),
        "",
        *[f"- {v}" for v in verdicts],
    ])
    report.write(args, body, seeds=f"{seeds[0]}..{seeds[-1]} (obstacle timing, LiDAR noise, "
                 "ant colony; SITL adds its own sensor noise)")
    return 0


def verdict(frame: str, rows: list[dict[str, Any]]) -> str:
    """The goal's check for one frame: reached without collision on 9 of 10 (scaled to
    the seeds run), and every such run's length within 10% of the one-process run's."""
    ok = [r for r in rows if r["sitl"]["outcome"] == "reached" and r["sitl"]["collisions"] == 0]
    coll = sum(1 for r in rows if r["sitl"]["collisions"] > 0)
    ratios = [r["sitl"]["length_m"] / r["one_process"]["length_m"] for r in ok
              if r["one_process"]["length_m"] > 0]
    worst = max((abs(x - 1.0) for x in ratios), default=math.nan)
    need = math.ceil(GOAL_REACHED / 10 * len(rows))
    met = len(ok) >= need and coll == 0 and worst <= GOAL_LENGTH
    mean = sum(ratios) / len(ratios) if ratios else math.nan
    return (f"{frame}: {len(ok)}/{len(rows)} reached without collision (goal >= {need}), "
            f"{coll} runs with collisions (goal 0), length over one-process mean "
            f"{mean:.3f}, worst {1 + worst if ratios else math.nan:.3f} (goal within "
            f"{GOAL_LENGTH:.0%}): {'meets the goal' if met else 'misses the goal'}")
