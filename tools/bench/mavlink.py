"""``antfield bench mavlink``: velocity command on the bus -> setpoint at the vehicle.

The bridge node runs on its own Zenoh session (or an InMemoryBus with ``--bus memory``);
a second session publishes ``cmd_vel``; the simulated rover (in a thread of this
process, so both ends read the same monotonic clock) notes when each
SET_POSITION_TARGET_LOCAL_NED arrives. Every command carries a unique speed, so the
first setpoint with that speed is its arrival (the streamer's re-sends are ignored).
The baseline, measured in the same run, is raw pymavlink send -> receive on loopback
into the same rover receive path, with no bus and no bridge.
"""

from __future__ import annotations

import argparse
import json
import math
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
from stack.vehicle.mavlink_link import TYPE_MASK_VELOCITY, open_connection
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


def bench_bridge(n: int, rate_hz: float, bus_kind: str) -> dict[str, Any]:
    """Commands on the bus -> setpoints at the rover, through the bridge node."""
    node_bus, pub_bus = _buses(bus_kind)
    params = VehicleBridgeParams(url="udpin:127.0.0.1:0", publish_raw=True,
                                 command_timeout_s=1.0)
    node = VehicleBridgeNode(node_bus, params)
    node.start()
    spin = threading.Thread(target=node.spin, daemon=True)
    spin.start()
    port = node.link.local_port
    rover = _Recorder(AutopilotConfig(estimate_delay_s=0.2, start=(0.0, 0.0, math.pi / 2),
                                      initial_mode=4))
    stop = threading.Event()
    rt = threading.Thread(target=run_rover, args=(rover, f"udpout:127.0.0.1:{port}"),
                          kwargs={"stop": stop}, daemon=True)
    rt.start()
    try:
        deadline = time.monotonic() + 20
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
        sent: dict[int, int] = {}
        period = 1.0 / rate_hz
        for i in range(n + 20):
            k = i % 3000
            rover.arrivals.pop(k, None)
            t = time.monotonic_ns()
            pub_bus.publish(CMD_VEL, af.VelocityCommand(stamp_ns=time.time_ns(),
                                                        vx=BASE_SPEED + k * STEP))
            if i >= 20:  # the first ones warm up the path
                sent[k] = t
            time.sleep(period)
        time.sleep(0.2)
        lat, lost = _latencies(sent, rover.arrivals)
    finally:
        stop.set()
        node.request_stop()
        spin.join(timeout=10)
        node.close()
        pub_bus.close()
        rt.join(timeout=3)
    return {**_percentiles(lat), "lost": lost}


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
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "mavlink")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    n = max(1, min(int(args.commands), 2900))
    base = bench_raw(n, args.rate_hz)
    bridge = bench_bridge(n, args.rate_hz, args.bus)
    ok = bridge["p99_ms"] < GOAL_P99_MS and bridge["lost"] == 0
    out = {"bridge": bridge, "baseline_raw_pymavlink": base, "goal_p99_ms": GOAL_P99_MS,
           "ratio_p99": bridge["p99_ms"] / base["p99_ms"] if base["p99_ms"] else math.nan,
           "bus": args.bus, "pass": ok}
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
        print(table.text())
        print(verdict)
    report.write(args, f"{n} velocity commands at {args.rate_hz:g} Hz after 20 warm-up ones; "
                 "latency from the publish call to the setpoint's arrival at the simulated "
                 "rover.\n\n" + table.markdown() + "\n\n" + verdict + ".",
                 seeds="none (nothing random: each command carries its own speed).")
    return 0 if ok else 1
