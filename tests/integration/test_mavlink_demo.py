"""The demo graph through MAVLink drives like the one-process run, which the direct
graph drives like too (tests/integration/test_graph.py): issue 6's bar, held without a
second launch per case.

In the U trap with DWA (the run the launch fault tests use; it is the same on every
machine load) the MAVLink graph reaches the goal within 5% of the one-process length.

On seed 4 of the dynamic scenario with IAPF (the demo's pair; the one seed of 0-11 whose
one-process length moves by under 1% when the obstacles run 0.4 s early or late), the
MAVLink graph reaches without a collision within a 15% sanity bound (its escape loop
around obstacle m2 comes out smaller, or not at all, as the ArduPilot-like vehicle
turns later), and its odometry keeps 50 Hz of simulated time."""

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


def _assert_reached(mavlink: dict[str, Any]) -> None:
    assert mavlink["outcome"] == "reached", mavlink["reason"]
    assert mavlink["messages"].get("mavlink/raw", 0) > 100  # it really went through MAVLink
    assert mavlink["collisions"] == 0, mavlink["collisions"]


def test_mavlink_demo_matches_the_direct_rover_in_the_u_trap(tmp_path: Path) -> None:
    """Against the one-process run, which the direct graph drives within 5% of on this
    map (tests/integration/test_graph.py), so the MAVLink graph is held to the same
    reference without a second launch."""
    one = run_scenario(load_scenario(str(ROOT / "scenarios" / "u_trap.yaml")),
                       global_planner="iaco_paper", local_planner="dwa").result
    assert one.reached and not one.collisions, one.message
    mavlink = _launch(tmp_path, MAVLINK, "scenario:=scenarios/u_trap.yaml", "controller:=dwa",
                      "controller_params:=scenarios/params/none.yaml")
    _assert_reached(mavlink)
    print(f"\nu_trap DWA: MAVLink graph {mavlink['path_length_m']:.2f} m, one-process "
          f"{one.path_length_m:.2f} m")
    assert abs(mavlink["path_length_m"] / one.path_length_m - 1.0) < 0.05, (
        mavlink["path_length_m"], one.path_length_m)


def test_the_mavlink_demo_drives_the_dynamic_demo_like_the_one_process_run(
    tmp_path: Path,
) -> None:
    one = run_scenario(load_scenario(str(ROOT / "scenarios" / "dynamic.yaml")),
                       local_planner="iapf", seed=4).result  # the scenario's planner, as the graphs
    assert one.reached and not one.collisions, one.message
    mavlink = _launch(tmp_path, MAVLINK, "seed:=4")
    _assert_reached(mavlink)
    lengths = (one.path_length_m, mavlink["path_length_m"], mavlink["global_paths"])
    # a sanity bound: how close the graphs drive to the one-process run (the 5% goal of
    # issue 13 §4) is `antfield bench graph`'s to measure over seeds, not a timed test's
    assert abs(mavlink["path_length_m"] / one.path_length_m - 1.0) < 0.15, lengths
    # the bridge's odometry keeps the direct rover's rate, 50 Hz of simulated time, over
    # the drive at least (it starts before the mission does)
    rate = mavlink["messages"]["odom"] / mavlink["travel_time_s"]
    print(f"\ndynamic seed 4: MAVLink graph {lengths}, odom {rate:.1f} Hz of sim time")
    assert rate > 0.8 * 50.0, (mavlink["messages"]["odom"], mavlink["travel_time_s"])
