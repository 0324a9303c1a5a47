"""The demo graph through MAVLink drives like the direct-mode rover (issue 6's bar):
both graphs reach the goal, with path lengths within 5%.

Two runs of each graph: the U trap with DWA (the run the launch fault tests use; it is
the same on every machine load) and seed 4 of the dynamic scenario with IAPF, what
``make demo`` runs (seed 4 drove 31.35 and 31.6 m through MAVLink, 31.28 m direct;
other seeds' lengths vary with timing by several percent for either rover)."""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path
from typing import Any

from tests.procs import free_port, run_launch

ROOT = Path(__file__).resolve().parents[2]
DIRECT = "scenarios/launch/demo.yaml"
MAVLINK = "scenarios/launch/demo_mavlink.yaml"


def _launch(out: Path, launch_file: str, *args: str) -> dict[str, Any]:
    if launch_file == MAVLINK:  # never the default 14550 another MAVLink peer may use
        args = (*args, f"mavlink_port:={free_port(socket.SOCK_DGRAM)}")
    argv = [sys.executable, "-m", "tools.cli", "launch", launch_file, *args, "speed:=4",
            "--port", str(free_port()), "--no-record", "--json", "--quiet",
            "--out", str(out / Path(launch_file).stem), "--timeout", "150"]
    _, stdout, stderr = run_launch(argv, 200, ROOT)
    assert stdout.strip(), stderr[-2000:]
    summary: dict[str, Any] = json.loads(stdout.strip().splitlines()[-1])
    return summary


def _assert_alike(direct: dict[str, Any], mavlink: dict[str, Any]) -> None:
    assert direct["outcome"] == "reached", direct["reason"]
    assert mavlink["outcome"] == "reached", mavlink["reason"]
    assert mavlink["messages"].get("mavlink/raw", 0) > 100  # it really went through MAVLink
    assert mavlink["collisions"] == 0, mavlink["collisions"]
    ratio = mavlink["path_length_m"] / direct["path_length_m"]
    assert abs(ratio - 1.0) < 0.05, (mavlink["path_length_m"], direct["path_length_m"])


def test_mavlink_demo_matches_the_direct_rover_in_the_u_trap(tmp_path: Path) -> None:
    u_trap = ("scenario:=scenarios/u_trap.yaml", "controller:=dwa")
    direct = _launch(tmp_path, DIRECT, *u_trap)
    mavlink = _launch(tmp_path, MAVLINK, *u_trap,
                      "controller_params:=scenarios/params/none.yaml")
    _assert_alike(direct, mavlink)


def test_mavlink_demo_matches_the_direct_rover_on_the_dynamic_demo(tmp_path: Path) -> None:
    direct = _launch(tmp_path, DIRECT, "seed:=4")
    mavlink = _launch(tmp_path, MAVLINK, "seed:=4")
    _assert_alike(direct, mavlink)
    # the bridge's odometry keeps the direct rover's rate (50 Hz of simulated time)
    assert mavlink["messages"]["odom"] > 0.8 * direct["messages"]["odom"], (
        mavlink["messages"]["odom"], direct["messages"]["odom"])
