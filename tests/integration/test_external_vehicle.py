"""external_vehicle.yaml against a vehicle the graph did not start: the simulated
MAVLink rover runs on its own (``--no-bus``, as a real rover or an autopilot's SITL
would), and the graph drives it to the goal through the vehicle bridge alone. The rover
runs its clock at 4x wall time and the graph follows the vehicle's clock
(``vehicle_clock:=true``), as it does a SITL started with ``--speedup 4``."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

from tests.helpers.procs import free_port

ROOT = Path(__file__).resolve().parents[2]


def test_external_vehicle_graph_drives_a_vehicle_it_did_not_start(tmp_path: Path) -> None:
    udp = free_port(kind=socket.SOCK_DGRAM)
    rover = subprocess.Popen(
        [sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
         "--url", f"udpout:127.0.0.1:{udp}",
         "--params-json", json.dumps({"scenario": "scenarios/u_trap.yaml", "speed": 4})],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, process_group=0)
    launch = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/external_vehicle.yaml",
         "scenario:=scenarios/u_trap.yaml", f"vehicle_url:=udpin:127.0.0.1:{udp}",
         "vehicle_clock:=true",
         "--port", str(free_port()), "--no-record", "--json", "--quiet",
         "--out", str(tmp_path), "--timeout", "150"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0)
    try:
        stdout, stderr = launch.communicate(timeout=200)
    finally:
        for p in (launch, rover):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT if p is rover else signal.SIGKILL)
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "reached", (summary["reason"], stderr[-1500:])
    assert summary["collisions"] == 0
    assert summary["messages"]["mavlink/raw"] > 100
    assert "sim/truth" not in summary["messages"]  # no simulated rover in this graph
