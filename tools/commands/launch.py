"""``antfield launch FILE [name:=value ...]``: start, supervise and stop a process graph.

The launcher opens the graph's hub Zenoh session on a free loopback port (every node
connects to it and then to each other by gossip), checks the launch file, starts the
recorder first when the file has a ``record:`` section, then every node; it prints a
live one-line mission status and, when the mission ends, a summary and a picture.
Exit code 0 when the mission reached its goal, 1 when it failed or stopped otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from stack.errors import ConfigError, TransportError
from stack.launch.graph import plan_graph, process_specs
from stack.launch.prefork import Prefork, die_with_parent, set_nice
from stack.launch.registry import NODE_TYPES
from stack.launch.spec import RecordSpec, ResolvedLaunch, load_launch, parse_overrides
from stack.launch.supervisor import Event, ProcessSpec, Supervisor
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.topics import ODOM, SIM_CLEARANCE, MessageError, decode, split_key
from stack.nodes.ready import RECORDER_READY
from stack.transport.config import TransportConfig
from stack.transport.zenoh_bus import ZenohBus
from tools.cli import STARTED

EVENT_KIND = {"started": "start", "exited": "exit", "restarting": "restart",
              "gave_up": "error", "stopping": "stop", "killed": "stop"}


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
    p.add_argument("--show-args", action="store_true", help="list the declared arguments")
    p.add_argument("--check", action="store_true", help="check the file and exit")
    p.add_argument("--speed", type=float, help="real-time factor of the simulation clock")
    p.add_argument("--timeout", type=float, default=0.0,
                   help="stop after this many wall seconds (0 = no limit)")
    p.add_argument("--port", type=int, default=0,
                   help="hub port on 127.0.0.1 (default 7447, the port `antfield topic` and "
                   "`antfield graph` connect to, or a free one when 7447 is taken)")
    p.add_argument("--out", type=Path, default=Path("out/launch"),
                   help="folder for the run summary (JSON) and picture")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--quiet", action="store_true", help="do not print node output")
    p.add_argument("--record", metavar="MCAP",
                   help="record every message to this file (overrides the file's record: path)")
    p.add_argument("--no-record", action="store_true", help="ignore the file's record: section")
    p.add_argument("--no-prefork", action="store_true",
                   help="exec every node afresh instead of forking it from a template process "
                   "that has already imported the node modules and loaded their kernels")
    p.set_defaults(func=run)


def reserve_port(preferred: int = 0) -> socket.socket:
    """A socket bound (not listening) to ``preferred`` on 127.0.0.1 if it is free, else to
    any free port: held until the hub's session opens there, so another launcher starting
    meanwhile picks a different port instead of racing for this one."""
    for port in (preferred, 0) if preferred else (0,):
        s = socket.socket()
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            s.close()
            continue
        return s
    raise OSError("no free loopback port")


def node_modules(launch: ResolvedLaunch) -> list[str]:
    """The modules of the file's nodes, for the prefork template (no imports here)."""
    mods = [NODE_TYPES[n.type].module if n.type in NODE_TYPES else n.module
            for n in launch.spec.nodes]
    return [m for m in mods if m]


def show_args(launch: ResolvedLaunch) -> None:
    print(f"{launch.source}: {launch.spec.name} — {launch.spec.description}".rstrip(" —"))
    cells = {name: f"{name}:={launch.args.get(name)!s}" for name in launch.spec.args}
    width = max((len(c) for c in cells.values()), default=0)
    for name, spec in launch.spec.args.items():
        extra = f" (one of {spec.choices})" if spec.choices else ""
        print(f"  {cells[name]:<{width}}  {spec.description}{extra}")


class RunMonitor:
    """What the launcher keeps from the bus: mission status, counts, the driven track."""

    def __init__(self, bus: ZenohBus, namespace: str, t0: float) -> None:
        self.counts: Counter[str] = Counter()
        self.status: af.MissionStatus | None = None
        self.final = threading.Event()
        self.track: list[tuple[float, float]] = []
        self.path: list[tuple[float, float]] = []
        self.plans: set[tuple[int, int]] = set()
        """(goal_id, plan_id) of every global path seen: more than one is a replan."""
        self.collisions = 0
        self.min_clearance: float | None = None
        self.first_cmd_s: float | None = None
        self._t0 = t0
        self.invalid: Counter[str] = Counter()
        """Payloads of odom and sim/clearance that failed validation, per topic."""
        # the high-rate topics come out of the one subscription that counts every message:
        # a second subscription to them would cross into Python twice per sample
        self._raw = bus.subscribe_raw(f"antfield/{namespace}/**", self._on_raw, queue_size=65536)
        bus.subscribe("mission/status", self._on_status)
        bus.subscribe("path", self._on_path)
        bus.subscribe("sim/collision", lambda s: self._count_collision())

    def _on_raw(self, raw: Any) -> None:
        try:
            name = split_key(raw.key)[1]
        except TransportError:
            name = raw.key
        self.counts[name] += 1
        if name == "cmd_vel" and self.first_cmd_s is None:
            self.first_cmd_s = time.monotonic() - self._t0
        try:
            if name == ODOM.name:
                self._on_odom(decode(ODOM, raw.payload))
            elif name == SIM_CLEARANCE.name:
                self._on_clearance(decode(SIM_CLEARANCE, raw.payload))
        except MessageError:
            self.invalid[name] += 1

    def _on_status(self, sample: Any) -> None:
        self.status = sample.msg
        if sample.msg.outcome is not None:
            self.final.set()

    def _on_odom(self, msg: af.Odometry) -> None:
        self.track.append((msg.pose.x, msg.pose.y))

    def _on_path(self, sample: Any) -> None:
        msg = sample.msg
        self.plans.add((msg.goal_id, msg.plan_id))
        self.path = [(float(x), float(y)) for x, y in msg.points]

    def _count_collision(self) -> None:
        self.collisions += 1

    def _on_clearance(self, msg: af.Clearance) -> None:
        c = float(msg.min_clearance_m)
        self.min_clearance = c if self.min_clearance is None else min(self.min_clearance, c)

    def driven_length(self) -> float:
        return float(sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
                         for a, b in zip(self.track[:-1], self.track[1:], strict=True)))

    def status_line(self) -> str:
        s = self.status
        if s is None:
            return "waiting for mission status..."
        rem = f"{s.distance_remaining_m:6.2f} m to go" if s.distance_remaining_m is not None else ""
        return (f"mission {s.state} {rem}  t={s.elapsed_s:6.1f} s  "
                f"driven {self.driven_length():6.2f} m")


def _recorder_setup(nice: int) -> None:
    """In the recorder before exec: SIGTERM when the launcher dies (even by SIGKILL), so
    it writes the file's summary and exits instead of recording an empty graph."""
    die_with_parent(signal.SIGTERM)
    set_nice(nice)


class RecorderProcess:
    """The recorder, started before every other node and stopped after them, so the
    first and the last messages of the graph are in the file."""

    def __init__(self, launch: ResolvedLaunch, record: RecordSpec, transport: list[str],
                 path: str | None) -> None:
        params: dict[str, Any] = record.model_dump(mode="json")
        nice = int(params.pop("nice"))
        if path:
            params["path"] = path
        params["path"] = str(params["path"]).replace("{name}", launch.spec.name)
        params["launch_file"] = str(launch.source)
        scenario = next((n.params.get("scenario") for n in launch.spec.nodes
                         if n.type == "sensor_sim"), None)
        if scenario:
            params["scenario"] = str(scenario)
        argv = [sys.executable, "-m", "stack.nodes.recorder", "--name", "recorder",
                "--namespace", launch.spec.namespace,
                "--params-json", json.dumps(params), *transport]
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, process_group=0,
                                     preexec_fn=lambda: _recorder_setup(nice))
        self.path: str | None = None
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._pump, daemon=True)

    def _read(self) -> None:
        """Start reading its output (not in the constructor: the launcher forks the
        prefork template after starting the recorder, and wants no thread then)."""
        if not self._reader.is_alive() and self._reader.ident is None:
            self._reader.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            if line.startswith(RECORDER_READY):
                self.path = next((w[5:] for w in line.split() if w.startswith("path=")), None)
                self._ready.set()

    def wait_ready(self, timeout: float) -> None:
        self._read()
        if not self._ready.wait(timeout):
            self.stop(1.0)
            tail = "; ".join(self.lines[-3:]) or "no output"
            raise ConfigError(f"the recorder did not report ready within {timeout:g} s ({tail})")

    def discard(self) -> None:
        """Stop a recorder whose graph will not run, and remove its (empty) file."""
        self._read()
        self._ready.wait(5.0)
        self.stop(1.0)
        if self.path:
            Path(self.path).unlink(missing_ok=True)

    def stop(self, timeout: float = 3.0) -> int | None:
        """SIGINT (the recorder finishes its file), then SIGKILL after ``timeout``."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self._reader.ident is not None:
            self._reader.join(timeout=1.0)
        return self.proc.returncode


def run(args: argparse.Namespace) -> int:
    launch = load_launch(args.file, parse_overrides(args.overrides))
    if args.show_args:
        show_args(launch)
        return 0
    if args.check:
        planned = plan_graph(launch, speed=args.speed)
        print(f"{args.file}: ok, {len(planned)} nodes: " + ", ".join(
            f"{n.spec.name} ({n.spec.type or n.spec.module})" for n in planned))
        return 0
    reserved = reserve_port(args.port or 7447)
    port = int(reserved.getsockname()[1])
    if args.port and port != args.port:
        reserved.close()
        raise TransportError(f"--port {args.port}: 127.0.0.1:{args.port} is in use; choose "
                             "another port, or leave --port out to take 7447 or a free one")
    hub = f"tcp/127.0.0.1:{port}"
    if not args.port and port != 7447:
        print(f"hub {hub} (7447 is taken: give introspection tools --connect {hub})")
    transport = ["--connect", hub]
    ns = launch.spec.namespace
    t_launch = STARTED
    record = launch.spec.record
    if args.record:
        record = (record or RecordSpec()).model_copy(update={"enabled": True})
    recorder: RecorderProcess | None = None
    if record is not None and record.enabled and not args.no_record:
        # the recorder starts while the graph is checked: it takes longer than the check
        recorder = RecorderProcess(launch, record, transport, args.record)
    prefork: Prefork | None = None
    bus: ZenohBus | None = None
    try:
        planned = plan_graph(launch, speed=args.speed)
        # The check imported every node module: fork the template now, while this process
        # has no other thread and no Zenoh session, so the nodes start with them imported.
        reserved.close()  # before the fork: the template must not keep the port bound
        if not args.no_prefork:
            prefork = Prefork(node_modules(launch), fork=threading.active_count() == 1)
        bus = ZenohBus(TransportConfig(listen=(hub,), connect=()), namespace=ns)
        if recorder is not None:
            recorder.wait_ready(15.0)
    except (ConfigError, TransportError):
        reserved.close()
        if recorder is not None:
            recorder.discard()
        if prefork is not None:
            prefork.close()
        if bus is not None:
            bus.close()
        raise
    if recorder is not None:
        print(f"recording to {recorder.path}")
    monitor = RunMonitor(bus, ns, t_launch)
    tty = sys.stdout.isatty()

    def on_event(ev: Event) -> None:
        bus.publish("launch/event", af.LaunchEvent(
            stamp_ns=time.time_ns(), event=EVENT_KIND[ev.kind], node=ev.node, pid=ev.pid,
            returncode=ev.returncode, detail=ev.detail))
        text = f"{ev.node}: {ev.kind} {ev.detail}".rstrip()
        level = fg.LogLevel.WARNING if ev.kind in ("exited", "gave_up", "killed") else (
            fg.LogLevel.INFO)
        bus.publish("log", fg.Log(timestamp=fg.Time.from_ns(time.time_ns()), level=level,
                                  message=text, name="launch"))
        if ev.kind != "started" or not args.quiet:
            sup.write_line("launch", text)

    def on_line(node: str, stream: str, line: str) -> None:
        level = _log_level(line, stream)
        bus.publish("log", fg.Log(timestamp=fg.Time.from_ns(time.time_ns()), level=level,
                                  message=line, name=node))

    # with a recorder, a node's first publication waits (<= 2 s) until the recorder's
    # subscriptions reached it, so its first messages are recorded
    wait = ["--wait-for-recorder", "2"] if recorder is not None else []
    specs = process_specs(launch, planned, [*transport, *wait])
    if launch.spec.foxglove and not any(n.type == "foxglove_bridge" for n in launch.spec.nodes):
        specs.append(ProcessSpec(
            name="foxglove_bridge",
            argv=[sys.executable, "-m", "stack.nodes.foxglove_bridge", "--name",
                  "foxglove_bridge", "--namespace", ns, "--params-json", "{}", *transport],
        ))
    out = sys.stdout if not args.quiet else open("/dev/null", "w")  # noqa: SIM115
    sup = Supervisor(specs, on_event=on_event, on_line=on_line, out=out, prefork=prefork)
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum: int, frame: Any) -> None:
        sup.request_stop(f"stopped by {signal.Signals(signum).name}", "signal")

    for s in previous:
        signal.signal(s, on_signal)

    def watch() -> None:
        last = 0.0
        while not monitor.final.wait(0.25):
            if args.timeout and time.monotonic() - t_launch > args.timeout:
                sup.request_stop(f"timed out after {args.timeout:g} s", "timeout")
                return
            if time.monotonic() - last > (0.5 if tty else 5.0):
                last = time.monotonic()
                line = monitor.status_line()
                if tty:
                    sys.stderr.write(f"\r\033[K{line}")
                    sys.stderr.flush()
                else:
                    sup.write_line("status", line)
        s = monitor.status
        assert s is not None
        sup.request_stop(f"mission {s.outcome}" + (f": {s.reason}" if s.reason else ""),
                         "mission")

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    t_stop = 0.0
    try:
        outcome = sup.run()
        t_stop = time.monotonic()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if prefork is not None:
            prefork.close()
        if recorder is not None:
            recorder.stop()
        bus.close()
    if tty:
        sys.stderr.write("\r\033[K")
    status = monitor.status
    reached = status is not None and status.outcome == "reached"
    summary: dict[str, Any] = {
        "launch": str(args.file),
        "outcome": status.outcome if status else None,
        "reason": outcome.reason,
        "path_length_m": monitor.driven_length(),
        "travel_time_s": status.elapsed_s if status else None,
        "min_clearance_m": monitor.min_clearance,
        "collisions": monitor.collisions,
        "first_cmd_vel_s": monitor.first_cmd_s,
        "wall_time_s": t_stop - t_launch,
        "restarts": outcome.restarts,
        "global_paths": len(monitor.plans),
        "invalid_payloads": dict(sorted(monitor.invalid.items())),
        "messages": dict(sorted(monitor.counts.items())),
        "recording": recorder.path if recorder else None,
        "args": {k: v for k, v in launch.args.items()},
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1, default=str))
    png = args.out / "run.png"
    _draw_run(launch, monitor, png)
    if args.json:
        print(json.dumps(summary, default=str))
    else:
        print(f"graph stopped: {outcome.reason}")
        print(f"  outcome {summary['outcome']}, driven {summary['path_length_m']:.2f} m, "
              f"travel time {_fmt(summary['travel_time_s'])} s (simulated), min clearance "
              f"{_fmt(summary['min_clearance_m'])} m, collisions {summary['collisions']}")
        restarts = ", ".join(f"{k} {v}" for k, v in outcome.restarts.items() if v) or "none"
        print(f"  first velocity command {_fmt(summary['first_cmd_vel_s'])} s after launch; "
              f"wall time {summary['wall_time_s']:.1f} s; global paths "
              f"{summary['global_paths']}; restarts {restarts}")
        print("  messages: " + ", ".join(f"{k} {v}" for k, v in summary["messages"].items()))
        if recorder is not None:
            print(f"  recorded {recorder.path} (exit {recorder.proc.returncode}); "
                  f"see `antfield info {recorder.path}`")
        print(f"  wrote {args.out / 'summary.json'} and {png}")
    return 0 if reached else 1


def _log_level(line: str, stream: str) -> fg.LogLevel:
    """A node's output line as a foxglove.Log level (Python logging's prefixes)."""
    head = line.split(" ", 1)[0].rstrip(":")
    levels = {"DEBUG": fg.LogLevel.DEBUG, "INFO": fg.LogLevel.INFO,
              "WARNING": fg.LogLevel.WARNING, "ERROR": fg.LogLevel.ERROR,
              "CRITICAL": fg.LogLevel.FATAL}
    if head in levels:
        return levels[head]
    return fg.LogLevel.WARNING if stream == "stderr" and "Traceback" in line else (
        fg.LogLevel.INFO)


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def _draw_run(launch: ResolvedLaunch, monitor: RunMonitor, png: Path) -> None:
    """Map, global path, driven track and the moving obstacles' tracks, from the sensor
    simulator's scenario when the graph has one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from robot_sim.world import World
    from stack.maps.loader import load_map
    from tools.plotting import draw_grid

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
