"""``antfield bench bus``: what the process graph must reach, measured in one run.

1. **raw**: Zenoh ping-pong between this process and a child process on loopback (plain
   ``zenoh`` sessions, the bus's peer configuration, a scan-sized ping and a
   command-sized pong echoed inside the child's callback): the baseline round trip.
2. **scan -> cmd**: a real controller process (wall clock, scheduled as the demo's
   launch file schedules it: ``SCHED_FIFO`` 50 where permitted) on the bench's hub session;
   the bench plays sensor and rover (a planned path, odometry at 50 Hz moving along it,
   LiDAR scans of the world at 10 Hz) and times each scan's publication to the arrival
   of the first velocity command the controller computed after it (the command's own
   stamp is later than the scan's publication; arrival is the Zenoh callback's time).
3. **jitter**: ``antfield launch`` of the demo graph at a real-time factor of 1 (the
   controller at 20 Hz of sim time), pinned to 2 cores. Jitter is the deviation of
   each period between consecutive tick starts from ``1 / rate``, ``|t[k] - t[k-1] -
   T|``, in the node's own time base: the sim-time view from the commands' stamps (the
   node time each tick started at, free of bus latency, divided by the clock's rate),
   and the wall-time view from the controller's own ``jitter_wall`` (tick-start wall
   time x rate) in node/status; beside a bare 20 Hz sleep loop in this process under
   the same load. A breakdown separates ticks that answered a scan from timer ticks
   and shows the sensor simulator's own scan period jitter and scan stamp -> tick.
4. **start / stop**: the same launch: its start to the first velocity command seen on
   the bus, and SIGINT to the launcher until the launcher and every node process are
   gone; beside the child of (1) (start to its first answer, SIGINT to exit).

With ``--security`` the same run also measures, for the cost of Zenoh's own security
(docs/security.md), the raw round trip with both sessions on mutually authenticated TLS
with passwords and generated access-control rules, and (with the graph part)
``demo_secure.yaml`` the way it measures the demo, observed as the read-only ``tools``
subject; each secured figure has its plain one as its baseline.

Each part prints the share of the CPU the host took while it measured (``steal`` in
``/proc/stat``): on a shared VM the latencies and the jitter move with it.

Everything listens on 127.0.0.1 only and every process is stopped by PID.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tools.bench import _report as report
from tools.bench._host import StealMeter

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "launch" / "demo.yaml"
DEMO_SECURE = ROOT / "scenarios" / "launch" / "demo_secure.yaml"
PING, PONG = "bench_ping", "bench_pong"
"""The raw round trip's two subjects when it is secured."""
SCENARIO = ROOT / "scenarios" / "dynamic.yaml"
NAMESPACE = "benchbus"
FAST_RETRY = "connect/retry:{period_init_ms: 20, period_max_ms: 50, period_increase_factor: 1}"

GOAL_SCAN_TO_CMD_P99_MS = 5.0
GOAL_SCAN_TO_CMD_RATIO = 3.0
GOAL_JITTER_P99_MS = 2.0
GOAL_FIRST_CMD_S = 3.0
GOAL_STOP_S = 2.0


# --- helpers ------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stats_ms(values_ms: Sequence[float]) -> dict[str, float]:
    if not values_ms:
        return {"n": 0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    a = np.asarray(values_ms, dtype=np.float64)
    return {"n": int(a.size), "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())}


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def _stop_pid(proc: subprocess.Popen[bytes], timeout_s: float = 3.0) -> None:
    """SIGINT a child by PID, SIGKILL it if it is still there after ``timeout_s``."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(2.0)


def _alive(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False
    return state not in ("Z", "X")


def _children(pid: int) -> list[int]:
    """Every descendant of ``pid`` (from /proc): the launcher's recorder and prefork
    template, and the nodes the template forked."""
    out: list[int] = []
    todo = [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*/children"):
            with contextlib.suppress(OSError):
                kids = [int(c) for c in task.read_text().split()]
                out += kids
                todo += kids
    return out


def _own_figures(counters: dict[str, Any]) -> dict[str, dict[str, float]]:
    """The controller's own timing figures from its node/status (``NAME_us.p99``), in ms."""
    out: dict[str, dict[str, float]] = {}
    for key, value in counters.items():
        name, sep, stat = key.rpartition("_us.")
        if sep:
            out.setdefault(name, {})[stat] = round(value / 1e3, 3)
    return out


def _two_cores() -> None:
    """In a child before exec: run on (at most) the first two CPUs we may use."""
    with contextlib.suppress(AttributeError, OSError):
        cpus = sorted(os.sched_getaffinity(0))[:2]
        os.sched_setaffinity(0, cpus)


# --- 1. raw Zenoh ping-pong --------------------------------------------------------------------


def pong_main(hub: str, config: str | None = None) -> int:
    """The child of the raw round trip: answer every ping on ``bench/pong`` at once
    (``config``: the secured session's Zenoh configuration file)."""
    import zenoh

    from stack.transport.config import TransportConfig, load_config_file

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda s, f: stop.set())
    signal.signal(signal.SIGTERM, lambda s, f: stop.set())
    conf = (load_config_file(Path(config)) if config else
            TransportConfig(connect=(hub,), cfg=(FAST_RETRY,)).to_zenoh())
    with zenoh.open(conf) as session:
        pub = session.declare_publisher(
            f"antfield/{NAMESPACE}/bench/pong",
            congestion_control=zenoh.CongestionControl.BLOCK, express=True,
        )
        pad = b"p" * 96  # a velocity command's JSON is about this long

        def on_ping(sample: Any) -> None:
            pub.put(sample.payload.to_bytes()[:8] + pad)

        session.declare_subscriber(f"antfield/{NAMESPACE}/bench/ping", on_ping)
        while not stop.wait(0.05):
            pass
    return 0


def _secured_raw(keys_dir: Path, hub: str) -> tuple[Any, Path]:
    """The ping side's ``zenoh.Config`` and the pong child's config file, both on TLS
    with mutual authentication, passwords and access-control rules for the two keys."""
    from stack.security.acl import AccessPolicy, node_subject
    from stack.security.keys import init_keys
    from stack.security.session import SessionSecurity
    from stack.transport.config import TransportConfig, write_config

    keys = init_keys(keys_dir, [PING, PONG])
    access = AccessPolicy((node_subject(PING, NAMESPACE, ["bench/ping"], ["bench/pong"]),
                           node_subject(PONG, NAMESPACE, ["bench/pong"], ["bench/ping"])))
    sec = SessionSecurity(keys, access=access)
    ping = sec.apply(TransportConfig(listen=(hub,), connect=()).to_zenoh(), PING)
    pong = sec.apply(TransportConfig(connect=(hub,), listen=("tls/127.0.0.1:0",),
                                     cfg=(FAST_RETRY,)).to_zenoh(), PONG)
    return ping, write_config(pong, keys_dir / f"{PONG}.json5")


def bench_raw(n: int, rate_hz: float, payload_size: int,
              secured: Path | None = None) -> dict[str, Any]:
    """Round trips of ``n`` pings (``payload_size`` bytes) to a child process and back;
    ``secured``: a key folder to make, and both sessions secured (module doc)."""
    import zenoh

    from stack.transport.config import TransportConfig

    port = _free_port()
    hub = f"{'tls' if secured else 'tcp'}/127.0.0.1:{port}"
    child_conf: list[str] = []
    if secured is not None:
        conf, child_file = _secured_raw(secured, hub)
        child_conf = [str(child_file)]
    else:
        conf = TransportConfig(listen=(hub,), connect=()).to_zenoh()
    session: Any = zenoh.open(conf)
    arrivals: dict[int, int] = {}
    got = threading.Event()

    def on_pong(sample: Any) -> None:
        t = time.perf_counter_ns()
        arrivals[int.from_bytes(sample.payload.to_bytes()[:8], "little")] = t
        got.set()

    pub = session.declare_publisher(
        f"antfield/{NAMESPACE}/bench/ping",
        congestion_control=zenoh.CongestionControl.BLOCK, express=True,
    )
    sub = session.declare_subscriber(f"antfield/{NAMESPACE}/bench/pong", on_pong)
    body = b"s" * max(payload_size - 8, 0)
    t_spawn = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "tools.bench.bus", "--pong", hub, *child_conf],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        process_group=0,
    )
    rtts: list[float] = []
    lost = 0
    start_s = stop_s = math.nan
    try:
        deadline = time.perf_counter() + 20.0
        seq = 1 << 40
        while not arrivals:  # warm-up: ping until the child answers
            if time.perf_counter() > deadline or child.poll() is not None:
                err = child.stderr.read().decode() if child.stderr and child.poll() else ""
                raise RuntimeError(f"bench bus: the ping-pong child never answered {err}")
            pub.put(seq.to_bytes(8, "little") + body)
            got.wait(0.01)
        start_s = time.perf_counter() - t_spawn
        for _ in range(20):  # let the route settle
            pub.put(seq.to_bytes(8, "little") + body)
            time.sleep(0.005)
        period = 1.0 / rate_hz
        next_t = time.perf_counter()
        for i in range(n):
            got.clear()
            t0 = time.perf_counter_ns()
            pub.put(i.to_bytes(8, "little") + body)
            if got.wait(1.0) and i in arrivals:
                rtts.append((arrivals[i] - t0) / 1e6)
            else:
                lost += 1
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
        t_int = time.perf_counter()
        os.kill(child.pid, signal.SIGINT)
        child.wait(5.0)
        stop_s = time.perf_counter() - t_int
    finally:
        _stop_pid(child)
        sub.undeclare()
        pub.undeclare()
        session.close()
    return {**_stats_ms(rtts), "lost": lost, "payload_bytes": payload_size,
            "child_start_s": start_s, "child_stop_s": stop_s, "secured": secured is not None}


# --- 2. scan -> velocity command through a controller process -----------------------------------


class _Route:
    """A pose moving along a polyline at a constant speed (the bench's stand-in rover)."""

    def __init__(self, pts: Any, speed: float) -> None:
        self.pts = np.asarray(pts, dtype=np.float64)
        seg = np.hypot(*np.diff(self.pts, axis=0).T)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.speed = speed

    def at(self, t: float) -> tuple[float, float, float]:
        s = min(t * self.speed, float(self.cum[-1]) - 1e-6)
        i = int(np.searchsorted(self.cum, s, side="right") - 1)
        i = min(max(i, 0), len(self.pts) - 2)
        a, b = self.pts[i], self.pts[i + 1]
        f = (s - self.cum[i]) / max(self.cum[i + 1] - self.cum[i], 1e-9)
        xy = a + f * (b - a)
        return float(xy[0]), float(xy[1]), math.atan2(b[1] - a[1], b[0] - a[0])


def bench_scan_to_cmd(
    n_scans: int, controller: str, scan_hz: float, realtime: int = 0
) -> dict[str, Any]:
    """Scans at ``scan_hz`` into a controller process (``SCHED_FIFO`` at ``realtime``, as
    the demo's launch file runs it; 0: normal); scan publication -> command arrival."""
    from robot_sim.world import World
    from stack.launch.prefork import child_setup
    from stack.maps.scenario import load_scenario
    from stack.messages import antfield as af
    from stack.messages.convert import goal_from, odometry_from, path_from_plan, scan_from
    from stack.messages.topics import CMD_VEL, GOAL, NODE_STATUS, ODOM, PATH, SCAN
    from stack.nav.interfaces import Pose2D, Velocity
    from stack.nav.planners import run_planner
    from stack.transport.config import TransportConfig
    from stack.transport.samples import RawSample, Sample
    from stack.transport.zenoh_bus import ZenohBus

    sc = load_scenario(str(SCENARIO))
    spec = sc.spec
    assert spec is not None
    plan = run_planner("astar", sc.grid, sc.start, sc.goal)
    route = _Route(plan.path_m, 0.8 * spec.rover.max_speed_m_s)
    world = World(sc.grid, spec.world.to_world_spec(spec.sim.seed))
    lidar = spec.lidar.build(spec.sim.seed)
    hub = f"tcp/127.0.0.1:{_free_port()}"
    bus = ZenohBus(TransportConfig(listen=(hub,), connect=()), NAMESPACE)
    bus.advertise(SCAN, ODOM, GOAL, PATH)
    cmds: list[tuple[int, int]] = []  # (received_ns, stamp_ns)
    lock = threading.Lock()

    def on_cmd(raw: RawSample) -> None:
        try:
            stamp = int(json.loads(raw.payload)["stamp_ns"])
        except (ValueError, KeyError, TypeError):
            return
        with lock:
            cmds.append((raw.received_ns, stamp))

    status: dict[str, Any] = {}

    def on_status(s: Sample[af.NodeStatus]) -> None:
        if s.msg.node == "controller":
            status.update(s.msg.counters)

    bus.subscribe_raw(bus.key(CMD_VEL), on_cmd, queue_size=100_000)
    bus.subscribe(NODE_STATUS, on_status)
    params = {"scenario": str(SCENARIO), "controller": controller, "input_timeout_s": 1.0}
    argv = [sys.executable, "-m", "stack.nodes.controller", "--name", "controller",
            "--namespace", NAMESPACE, "--params-json", json.dumps(params), "--connect", hub]
    proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, process_group=0,
                            preexec_fn=lambda: child_setup(realtime=realtime))
    gx, gy = sc.grid.centre(sc.goal)
    t_route = time.monotonic()

    def pose() -> Pose2D:
        x, y, yaw = route.at(time.monotonic() - t_route)
        return Pose2D(x, y, yaw)

    def send_odom() -> None:
        bus.publish(ODOM, odometry_from(pose(), Velocity(route.speed), time.time_ns()))

    def send_scan() -> int:
        p = pose()
        data = lidar.scan(world, p, time.monotonic() - t_route)
        msg = scan_from(data, time.time_ns(), sensor_pose=p)
        t = time.time_ns()
        bus.publish(SCAN, msg)
        return t

    latencies: list[float] = []
    missed = 0
    steal = math.nan
    try:
        deadline = time.monotonic() + 20.0
        nodes: list[Any] = []
        while not any(e.name == "controller" for e in nodes):
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("bench bus: the controller process did not come up")
            nodes = bus.list_nodes(0.2, namespace=NAMESPACE)
        bus.publish(GOAL, goal_from((gx, gy), time.time_ns(),
                                    tolerance_m=spec.sim.goal_tolerance_m, goal_id=1))
        bus.publish(PATH, path_from_plan(plan, time.time_ns(), goal_id=1))
        t_route = time.monotonic()
        period = 1.0 / scan_hz
        odom_period = 0.02
        next_scan = time.monotonic()
        warm_left: int | None = None
        while warm_left is None or warm_left > 0:
            # warm-up on the timed scans' own schedule until the controller drives, then
            # one more second of it, so its grid has locked onto the scans' phase
            if time.monotonic() > deadline:
                raise RuntimeError("bench bus: the controller never commanded")
            send_odom()
            send_scan()
            if warm_left is None and cmds:
                warm_left = round(scan_hz)
            elif warm_left is not None:
                warm_left -= 1
            next_scan += period
            time.sleep(max(0.0, next_scan - time.monotonic()))
        scans: list[int] = []
        next_odom = next_scan - period / 2
        meter = StealMeter()
        for _ in range(n_scans):
            while True:
                now = time.monotonic()
                if next_odom < next_scan and now >= next_odom:
                    send_odom()
                    next_odom += odom_period
                    continue
                if now >= next_scan:
                    break
                time.sleep(max(0.0, min(next_scan, next_odom) - now))
            scans.append(send_scan())
            next_scan += period
            next_odom = max(next_odom, next_scan - period + odom_period / 2)
        steal = meter.percent
        time.sleep(0.2)
        time.sleep(1.2)  # one more node/status with the controller's own figures
        with lock:
            got = sorted(cmds)
        j = 0
        for k, t_pub in enumerate(scans):
            t_next = scans[k + 1] if k + 1 < len(scans) else t_pub + round(period * 1e9)
            while j < len(got) and got[j][0] < t_pub:
                j += 1
            first = next((c for c in got[j:] if c[1] >= t_pub), None)
            if first is None or first[0] >= t_next:
                missed += 1
            else:
                latencies.append((first[0] - t_pub) / 1e6)
    finally:
        _stop_pid(proc)
        bus.close()
    return {**_stats_ms(latencies), "missed": missed, "controller": controller,
            "scan_hz": scan_hz, "steal_percent": steal, "realtime": realtime,
            "controller_reported": _own_figures(status),
            "controller_counters": {k: v for k, v in status.items() if "_us." not in k}}


# --- 3 and 4. the demo graph: jitter, start and stop ----------------------------------------------


def _bare_loop(stop: threading.Event, period_s: float, out: list[float]) -> None:
    """A 20 Hz sleep loop with nothing to do: the timer floor under the same load."""
    nxt = time.perf_counter() + period_s
    last = None
    while not stop.is_set():
        time.sleep(max(0.0, nxt - time.perf_counter()))
        now = time.perf_counter()
        if last is not None:
            out.append(now - last)
        last = now
        nxt += period_s
        if nxt < now:
            nxt = now + period_s


def bench_graph(
    launch_file: Path, run_s: float, rate_hz: float, extra: Sequence[str] = (),
    keys_dir: Path | None = None,
) -> dict[str, Any]:
    """Launch the graph at speed 1, time its first command, its ticks, and its Ctrl-C;
    ``keys_dir``: the graph is secured with this key folder (made here), and the bench
    watches it as the read-only tools subject."""
    from stack.launch.spec import load_launch
    from stack.messages import antfield as af
    from stack.messages.topics import CLOCK, CMD_VEL, GOAL, MAP, NODE_STATUS, ODOM, PATH, SCAN
    from stack.transport.config import TransportConfig
    from stack.transport.liveliness import NodeEvent
    from stack.transport.samples import RawSample, Sample
    from stack.transport.zenoh_bus import ZenohBus

    overrides = {"speed": "1", **({"keys": str(keys_dir)} if keys_dir else {})}
    spec = load_launch(launch_file, overrides).spec
    ns = spec.namespace
    port = _free_port()
    hub = f"tcp/127.0.0.1:{port}"
    out_dir = tempfile.mkdtemp(prefix="antfield-bench-bus-")
    argv = [sys.executable, "-m", "tools.cli", "launch", str(launch_file), "speed:=1",
            "--port", str(port), "--quiet", "--out", out_dir, *extra]
    if launch_file in (DEMO, DEMO_SECURE) and not any(
            a.startswith("--record") or a == "--no-record" for a in extra):
        argv += ["--record", str(Path(out_dir) / "bench.mcap")]  # as recorded, not in runs/
    if keys_dir is not None:
        from stack.security.acl import LAUNCHER, RECORDER, TOOLS
        from stack.security.keys import init_keys
        from stack.security.session import SessionSecurity

        keys = init_keys(keys_dir, [LAUNCHER, RECORDER, TOOLS, *(n.name for n in spec.nodes)])
        argv.append(f"keys:={keys_dir}")
        # a peer as the tools subject, not tools.json5's client: it must be up before the
        # launcher's hub is, to see the first command (a client fails to open without it)
        tls_hub = f"tls/127.0.0.1:{port}"
        bus = ZenohBus(SessionSecurity(keys).apply(TransportConfig(
            connect=(tls_hub,), listen=("tls/127.0.0.1:0",), cfg=(FAST_RETRY,)).to_zenoh(),
            TOOLS), ns)
    else:
        bus = ZenohBus(TransportConfig(connect=(hub,), cfg=(FAST_RETRY,)), ns)
    cmds: list[tuple[int, int]] = []
    first = threading.Event()
    rate = {"speed": 1.0}
    pids: dict[str, int] = {}
    status: dict[str, Any] = {}
    lock = threading.Lock()

    def on_cmd(raw: RawSample) -> None:
        first.set()
        try:
            stamp = int(json.loads(raw.payload)["stamp_ns"])
        except (ValueError, KeyError, TypeError):
            return
        with lock:
            cmds.append((raw.received_ns, stamp))

    def on_clock(s: Sample[af.Clock]) -> None:
        rate["speed"] = s.msg.rate or 1.0

    def on_status(s: Sample[af.NodeStatus]) -> None:
        if s.msg.pid:
            pids[s.msg.node] = s.msg.pid
        if s.msg.node == "controller":
            status.update(s.msg.counters)

    scans: list[tuple[int, int]] = []

    def on_scan(raw: RawSample) -> None:
        try:
            stamp = int(json.loads(raw.payload)["timestamp"]["sec"]) * 10**9 + int(
                json.loads(raw.payload)["timestamp"]["nsec"])
        except (ValueError, KeyError, TypeError):
            return
        with lock:
            scans.append((raw.received_ns, stamp))

    seen: dict[str, float] = {}  # start breakdown: s after the launch each thing was first seen

    def mark(what: str) -> None:
        if what not in seen:
            seen[what] = (time.time_ns() - t0) / 1e9

    def on_node(e: NodeEvent) -> None:
        if e.alive:
            mark(f"node {e.name}")

    for topic in (PATH, GOAL, MAP, ODOM, SCAN):
        bus.subscribe_raw(bus.key(topic), lambda raw, t=topic.name: mark(f"first {t}"),
                          queue_size=10)
    bus.watch_nodes(on_node, namespace=ns)
    bus.subscribe_raw(bus.key(CMD_VEL), on_cmd, queue_size=100_000)
    bus.subscribe_raw(bus.key(SCAN), on_scan, queue_size=100_000)
    bus.subscribe(CLOCK, on_clock)
    bus.subscribe(NODE_STATUS, on_status, queue_size=1000)
    t0 = time.time_ns()
    proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, process_group=0, preexec_fn=_two_cores)
    known: set[int] = set()
    bare: list[float] = []
    stop_bare = threading.Event()
    result: dict[str, Any] = {"launch": " ".join(argv[3:])}
    try:
        if not first.wait(30.0):
            raise RuntimeError("bench bus: no velocity command within 30 s of the launch")
        with lock:
            result["first_cmd_s"] = (cmds[0][0] - t0) / 1e9
            n0 = len(cmds)
        result["start_breakdown_s"] = dict(sorted(seen.items(), key=lambda kv: kv[1]))
        loop = threading.Thread(target=_bare_loop, args=(stop_bare, 1.0 / rate_hz, bare),
                                daemon=True)
        loop.start()
        meter = StealMeter()
        end = time.monotonic() + run_s
        while time.monotonic() < end and proc.poll() is None:
            known.update(_children(proc.pid))
            time.sleep(0.1)
        stop_bare.set()
        result["steal_percent"] = meter.percent
        loop.join(1.0)
        known.update(_children(proc.pid))
        known.update(p for p in pids.values() if p)
        with lock:
            window = list(cmds[n0:])
            scan_window = list(scans)
        if proc.poll() is not None:
            raise RuntimeError(f"bench bus: the launcher ended early (exit {proc.returncode})")
        t_int = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        gone_nodes = math.nan
        while time.monotonic() - t_int < 10.0:
            alive = [p for p in known if _alive(p)]
            if not alive and math.isnan(gone_nodes):
                gone_nodes = time.monotonic() - t_int
            if not alive and proc.poll() is not None:
                break
            time.sleep(0.005)
        result["stop_s"] = time.monotonic() - t_int
        result["nodes_gone_s"] = gone_nodes
        result["launcher_exit"] = proc.poll()
        result["processes"] = len(known) + 1
    finally:
        stop_bare.set()
        for pid in [proc.pid, *known]:
            if _alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(3.0)
        bus.close()
        shutil.rmtree(out_dir, ignore_errors=True)
    nominal = 1.0 / rate_hz
    stamps = np.asarray([s for _, s in window], dtype=np.float64) / 1e9 / rate["speed"]
    periods = np.diff(stamps)
    gaps = int(np.sum(periods > 3 * nominal))
    periods = periods[periods <= 3 * nominal]
    jitter = np.abs(periods - nominal) * 1e3
    bare_j = np.abs(np.asarray(bare) - nominal) * 1e3
    result["jitter"] = {**_stats_ms(list(jitter)), "gaps": gaps, "rate_hz": rate_hz,
                        "speed": rate["speed"]}
    result["breakdown"] = _tick_breakdown(window, scan_window, rate["speed"], nominal)
    result["bare_loop_jitter"] = _stats_ms(list(bare_j))
    result["controller_reported"] = _own_figures(status)
    return result


def _tick_breakdown(
    cmds: Sequence[tuple[int, int]], scans: Sequence[tuple[int, int]], speed: float,
    nominal_s: float,
) -> dict[str, Any]:
    """Where the period jitter comes from: ticks that answer a scan (their command's stamp
    within half a period after a scan's stamp) against timer ticks, the scans' own period
    jitter (the sensor simulator's loop) and the scan stamp -> tick delay, all in node time
    scaled to wall seconds (``/ speed``); ``arrival`` views use this process's receive times."""
    if len(cmds) < 3 or len(scans) < 3:
        return {}
    c_stamp = np.asarray([s for _, s in cmds], dtype=np.float64) / 1e9 / speed
    c_rx = np.asarray([r for r, _ in cmds], dtype=np.float64) / 1e9
    s_stamp = np.asarray(sorted(s for _, s in scans), dtype=np.float64) / 1e9 / speed
    s_rx = np.asarray(sorted(r for r, _ in scans), dtype=np.float64) / 1e9
    idx = np.searchsorted(s_stamp, c_stamp, side="right") - 1
    ok = idx >= 0
    since = np.where(ok, c_stamp - s_stamp[np.clip(idx, 0, None)], np.inf)
    on_scan = since < nominal_s / 2
    dev = np.abs(np.diff(c_stamp) - nominal_s) * 1e3
    keep = np.diff(c_stamp) <= 3 * nominal_s
    scan_nominal = 2 * nominal_s
    sdiff = np.diff(s_stamp)
    sdev = np.abs(sdiff[sdiff <= 3 * scan_nominal] - scan_nominal) * 1e3
    rx_dev = np.abs(np.diff(c_rx) - nominal_s) * 1e3
    srx = np.diff(s_rx)
    return {
        "ticks_on_scan": int(on_scan.sum()),
        "ticks_on_timer": int((~on_scan).sum()),
        "jitter_into_scan_tick": _stats_ms(list(dev[keep & on_scan[1:]])),
        "jitter_into_timer_tick": _stats_ms(list(dev[keep & ~on_scan[1:]])),
        "scan_stamp_to_tick": _stats_ms(list(since[on_scan] * 1e3)),
        "scan_period_jitter": _stats_ms(list(sdev)),
        "scan_arrival_jitter": _stats_ms(
            list(np.abs(srx[srx <= 3 * scan_nominal] - scan_nominal) * 1e3)),
        "cmd_arrival_jitter": _stats_ms(list(rx_dev[rx_dev <= 2e3 * nominal_s])),
    }


# --- the command -----------------------------------------------------------------------------


def run_all(args: argparse.Namespace) -> dict[str, Any]:
    from robot_sim.world import World
    from stack.maps.scenario import load_scenario
    from stack.messages.convert import scan_from
    from stack.messages.topics import SCAN, encode
    from stack.nav.interfaces import Pose2D

    sc = load_scenario(str(SCENARIO))
    assert sc.spec is not None
    lidar = sc.spec.lidar.build(0)
    world = World(sc.grid, sc.spec.world.to_world_spec(0))
    x, y = sc.grid.centre(sc.start)
    scan_bytes = len(encode(scan_from(lidar.scan(world, Pose2D(x, y, 0.0), 0.0), 0), SCAN))
    raw = bench_raw(args.pings, 50.0, scan_bytes)
    realtime = args.controller_realtime
    if realtime is None:
        from stack.launch.spec import load_launch

        nodes = load_launch(DEMO).spec.nodes
        realtime = next((n.realtime for n in nodes if n.type == "controller"), 0)
    s2c = (bench_scan_to_cmd(args.scans, args.controller, 10.0, realtime)
           if "scan" in args.only else {})
    s2c["scan_bytes"] = scan_bytes
    graph = (bench_graph(Path(args.launch), args.graph_s, 20.0, args.launch_arg)
             if "graph" in args.only else {})
    out: dict[str, Any] = {"raw_rtt": raw, "scan_to_cmd": s2c, "graph": graph}
    if args.security:
        keys = Path(tempfile.mkdtemp(prefix="antfield-bench-keys-"))
        try:
            out["secure_raw_rtt"] = bench_raw(args.pings, 50.0, scan_bytes, keys / "raw")
            out["secure_graph"] = (bench_graph(DEMO_SECURE, args.graph_s, 20.0,
                                               args.launch_arg, keys / "graph")
                                   if "graph" in args.only else {})
        finally:
            shutil.rmtree(keys, ignore_errors=True)
    return out


def _verdicts(r: dict[str, Any]) -> list[dict[str, Any]]:
    raw, s2c, g = r["raw_rtt"], r["scan_to_cmd"], r["graph"]
    rows = [
        {"what": "raw Zenoh round trip p50", "value": raw["p50_ms"], "unit": "ms",
         "goal": None, "baseline": raw["p50_ms"]},
        {"what": "raw Zenoh round trip p99", "value": raw["p99_ms"], "unit": "ms",
         "goal": None, "baseline": raw["p99_ms"]},
    ]
    if "p50_ms" in s2c:
        rows += [
            {"what": "scan -> cmd_vel p50", "value": s2c["p50_ms"], "unit": "ms",
             "goal": None, "baseline": raw["p50_ms"]},
            {"what": "scan -> cmd_vel p99", "value": s2c["p99_ms"], "unit": "ms",
             "goal": min(GOAL_SCAN_TO_CMD_P99_MS, GOAL_SCAN_TO_CMD_RATIO * raw["p99_ms"]),
             "baseline": raw["p99_ms"]},
        ]
    if "jitter" in g:
        rows += [
            {"what": "controller period jitter p99", "value": g["jitter"]["p99_ms"],
             "unit": "ms", "goal": GOAL_JITTER_P99_MS,
             "baseline": g["bare_loop_jitter"]["p99_ms"]},
            {"what": "  same, wall-time view", "unit": "ms", "goal": None,
             "value": g["controller_reported"].get("jitter_wall", {}).get("p99", math.nan),
             "baseline": g["bare_loop_jitter"]["p99_ms"]},
            {"what": "launch -> first cmd_vel", "value": g["first_cmd_s"], "unit": "s",
             "goal": GOAL_FIRST_CMD_S, "baseline": raw["child_start_s"]},
            {"what": "SIGINT -> all processes gone", "value": g["stop_s"], "unit": "s",
             "goal": GOAL_STOP_S, "baseline": raw["child_stop_s"]},
        ]
    sraw, sg = r.get("secure_raw_rtt"), r.get("secure_graph") or {}
    if sraw is not None:
        rows += [
            {"what": "secured: raw round trip p50", "value": sraw["p50_ms"], "unit": "ms",
             "goal": None, "baseline": raw["p50_ms"]},
            {"what": "secured: raw round trip p99", "value": sraw["p99_ms"], "unit": "ms",
             "goal": None, "baseline": raw["p99_ms"]},
            {"what": "secured: session open -> answer", "value": sraw["child_start_s"],
             "unit": "s", "goal": None, "baseline": raw["child_start_s"]},
        ]
    if "jitter" in sg and "jitter" in g:
        rows += [
            {"what": "secured: controller jitter p99", "value": sg["jitter"]["p99_ms"],
             "unit": "ms", "goal": None, "baseline": g["jitter"]["p99_ms"]},
            {"what": "secured: launch -> first cmd_vel", "value": sg["first_cmd_s"],
             "unit": "s", "goal": None, "baseline": g["first_cmd_s"]},
            {"what": "secured: SIGINT -> all gone", "value": sg["stop_s"], "unit": "s",
             "goal": None, "baseline": g["stop_s"]},
        ]
    for row in rows:
        row["ratio"] = _ratio(row["value"], row["baseline"])
        row["pass"] = None if row["goal"] is None else bool(row["value"] < row["goal"])
    return rows


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bus",
        help="Zenoh round trip, scan -> command, controller jitter, launch start/stop",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--pings", type=int, default=300, help="raw round trips (300, at 50 Hz)")
    p.add_argument("--scans", type=int, default=250, help="timed scans at 10 Hz (250)")
    p.add_argument("--controller", default="iapf", help="local planner of the controller")
    p.add_argument("--controller-realtime", type=int, metavar="PRIO",
                   help="SCHED_FIFO priority of the scan -> cmd controller (default: the "
                        "demo launch file's controller; 0: normal scheduling)")
    p.add_argument("--graph-s", type=float, default=15.0,
                   help="wall seconds of the demo graph for the jitter (15)")
    p.add_argument("--launch", type=Path, default=DEMO, help="launch file (the demo)")
    p.add_argument("--launch-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for antfield launch (repeatable), e.g. --no-record")
    p.add_argument("--only", default="raw,scan,graph",
                   help="comma-separated parts to run (raw always runs: it is the baseline)")
    p.add_argument("--security", action="store_true",
                   help="also measure the raw round trip and demo_secure.yaml with Zenoh's "
                   "TLS, passwords and access control, beside the plain figures")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "bus")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    command = report.command_line(args)  # before the options below are normalised
    args.pings = max(20, min(int(args.pings), 3000))
    args.scans = max(20, min(int(args.scans), 600))
    args.graph_s = max(3.0, min(float(args.graph_s), 60.0))
    args.only = {p.strip() for p in str(args.only).split(",")}
    t0 = time.monotonic()
    result = run_all(args)
    rows = _verdicts(result)
    ok = all(r["pass"] is not False for r in rows)
    result["rows"] = rows
    result["pass"] = ok
    result["elapsed_s"] = time.monotonic() - t0
    if args.json:
        print(json.dumps(result, default=float))
    table = report.Table(["measure", "value", "goal", "baseline", "ratio", "result"],
                         [-32, 11, 9, 9, 8, -6])
    for r in rows:
        table.add(r["what"], f"{r['value']:.3f} {r['unit']}",
                  "—" if r["goal"] is None else f"< {r['goal']:.3g}", f"{r['baseline']:.3f}",
                  f"{r['ratio']:.2f}x",
                  "" if r["pass"] is None else ("PASS" if r["pass"] else "FAIL"))
    raw, s2c, g = result["raw_rtt"], result["scan_to_cmd"], result["graph"]
    notes = [f"raw: {raw['n']} pings of {raw['payload_bytes']} B, lost {raw['lost']}"]
    if "n" in s2c:
        notes.append(f"scan->cmd: {s2c['n']} scans ({s2c['controller']}, realtime priority "
                     f"{s2c['realtime'] or 'none'}), missed {s2c['missed']}, host took "
                     f"{s2c['steal_percent']:.1f}% of the CPU, "
                     f"controller's own figures {s2c['controller_reported']}")
    if "jitter" in g:
        notes.append(f"graph: jitter over {g['jitter']['n']} periods (gaps "
                     f"{g['jitter']['gaps']}), host took {g['steal_percent']:.1f}% of the CPU, "
                     f"bare loop {g['bare_loop_jitter']['n']}; nodes gone "
                     f"{g['nodes_gone_s']:.2f} s, launcher exit {g['launcher_exit']}; "
                     f"controller {g['controller_reported']}")
    if "secure_raw_rtt" in result:
        sr = result["secure_raw_rtt"]
        notes.append(f"secured (mTLS + usrpwd + access control, same run): raw {sr['n']} "
                     f"pings, lost {sr['lost']}; graph demo_secure.yaml"
                     + (f", jitter over {result['secure_graph']['jitter']['n']} periods, "
                        f"launcher exit {result['secure_graph']['launcher_exit']}"
                        if "jitter" in (result.get("secure_graph") or {}) else " not run"))
    notes.append(f"baselines: raw round trip; bare 20 Hz sleep loop; ping-pong child start "
                 f"and stop. {result['elapsed_s']:.0f} s. {'PASS' if ok else 'FAIL'}")
    if not args.json:
        print(table.text())
        print("\n".join(notes))
    if args.markdown:
        from stack.maps.scenario import load_scenario

        spec = load_scenario(str(SCENARIO)).spec
        seed = spec.sim.seed if spec is not None else 0
        launch = Path(args.launch).resolve()
        shown = launch.relative_to(ROOT) if launch.is_relative_to(ROOT) else launch
        report.write(args, table.markdown() + "\n\n" + "\n".join(f"- {n}" for n in notes),
                     command=command,
                     seeds=f"scan -> cmd: the world and LiDAR of "
                     f"`{SCENARIO.relative_to(ROOT)}` with its sim seed {seed}; the graph: "
                     f"the seeds of `{shown}` and its scenario.")
    return 0 if ok else 1


if __name__ == "__main__":
    if len(sys.argv) in (3, 4) and sys.argv[1] == "--pong":
        sys.exit(pong_main(*sys.argv[2:]))
    print("usage: antfield bench bus [--json]", file=sys.stderr)
    sys.exit(2)
