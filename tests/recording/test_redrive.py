"""Offline re-drive: a recorded run re-planned and re-controlled gives the same output with
the same seed and parameters, and names the first divergence otherwise."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from stack.errors import ConfigError, NoValidCommand
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages.convert import (
    command_from,
    goal_from,
    grid_from,
    odometry_from,
    path_from_plan,
    path_points,
    scan_from,
)
from stack.messages.topics import encode, get_topic, json_schema_bytes
from stack.nav.controllers import make_controller
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from stack.nav.planners import run_planner
from stack.recording.redrive import RedriveConfig, redrive
from stack.recording.writer import McapRecorder
from tools.cli import main

T0 = 1_700_000_000_000_000_000
DT_NS = 100_000_000


def _write(path: Path, items: list[tuple[str, Message]]) -> None:
    with McapRecorder(path) as rec:
        for i, (name, msg) in enumerate(items):
            t = get_topic(name)
            rec.write_message(f"antfield/robot/{name}", t.schema_name, json_schema_bytes(t),
                              "json", encode(msg, t), T0 + i * 1000, T0 + i * 1000)


def _grid() -> GridMap:
    blocked = np.zeros((12, 12), dtype=bool)
    blocked[3:9, 6] = True
    return GridMap(blocked, cell_m=0.5, origin=(0.0, 0.0), name="wall")


def _scan(pose: Pose2D) -> ScanData:
    ang = np.linspace(-math.pi, math.pi, 36, endpoint=False)
    ranges = (3.0 + np.cos(ang + pose.x)).astype(np.float32)  # seeded-free, pose-dependent
    return ScanData(ranges=ranges, angle_min=-math.pi, angle_increment=2 * math.pi / 36,
                    range_max=10.0)


def _run(planner: str, seed: int | None, gain: float, steps: int = 25) -> list[tuple[str, Message]]:
    """A mission as the nodes would record it: map, odom, goal, path, then scan/odom/cmd_vel."""
    grid = _grid()
    start, goal_cell = (10, 1), (1, 10)
    sx, sy = grid.centre(start)
    gx, gy = grid.centre(goal_cell)
    pose = Pose2D(sx, sy, 0.0)
    items: list[tuple[str, Message]] = [("map", grid_from(grid, T0))]
    items.append(("odom", odometry_from(pose, Velocity(), T0)))
    goal = goal_from((gx, gy), T0, goal_id=1)
    items.append(("goal", goal))
    result = run_planner(planner, grid, start, goal_cell, seed=seed)
    path = path_from_plan(result, T0, plan_id=1, goal_id=1)
    items.append(("path", path))
    ctrl = make_controller("iapf", {"attractive_gain": gain})
    pts = path_points(path)
    ctrl.set_path(pts if np.allclose(pts[-1], (gx, gy)) else np.vstack([pts, [[gx, gy]]]))
    ctrl.reset()
    vel = Velocity()
    for k in range(steps):
        stamp = T0 + (k + 1) * DT_NS
        scan = _scan(pose)
        items.append(("scan", scan_from(scan, stamp, sensor_pose=pose)))
        items.append(("odom", odometry_from(pose, vel, stamp)))
        try:
            cmd = ctrl.compute_command(pose, vel, scan)
        except NoValidCommand:
            cmd = Velocity()
        items.append(("cmd_vel", command_from(cmd, stamp)))
        yaw = pose.yaw + cmd.wz * 0.1
        pose = Pose2D(pose.x + cmd.vx * math.cos(yaw) * 0.1,
                      pose.y + cmd.vx * math.sin(yaw) * 0.1, yaw)
        vel = cmd
    items.append(("mission/status", af.MissionStatus(stamp_ns=T0 + 99 * DT_NS, state="reached",
                                                     outcome="reached", goal_id=1)))
    items.append(("cmd_vel", command_from(Velocity(), T0 + 100 * DT_NS)))  # the node's stop
    return items


def test_same_seed_and_params_redrive_identically(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path, _run("iaco", seed=11, gain=5.0))
    report = redrive([path], config=RedriveConfig(range_max_m=10.0))
    assert report.identical, report.lines()
    ctrl = report.stages["controller"]
    assert ctrl.compared == 25 and ctrl.matching == 25 and ctrl.skipped == 1
    assert report.stages["planner"].compared == 1


def test_other_params_diverge_and_the_first_divergence_is_named(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _write(path, _run("astar", seed=None, gain=5.0))
    report = redrive([path], ["controller"],
                     RedriveConfig(controller_params={"max_speed_mps": 0.05}, range_max_m=10.0))
    ctrl = report.stages["controller"]
    assert not report.identical and ctrl.first_divergence is not None
    assert ctrl.first_divergence.index == 1
    assert ctrl.first_divergence.recorded != ctrl.first_divergence.computed
    assert ctrl.first_divergence.inputs["path_plan_id"] == 1


def test_a_changed_seed_shows_in_the_planner_stage(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    items = _run("iaco", seed=11, gain=5.0, steps=2)
    recorded = next(m for n, m in items if n == "path")
    assert isinstance(recorded, af.GlobalPath)
    moved = recorded.model_copy(update={"points": (*recorded.points[:-1], (99.0, 99.0))})
    _write(path, [(n, moved if m is recorded else m) for n, m in items])
    report = redrive([path], ["planner"])
    planner = report.stages["planner"]
    assert planner.divergences == 1 and planner.first_divergence is not None
    assert planner.first_divergence.inputs["seed"] == 11


def test_replay_through_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "run.mcap"
    _write(path, _run("astar", seed=None, gain=5.0, steps=5))
    assert main(["replay", str(path), "--through", "planner,controller", "--json",
                 "--range-max", "10"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["identical"] and out["stages"]["controller"]["compared"] == 5
    assert main(["replay", str(path), "--through", "controller", "--controller-params",
                 '{"max_speed_mps": 0.05}', "--range-max", "10"]) == 1
    assert "first divergence #1" in capsys.readouterr().out


def test_a_recording_without_navigation_topics_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapRecorder(path) as rec:
        rec.write_message("antfield/a/log", "foxglove.Log", b"", "json", b"{}", T0, T0)
    with pytest.raises(ConfigError, match="namespaces"):
        redrive([path])
