"""The four nodes as real processes over Zenoh on loopback.

The test's own session listens on ``tcp/127.0.0.1:<free port>`` (the launcher's role);
every node connects there with multicast scouting off and listens on an ephemeral
loopback port, and the peers find each other by gossip over that link. The scenario
runs at speed 4 on the simulation clock. Every process is stopped by PID in
``finally``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
import pytest

from robot_sim.run import SimRun, run_scenario
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages.topics import CMD_VEL, MISSION_STATUS, ODOM, SCAN
from stack.transport.config import TransportConfig
from stack.transport.samples import Sample
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = str(ROOT / "scenarios" / "u_trap.yaml")
GLOBAL, LOCAL = "iaco", "dwa"
SPEED = 4.0
NAMESPACE = "itest"




@dataclass
class Observer:
    """What the test's session saw, with wall arrival times."""

    t0: float
    odom: list[tuple[float, af.Odometry]] = field(default_factory=list)
    scans: list[float] = field(default_factory=list)
    cmds: list[tuple[float, int]] = field(default_factory=list)
    reached: threading.Event = field(default_factory=threading.Event)
    outcome: af.MissionStatus | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_odom(self, s: Sample[af.Odometry]) -> None:
        now = time.monotonic()
        with self.lock:
            self.odom.append((now, s.msg))

    def on_scan(self, s: Sample[Any]) -> None:
        self.scans.append(time.monotonic())

    def on_cmd(self, s: Sample[af.VelocityCommand]) -> None:
        self.cmds.append((time.monotonic(), s.timestamp_ns or 0))

    def on_status(self, s: Sample[af.MissionStatus]) -> None:
        if s.msg.outcome is not None:
            self.outcome = s.msg
            self.reached.set()

    def driven_m(self) -> float:
        with self.lock:
            pts = np.array([(m.pose.x, m.pose.y) for _, m in self.odom])
        return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


class Graph:
    """The four node processes around one observing session."""

    def __init__(self, reference: SimRun, scenario: str = SCENARIO, global_planner: str = GLOBAL,
                 local_planner: str = LOCAL) -> None:
        self.hub = f"tcp/127.0.0.1:{free_port()}"
        self.bus = ZenohBus(TransportConfig(listen=(self.hub,), connect=()), NAMESPACE)
        self.obs = Observer(time.monotonic())
        self.bus.subscribe(ODOM, self.obs.on_odom, queue_size=10_000)
        self.bus.subscribe(SCAN, self.obs.on_scan, queue_size=1_000)
        self.bus.subscribe(CMD_VEL, self.obs.on_cmd, queue_size=10_000)
        self.bus.subscribe(MISSION_STATUS, self.obs.on_status)
        yaw = float(reference.result.trajectory[0, 3])
        self.params: dict[str, dict[str, Any]] = {
            "sensor_sim": {"scenario": scenario, "speed": SPEED},
            "rover": {"scenario": scenario, "start_yaw_rad": yaw},
            "planner": {"scenario": scenario, "planner": global_planner},
            "controller": {"scenario": scenario, "controller": local_planner},
        }
        self.modules = {
            "sensor_sim": "robot_sim.nodes.sensor_sim",
            "rover": "stack.nodes.rover",
            "planner": "stack.nodes.planner",
            "controller": "stack.nodes.controller",
        }
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, IO[bytes]] = {}
        self._files = contextlib.ExitStack()
        self.tails: dict[str, str] = {}
        """What each process that did not exit 0 last wrote to stderr (after stop_all)."""

    def start(self, name: str) -> subprocess.Popen[bytes]:
        argv = [
            sys.executable, "-m", self.modules[name], "--name", name,
            "--namespace", NAMESPACE, "--use-sim-time",
            "--params-json", json.dumps(self.params[name]), "--connect", self.hub,
        ]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        # stderr to a file nobody has to drain (a full pipe would block the node), kept
        # for the failure message
        log = self.logs[name] = self._files.enter_context(tempfile.TemporaryFile())  # noqa: SIM115
        proc = subprocess.Popen(argv, cwd=ROOT, env=env, process_group=0,
                                stdout=subprocess.DEVNULL, stderr=log)
        self.procs[name] = proc
        return proc

    def start_all(self) -> None:
        self.obs.t0 = time.monotonic()
        for name in self.modules:
            self.start(name)

    def stop_all(self) -> dict[str, int | None]:
        """SIGINT every process by PID, SIGKILL what is left after 10 s; exit codes. (The
        launcher's own allowance is 1 s; on a loaded 2-core box the sensor simulator once
        took over 3 s to exit here.)"""
        procs = list(self.procs.items())
        for _, p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + 10.0
        codes: dict[str, int | None] = {}
        for name, p in procs:
            try:
                codes[name] = p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(2.0)
                codes[name] = None
        self.bus.close()
        for name, code in codes.items():
            if code != 0:
                self.logs[name].seek(0)
                self.tails[name] = self.logs[name].read().decode(errors="replace")[-1500:]
        self._files.close()
        return codes


@pytest.fixture(scope="module")
def reference() -> SimRun:
    run = run_scenario(load_scenario(SCENARIO), global_planner=GLOBAL, local_planner=LOCAL)
    assert run.result.reached, run.result.message
    return run


@pytest.fixture
def graph(reference: SimRun) -> Iterator[Graph]:
    g = Graph(reference)
    try:
        yield g
    finally:
        g.stop_all()


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else math.nan


def test_graph_reaches_the_goal_like_the_one_process_run(
    graph: Graph, reference: SimRun
) -> None:
    graph.start_all()
    obs = graph.obs
    assert obs.reached.wait(45.0), "no mission outcome within 45 s"
    assert obs.outcome is not None and obs.outcome.outcome == "reached", obs.outcome
    one = reference.result.path_length_m
    driven = obs.driven_m()
    first_cmd = obs.cmds[0][0] - obs.t0
    per_scan: dict[int, float] = {}
    j = 0
    for t_cmd, _ in obs.cmds:
        while j + 1 < len(obs.scans) and obs.scans[j + 1] <= t_cmd:
            j += 1
        if obs.scans and obs.scans[j] <= t_cmd:
            per_scan.setdefault(j, t_cmd - obs.scans[j])
    stamps = np.array([ts for _, ts in obs.cmds if ts], dtype=np.float64) / 1e9
    periods = np.diff(stamps)
    period = 1.0 / 20.0 / SPEED
    jitter = np.abs(periods[(periods > 0.2 * period) & (periods < 3 * period)] - period)
    print(
        f"\nlaunch->first cmd_vel {first_cmd:.2f} s; scan->cmd p50/p99 "
        f"{_percentile(list(per_scan.values()), 50) * 1e3:.2f}/"
        f"{_percentile(list(per_scan.values()), 99) * 1e3:.2f} ms; controller period "
        f"{period * 1e3:.1f} ms wall, jitter p99 {_percentile(list(jitter), 99) * 1e3:.2f} ms; "
        f"driven {driven:.2f} m vs one-process {one:.2f} m "
        f"({(driven - one) / one:+.1%}); sim time {obs.outcome.elapsed_s:.1f} s vs "
        f"{reference.result.travel_time_s:.1f} s"
    )
    assert abs(driven - one) <= 0.05 * one  # the start-up time is bench bus's (goal 3 s)
    codes = graph.stop_all()
    assert codes == dict.fromkeys(graph.modules, 0), (codes, graph.tails)


def test_the_demo_planners_through_the_graph_drive_like_the_one_process_run() -> None:
    """IACO + IAPF (the demo's pair) on static_0 (map1, no moving obstacles, so both
    runs meet the same world): the graph's controller ticks at 20 Hz on 10 Hz scans
    where the one-process loop steps at 10 Hz, and still reaches with the same outcome
    and a driven length within 5%."""
    scenario = str(ROOT / "scenarios" / "static_0.yaml")
    ref = run_scenario(load_scenario(scenario), global_planner="iaco", local_planner="iapf")
    assert ref.result.reached, ref.result.message
    g = Graph(ref, scenario, "iaco", "iapf")
    try:
        g.start_all()
        assert g.obs.reached.wait(60.0), "no mission outcome within 60 s"
        assert g.obs.outcome is not None and g.obs.outcome.outcome == "reached", g.obs.outcome
        one, driven = ref.result.path_length_m, g.obs.driven_m()
        print(f"\nstatic_0 IACO-IAPF: driven {driven:.2f} m vs one-process {one:.2f} m "
              f"({(driven - one) / one:+.1%}); sim time {g.obs.outcome.elapsed_s:.1f} s vs "
              f"{ref.result.travel_time_s:.1f} s")
        assert abs(driven - one) <= 0.05 * one
    finally:
        codes = g.stop_all()
    assert codes == dict.fromkeys(g.modules, 0), (codes, g.tails)
