"""``antfield sim SCENARIO``: plan globally, drive with a local planner, print the outcome.

A thin shell over :func:`robot_sim.run.run_scenario` (see there for the three steps
and the seed): parse the flags, run, print one line or one JSON object, draw on
request.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
from typing import Any

from robot_sim.run import SimRun, run_scenario
from stack.errors import ConfigError
from stack.maps.scenario import load_scenario
from stack.nav.controllers import controllers
from stack.nav.planners import planners
from tools.argtypes import at_least, non_negative_int
from tools.common import parse_sets, print_json
from tools.vehicles import VEHICLES, vehicle_model


def summary_line(run: SimRun) -> str:
    """One human line: who, what happened, the numbers."""
    r = run.result
    head = f"{run.scenario.name}: {run.label} (seed {run.seed}): {r.outcome}"
    if run.plan is not None:
        head += f"; global {run.plan.length_m:.2f} m in {run.plan.elapsed_s * 1e3:.0f} ms"
    rtf = r.travel_time_s / r.elapsed_s if r.elapsed_s > 0 else math.inf
    text = (
        f"{head}; drove {r.path_length_m:.2f} m in {r.travel_time_s:.1f} s, min clearance "
        f"{r.min_clearance_m:.3f} m, {len(r.collisions)} collisions, {r.steps} steps, "
        f"{r.elapsed_s:.2f} s wall ({rtf:.0f}x real time), {run.loops} loops"
    )
    if not r.reached:
        text += f"; {r.message or r.outcome}"
    return text


def write_trajectory_csv(path: Path, run: SimRun) -> None:
    """The run's trajectory, one row per step: ``t,x,y,yaw,v,w``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["t", "x", "y", "yaw", "v", "w"])
        for row in run.result.trajectory:
            out.writerow([f"{row[0]:.3f}", *(f"{v:.6f}" for v in row[1:])])


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "sim",
        help="simulate one scenario: global plan, local planner, rover, LiDAR",
        description="Plan globally on the scenario's static map, then drive the simulated "
        "rover with the local planner at a fixed step, sensing moving and added obstacles "
        "with the LiDAR only. Prints a summary, or one JSON object with --json.",
        epilog=f"global planners: none, {', '.join(sorted(planners()))}; local planners: "
        f"{', '.join(sorted(controllers()))}. Example: antfield sim scenarios/static_1.yaml "
        "--global iaco --local iapf --seed 3 --plot run.png",
    )
    p.add_argument("scenario", type=Path, help="scenario .yaml (e.g. scenarios/u_trap.yaml)")
    p.add_argument("--global", dest="global_planner", metavar="NAME",
                   help="global planner, or none (default: the scenario's planner)")
    p.add_argument("--local", dest="local_planner", metavar="NAME",
                   help="local planner (default: the scenario's controller)")
    p.add_argument("--seed", type=non_negative_int,
                   help="seed of planner, LiDAR and obstacle timing")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="controller parameter, repeatable (e.g. --set goal_distance_exponent=1)")
    p.add_argument("--vehicle", choices=VEHICLES, default="unicycle",
                   help="what the rover moves like: unicycle (the scenario's kinematics, "
                   "default), or ArduPilot Rover's measured GUIDED response on its SITL "
                   "models rover (a car) and rover-skid (skid steering), with the "
                   "controller told the vehicle's limits as the bridge tells it")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", type=Path, help="draw the run to PNG")
    p.add_argument("--trajectory", metavar="CSV", type=Path,
                   help="write the driven trajectory as CSV with the header t,x,y,yaw,v,w "
                   "(s, m, m, rad, m/s, rad/s; one row per step)")
    p.add_argument("--gif", metavar="GIF", type=Path, help="animate the run to GIF")
    p.add_argument("--gif-frames", type=at_least(2, int), default=100, metavar="N",
                   help="at most N GIF frames, every k-th step (default 100)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    local = args.local_planner or (scenario.spec.controller.name if scenario.spec else "iapf")
    vehicle, limits = vehicle_model(args.vehicle, local)
    result = run_scenario(
        scenario,
        global_planner=args.global_planner,
        local_planner=args.local_planner,
        seed=args.seed,
        controller_params={**limits, **parse_sets(args.set)},
        vehicle=vehicle,
    )
    written = []
    if args.trajectory:
        write_trajectory_csv(args.trajectory, result)
        written.append(args.trajectory)
    if args.plot or args.gif:
        from tools.sim_plot import save_run_gif, save_run_png

        if args.plot:
            save_run_png(args.plot, result)
            written.append(args.plot)
        if args.gif:
            save_run_gif(args.gif, result, max_frames=max(args.gif_frames, 2))
            written.append(args.gif)
    if args.json:
        print_json(result.summary())
    else:
        print(summary_line(result))
        for f in written:
            print(f"wrote {f}")
    return 0
