"""``antfield bench mavlink``: velocity command on the bus -> setpoint at the vehicle.

The bridge node runs on its own Zenoh session (or an InMemoryBus with ``--bus memory``);
a second session publishes ``cmd_vel``; the simulated rover (in a thread of this
process, so both ends read the same monotonic clock) notes when each
SET_POSITION_TARGET_LOCAL_NED arrives. Every command carries a unique speed, so the
first setpoint with that speed is its arrival (the streamer's re-sends are ignored).
The baseline, measured in the same run, is raw pymavlink send -> receive on loopback
into the same rover receive path, with no bus and no bridge.

``--url URL`` measures a real vehicle instead (ArduPilot's SITL, or a rover on a
radio): the bridge drives it through a relay in this process that forwards every
datagram both ways and notes when each setpoint passes on its way to the vehicle, so
the latency is the same bus -> bridge -> wire path, while the bridge runs the real
vehicle's session (its rates, its arming: up to ``arm_timeout_s``, 90 s, for a fresh
ArduPilot). The vehicle must be disarmed and free to drive slowly forward (0.1-0.4 m/s
for the length of the run); the bridge ends with HOLD and disarm. The output names the
vehicle measured (its HEARTBEAT and AUTOPILOT_VERSION) and the odometry rate received.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import select
import socket
import statistics
import threading
import time
from typing import Any

from robot_sim.mavlink_rover import AutopilotConfig, RoverAutopilot
from robot_sim.nodes.mavlink_rover import run_rover
from stack.errors import AntfieldError
from stack.messages import antfield as af
from stack.messages.topics import CMD_VEL
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.transport.bus import BaseBus
from stack.vehicle.mavlink_link import (
    TYPE_MASK_VELOCITY,
    FrameParser,
    MavlinkLink,
    open_connection,
    read_available,
)
from stack.vehicle.session import SessionState
from tools.bench import _report as report

GOAL_P99_MS = 20.0
BASE_SPEED = 0.1
STEP = 1e-4


class _Recorder(RoverAutopilot):
    """The rover, noting the arrival time of each new setpoint speed."""

    def __init__(self, config: AutopilotConfig) -> None:
        super().__init__(config)
        self.arrivals: dict[int, int] = {}

    def handle(self, msg: Any, now: float) -> list[Any]:
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            t = time.monotonic_ns()
            k = round((math.hypot(msg.vx, msg.vy) - BASE_SPEED) / STEP)
            self.arrivals.setdefault(k, t)
        return super().handle(msg, now)


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _buses(kind: str) -> tuple[BaseBus, BaseBus]:
    if kind == "memory":
        from stack.transport.memory import InMemoryBus

        mem = InMemoryBus("bench", synchronous=False)
        return mem, InMemoryBus("bench", network=mem.network, synchronous=False)
    from stack.transport.config import TransportConfig
    from stack.transport.zenoh_bus import ZenohBus

    ep = f"tcp/127.0.0.1:{_free_port()}"
    a = ZenohBus(TransportConfig(listen=(ep,), connect=()), "bench")
    b = ZenohBus(TransportConfig(listen=(), connect=(ep,)), "bench")
    return a, b


def _percentiles(lat_ms: list[float]) -> dict[str, float]:
    if not lat_ms:
        return {"n": 0, "p50_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    q = statistics.quantiles(lat_ms, n=100, method="inclusive") if len(lat_ms) > 1 else lat_ms * 99
    return {"n": len(lat_ms), "p50_ms": statistics.median(lat_ms), "p99_ms": q[98],
            "max_ms": max(lat_ms)}


def _latencies(sent: dict[int, int], arrivals: dict[int, int]) -> tuple[list[float], int]:
    lat = [(arrivals[k] - t) / 1e6 for k, t in sent.items() if k in arrivals]
    return lat, len(sent) - len(lat)


class _Relay:
    """Forwards datagrams between the bridge (``udpout`` to its port) and a real vehicle
    (``url``), noting the arrival time of each new setpoint speed bound for the vehicle."""

    def __init__(self, url: str, bridge_port: int) -> None:
        self.vehicle = open_connection(url)
        self.bridge = open_connection(f"udpout:127.0.0.1:{bridge_port}")
        self.parser = FrameParser(self.bridge.mav, datagram=True)
        self.arrivals: dict[int, int] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        fds = {self.vehicle.fd: (self.vehicle, self.bridge),
               self.bridge.fd: (self.bridge, self.vehicle)}
        while not self.stop.is_set():
            ready, _, _ = select.select(list(fds), [], [], 0.05)
            for fd in ready:
                src, dst = fds[fd]
                with contextlib.suppress(OSError):
                    while data := read_available(src):
                        if src is self.bridge:
                            self._note(data)
                        dst.write(data)

    def _note(self, data: bytes) -> None:
        t = time.monotonic_ns()
        for msg in self.parser.feed(data):
            if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                k = round((math.hypot(msg.vx, msg.vy) - BASE_SPEED) / STEP)
                self.arrivals.setdefault(k, t)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2)
        self.vehicle.close()
        self.bridge.close()


def describe_vehicle(link: MavlinkLink, url: str) -> str:
    """The vehicle at ``url`` as it announces itself over ``link``: autopilot, type,
    firmware version, system id."""
    hb = link.latest("HEARTBEAT")
    if hb is None:
        return f"{url}: no HEARTBEAT"
    autopilot = {3: "ArduPilot", 12: "PX4"}.get(int(hb.autopilot), f"autopilot {hb.autopilot}")
    kind = {10: "Rover"}.get(int(hb.type), f"type {hb.type}")
    version = ""
    av = link.latest("AUTOPILOT_VERSION")
    if av is not None and int(av.flight_sw_version):
        v = int(av.flight_sw_version)
        version = f" {v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}"
    return f"{autopilot} {kind}{version} (system {link.target_system}) at {url}"


def bench_bridge(n: int, rate_hz: float, bus_kind: str, url: str | None = None,
                 active_timeout_s: float = 120.0) -> dict[str, Any]:
    """Commands on the bus -> setpoints at the vehicle, through the bridge node: the
    simulated rover in this process, or the real vehicle at ``url`` through a relay."""
    node_bus, pub_bus = _buses(bus_kind)
    params = VehicleBridgeParams(url="udpin:127.0.0.1:0", publish_raw=True,
                                 command_timeout_s=1.0)
    node = VehicleBridgeNode(node_bus, params)
    node.start()
    spin = threading.Thread(target=node.spin, daemon=True)
    spin.start()
    port = node.link.local_port
    assert port is not None
    stop = threading.Event()
    relay: _Relay | None = None
    rt: threading.Thread | None = None
    if url is None:
        rover = _Recorder(AutopilotConfig(estimate_delay_s=0.2, start=(0.0, 0.0, math.pi / 2),
                                          initial_mode=4))
        arrivals = rover.arrivals
        rt = threading.Thread(target=run_rover, args=(rover, f"udpout:127.0.0.1:{port}"),
                              kwargs={"stop": stop}, daemon=True)
        rt.start()
    else:
        relay = _Relay(url, port)
        arrivals = relay.arrivals
    vehicle = "simulated rover (robot_sim.mavlink_rover, in this process)"
    try:
        deadline = time.monotonic() + (20 if url is None else active_timeout_s)
        while node.session.state != SessionState.ACTIVE:
            if time.monotonic() > deadline or node.fatal is not None:
                raise AntfieldError(f"bench mavlink: bridge did not become active "
                                    f"({node.session.state}, {node.fatal})")
            time.sleep(0.02)
        # returns as soon as the bridge's cmd_vel subscription reaches this session (ms);
        # the 5 s only bound a bridge that never subscribes, which is then an error
        if not pub_bus.wait_for_subscribers(CMD_VEL, 5.0):
            raise AntfieldError("bench mavlink: the bridge's cmd_vel subscription did not "
                                "reach the publishing session within 5 s")
        if url is not None:
            vehicle = describe_vehicle(node.link, url)
        sent: dict[int, int] = {}
        period = 1.0 / rate_hz
        for i in range(n + 20):
            k = i % 3000
            arrivals.pop(k, None)
            t = time.monotonic_ns()
            pub_bus.publish(CMD_VEL, af.VelocityCommand(stamp_ns=time.time_ns(),
                                                        vx=BASE_SPEED + k * STEP))
            if i >= 20:  # the first ones warm up the path
                sent[k] = t
            time.sleep(period)
        time.sleep(0.2)
        lat, lost = _latencies(sent, arrivals)
        odom_rate = node.session.odom_rate_hz()
    finally:  # the vehicle last: the bridge ends with HOLD and disarm
        node.request_stop()
        spin.join(timeout=10)
        node.close()
        pub_bus.close()
        stop.set()
        if rt is not None:
            rt.join(timeout=3)
        if relay is not None:
            relay.close()
    return {**_percentiles(lat), "lost": lost, "vehicle": vehicle, "odom_rate_hz": odom_rate}


def bench_raw(n: int, rate_hz: float) -> dict[str, Any]:
    """Baseline: pymavlink sends SET_POSITION_TARGET_LOCAL_NED straight to the rover."""
    port = _free_port(socket.SOCK_DGRAM)
    rover = _Recorder(AutopilotConfig(estimate_delay_s=0.0))
    stop = threading.Event()
    rt = threading.Thread(target=run_rover, args=(rover, f"udpin:127.0.0.1:{port}"),
                          kwargs={"stop": stop}, daemon=True)
    rt.start()
    conn = open_connection(f"udpout:127.0.0.1:{port}")
    sent: dict[int, int] = {}
    try:
        period = 1.0 / rate_hz
        for i in range(n + 20):
            k = i % 3000
            rover.arrivals.pop(k, None)
            t = time.monotonic_ns()
            conn.mav.set_position_target_local_ned_send(
                0, 1, 1, 1, TYPE_MASK_VELOCITY, 0, 0, 0, BASE_SPEED + k * STEP, 0, 0,
                0, 0, 0, 0, 0)
            if i >= 20:
                sent[k] = t
            time.sleep(period)
        time.sleep(0.2)
        lat, lost = _latencies(sent, rover.arrivals)
    finally:
        stop.set()
        rt.join(timeout=3)
        conn.close()
    return {**_percentiles(lat), "lost": lost}


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "mavlink",
        help="cmd_vel on the bus -> SET_POSITION_TARGET_LOCAL_NED at the vehicle",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--commands", "-n", type=int, default=500, help="timed commands (500)")
    p.add_argument("--rate-hz", type=float, default=50.0, help="command rate (50 Hz)")
    p.add_argument("--bus", choices=("zenoh", "memory"), default="zenoh")
    p.add_argument("--url", help="measure the real vehicle at this pymavlink URL (e.g. "
                   "udpin:127.0.0.1:14550 for ArduPilot's SITL) instead of the simulated one")
    p.add_argument("--active-timeout", type=float, default=120.0, metavar="S",
                   help="wall seconds for a real vehicle to arm (120)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "mavlink")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    n = max(1, min(int(args.commands), 2900))
    base = bench_raw(n, args.rate_hz)
    bridge = bench_bridge(n, args.rate_hz, args.bus, args.url, args.active_timeout)
    ok = bridge["p99_ms"] < GOAL_P99_MS and bridge["lost"] == 0
    out = {"bridge": bridge, "baseline_raw_pymavlink": base, "goal_p99_ms": GOAL_P99_MS,
           "ratio_p99": bridge["p99_ms"] / base["p99_ms"] if base["p99_ms"] else math.nan,
           "bus": args.bus, "vehicle": bridge["vehicle"], "pass": ok}
    rate = bridge["odom_rate_hz"]
    measured = (f"vehicle measured: {bridge['vehicle']}; odometry received at "
                + ("no rate" if rate is None else f"{rate:.1f} Hz of its time"))
    table = report.Table(["path", "n", "p50 ms", "p99 ms", "max ms", "lost"],
                         [-36, 5, 9, 9, 9, 5])
    for label, r in ((f"cmd_vel ({args.bus}) -> bridge -> vehicle", bridge),
                     ("baseline: pymavlink -> vehicle", base)):
        table.add(label, r["n"], f"{r['p50_ms']:.3f}", f"{r['p99_ms']:.3f}",
                  f"{r['max_ms']:.3f}", r["lost"])
    verdict = (f"p99 ratio to baseline {out['ratio_p99']:.1f}x; goal p99 < {GOAL_P99_MS:g} ms: "
               f"{'PASS' if ok else 'FAIL'}")
    if args.json:
        print(json.dumps(out))
    else:
        print(measured)
        print(table.text())
        print(verdict)
    arrival = ("the simulated rover" if args.url is None else
               "a relay in this process on its way to the vehicle")
    report.write(args, f"{n} velocity commands at {args.rate_hz:g} Hz after 20 warm-up ones; "
                 f"latency from the publish call to the setpoint's arrival at {arrival}; "
                 f"{measured}.\n\n" + table.markdown() + "\n\n" + verdict + ".",
                 seeds="none (nothing random: each command carries its own speed).")
    return 0 if ok else 1
