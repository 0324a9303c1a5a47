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
from stack.nodes.redrive import RedriveConfig, redrive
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
    assert ctrl.compared == ctrl.matching == 26  # the stop command too: zero either way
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
    assert out["identical"] and out["stages"]["controller"]["compared"] == 6
    assert main(["replay", str(path), "--through", "controller", "--controller-params",
                 '{"max_speed_mps": 0.05}', "--range-max", "10"]) == 1
    assert "first divergence #1" in capsys.readouterr().out


def test_a_recording_without_navigation_topics_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapRecorder(path) as rec:
        rec.write_message("antfield/a/log", "foxglove.Log", b"", "json", b"{}", T0, T0)
    with pytest.raises(ConfigError, match="namespaces"):
        redrive([path])


# --- a controller node's own run, recorded as the recorder would ------------------------------


def _node_run(path: Path, steps: int = 60, *, odom_late: bool = False,
              limits: af.VehicleLimits | None = None, **params: object) -> int:
    """A ControllerNode on an InMemoryBus closed through the rover and LiDAR simulators;
    every sample on ``antfield/**`` is written in the order published, or with
    ``odom_late`` each odometry after the command computed from it (as a recorder on
    another link can receive them). Returns the number of commands."""
    from robot_sim.lidar import Lidar
    from robot_sim.rover import RoverLimits, RoverState, step_state
    from robot_sim.world import World
    from stack.messages.convert import path_from, velocity_of
    from stack.messages.topics import CMD_VEL, GOAL, ODOM, PATH, SCAN, VEHICLE_LIMITS
    from stack.nodes.clock import ManualClock
    from stack.nodes.controller import ControllerNode, ControllerNodeParams
    from stack.transport.memory import InMemoryBus, MemoryNetwork

    occ = np.zeros((8, 12), dtype=bool)
    occ[3:8, 6] = True
    world = World(GridMap(occ, cell_m=1.0, name="wall"))
    pts = [(1.5, 1.5), (4.5, 3.5), (5.5, 6.5), (7.5, 6.5), (10.5, 1.5)]
    rover = RoverLimits(max_speed_m_s=0.6, max_accel_m_s2=0.5)
    net = MemoryNetwork()
    rec = McapRecorder(path)
    log_ns = [T0]

    held: list[object] = []

    def write(sample: object) -> None:
        key = sample.key  # type: ignore[attr-defined]
        if odom_late and key.endswith("/odom"):
            held.append(sample)
            return
        t = get_topic(key.split("/", 2)[2])
        log_ns[0] += 1000
        rec.write_message(key, t.schema_name, json_schema_bytes(t), "json",
                          sample.payload, log_ns[0], log_ns[0])  # type: ignore[attr-defined]
        if key.endswith("/cmd_vel"):
            for late in held:
                log_ns[0] += 1000
                rec.write_message(late.key, "antfield.Odometry",  # type: ignore[attr-defined]
                                  json_schema_bytes("odom"), "json",
                                  late.payload, log_ns[0], log_ns[0])  # type: ignore[attr-defined]
            held.clear()

    net.subscribe("antfield/**", write)
    clock = ManualClock(0)
    node = ControllerNode(
        InMemoryBus(network=net),
        ControllerNodeParams.model_validate(
            {"controller": "iapf", "rate_hz": 10.0, "rover": rover.model_dump(), **params}),
        clock=clock,
    )
    node.start()
    test = InMemoryBus(network=net)
    cmds = test.subscribe(CMD_VEL, queue_size=10_000)
    if limits is not None:
        test.publish(VEHICLE_LIMITS, limits)
        node.tick(clock.now_ns())
    test.publish(GOAL, goal_from(pts[-1], 0, tolerance_m=0.25, goal_id=1))
    test.publish(PATH, path_from(pts, 0, planner="astar", goal_id=1))
    lidar = Lidar(seed=0)
    state = RoverState(Pose2D(1.5, 1.5, 0.5), Velocity())
    n = 0
    for _ in range(steps):
        now = clock.now_ns()
        test.publish(ODOM, odometry_from(state.pose, state.velocity, now))
        test.publish(SCAN, scan_from(lidar.scan(world, state.pose, now / 1e9), now,
                                     sensor_pose=state.pose))
        node.tick(now)
        got = cmds.drain()
        n += len(got)
        state = step_state(state, velocity_of(got[-1].msg) if got else Velocity(), 0.1, rover)
        clock.advance_s(0.1)
    rec.finish()
    return n


def test_a_controller_node_run_redrives_identically_with_its_recorded_params(
    tmp_path: Path,
) -> None:
    path = tmp_path / "node.mcap"
    n = _node_run(path)
    report = redrive([path], ["controller"])
    ctrl = report.stages["controller"]
    assert report.identical, report.lines()
    assert ctrl.compared == n == 60 and ctrl.skipped == 0
    assert any("from the recording" in note for note in ctrl.notes)
    # the CLI's default --controller (iapf) does not override the recorded node
    assert main(["replay", str(path), "--through", "controller"]) == 0


@pytest.mark.parametrize("steering", ["ackermann", "skid"])
def test_a_run_on_a_vehicles_limits_redrives_identically(tmp_path: Path, steering: str) -> None:
    """The node drove with the vehicle's turning lag as its heading lead and, for a car,
    with every command shaped to the car's turn radius: the re-drive takes the recorded
    ``vehicle/limits`` as the node did, and computes the same commands."""
    path = tmp_path / "vehicle.mcap"
    car = steering == "ackermann"
    limits = af.VehicleLimits(stamp_ns=0, steering=steering, can_pivot=not car,
                              max_speed_m_s=0.6, max_yaw_rate_rad_s=1.2,
                              min_turn_radius_m=0.9 if car else 0.0,
                              max_yaw_accel_rad_s2=2.0, latency_s=0.06, source="vehicle")
    n = _node_run(path, limits=limits)
    report = redrive([path], ["controller"])
    ctrl = report.stages["controller"]
    assert report.identical, report.lines()
    assert ctrl.compared == n and n >= 59


def test_a_run_recorded_in_the_foxglove_profile_redrives_as_its_json_recording(
    tmp_path: Path,
) -> None:
    """The same run written by the recorder's engine with its scans as protobuf (the
    default profile) re-drives identically: the reader gives the scans back as the bus's
    JSON, no-return beams included."""
    from stack.messages.topics import TOPICS, split_key
    from stack.recording import inspect, iter_messages
    from stack.recording.recorder import ReceivedSample, Recorder

    src, proto = tmp_path / "json.mcap", tmp_path / "foxglove.mcap"
    n = _node_run(src)
    rec = Recorder(McapRecorder(proto), profile="foxglove")
    rec.record_batch([ReceivedSample(m.topic, m.data, TOPICS[split_key(m.topic)[1]].encoding,
                                     m.log_time_ns) for m in iter_messages(src)])
    rec.finish()
    scans = [t for t in inspect(proto).topics if t.topic.endswith("/scan")]
    assert scans and scans[0].message_encoding == "protobuf"
    report = redrive([proto], ["controller"])
    assert report.identical, report.lines()
    assert report.stages["controller"].compared == n


def test_a_command_recorded_before_its_odometry_still_redrives_identically(
    tmp_path: Path,
) -> None:
    path = tmp_path / "late.mcap"
    n = _node_run(path, odom_late=True)
    report = redrive([path], ["controller"])
    assert report.identical, report.lines()
    assert report.stages["controller"].compared == n


def test_one_changed_node_parameter_names_the_first_divergence(tmp_path: Path) -> None:
    path = tmp_path / "node.mcap"
    _node_run(path)
    report = redrive([path], ["controller"],
                     RedriveConfig(controller_params={"max_speed_mps": 0.1}))
    d = report.stages["controller"].first_divergence
    assert not report.identical and d is not None
    assert d.index >= 1 and d.recorded != d.computed and d.max_abs_diff > 0.0
    assert d.computed["vx"] <= 0.1 < d.recorded["vx"]
    assert d.inputs["goal_id"] == 1 and d.inputs["stamp_ns"] == (d.index - 1) * 100_000_000
    report = redrive([path], ["controller"],
                     RedriveConfig(node_params={"rover": {"max_speed_m_s": 0.3}}))
    assert report.stages["controller"].first_divergence is not None


def test_the_recorded_controller_wins_unless_another_is_named(tmp_path: Path) -> None:
    """Regression: a re-drive given ``iapf`` by name kept a recorded ``dwa`` (the name was
    taken for the CLI's default), and without a name the CLI re-drove what it was told."""
    path = tmp_path / "dwa.mcap"
    _node_run(path, steps=30, controller="dwa")
    report = redrive([path], ["controller"])
    assert report.identical, report.lines()
    assert any("from the recording (dwa," in n for n in report.stages["controller"].notes)
    assert main(["replay", str(path), "--through", "controller"]) == 0
    named = redrive([path], ["controller"], RedriveConfig(controller="iapf"))
    assert any("iapf instead of the recorded dwa" in n for n in named.stages["controller"].notes)
    assert not named.identical
