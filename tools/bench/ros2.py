"""``antfield bench ros2``: what the ROS 2 bridge adds, scan -> ``/scan`` and ROS 2
``/cmd_vel`` -> the rover's ``cmd_vel``, and its CPU at the demo's rates.

The bridge runs as its own process (``python -m stack.nodes.ros2_bridge``, on sim time),
as the launcher starts it; this process holds the graph's side (a Zenoh bus publishing
the demo's traffic: a scan of the scenario's LiDAR at 10 Hz, odometry at 50 Hz, commands
at 20 Hz and the clock at 20 Hz, times ``--speed``, and the map once) and a ROS 2 side
written from rmw_zenoh's design document (a plain Zenoh session on the data key
expressions). All on loopback; processes on one host share CLOCK_MONOTONIC, so a send
time here and an arrival time there compare.

- scan -> ``/scan``: bus publish -> the CDR sample at the ROS 2 side (its header stamp
  names the scan), against the baseline of the same scan to a plain bus subscription on
  another session (decoded), measured in the same run: the bridge's decode, conversion,
  CDR and second hop are the difference.
- ``/cmd_vel`` -> rover: a ROS 2 Twist put with rmw_zenoh's attachment -> the ``cmd_vel``
  at a bus subscription (the rover's), with the bridge on ``teleop: true``; the baseline
  is a bus publish of the same command to the same subscription.
- CPU: the bridge process's user + system time over the scan phase (teleop off, every
  outbound topic flowing), as a share of one core.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import queue
import statistics
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages.convert import grid_from, scan_from
from stack.messages.topics import CLOCK, CMD_VEL, MAP, ODOM, SCAN
from stack.nav.interfaces import Pose2D, ScanData
from stack.ros2 import convert as rc
from stack.ros2.attachment import Attachment
from stack.ros2.names import topic_keyexpr
from stack.transport.config import TransportConfig
from stack.transport.samples import Sample
from stack.transport.zenoh_bus import ZenohBus
from tools.bench import _report as report

SCENARIO = "scenarios/dynamic.yaml"
NAMESPACE = "bench"
T0 = 1_000_000_000_000
RATES_HZ = {"scan": 10.0, "odom": 50.0, "cmd_vel": 20.0, "clock": 20.0}
"""The demo graph's rates at a real-time factor of 1 (sensor_sim, rover, controller)."""
_Z: Any = zenoh


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stats(lat_ms: list[float], sent: int) -> dict[str, float]:
    if not lat_ms:
        return {"n": 0, "lost": sent, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    q = statistics.quantiles(lat_ms, n=100, method="inclusive") if len(lat_ms) > 1 else lat_ms * 99
    return {"n": len(lat_ms), "lost": sent - len(lat_ms), "p50_ms": statistics.median(lat_ms),
            "p99_ms": q[98], "max_ms": max(lat_ms)}


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Bridge:
    """The bridge as its own process, stopped by its PID."""

    def __init__(self, endpoint: str, teleop: bool) -> None:
        params = json.dumps({"teleop": teleop, "scenario": SCENARIO})
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "stack.nodes.ros2_bridge", "--namespace", NAMESPACE,
             "--use-sim-time", "--params-json", params, "--connect", endpoint,
             "--log-level", "WARNING"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def close(self) -> str:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.stderr.read() if self.proc.stderr else ""


class _Graph:
    """The graph's side: one bus publishing the demo's traffic at its rates."""

    def __init__(self, endpoint: str, speed: float) -> None:
        self.bus = ZenohBus(TransportConfig(listen=(endpoint,), connect=()), NAMESPACE)
        sc = load_scenario(SCENARIO)
        self.map = grid_from(sc.grid, T0)
        beams = sc.spec.lidar.beams if sc.spec is not None else 360
        rng = np.random.default_rng(0)
        self.ranges = rng.uniform(0.2, 9.0, beams).astype(np.float32)
        self.ranges[self.ranges > 8.0] = np.inf
        self.speed = speed
        self.scan_sent: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def scan(self, stamp_ns: int) -> Any:
        inc = 2 * math.pi / len(self.ranges)
        return scan_from(ScanData(self.ranges, -math.pi, inc, 8.0), stamp_ns,
                         sensor_pose=Pose2D(1.0, 2.0, 0.5))

    def start(self, duration_s: float, *, with_cmd: bool) -> None:
        self.bus.publish(MAP, self.map)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, args=(duration_s, with_cmd),
                                        daemon=True)
        self._thread.start()

    def _run(self, duration_s: float, with_cmd: bool) -> None:
        periods = {k: 1.0 / (v * (self.speed if k != "clock" else 1.0))
                   for k, v in RATES_HZ.items()}
        if not with_cmd:
            periods.pop("cmd_vel")
        t0 = time.monotonic()
        due = dict.fromkeys(periods, t0)
        i = 0
        while not self._stop.is_set() and time.monotonic() - t0 < duration_s:
            now = time.monotonic()
            for k in periods:
                if now < due[k]:
                    continue
                due[k] += periods[k]
                i += 1
                stamp = T0 + i
                if k == "scan":
                    self.scan_sent[stamp] = time.monotonic_ns()
                    self.bus.publish(SCAN, self.scan(stamp))
                elif k == "odom":
                    self.bus.publish(ODOM, af.Odometry(stamp_ns=stamp,
                                                       pose=af.Pose2DMsg(x=1.0, y=2.0, yaw=0.5)))
                elif k == "cmd_vel":
                    self.bus.publish(CMD_VEL, af.VelocityCommand(stamp_ns=stamp, vx=0.3))
                else:
                    self.bus.publish(CLOCK, af.Clock(stamp_ns=stamp, sim_time_ns=stamp))
            time.sleep(max(0.0, min(due.values()) - time.monotonic()))

    def join(self) -> None:
        if self._thread is not None:
            self._thread.join()

    def close(self) -> None:
        self._stop.set()
        self.join()
        self.bus.close()


def _ros_session(endpoint: str) -> Any:
    return _Z.open(TransportConfig(connect=(endpoint,), listen=("tcp/127.0.0.1:0",)).to_zenoh())


def _wait(cond: Any, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            raise RuntimeError(f"bench ros2: {what} within {timeout_s:g} s")
        time.sleep(0.05)


def bench_scan(endpoint: str, duration_s: float, speed: float) -> dict[str, Any]:
    """Phase one: scans out through the bridge (teleop off), baseline, and its CPU."""
    graph = _Graph(endpoint, speed)
    bridge = _Bridge(endpoint, teleop=False)
    ros = _ros_session(endpoint)
    base = ZenohBus(TransportConfig(connect=(endpoint,), listen=("tcp/127.0.0.1:0",)), NAMESPACE)
    ros_arr: dict[int, int] = {}
    base_arr: dict[int, int] = {}
    counts = {"odom": 0, "tf": 0, "cmd_vel": 0, "clock": 0, "map": 0}

    def on_scan(s: Any) -> None:
        t = time.monotonic_ns()
        sec, nsec = struct.unpack_from("<iI", s.payload.to_bytes(), 4)  # CDR header stamp
        ros_arr.setdefault(sec * 1_000_000_000 + nsec, t)

    def on_base(s: Sample[Any]) -> None:
        base_arr.setdefault(s.msg.stamp_ns, time.monotonic_ns())

    subs = []
    try:
        for t in rc.OUTBOUND:
            key = topic_keyexpr(0, t.name, t.msgtype, t.type_hash)
            if t.name == "/scan":
                subs.append(ros.declare_subscriber(key, on_scan))
            else:
                name = t.name.strip("/")

                def count(s: Any, name: str = name) -> None:
                    counts[name] += 1

                subs.append(ros.declare_subscriber(key, count))
        base.subscribe(SCAN, on_base)
        _wait(lambda: bridge.proc.poll() is not None or _bridge_up(ros), 30.0,
              "the bridge's ROS 2 node did not appear")
        if bridge.proc.poll() is not None:
            raise RuntimeError(f"bench ros2: the bridge exited: {bridge.close()[-500:]}")
        warm = 3.0
        graph.start(warm, with_cmd=True)  # warm-up: routes, caches, first conversions
        graph.join()
        _wait(lambda: bool(ros_arr), 20.0, "no /scan came through the bridge")
        graph.scan_sent.clear()
        ros_arr.clear()
        base_arr.clear()
        for k in counts:
            counts[k] = 0
        cpu0, wall0 = _cpu_s(bridge.proc.pid), time.monotonic()
        graph.start(duration_s, with_cmd=True)
        graph.join()
        cpu1, wall1 = _cpu_s(bridge.proc.pid), time.monotonic()
        time.sleep(0.5)  # the last samples in flight
        sent = dict(graph.scan_sent)
        bridged = _stats([(ros_arr[k] - t) / 1e6 for k, t in sent.items() if k in ros_arr],
                         len(sent))
        baseline = _stats([(base_arr[k] - t) / 1e6 for k, t in sent.items() if k in base_arr],
                          len(sent))
        return {"bridge": bridged, "baseline": baseline,
                "cpu_percent": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
                "scans": len(sent), "received": dict(counts)}
    finally:
        for s in subs:
            with contextlib.suppress(zenoh.ZError):
                s.undeclare()
        ros.close()
        base.close()
        bridge.close()
        graph.close()


def _bridge_up(ros: Any) -> bool:
    replies = ros.liveliness().get("@ros2_lv/0/**", timeout=1.0)
    keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
    return sum("/antfield_bridge/" in k for k in keys) >= 3


def bench_cmd(endpoint: str, n: int, rate_hz: float) -> dict[str, Any]:
    """Phase two: ROS 2 /cmd_vel -> bus cmd_vel through the bridge (teleop on), baseline."""
    hub = ZenohBus(TransportConfig(listen=(endpoint,), connect=()), NAMESPACE)
    bridge = _Bridge(endpoint, teleop=True)
    ros = _ros_session(endpoint)
    base = ZenohBus(TransportConfig(connect=(endpoint,), listen=("tcp/127.0.0.1:0",)), NAMESPACE)
    arrivals: queue.SimpleQueue[tuple[int, int]] = queue.SimpleQueue()

    def on_cmd(s: Sample[af.VelocityCommand]) -> None:
        arrivals.put((round(s.msg.vx * 1e5), time.monotonic_ns()))

    t = rc.TELEOP_TWIST
    pub = None
    try:
        hub.subscribe(CMD_VEL, on_cmd)
        _wait(lambda: bridge.proc.poll() is not None or _bridge_up(ros), 30.0,
              "the bridge's ROS 2 node did not appear")
        if bridge.proc.poll() is not None:
            raise RuntimeError(f"bench ros2: the bridge exited: {bridge.close()[-500:]}")
        hub.publish(CLOCK, af.Clock(stamp_ns=T0, sim_time_ns=T0))  # the bridge runs on it
        pub = ros.declare_publisher(topic_keyexpr(0, t.name, t.msgtype, t.type_hash))
        gid = bytes(range(16))

        def put(k: int, seq: int) -> int:
            twist = rc.cmd_to_ros(af.VelocityCommand(stamp_ns=0, vx=k / 1e5), stamped=False)
            cdr = rc.serialize(twist)
            att = Attachment(seq, time.time_ns(), gid).encode()
            t0 = time.monotonic_ns()
            pub.put(cdr, attachment=att)
            return t0

        def run(send: Any, count: int, first: int) -> dict[str, Any]:
            sent: dict[int, int] = {}
            for i in range(count):
                k = first + i
                sent[k] = send(k, i + 1)
                time.sleep(1.0 / rate_hz)
            time.sleep(0.5)
            got: dict[int, int] = {}
            while not arrivals.empty():
                k, at = arrivals.get()
                got.setdefault(k, at)
            return _stats([(got[k] - s) / 1e6 for k, s in sent.items() if k in got], len(sent))

        for i in range(50):  # warm-up until the route stands
            put(1, i + 1)
            time.sleep(0.05)
            if not arrivals.empty():
                break
        while not arrivals.empty():
            arrivals.get()
        bridged = run(put, n, 1000)

        def bus_put(k: int, seq: int) -> int:
            t0 = time.monotonic_ns()
            base.publish(CMD_VEL, af.VelocityCommand(stamp_ns=seq, vx=k / 1e5))
            return t0

        for _ in range(10):
            bus_put(2, 0)
            time.sleep(0.02)
        time.sleep(0.3)
        while not arrivals.empty():
            arrivals.get()
        baseline = run(bus_put, n, 1000 + n)
        return {"bridge": bridged, "baseline": baseline}
    finally:
        if pub is not None:
            with contextlib.suppress(zenoh.ZError):
                pub.undeclare()
        ros.close()
        base.close()
        bridge.close()
        hub.close()


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "ros2",
        help="the ROS 2 bridge's added latency (scan -> /scan, /cmd_vel -> rover) and CPU",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--duration", type=float, default=30.0, metavar="S",
                   help="seconds of the demo's traffic for the scan phase (30)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="real-time factor of the traffic (1, demo_ros2's; the demo's is 4)")
    p.add_argument("--commands", "-n", type=int, default=300, help="timed /cmd_vel (300)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "ros2")
    p.set_defaults(func=run)


def _row(table: report.Table, label: str, r: dict[str, Any]) -> None:
    table.add(label, r["n"], f"{r['p50_ms']:.3f}", f"{r['p99_ms']:.3f}", f"{r['max_ms']:.3f}",
              r["lost"])


def run(args: argparse.Namespace) -> int:
    duration = max(1.0, min(float(args.duration), 120.0))
    n = max(10, min(int(args.commands), 2000))
    load0 = os.getloadavg()[0]
    scan = bench_scan(f"tcp/127.0.0.1:{_free_port()}", duration, float(args.speed))
    cmd = bench_cmd(f"tcp/127.0.0.1:{_free_port()}", n, RATES_HZ["cmd_vel"])
    added = {
        "scan_p50_ms": scan["bridge"]["p50_ms"] - scan["baseline"]["p50_ms"],
        "scan_p99_ms": scan["bridge"]["p99_ms"] - scan["baseline"]["p99_ms"],
        "cmd_vel_p50_ms": cmd["bridge"]["p50_ms"] - cmd["baseline"]["p50_ms"],
        "cmd_vel_p99_ms": cmd["bridge"]["p99_ms"] - cmd["baseline"]["p99_ms"],
    }
    load = (load0, os.getloadavg()[0])
    out = {"scan": scan, "cmd_vel": cmd, "added": added, "speed": args.speed,
           "loadavg_1min": load}
    table = report.Table(["path", "n", "p50 ms", "p99 ms", "max ms", "lost"],
                         [-40, 5, 9, 9, 9, 5])
    _row(table, "scan: bus -> bridge -> ROS 2 /scan", scan["bridge"])
    _row(table, "baseline: scan, bus -> bus subscriber", scan["baseline"])
    _row(table, "ROS 2 /cmd_vel -> bridge -> bus cmd_vel", cmd["bridge"])
    _row(table, "baseline: cmd_vel, bus -> bus subscriber", cmd["baseline"])
    rates = ", ".join(f"{k} {v * (args.speed if k != 'clock' else 1):g} Hz"
                      for k, v in RATES_HZ.items())
    summary = (f"added by the bridge: scan p50 {added['scan_p50_ms']:+.3f} ms, p99 "
               f"{added['scan_p99_ms']:+.3f} ms; /cmd_vel p50 {added['cmd_vel_p50_ms']:+.3f} ms, "
               f"p99 {added['cmd_vel_p99_ms']:+.3f} ms; bridge CPU {scan['cpu_percent']:.1f}% of "
               f"one core at {rates} and the map once; the host's 1-minute load average "
               f"{load[0]:.1f} at the start, {load[1]:.1f} at the end (2 cores shared)")
    if args.json:
        print(json.dumps(out))
    else:
        print(table.text())
        print(summary)
        print(f"ROS 2 side received in the scan phase: {scan['received']}")
    report.write(args, f"{duration:g} s of the demo's traffic ({rates}, the map once) through "
                 f"the bridge process on sim time, then {n} ROS 2 Twist commands at "
                 f"{RATES_HZ['cmd_vel']:g} Hz with teleop on; latency from the publish call to "
                 "the arrival at the other side, baselines on the same bus in the same run; "
                 "CPU of the bridge process over the scan phase.\n\n" + table.markdown()
                 + "\n\n" + summary + ".",
                 seeds="0 (the scan's ranges); nothing else random")
    return 0
