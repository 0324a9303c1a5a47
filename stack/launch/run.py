"""Run a checked launch file as a process graph: hub, recorder, prefork, supervisor,
mission watch, summary.

:func:`run_graph` opens the graph's hub Zenoh session on a loopback port (every node
connects to it and then to each other by gossip), starts the recorder first when the
file has a ``record:`` section, forks the prefork template, starts every node under the
:class:`~stack.launch.supervisor.Supervisor`, watches the mission status and stops the
graph when the mission ends, on SIGINT/SIGTERM or at the timeout. It returns a typed
:class:`GraphRun`; printing the summary and drawing it are the caller's.

Every session's Zenoh configuration (the hub's, each node's, the recorder's) comes
from :func:`stack.launch.sessions.graph_sessions`, read before anything starts: the
``--zenoh-config`` / ``ZENOH_CONFIG`` / ``zenoh:`` precedence, and with ``security:`` one
private configuration file per process (TLS, password, access-control rules).

The recorder is supervised too (:class:`~stack.launch.recorder_process.GraphRecorder`):
its death is a ``launch/event`` and a line on stderr at once, then a restart into the
next split file, or the graph's stop with ``record: {required: true}``. A recording that
failed is :attr:`GraphRun.recording_failed` (the launcher exits non-zero).
"""

from __future__ import annotations

import dataclasses
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from stack.errors import ConfigError, TransportError, UnknownName
from stack.launch.graph import PlannedNode, graph_namespaces, plan_graph, process_specs
from stack.launch.monitor import RunMonitor
from stack.launch.prefork import Prefork
from stack.launch.recorder_process import GraphRecorder, RecordingSummary
from stack.launch.registry import NODE_TYPES, get_node_type
from stack.launch.sessions import FOXGLOVE, GraphSessions, graph_sessions
from stack.launch.spec import RecordSpec, ResolvedLaunch
from stack.launch.supervisor import Event, ProcessSpec, Supervisor
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.transport.hubs import register_hub, unregister_hub
from stack.transport.zenoh_bus import ZenohBus

DEFAULT_HUB_PORT = 7447
"""The hub port `antfield topic` and `antfield graph` connect to by default."""
EVENT_KIND = {"started": "start", "exited": "exit", "restarting": "restart",
              "gave_up": "error", "stopping": "stop", "killed": "stop"}


@dataclass(frozen=True)
class GraphOptions:
    """How to run a launch file (the ``antfield launch`` flags)."""

    speed: float | None = None
    timeout_s: float = 0.0
    """Stop after this many wall seconds (0: no limit)."""
    port: int = 0
    """Hub port on 127.0.0.1; 0: 7447, or a free one when 7447 is taken."""
    record_path: str | None = None
    no_record: bool = False
    prefork: bool = True
    quiet: bool = False
    zenoh_config: Path | None = None
    """``--zenoh-config``: the base of every session's configuration (module
    :mod:`stack.launch.sessions` says which file wins)."""
    started: float = field(default_factory=time.monotonic)
    """``time.monotonic()`` of the launcher's start: launch -> first command is from it."""


@dataclass(frozen=True)
class GraphRun:
    """A finished graph: why it stopped, what the launcher saw, the recording."""

    launch: ResolvedLaunch
    reason: str
    restarts: dict[str, int]
    monitor: RunMonitor
    wall_time_s: float
    recording: RecordingSummary | None
    """Files, restarts, gaps and failure of the recording (None: nothing recorded)."""

    @property
    def status(self) -> af.MissionStatus | None:
        return self.monitor.status

    @property
    def reached(self) -> bool:
        return self.status is not None and self.status.outcome == "reached"

    @property
    def recording_failed(self) -> str | None:
        """Why the recording failed (a full disk, the recorder dead for good), or None."""
        return self.recording.failed if self.recording is not None else None

    def summary(self) -> dict[str, Any]:
        """The run summary (``summary.json``, ``--json``)."""
        status, m = self.status, self.monitor
        return {
            "launch": str(self.launch.source),
            "namespace": self.launch.spec.namespace,
            "outcome": status.outcome if status else None,
            "reason": self.reason,
            "path_length_m": m.driven_length(),
            "travel_time_s": status.elapsed_s if status else None,
            "min_clearance_m": m.min_clearance,
            "collisions": m.collisions,
            "first_cmd_vel_s": m.first_cmd_s,
            "wall_time_s": self.wall_time_s,
            "restarts": self.restarts,
            "global_paths": len(m.plans),
            "invalid_payloads": dict(sorted(m.invalid.items())),
            "messages": dict(sorted(m.counts.items())),
            "recording": self.recording.as_dict() if self.recording is not None else None,
            "args": dict(self.launch.args.items()),
        }


def reserve_port(preferred: int = 0) -> socket.socket:
    """A socket bound (not listening) to ``preferred`` on 127.0.0.1 if it is free, else to
    any free port: held until the hub's session opens there, so another launcher starting
    meanwhile picks a different port instead of racing for this one."""
    for port in (preferred, 0) if preferred else (0,):
        s = socket.socket()
        # a port left in TIME_WAIT by a killed launcher is free to listen on again (Zenoh's
        # listener sets SO_REUSEADDR too); one with a live listener still refuses the bind
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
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


def log_level(line: str, stream: str) -> fg.LogLevel:
    """A node's output line as a foxglove.Log level (Python logging's prefixes)."""
    head = line.split(" ", 1)[0].rstrip(":")
    levels = {"DEBUG": fg.LogLevel.DEBUG, "INFO": fg.LogLevel.INFO,
              "WARNING": fg.LogLevel.WARNING, "ERROR": fg.LogLevel.ERROR,
              "CRITICAL": fg.LogLevel.FATAL}
    if head in levels:
        return levels[head]
    return fg.LogLevel.WARNING if stream == "stderr" and "Traceback" in line else (
        fg.LogLevel.INFO)


def _hub(port_flag: int, say: Callable[[str], None]) -> tuple[socket.socket, str]:
    reserved = reserve_port(port_flag or DEFAULT_HUB_PORT)
    port = int(reserved.getsockname()[1])
    if port_flag and port != port_flag:
        reserved.close()
        raise TransportError(f"--port {port_flag}: 127.0.0.1:{port_flag} is in use; choose "
                             "another port, or leave --port out to take 7447 or a free one")
    hub = f"tcp/127.0.0.1:{port}"
    if not port_flag and port != DEFAULT_HUB_PORT:
        say(f"hub {hub} (7447 is taken; antfield topic, graph and clock find this hub "
            "by themselves)")
    return reserved, hub


def _declared(launch: ResolvedLaunch) -> list[PlannedNode]:
    """Each node's type and remaps, unchecked: what a secured graph's access rules are
    made from (its topics), known before the recorder starts, so the recorder starts
    while :func:`plan_graph` checks the parameters and scenarios, as without security.
    An unknown node type is the check's own error, here already."""
    out = []
    for i, spec in enumerate(launch.spec.nodes):
        source = launch.node_sources.get(spec.name, launch.source)
        node_type = None
        if spec.type is not None:
            try:
                node_type = get_node_type(spec.type)
            except UnknownName as err:
                raise ConfigError(f"{source}: nodes[{i}].type: {err}") from None
        out.append(PlannedNode(spec, node_type, {}, source, i))
    return out


def _warn(line: str) -> None:
    """A launcher line on stderr, over the live status line on a terminal."""
    sys.stderr.write(("\r\033[K" if sys.stderr.isatty() else "") + line + "\n")
    sys.stderr.flush()


def run_graph(launch: ResolvedLaunch, options: GraphOptions,
              say: Callable[[str], None] = print,
              warn: Callable[[str], None] = _warn) -> GraphRun:
    """Start, supervise and stop the graph of ``launch`` (module doc). ``say`` gets the
    launcher's own lines (hub, recording); ``warn`` what went wrong with the recorder, at
    once, even when quiet; node output goes to stdout unless quiet."""
    reserved, hub_tcp = _hub(options.port, say)
    ns = launch.spec.namespace
    sessions: GraphSessions | None = None
    try:  # the configuration (and a secured graph's rules) before anything starts
        declared = _declared(launch) if launch.spec.security.enabled else None
        sessions = graph_sessions(launch, hub_tcp, declared, zenoh_config=options.zenoh_config)
    except (ConfigError, TransportError):
        reserved.close()
        raise
    hub = sessions.hub_endpoint
    record = launch.spec.record
    if options.record_path:
        record = (record or RecordSpec()).model_copy(update={"enabled": True})
    recorder: GraphRecorder | None = None
    if record is not None and record.enabled and not options.no_record:
        # the recorder starts while the graph is checked: it takes longer than the check
        recorder = GraphRecorder(launch, record, sessions.args("recorder"), options.record_path)
    prefork: Prefork | None = None
    bus: ZenohBus | None = None
    try:
        planned = plan_graph(launch, speed=options.speed)
        # The check imported every node module: fork the template now, while this process
        # has no other thread and no Zenoh session, so the nodes start with them imported.
        reserved.close()  # before the fork: the template must not keep the port bound
        if options.prefork:
            prefork = Prefork(node_modules(launch), fork=threading.active_count() == 1)
        bus = ZenohBus(sessions.hub_config, namespace=ns)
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
        sessions.close()
        raise
    if recorder is not None:
        say(f"recording to {recorder.path}")
        others = graph_namespaces(launch)[1:]
        if others:  # the recorder records the graph's namespace, not the nodes' own
            warn(f"[launch] the recorder records namespace {ns}: what the nodes in "
                 f"{', '.join(others)} publish is not in the recording unless record: "
                 f"topics names its keys (e.g. antfield/{others[0]}/scan)")
    hub_file = register_hub(hub, ns)
    monitor = RunMonitor(bus, ns, options.started)
    live_bus = bus

    def publish_event(ev: Event) -> str:
        live_bus.publish("launch/event", af.LaunchEvent(
            stamp_ns=time.time_ns(), event=EVENT_KIND[ev.kind], node=ev.node, pid=ev.pid,
            returncode=ev.returncode, detail=ev.detail))
        text = f"{ev.node}: {ev.kind} {ev.detail}".rstrip()
        level = fg.LogLevel.WARNING if ev.kind in ("exited", "gave_up", "killed") else (
            fg.LogLevel.INFO)
        live_bus.publish("log", fg.Log(timestamp=fg.Time.from_ns(time.time_ns()), level=level,
                                       message=text, name="launch"))
        return text

    def on_event(ev: Event) -> None:
        text = publish_event(ev)
        if ev.kind != "started" or not options.quiet:
            sup.write_line("launch", text)

    def on_recorder_event(ev: Event) -> None:
        text = publish_event(ev)
        warn(f"[launch] {ev.detail}" if ev.kind == "gave_up" else f"[launch] {text}")

    def on_line(node: str, stream: str, line: str) -> None:
        live_bus.publish("log", fg.Log(timestamp=fg.Time.from_ns(time.time_ns()),
                                       level=log_level(line, stream), message=line, name=node))

    # with a recorder, a node's first publication waits (<= 2 s) until the recorder's
    # subscriptions reached it, so its first messages are recorded
    wait = ["--wait-for-recorder", "2"] if recorder is not None else []
    specs = [dataclasses.replace(s, argv=[*s.argv, *sessions.args(s.name)])
             for s in process_specs(launch, planned, wait)]
    if launch.spec.foxglove and not any(n.type == FOXGLOVE for n in launch.spec.nodes):
        specs.append(ProcessSpec(
            name=FOXGLOVE,
            argv=[sys.executable, "-m", "stack.nodes.foxglove_bridge", "--name",
                  FOXGLOVE, "--namespace", ns, "--params-json", "{}",
                  *sessions.args(FOXGLOVE)],
        ))
    out: IO[str] = sys.stdout if not options.quiet else open("/dev/null", "w")  # noqa: SIM115
    sup = Supervisor(specs, on_event=on_event, on_line=on_line, out=out, prefork=prefork)
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def on_signal(signum: int, frame: Any) -> None:
        sup.request_stop(f"stopped by {signal.Signals(signum).name}", "signal")

    for s in previous:
        signal.signal(s, on_signal)
    if recorder is not None:
        recorder.watch(counts=lambda: monitor.counts, on_event=on_recorder_event,
                       stop_graph=lambda why: sup.request_stop(why, "recorder"))
    watcher = threading.Thread(target=_watch, args=(monitor, sup, options), daemon=True)
    watcher.start()
    t_stop = time.monotonic()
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
        unregister_hub(hub_file)
        sessions.close()
    if sys.stdout.isatty():
        sys.stderr.write("\r\033[K")
    return GraphRun(
        launch=launch, reason=outcome.reason, restarts=dict(outcome.restarts), monitor=monitor,
        wall_time_s=t_stop - options.started,
        recording=recorder.summary() if recorder else None,
    )


def _watch(monitor: RunMonitor, sup: Supervisor, options: GraphOptions) -> None:
    """Print the live status line; stop the graph at the mission's end or the timeout."""
    tty = sys.stdout.isatty()
    last = 0.0
    while not monitor.final.wait(0.25):
        if options.timeout_s and time.monotonic() - options.started > options.timeout_s:
            sup.request_stop(f"timed out after {options.timeout_s:g} s", "timeout")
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
    sup.request_stop(f"mission {s.outcome}" + (f": {s.reason}" if s.reason else ""), "mission")
