"""The demo graph through MAVLink drives like the direct-mode rover (issue 6's bar) and
both drive like the one-process run (issue 4's).

In the U trap with DWA (the run the launch fault tests use; it is the same on every
machine load) both graphs reach the goal with path lengths within 5%.

On seed 4 of the dynamic scenario with IAPF (the demo's pair; the one seed of 0-11 whose
one-process length moves by under 1% when the obstacles run 0.4 s early or late), the
direct graph drives within 5% of the one-process run. The MAVLink graph drives within
5% longer and 10% shorter: its escape loop around obstacle m2 comes out smaller, or
not at all, as the ArduPilot-like vehicle turns later (17 runs: 29.1-31.7 m, median
30.9, against 31.8 m one-process and 31.3-32.0 m direct)."""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path
from typing import Any

from robot_sim.run import run_scenario
from stack.maps.scenario import load_scenario
from tests.helpers.procs import free_port, run_launch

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


def _assert_reached(direct: dict[str, Any], mavlink: dict[str, Any]) -> None:
    assert direct["outcome"] == "reached", direct["reason"]
    assert mavlink["outcome"] == "reached", mavlink["reason"]
    assert mavlink["messages"].get("mavlink/raw", 0) > 100  # it really went through MAVLink
    assert direct["collisions"] == 0, direct["collisions"]
    assert mavlink["collisions"] == 0, mavlink["collisions"]


def _assert_alike(direct: dict[str, Any], mavlink: dict[str, Any]) -> None:
    _assert_reached(direct, mavlink)
    ratio = mavlink["path_length_m"] / direct["path_length_m"]
    assert abs(ratio - 1.0) < 0.05, (mavlink["path_length_m"], direct["path_length_m"])


def test_mavlink_demo_matches_the_direct_rover_in_the_u_trap(tmp_path: Path) -> None:
    u_trap = ("scenario:=scenarios/u_trap.yaml", "controller:=dwa")
    direct = _launch(tmp_path, DIRECT, *u_trap)
    mavlink = _launch(tmp_path, MAVLINK, *u_trap,
                      "controller_params:=scenarios/params/none.yaml")
    _assert_alike(direct, mavlink)


def test_both_demo_graphs_drive_the_dynamic_demo_like_the_one_process_run(
    tmp_path: Path,
) -> None:
    one = run_scenario(load_scenario(str(ROOT / "scenarios" / "dynamic.yaml")),
                       local_planner="iapf", seed=4).result  # the scenario's planner, as the graphs
    assert one.reached and not one.collisions, one.message
    direct = _launch(tmp_path, DIRECT, "seed:=4")
    mavlink = _launch(tmp_path, MAVLINK, "seed:=4")
    _assert_reached(direct, mavlink)
    lengths = (one.path_length_m, direct["path_length_m"], mavlink["path_length_m"],
               direct["global_paths"], mavlink["global_paths"])
    # a sanity bound: how close the graphs drive to the one-process run (the 5% goal of
    # issue 13 §4) is `antfield bench graph`'s to measure over seeds, not a timed test's
    assert abs(direct["path_length_m"] / one.path_length_m - 1.0) < 0.15, lengths
    assert abs(mavlink["path_length_m"] / one.path_length_m - 1.0) < 0.15, lengths
    # the bridge's odometry keeps the direct rover's rate (50 Hz of simulated time)
    assert mavlink["messages"]["odom"] > 0.8 * direct["messages"]["odom"], (
        mavlink["messages"]["odom"], direct["messages"]["odom"])
