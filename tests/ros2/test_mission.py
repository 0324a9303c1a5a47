"""A mission driven from ROS 2: ``demo_ros2.yaml`` without the scenario's goal, and a
``/goal_pose`` sent as rviz2 would send it (a plain Zenoh session with rmw_zenoh's tokens,
CDR and attachment, tests/helpers/ros2.py); the launcher must report the goal reached.
The launcher runs in its own process group on a free loopback port; every process it
started is stopped by PID."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from stack.maps.scenario import load_scenario
from tests.helpers.procs import alive, free_port, started, wait_until
from tests.helpers.ros2 import JAZZY_HASHES, RmwPeer

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = "scenarios/u_trap.yaml"
TS = get_typestore(Stores.ROS2_JAZZY)


def _pose_stamped(x: float, y: float) -> bytes:
    T = TS.types
    msg = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                        frame_id="map"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def test_a_goal_pose_from_ros2_drives_the_mission_to_the_goal(tmp_path: Path) -> None:
    from tools.bench.bus import _children

    port = free_port()
    out, err = tmp_path / "stdout", tmp_path / "stderr"
    with out.open("w") as fo, err.open("w") as fe:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo_ros2.yaml",
             f"scenario:={SCENARIO}", "controller:=dwa", "speed:=8", "scenario_goal:=false",
             "--port", str(port), "--no-record", "--out", str(tmp_path / "out"),
             "--timeout", "90", "--json", "--quiet"],
            cwd=ROOT, stdout=fo, stderr=fe, process_group=0)
    seen: dict[int, int | None] = {}
    peer: RmwPeer | None = None
    try:
        peer = RmwPeer(f"tcp/127.0.0.1:{port}")
        peer.wait_tokens(lambda toks: any("/MS/%/%/antfield_bridge/%goal_pose/" in t
                                          for t in toks), 60.0)
        for pid in _children(proc.pid):
            seen.setdefault(pid, started(pid))
        plans = peer.subscribe("/plan", "nav_msgs::msg::dds_::Path_",
                               "RIHS01_" + JAZZY_HASHES["nav_msgs/msg/Path"])
        pub = peer.publisher("/goal_pose", "geometry_msgs::msg::dds_::PoseStamped_",
                             "RIHS01_" + JAZZY_HASHES["geometry_msgs/msg/PoseStamped"])
        sc = load_scenario(ROOT / SCENARIO)
        gx, gy = sc.grid.centre(sc.goal)
        plan: list[object] = []

        def planned() -> bool:  # one goal per second until a plan for it comes back
            peer.put(pub, _pose_stamped(gx, gy))
            with contextlib.suppress(queue.Empty):
                plan.append(TS.deserialize_cdr(plans.get(timeout=1.0).payload,
                                               "nav_msgs/msg/Path"))
            return bool(plan)

        wait_until(planned, 30.0, step_s=0.0)
        last = plan[0].poses[-1].pose.position  # type: ignore[attr-defined]
        assert (last.x, last.y) == pytest.approx((gx, gy), abs=sc.grid.cell_m)
        code = proc.wait(120)
        lines = [ln for ln in out.read_text().splitlines() if ln.startswith("{")]
        assert code == 0, err.read_text()[-2000:]
        summary = json.loads(lines[-1])
        assert summary["outcome"] == "reached"
    finally:
        if peer is not None:
            peer.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
        for pid, t in seen.items():
            if alive(pid, t):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
    assert not [pid for pid, t in seen.items() if alive(pid, t)], "processes left"
