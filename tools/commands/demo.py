"""``antfield demo``: the main demonstration (``make demo``).

Runs the process graph of ``scenarios/launch/demo_mavlink.yaml`` (sensor simulator,
the simulated ArduPilot-like rover and the vehicle bridge speaking MAVLink 2 over
loopback UDP, IACO planner, IAPF controller and recorder as separate processes on
Zenoh) on map1 with moving obstacles at a real-time factor of 4, then prints the
summary and writes a picture. ``--direct`` runs ``scenarios/launch/demo.yaml`` instead,
the same graph with the direct-mode rover; ``--launch FILE`` any other launch file.
``--plan-only`` plans map1 and map2 with IACO, ACO and A* instead, in one process.
"""

from __future__ import annotations

import argparse
import socket
from pathlib import Path
from typing import Any

from stack.maps.loader import load_map
from stack.nav.planners import run_planner
from tools.argtypes import non_negative_int

MAVLINK = "scenarios/launch/demo_mavlink.yaml"
"""The main demo: the graph drives the simulated rover through the MAVLink bridge."""
DIRECT = "scenarios/launch/demo.yaml"
"""The same graph with the direct-mode rover (``--direct``)."""


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="run the main demo (what `make demo` runs)",
        description="Launch the demo process graph, driving through MAVLink "
        "(scenarios/launch/demo_mavlink.yaml), until the rover reaches the goal; print the "
        "summary and write out/demo/run.png. With --plan-only, plan map1 and map2 with IACO, "
        "ACO and A* and write out/demo/plans.png.",
    )
    p.add_argument("--plan-only", action="store_true", help="only the planning comparison")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--direct", action="store_const", dest="launch", const=DIRECT,
                       help=f"the direct-mode rover instead of MAVLink ({DIRECT})")
    which.add_argument("--launch", default=MAVLINK,
                       help=f"launch file to run (default {MAVLINK})")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="seed of the planners and world (default 0)")
    p.set_defaults(func=run, launch=MAVLINK)


def run(args: argparse.Namespace) -> int:
    if not args.plan_only:
        from tools.commands import launch

        extra = [f"mavlink_port:={free_udp_port()}"] if args.launch == MAVLINK else []
        parser = argparse.ArgumentParser(prog="antfield")
        launch.register(parser.add_subparsers())
        return launch.run(parser.parse_args(["launch", args.launch, f"seed:={args.seed}",
                                             *extra, "--out", str(args.out),
                                             "--timeout", "120"]))
    return plan_demo(args)


def free_udp_port() -> int:
    """A loopback UDP port free now, for the rover and bridge: a second demo (or another
    MAVLink peer on 14550) on the same machine must not receive this one's traffic."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def plan_demo(args: argparse.Namespace) -> int:
    from tools.plotting import save_maps_png

    args.out.mkdir(parents=True, exist_ok=True)
    panels = []
    for name in ("map1", "map2"):
        loaded = load_map(f"scenarios/maps/{name}.yaml")
        assert loaded.start is not None and loaded.goal is not None
        results = [
            run_planner(p, loaded.grid, loaded.start, loaded.goal, seed=args.seed)
            for p in ("aco", "astar", "iaco")
        ]
        for r in results:
            seed = f"seed {r.seed}" if r.seed is not None else "exact"
            print(
                f"{name}: {r.planner:<6} {r.length_m:7.2f} m  {r.turning_points:3d} turns  "
                f"{r.elapsed_s * 1e3:7.1f} ms  ({seed}, {r.corner_rule} corner rule)"
            )
        panels.append((name, loaded.grid, loaded.start, loaded.goal,
                       {r.planner: r for r in results}))
    png = args.out / "plans.png"
    save_maps_png(png, panels)
    print(f"wrote {png}")
    return 0
