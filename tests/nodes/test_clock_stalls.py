"""Time does not jump: after a stall (a stopped process, a loaded host) the simulation
clock advances one bounded step and resumes where it stopped; the skipped wall time is
counted. Unit tests on a fake wall clock, and the real sensor simulator SIGSTOPped for
3 s and continued."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.messages import antfield as af
from stack.messages.topics import CLOCK, NODE_STATUS
from stack.nodes.clock import SimClockMaster
from stack.transport.config import TransportConfig
from stack.transport.samples import Sample
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port, wait_until

ROOT = Path(__file__).resolve().parents[2]


class FakeWall:
    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns

    def advance(self, s: float) -> None:
        self.ns += round(s * 1e9)


def test_a_stall_advances_the_clock_one_step_and_is_counted() -> None:
    wall = FakeWall()
    clock = SimClockMaster(4.0, max_step_s=0.25, wall_ns=wall)
    for _ in range(10):  # normal reads every 50 ms: 4x wall time
        wall.advance(0.05)
        clock.now_ns()
    assert clock.now_ns() == pytest.approx(2.0e9)
    assert clock.stalls == 0
    wall.advance(3.0)  # the process was stopped for 3 s
    assert clock.now_ns() == pytest.approx(2.0e9 + 0.25 * 4e9)
    assert clock.stalls == 1 and clock.skipped_wall_ns == pytest.approx(2.75e9)
    wall.advance(0.05)  # and runs on from there at its speed
    assert clock.now_ns() == pytest.approx(3.0e9 + 0.05 * 4e9)


def test_without_a_step_bound_the_clock_follows_wall_time() -> None:
    wall = FakeWall()
    clock = SimClockMaster(2.0, wall_ns=wall)
    wall.advance(3.0)
    assert clock.now_ns() == pytest.approx(6e9) and clock.stalls == 0


def test_a_paused_clock_is_no_stall_and_resumes_where_it_was() -> None:
    wall = FakeWall()
    clock = SimClockMaster(1.0, max_step_s=0.25, wall_ns=wall)
    wall.advance(0.1)
    clock.pause()
    wall.advance(10.0)
    clock.resume()
    wall.advance(0.1)
    assert clock.now_ns() == pytest.approx(0.2e9) and clock.stalls == 0


def test_a_bad_step_is_refused() -> None:
    with pytest.raises(ConfigError, match="max_step_s"):
        SimClockMaster(1.0, max_step_s=0.0)


def test_a_stopped_sensor_simulator_resumes_its_clock_without_a_jump() -> None:
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    clocks: list[af.Clock] = []
    statuses: list[af.NodeStatus] = []
    lock = threading.Lock()

    def on_clock(s: Sample[af.Clock]) -> None:
        with lock:
            clocks.append(s.msg)

    def on_status(s: Sample[af.NodeStatus]) -> None:
        if s.msg.node == "sensor_sim":
            with lock:
                statuses.append(s.msg)

    with ZenohBus(TransportConfig(listen=(hub,), connect=()), namespace="stall") as bus:
        bus.subscribe(CLOCK, on_clock)
        bus.subscribe(NODE_STATUS, on_status)
        proc = subprocess.Popen(
            [sys.executable, "-m", "robot_sim.nodes.sensor_sim", "--namespace", "stall",
             "--params-json",
             f'{{"scenario": "{ROOT / "scenarios/static_0.yaml"}", "speed": 4.0}}',
             "--connect", hub],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, process_group=0,
        )
        try:
            assert wait_until(lambda: len(clocks) >= 10, 60.0) >= 0, "no clock"
            os.kill(proc.pid, signal.SIGSTOP)
            threading.Event().wait(3.0)  # the fault itself: stopped for 3 s of wall time
            with lock:
                before = len(clocks)
            os.kill(proc.pid, signal.SIGCONT)
            assert wait_until(lambda: len(clocks) >= before + 10, 30.0) >= 0
            assert wait_until(lambda: any(st.counters.get("clock_stalls", 0) >= 1
                                          for st in statuses), 10.0) >= 0
        finally:
            os.killpg(proc.pid, signal.SIGCONT)
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    with lock:
        sims = [c.sim_time_ns for c in clocks]
        status = statuses[-1]
    steps = [(b - a) / 1e9 for a, b in itertools.pairwise(sims)]
    # one message at 20 Hz of wall time covers 0.2 s of sim time at speed 4; a stall may
    # add at most the bounded step (0.25 s of wall time, 1 s of sim time)
    assert max(steps) <= 1.0 + 0.5, max(steps)
    assert min(steps) >= 0.0
    assert status.counters["clock_skipped_ms"] >= 2000
