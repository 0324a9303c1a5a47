"""The bridge against ArduPilot Rover's own SITL (tests/helpers/sitl.py; skipped with one
line saying how to get SITL where ARDUPILOT_SITL names none). The vehicle runs at
``--speedup`` 5 or 10 to keep these inside the suite's time budget; what they rely on is
written down in docs/mavlink.md#sitl-timings-and-limits."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from stack.messages import antfield as af
from stack.messages.topics import CLOCK, LOG, VEHICLE_STATUS
from stack.nodes.clock import SimClockFollower
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.recording.reader import iter_messages
from stack.transport.memory import InMemoryBus
from stack.vehicle.mavlink_link import CommandRejected, LinkConfig, MavlinkLink
from stack.vehicle.session import SessionConfig, SessionState, VehicleSession
from tests.helpers.procs import free_port, run_launch, wait_until
from tests.helpers.sitl import require_sitl, start_sitl

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

ROOT = Path(__file__).resolve().parents[2]
RATE_REASON = "Requested rate for message ID 32 too fast. Increase SCHED_LOOP_RATE"


def test_sitl_refusals_rates_and_arming_on_its_clock() -> None:
    """Against SITL at speedup 10: an early arm is refused with ArduPilot's own reason
    (sent after the ACK); 50 Hz of LOCAL_POSITION_NED is denied with a two-part
    STATUSTEXT, 40 Hz granted and received (on the vehicle's clock); GUIDED arming,
    refused until the EKF uses GPS (~41 s of vehicle time), succeeds within the default
    bound, which counts the vehicle's time (about 4 s of wall time here)."""
    with start_sitl("rover-skid", speedup=10) as sitl, \
            MavlinkLink(LinkConfig(url=sitl.url)) as link:
        link.wait_heartbeat(10)
        with pytest.raises(CommandRejected) as err:
            link.arm()
        reason = err.value.reason or ""
        assert reason.startswith(("Arm: ", "PreArm: ")), reason
        session = VehicleSession(link, SessionConfig())
        assert session.request_rate("LOCAL_POSITION_NED", 50.0) == 40.0
        assert any(RATE_REASON in w and "granted 40 Hz" in w for w in session.warnings)
        assert RATE_REASON in [t.text for t in link.statustexts()]  # joined where logged
        time.sleep(1.2 * session.odom_meter.window_s / sitl.speedup)
        rate = session.odom_rate_hz()
        assert rate is not None and 36.0 < rate < 44.0, rate
        t0, v0 = time.monotonic(), link.vehicle_time_s()
        session.start()
        v1 = link.vehicle_time_s()
        assert session.state == SessionState.ACTIVE
        wait_until(lambda: link.snapshot().armed, 2)  # as its next HEARTBEAT says
        assert v0 is not None and v1 is not None and v1 > 35.0, (v0, v1)
        assert time.monotonic() - t0 < 0.5 * session.config.arm_timeout_s
        errors = session.shutdown()
        assert not errors, errors


def test_sitl_drives_the_graph_clock_at_its_speedup() -> None:
    """The bridge with ``clock_master`` against SITL at speedup 5: the clock it publishes
    (what sensor_sim ``follow_clock`` and every ``use_sim_time`` node run on) advances
    5 times as fast as wall time; the 50 Hz it is asked for falls back to 40 Hz,
    measured and reported in vehicle/status; it arms within the default bound."""
    with start_sitl("rover-skid", speedup=5) as sitl:
        bus = InMemoryBus("t", synchronous=False)
        probe = InMemoryBus("t", network=bus.network, synchronous=False)
        statuses: list[af.VehicleStatus] = []
        logs: list[str] = []
        clocks: list[tuple[float, af.Clock]] = []
        follower = SimClockFollower()

        def on_clock(sample: Any) -> None:
            clocks.append((time.monotonic(), sample.msg))
            follower.update(sample.msg)

        probe.subscribe(VEHICLE_STATUS, lambda s: statuses.append(s.msg))
        probe.subscribe(LOG, lambda s: logs.append(s.msg.message))
        probe.subscribe(CLOCK, on_clock)
        node = VehicleBridgeNode(bus, VehicleBridgeParams(
            url=sitl.url, clock_master=True, telemetry_rate_hz=50.0, connect_timeout_s=10.0))
        node.start()
        spin = threading.Thread(target=node.spin, daemon=True)
        spin.start()
        try:
            wait_until(lambda: len(clocks) > 10, 10)
            (w0, c0), f0 = clocks[-1], follower.now_ns()
            time.sleep(2.0)
            (w1, c1), f1 = clocks[-1], follower.now_ns()
            rate = (c1.sim_time_ns - c0.sim_time_ns) / 1e9 / (w1 - w0)
            assert 4.5 < rate < 5.5, rate
            assert 4.5 < (f1 - f0) / 1e9 / 2.0 < 5.5
            assert 4.5 < c1.rate < 5.5
            wait_until(lambda: bool(statuses) and statuses[-1].system_status == "active", 30)
            wait_until(lambda: statuses[-1].odom_rate_hz is not None
                       and 36.0 < statuses[-1].odom_rate_hz < 44.0, 5)
            assert statuses[-1].odom_rate_granted_hz == 40.0
            assert any(RATE_REASON in m for m in logs), logs
            assert not any("far below" in m for m in logs)
        finally:
            node.request_stop()
            spin.join(timeout=10)
            node.close()
            probe.close()


def test_sitl_bench_mavlink_measures_the_real_vehicle() -> None:
    """``antfield bench mavlink --url``: the bridge drives SITL through the bench's relay,
    and the result names ArduPilot Rover as the vehicle measured."""
    with start_sitl("rover-skid", speedup=10) as sitl:
        out = subprocess.run(
            [sys.executable, "-m", "tools.cli", "bench", "mavlink", "--url", sitl.url,
             "-n", "50", "--bus", "memory", "--json"],
            cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert out.returncode == 0, out.stderr[-1500:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["vehicle"].startswith("ArduPilot Rover"), result["vehicle"]
    assert sitl.url in result["vehicle"]
    assert result["bridge"]["n"] == 50 and result["bridge"]["lost"] == 0


def sim_per_wall(stamps: list[tuple[int, int]]) -> float:
    """Node-time seconds per wall second between the first fifth and the end of a run
    of (wall log time, node-time stamp) pairs."""
    (w0, s0), (w1, s1) = stamps[len(stamps) // 5], stamps[-1]
    return (s1 - s0) / (w1 - w0)


def test_sitl_external_vehicle_graph_runs_on_the_vehicles_clock(tmp_path: Path) -> None:
    """``external_vehicle.yaml vehicle_clock:=true`` against SITL at speedup 5: the whole
    graph runs on the vehicle's clock, the bridge its master: the recorded clock and the
    sensor simulator's scans (10 Hz of node time) advance 5 times as fast as wall time,
    and the bridge arms and the controller drives (whether the mission succeeds on
    ArduPilot is not asked here)."""
    mcap = tmp_path / "run.mcap"
    with start_sitl("rover-skid", speedup=5) as sitl:
        _code, stdout, stderr = run_launch(
            [sys.executable, "-m", "tools.cli", "launch",
             "scenarios/launch/external_vehicle.yaml", f"vehicle_url:={sitl.url}",
             "vehicle_clock:=true", "--port", str(free_port()), "--json", "--quiet",
             "--out", str(tmp_path), "--record", str(mcap), "--timeout", "15"],
            timeout_s=60, cwd=ROOT)
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["first_cmd_vel_s"] is not None, (summary["reason"], stderr[-1500:])
    stamps: dict[str, list[tuple[int, int]]] = {"clock": [], "scan": []}
    for m in iter_messages(mcap):
        topic = m.topic.rsplit("/", 1)[-1]
        if topic in stamps:
            d = json.loads(m.data)
            stamp = d["sim_time_ns"] if topic == "clock" else (
                d["timestamp"]["sec"] * 10**9 + d["timestamp"]["nsec"])
            stamps[topic].append((m.log_time_ns, stamp))
    assert len(stamps["scan"]) > 50, summary
    for topic, pairs in stamps.items():
        assert 4.5 < sim_per_wall(pairs) < 5.5, (topic, sim_per_wall(pairs))


def test_sitl_bench_ardupilot_runs_the_mission_beside_the_one_process_run(
        tmp_path: Path) -> None:
    """``antfield bench ardupilot`` on one seed of the skid-steered frame: SITL started and
    stopped by the bench, the whole graph drove the mission on the vehicle's clock, and
    the table, the JSON and the verdict line hold the run beside the one-process runs
    of the same seed (whether SITL's run meets the goal is the bench's, not this test's,
    question: it depends on the host's load at speedup 5)."""
    require_sitl("rover-skid")
    out_json = tmp_path / "ardupilot.json"
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "bench", "ardupilot", "--seeds", "1", "--seed",
         "2", "--frame", "rover-skid", "--speedup", "5", "--json", str(out_json), "--quiet"],
        cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert out.returncode == 0, out.stderr[-1500:]
    result = json.loads(out_json.read_text())
    assert result["seeds"] == [2] and result["speedup"] == 5.0
    (run,) = result["runs"]["rover-skid"]
    assert run["one_process"]["outcome"] == "reached"
    assert run["model"]["length_m"] > 20.0
    assert run["sitl"]["length_m"] > 10.0, run["sitl"]  # the graph drove the vehicle
    assert run["sitl"]["outcome"] != "LaunchFailed", run["sitl"]
    assert "rover-skid: " in out.stdout and "reached without collision" in out.stdout
