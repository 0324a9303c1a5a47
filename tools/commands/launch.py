"""``antfield launch FILE [name:=value ...]``: start, supervise and stop a process graph.

``--namespace NS`` (or the argument ``namespace:=NS``, which every launch file takes)
moves the whole graph into NS (``antfield/NS/...``) without editing the file: its nodes,
its recorder, which records NS alone, and the launcher's own topics; a node's own
``namespace:`` stays. Three launches of one file in three namespaces share a bus without
hearing each other, and each recording holds its own graph.

A thin shell over :func:`stack.launch.run.run_graph`: parse the flags, run the graph,
print the summary, write it as JSON and draw the run. Exit code 0 when the mission
reached its goal, 1 when it failed or stopped otherwise, or when the recording failed
(``recording failed: ...`` on stderr; a restarted recorder's gaps are in the summary).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.launch.graph import plan_graph, with_namespace
from stack.launch.run import GraphOptions, GraphRun, run_graph
from stack.launch.spec import ResolvedLaunch, load_launch, parse_overrides
from tools.argtypes import non_negative_float, port, positive_float
from tools.discovery import STARTED


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "launch",
        help="start a process graph from a launch file",
        description="Start every node of a launch file as its own process, supervise them "
        "(respawn policies, required nodes), print a live mission status and stop them all on "
        "Ctrl-C or when the mission ends. Arguments declared in the file are set with "
        "name:=value.",
        epilog="Example: antfield launch scenarios/launch/demo.yaml speed:=2",
    )
    p.add_argument("file", type=Path, help="launch file (YAML)")
    p.add_argument("overrides", nargs="*", metavar="name:=value", help="argument overrides")
    p.add_argument("--namespace", "-n", metavar="NS",
                   help="run the graph in this namespace instead of the file's namespace: "
                   "(same as namespace:=NS)")
    p.add_argument("--show-args", action="store_true", help="list the declared arguments")
    p.add_argument("--check", action="store_true", help="check the file and exit")
    p.add_argument("--speed", type=positive_float, help="real-time factor of the simulation clock")
    p.add_argument("--timeout", type=non_negative_float, default=0.0,
                   help="stop after this many wall seconds (0 = no limit)")
    p.add_argument("--port", type=port, default=0,
                   help="hub port on 127.0.0.1 (default 7447, the port `antfield topic` and "
                   "`antfield graph` connect to, or a free one when 7447 is taken)")
    p.add_argument("--out", type=Path, default=Path("out/launch"),
                   help="folder for the run summary (JSON) and picture")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="do not print node output")
    p.add_argument("--record", metavar="MCAP",
                   help="record every message to this file (overrides the file's record: path)")
    p.add_argument("--no-record", action="store_true", help="ignore the file's record: section")
    p.add_argument("--zenoh-config", metavar="FILE", type=Path,
                   help="Zenoh JSON5 configuration, the base of every session of the graph "
                   "(default: $ZENOH_CONFIG, else the file's zenoh.config, else built in)")
    p.add_argument("--no-prefork", action="store_true",
                   help="exec every node afresh instead of forking it from a template process "
                   "that has already imported the node modules and loaded their kernels")
    p.set_defaults(func=run)


def show_args(launch: ResolvedLaunch) -> None:
    print(f"{launch.source}: {launch.spec.name} — {launch.spec.description}".rstrip(" —"))
    cells = {name: f"{name}:={launch.args.get(name)!s}" for name in launch.spec.args}
    builtin = f"{NAMESPACE_ARG}:={launch.spec.namespace}"
    width = max((len(c) for c in [*cells.values(), builtin]), default=0)
    for name, spec in launch.spec.args.items():
        extra = f" (one of {spec.choices})" if spec.choices else ""
        print(f"  {cells[name]:<{width}}  {spec.description}{extra}")
    if NAMESPACE_ARG not in launch.spec.args:
        print(f"  {builtin:<{width}}  the graph's namespace (every launch file takes it)")


NAMESPACE_ARG = "namespace"
"""The launch argument every file takes: ``namespace:=NS`` is ``--namespace NS``."""


def load_with_namespace(file: Path, items: list[str], flag: str | None) -> ResolvedLaunch:
    """The launch file with its overrides, moved into the namespace of ``--namespace`` or
    ``namespace:=`` (a file that declares a ``namespace`` argument gets the value too)."""
    overrides = parse_overrides(items)
    given = overrides.pop(NAMESPACE_ARG, None)
    if given is not None and flag is not None and given != flag:
        raise ConfigError(f"--namespace {flag} and namespace:={given} disagree; give one")
    namespace = flag if flag is not None else given
    launch = load_launch(file, overrides)
    if given is not None and NAMESPACE_ARG in launch.spec.args:
        launch = load_launch(file, {**overrides, NAMESPACE_ARG: given})
    where = "--namespace" if flag is not None else "namespace:="
    return with_namespace(launch, namespace, where)


def run(args: argparse.Namespace) -> int:
    launch = load_with_namespace(args.file, args.overrides, args.namespace)
    if args.show_args:
        show_args(launch)
        return 0
    if args.check:
        planned = plan_graph(launch, speed=args.speed)
        print(f"{args.file}: ok, namespace {launch.spec.namespace}, {len(planned)} nodes: "
              + ", ".join(
            f"{n.spec.name} ({n.spec.type or n.spec.module})" for n in planned))
        return 0
    options = GraphOptions(
        speed=args.speed, timeout_s=args.timeout, port=args.port, record_path=args.record,
        no_record=args.no_record, prefork=not args.no_prefork, quiet=args.quiet,
        zenoh_config=args.zenoh_config, started=STARTED,
    )
    done = run_graph(launch, options)
    summary = done.summary()
    summary["launch"] = str(args.file)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    png = args.out / "run.png"
    _draw_run(done, png)
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(f"graph stopped: {done.reason}")
        print(f"  outcome {summary['outcome']}, driven {summary['path_length_m']:.2f} m, "
              f"travel time {_fmt(summary['travel_time_s'])} s (simulated), min clearance "
              f"{_fmt(summary['min_clearance_m'])} m, collisions {summary['collisions']}")
        restarts = ", ".join(f"{k} {v}" for k, v in done.restarts.items() if v) or "none"
        print(f"  first velocity command {_fmt(summary['first_cmd_vel_s'])} s after launch; "
              f"wall time {summary['wall_time_s']:.1f} s; global paths "
              f"{summary['global_paths']}; restarts {restarts}")
        print("  messages: " + ", ".join(f"{k} {v}" for k, v in summary["messages"].items()))
        rec = done.recording
        if rec is not None:
            files = ", ".join(rec.files) or "no file"
            print(f"  recorded {files} (recorder {rec.exit if rec.exit is not None else '-'}); "
                  f"see `antfield info {rec.files[0] if rec.files else rec.path}`")
            for gap in rec.gaps:
                print(f"  recording gap {gap.restart}: {gap.gap_s:.2f} s, {gap.missed_total} "
                      f"messages not recorded, then {gap.file}")
            for f in rec.needs_recovery:
                print(f"  {f} has no summary: run `antfield recover {f}`")
        print(f"  wrote {args.out / 'summary.json'} and {png}")
    if done.recording_failed is not None:
        print(f"recording failed: {done.recording_failed}", file=sys.stderr, flush=True)
        return 1
    return 0 if done.reached else 1


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _draw_run(done: GraphRun, png: Path) -> None:
    """Map, global path, driven track and the moving obstacles' tracks, from the sensor
    simulator's scenario when the graph has one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from robot_sim.world import World
    from stack.maps.loader import load_map
    from tools.plotting import draw_grid

    launch, monitor = done.launch, done.monitor
    fig, ax = plt.subplots(figsize=(7, 7))
    sim = next((n for n in launch.spec.nodes if n.type == "sensor_sim"), None)
    scenario = sim.params.get("scenario") if sim else None
    if scenario:
        loaded = load_map(scenario)
        draw_grid(ax, loaded.grid)
        spec = loaded.scenario.spec if loaded.scenario else None
        if spec is not None and getattr(spec, "world", None) is not None:
            seed = int(sim.params.get("seed", 0)) if sim else 0
            world = World(loaded.grid, spec.world.to_world_spec(seed))
            t_end = monitor.status.elapsed_s if monitor.status else 0.0
            times = np.linspace(0.0, max(t_end, 1.0), 200)
            tracks = np.stack([world.obstacles_at(float(t)) for t in times])
            for k in range(tracks.shape[1]):
                ax.plot(tracks[:, k, 0], tracks[:, k, 1], ":", color="#9467bd", linewidth=1,
                        label="moving obstacles" if k == 0 else None)
    if monitor.path:
        xs, ys = zip(*monitor.path, strict=True)
        ax.plot(xs, ys, "--o", color="#1f77b4", markersize=3, label="global path")
    if monitor.track:
        xs, ys = zip(*monitor.track, strict=True)
        ax.plot(xs, ys, "-", color="#d62728", linewidth=1.5,
                label=f"driven {monitor.driven_length():.2f} m")
    ax.set_aspect("equal")
    ax.legend(loc="upper left", fontsize=8)
    s = monitor.status
    ax.set_title(f"{launch.spec.name}: {s.outcome if s else 'no status'}"
                 + (f" ({s.reason})" if s and s.reason else ""))
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
