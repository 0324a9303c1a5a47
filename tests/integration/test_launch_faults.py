"""Faults against the graph as ``antfield launch`` runs it: real processes over Zenoh.

Each test starts ``antfield launch scenarios/launch/demo.yaml`` (U trap, DWA, speed 4,
no recording) with its hub on a free loopback port, and watches the graph from its own
Zenoh session connected to that hub: launcher events (PIDs, restarts), odometry,
mission status and every node's status counters. The launcher and every node PID it
reported are stopped by PID in ``finally``; every wait has a timeout.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from stack.launch.registry import get_node_type
from stack.messages import antfield as af
from stack.messages.topics import (
    CMD_VEL,
    LAUNCH_EVENT,
    MISSION_STATUS,
    NODE_STATUS,
    ODOM,
    PATH,
    TOPICS,
    Congestion,
)
from stack.transport.config import TransportConfig
from stack.transport.samples import Sample
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import alive, free_port

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios" / "launch" / "demo.yaml"
U_TRAP = ROOT / "scenarios" / "u_trap.yaml"
NAMESPACE = "demo"  # the demo launch file's
NODES = ("sensor_sim", "rover", "planner", "controller")
FAST_RETRY = "connect/retry:{period_init_ms: 20, period_max_ms: 100, period_increase_factor: 1}"
GARBAGE = (b"", b"\x00\xff\xfe garbage \x80", b"{}", b'{"stamp_ns": "soon"}', b"[1, 2, 3]")
MALFORMED = (*GARBAGE, b"null", b'{"stamp_ns": 1, "frame_id": 7}', b"[" * 5000,
             b'{"timestamp": {"sec": -1}, "points": [["a", "b"]], "ranges": ["x"]}')
JUNK_PER_TOPIC = 1000
HUGE = 36 * 1024 * 1024
"""The 36 MB path that froze cmd_vel, scan and clock for 19.8 s (issue 14)."""


def bad_path(size: int) -> bytes:
    """A path of ``size`` B whose every point is wrong: before payload limits and fail-fast
    validation, 36 MB of it took a minute to refuse (two errors a point, each listed)."""
    head, point = b'{"stamp_ns":1,"planner":"x","length_m":1,"points":[', b'["a","b"],'
    n = (size - len(head) - 20) // len(point)
    return head + point * n + b'["a","b"]]}'






class Launch:
    """One ``antfield launch`` process and what a session on its hub sees."""

    def __init__(self, tmp_path: Path, *overrides: str) -> None:
        self.port = free_port()
        self.hub = f"tcp/127.0.0.1:{self.port}"
        self.out = tmp_path / "out"
        self.log = tmp_path / "launch.log"
        self.cond = threading.Condition()
        self.events: list[af.LaunchEvent] = []
        self.pids: dict[str, int] = {}
        self.status: dict[str, af.NodeStatus] = {}
        self.status_at: dict[str, float] = {}
        self.odom: list[tuple[float, af.Odometry]] = []
        self.outcome: af.MissionStatus | None = None
        self.bus = ZenohBus(TransportConfig(connect=(self.hub,), cfg=(FAST_RETRY,)), NAMESPACE)
        self.bus.subscribe(LAUNCH_EVENT, self._on_event, queue_size=1000)
        self.bus.subscribe(NODE_STATUS, self._on_status, queue_size=1000)
        self.bus.subscribe(ODOM, self._on_odom, queue_size=10_000)
        self.bus.subscribe(MISSION_STATUS, self._on_mission)
        argv = [sys.executable, "-m", "tools.cli", "launch", str(DEMO),
                f"scenario:={U_TRAP}", "controller:=dwa", *overrides,
                "--port", str(self.port), "--no-record", "--json", "--out", str(self.out)]
        self._log = self.log.open("wb")
        self.proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.PIPE, stderr=self._log, process_group=0)

    # --- what the session sees ----------------------------------------------------------------
    def _on_event(self, s: Sample[af.LaunchEvent]) -> None:
        with self.cond:
            self.events.append(s.msg)
            self.cond.notify_all()

    def _on_status(self, s: Sample[af.NodeStatus]) -> None:
        with self.cond:
            self.status[s.msg.node] = s.msg
            self.status_at[s.msg.node] = time.monotonic()
            if s.msg.pid and s.msg.state != "stopped":
                self.pids[s.msg.node] = s.msg.pid
            self.cond.notify_all()

    def _on_odom(self, s: Sample[af.Odometry]) -> None:
        with self.cond:
            self.odom.append((time.monotonic(), s.msg))
            self.cond.notify_all()

    def _on_mission(self, s: Sample[af.MissionStatus]) -> None:
        if s.msg.outcome is not None:
            with self.cond:
                self.outcome = s.msg
                self.cond.notify_all()

    def wait_for(self, what: str, predicate: Callable[[], bool], timeout: float) -> None:
        """Until ``predicate()`` (checked on every observation), the launcher's exit or
        ``timeout`` s; AssertionError naming ``what`` unless it came true."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    raise AssertionError(f"{what} within {timeout:g} s (launcher exit "
                                         f"{self.proc.poll()}; log: {self.tail()})")
                self.cond.wait(min(left, 0.05))

    def driven_m(self) -> float:
        pts = [(m.pose.x, m.pose.y) for _, m in self.odom]
        return float(sum(math.hypot(b[0] - a[0], b[1] - a[1])
                         for a, b in itertools.pairwise(pts)))

    def seen_pids(self) -> set[int]:
        """Every node PID the launcher or a node status reported."""
        with self.cond:
            return {e.pid for e in self.events if e.pid} | set(self.pids.values())

    def node_pids(self) -> dict[str, int]:
        with self.cond:
            return dict(self.pids)

    def tail(self, n: int = 1500) -> str:
        with contextlib.suppress(OSError):
            return self.log.read_text(errors="replace")[-n:]
        return ""

    # --- ending ---------------------------------------------------------------------------------
    def wait_exit(self, timeout: float) -> tuple[int, dict[str, Any]]:
        """The launcher's exit code and its JSON summary (its last stdout line)."""
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the launcher did not exit within {timeout:g} s") from None
        lines = [ln for ln in out.decode(errors="replace").splitlines() if ln.startswith("{")]
        return self.proc.returncode, (json.loads(lines[-1]) if lines else {})

    def close(self) -> None:
        """SIGINT the launcher by PID, SIGKILL it and any node PID still alive after 5 s."""
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGINT)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.communicate(timeout=5.0)
        pids = [self.proc.pid, *self.seen_pids()]
        for pid in pids:
            if alive(pid):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(5.0)
        self.bus.close()
        self._log.close()
        assert not [p for p in pids if alive(p)], "processes left behind"


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Callable[..., Launch]]:
    runs: list[Launch] = []

    def start(*overrides: str) -> Launch:
        run = Launch(tmp_path, *overrides)
        runs.append(run)
        return run

    try:
        yield start
    finally:
        for run in runs:
            run.close()


def _all_up(run: Launch, timeout: float = 20.0) -> dict[str, int]:
    run.wait_for("every node's status", lambda: all(n in run.status for n in NODES), timeout)
    pids = run.node_pids()
    assert set(pids) >= set(NODES), pids
    return pids


def test_sigkilled_controller_stops_the_rover_is_respawned_and_the_mission_reaches(
    launch: Callable[..., Launch],
) -> None:
    run = launch()
    pids = _all_up(run)
    run.wait_for("the rover driving 3 m", lambda: run.driven_m() >= 3.0, 30.0)
    victim = pids["controller"]
    killed_at = time.monotonic()
    os.kill(victim, signal.SIGKILL)

    def stopped() -> bool:
        return any(t > killed_at and abs(m.twist.vx) < 1e-9 and abs(m.twist.wz) < 1e-9
                   for t, m in run.odom[-50:])

    run.wait_for("the rover stopped", stopped, 0.5)
    stop_s = next(t for t, m in run.odom if t > killed_at and abs(m.twist.vx) < 1e-9
                  and abs(m.twist.wz) < 1e-9) - killed_at
    at_stop = run.driven_m()
    run.wait_for("the launcher restarting the controller",
                 lambda: any(e.event == "restart" and e.node == "controller"
                             for e in run.events), 10.0)
    # the new process is still importing: no controller runs, so the rover stands and
    # nobody declares an outcome
    assert run.outcome is None, run.outcome
    assert run.driven_m() == pytest.approx(at_stop, abs=1e-6)
    # the new process announces itself once imported and warmed up: slow on a loaded machine
    run.wait_for("the restarted controller up",
                 lambda: run.pids.get("controller", victim) != victim, 30.0)
    run.wait_for("the mission outcome after the restart", lambda: run.outcome is not None, 50.0)
    assert run.outcome is not None and run.outcome.outcome == "reached", run.outcome
    assert run.driven_m() > at_stop + 3.0, "the restarted controller never drove"
    code, summary = run.wait_exit(10.0)
    assert code == 0, (code, summary.get("reason"), run.tail())
    assert summary["restarts"]["controller"] == 1, summary["restarts"]
    assert summary["outcome"] == "reached"
    print(f"\nrover stopped {stop_s * 1e3:.0f} ms after the SIGKILL; "
          f"reason: {summary['reason']}")


def test_garbage_on_every_registry_topic_is_counted_and_survived(
    launch: Callable[..., Launch],
) -> None:
    run = launch()
    before = _all_up(run)
    burst_at = time.monotonic()
    for topic in TOPICS.values():
        key = run.bus.key(topic)
        for payload in GARBAGE:
            run.bus.publish_raw(key, payload, topic.encoding)

    def uncounted() -> list[str]:
        """node.topic pairs whose garbage no status published since the burst counts."""
        missing = []
        for node in NODES:
            st = run.status.get(node)
            fresh = run.status_at.get(node, 0.0) > burst_at
            for t in get_node_type(node).subscribes:
                if st is None or not fresh or not st.counters.get(f"{t}.decode_errors"):
                    missing.append(f"{node}.{t}")
        return missing

    with contextlib.suppress(AssertionError):
        run.wait_for("the garbage counted", lambda: not uncounted(), 5.0)
    assert not uncounted(), f"not counted: {uncounted()}"
    drops = {n: {k: v for k, v in run.status[n].counters.items() if k.endswith(".decode_errors")}
             for n in NODES}
    assert run.proc.poll() is None, "the launcher ended"
    assert run.node_pids() == before, "a node was restarted"
    assert not [e for e in run.events if e.event in ("exit", "restart")], run.events
    for node, pid in before.items():
        assert alive(pid), f"{node} ({pid}) died"
        assert run.status[node].pid == pid
        assert run.status[node].state != "stopped"
    print("\n" + "; ".join(f"{n}: {sum(d.values())} dropped" for n, d in drops.items()))
    os.kill(run.proc.pid, signal.SIGINT)  # the launcher's own monitor counted its share
    _, summary = run.wait_exit(15.0)
    assert summary["invalid_payloads"] == {"odom": len(GARBAGE), "sim/clearance": len(GARBAGE)}


def test_a_36_mb_path_and_junk_on_every_topic_never_stall_the_controller(
    launch: Callable[..., Launch],
) -> None:
    """Mid-mission: one payload over its topic's limit on every topic (the 36 MB one on
    path, and a malformed path just within the limit), then 1,000 malformed messages on
    every topic, interleaved over a few seconds.
    Commands keep coming (largest gap under 100 ms, as the controller stamped them), the
    mission is reached, nobody restarts, and each node's status says what it dropped:
    too_large before parsing, decode_errors after, dropped/missed where a queue or the
    link lost it."""
    run = launch()
    pids = _all_up(run)
    cmd_at: list[int] = []
    # when the controller published each command (its session's timestamp), not when this
    # process, unprivileged and busy publishing junk, got around to reading it
    run.bus.subscribe(CMD_VEL, lambda s: cmd_at.append(s.timestamp_ns or s.received_ns),
                      queue_size=10_000)
    run.wait_for("the rover driving 2 m", lambda: run.driven_m() >= 2.0, 30.0)
    with run.cond:
        before = {n: dict(run.status[n].counters) for n in NODES}
    keys = {name: run.bus.key(topic) for name, topic in TOPICS.items()}
    huge, within = bad_path(HUGE), bad_path(PATH.max_payload_bytes)
    attack_at = time.monotonic_ns()
    run.bus.publish_raw(keys["path"], huge, PATH.encoding)
    run.bus.publish_raw(keys["path"], within, PATH.encoding)  # parsed, one error
    for name, topic in TOPICS.items():
        if name != "path":
            run.bus.publish_raw(keys[name], b" " * (topic.max_payload_bytes + 1), topic.encoding)
    for i in range(JUNK_PER_TOPIC):
        for name, topic in TOPICS.items():
            run.bus.publish_raw(keys[name], MALFORMED[i % len(MALFORMED)], topic.encoding)
        time.sleep(0.002)
    attack_end = time.monotonic()
    attack_s = (time.monotonic_ns() - attack_at) / 1e9

    def fresh() -> bool:
        return all(run.status_at.get(n, 0.0) > attack_end + 0.5 for n in NODES)

    run.wait_for("every node's status after the attack", fresh, 10.0)
    checked_at = time.monotonic_ns()
    with run.cond:
        after = {n: dict(run.status[n].counters) for n in NODES}
    run.wait_for("the mission outcome", lambda: run.outcome is not None, 60.0)
    assert run.outcome is not None and run.outcome.outcome == "reached", run.outcome
    assert run.node_pids() == pids, "a node was restarted"

    # the controller's commands, from the attack until the status check, and as long before
    t0, t1 = cmd_at_wall(attack_at), cmd_at_wall(checked_at)
    during = [t for t in cmd_at if t0 <= t <= t1]
    calm = [t for t in cmd_at if 2 * t0 - t1 <= t < t0]
    assert len(during) > 10, f"{len(during)} commands during the attack"
    gaps = sorted(((b - a) / 1e6, (a - t0) / 1e9) for a, b in itertools.pairwise(during))
    worst = gaps[-1][0]
    print("\nlargest gaps (ms, at s after the attack began):",
          [f"{g:.0f}@{at:.2f}" for g, at in gaps[-5:]])
    calm_worst = max(((b - a) / 1e6 for a, b in itertools.pairwise(calm)), default=0.0)

    def delta(node: str, counter: str) -> int:
        return after[node].get(counter, 0) - before[node].get(counter, 0)

    unaccounted = []
    for node in NODES:
        for t in get_node_type(node).subscribes:
            errors, large = delta(node, f"{t}.decode_errors"), delta(node, f"{t}.too_large")
            lost = delta(node, f"{t}.dropped") + delta(node, f"{t}.missed")
            if errors == 0 or errors + large + lost < JUNK_PER_TOPIC + 1:
                unaccounted.append(f"{node}.{t}: {errors} invalid, {large} too large, "
                                   f"{lost} dropped or missed")
            limit = TOPICS[t].max_payload_bytes
            too_large = 1 + sum(len(MALFORMED[i % len(MALFORMED)]) > limit
                                for i in range(JUNK_PER_TOPIC))
            if TOPICS[t].congestion is Congestion.BLOCK and large != too_large:
                unaccounted.append(f"{node}.{t}: {large} too large, expected {too_large}")
    print(f"\nattack {attack_s:.1f} s; {len(during)} commands from it to the status check, "
          f"largest gap {worst:.1f} ms (before it: {calm_worst:.1f} ms); controller: " + ", ".join(
              f"{k}={delta('controller', k)}" for k in sorted(after["controller"])
              if k.split(".")[-1] in ("too_large", "decode_errors") and
              delta("controller", k)))
    for node in ("sensor_sim", "controller"):
        assert delta(node, "path.too_large") == 1, (node, after[node])
    assert not unaccounted, unaccounted
    assert worst < 100.0, f"largest gap between commands {worst:.0f} ms"
    code, summary = run.wait_exit(15.0)
    assert code == 0, (code, summary.get("reason"), run.tail())


def cmd_at_wall(monotonic_ns: int) -> int:
    """The epoch time (what Zenoh timestamps are) of a ``time.monotonic_ns()`` reading."""
    return time.time_ns() - (time.monotonic_ns() - monotonic_ns)


def test_a_required_node_exiting_stops_the_graph_with_the_reason(
    launch: Callable[..., Launch],
) -> None:
    run = launch()
    pids = _all_up(run)
    os.kill(pids["rover"], signal.SIGKILL)  # required: true, respawn never
    code, summary = run.wait_exit(10.0)
    assert code != 0
    assert summary["reason"] == f"required node rover exited with code {-signal.SIGKILL}", summary
    assert summary["outcome"] is None
    gone = time.monotonic() + 3.0
    while time.monotonic() < gone and any(alive(p) for p in pids.values()):
        time.sleep(0.02)
    assert not [n for n, p in pids.items() if alive(p)], "node processes outlived the launcher"
