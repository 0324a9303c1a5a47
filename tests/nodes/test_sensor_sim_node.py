"""Sensor simulator node on an in-memory bus: map, goal, scan as the Lidar casts it,
collisions, clearance, scene and the clock master."""

from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
import pytest

from robot_sim.nodes.sensor_sim import SensorSimNode, SensorSimParams
from robot_sim.world import World
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.convert import (
    grid_map_of,
    odometry_from,
    path_from,
    scan_data_of,
    scan_pose,
)
from stack.messages.topics import (
    CLOCK,
    CLOCK_CONTROL,
    GOAL,
    MAP,
    ODOM,
    PATH,
    SCAN,
    SCENE,
    SIM_CLEARANCE,
    SIM_COLLISION,
    SIM_TRUTH,
)
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.clock import SimClockFollower, SimClockMaster
from stack.transport.memory import InMemoryBus, MemoryNetwork

SCENARIO = "scenarios/u_trap.yaml"

Graph = tuple[SensorSimNode, InMemoryBus]


@pytest.fixture
def graph() -> Graph:
    net = MemoryNetwork()
    node = SensorSimNode(
        InMemoryBus(network=net),
        SensorSimParams(scenario=SCENARIO, scene_rate_hz=10.0),
        clock=SimClockMaster(1.0, paused=True),
    )
    node.start()
    return node, InMemoryBus(network=net)


def test_map_and_goal_are_latched_for_late_joiners(graph: Graph) -> None:
    _, test = graph
    sc = load_scenario(SCENARIO)
    grid_msg = test.get_latched(MAP)
    assert grid_msg is not None
    grid = grid_map_of(grid_msg.msg)
    assert np.array_equal(grid.occupancy, sc.grid.occupancy) and grid.cell_m == sc.grid.cell_m
    goal = test.get_latched(GOAL)
    assert goal is not None
    assert (goal.msg.x, goal.msg.y) == sc.grid.centre(sc.goal)
    assert goal.msg.tolerance_m == sc.spec.sim.goal_tolerance_m  # type: ignore[union-attr]


def test_scan_is_the_lidar_cast_from_the_latest_odometry(graph: Graph) -> None:
    node, test = graph
    scans = test.subscribe(SCAN)
    pose = Pose2D(3.5, 9.5, 0.7)
    test.publish(ODOM, odometry_from(pose, Velocity(), 0))
    node.tick(2_000_000_000)
    sample = scans.poll()
    assert sample is not None
    sc = load_scenario(SCENARIO)
    assert sc.spec is not None
    ref = sc.spec.lidar.build(sc.spec.sim.seed)
    world = World(sc.grid, sc.spec.world.to_world_spec(sc.spec.sim.seed))
    expected = ref.scan(world, pose, 2.0)
    got = scan_data_of(sample.msg, range_max=ref.range_max_m, range_min=ref.range_min_m)
    sp = scan_pose(sample.msg)
    assert (sp.x, sp.y, sp.yaw) == pytest.approx((3.5, 9.5, 0.7))
    assert got.angle_min == pytest.approx(expected.angle_min)
    assert got.angle_increment == pytest.approx(expected.angle_increment)
    finite = np.isfinite(expected.ranges) & (expected.ranges > 0)
    assert finite.any()
    assert np.allclose(got.ranges[finite], expected.ranges[finite], atol=1e-6)
    assert np.all(~np.isfinite(got.ranges[~finite]))
    assert sample.msg.stamp_ns == 2_000_000_000


def test_contact_is_one_collision_event_and_clearance_follows(graph: Graph) -> None:
    node, test = graph
    hits = test.subscribe(SIM_COLLISION)
    clear = test.subscribe(SIM_CLEARANCE, queue_size=100)
    sc = load_scenario(SCENARIO)
    r, c = np.argwhere(sc.grid.occupancy)[0]
    wall = sc.grid.centre((int(r), int(c)))
    for k, xy in enumerate([(2.5, 9.5), wall, wall, (2.5, 9.5)]):
        test.publish(ODOM, odometry_from(Pose2D(*xy), Velocity(), 0))
        node.tick(k * 100_000_000)
    events = hits.drain()
    assert len(events) == 1 and events[0].msg.obstacle in ("static", "border")
    values = [s.msg.min_clearance_m for s in clear.drain()]
    assert len(values) == 4 and values[0] > 0 and values[1] <= 0 and values[3] > 0
    assert node.counters["collisions"] == 1


def test_a_collision_reports_the_speed_at_the_contact(graph: Graph) -> None:
    """The odometry's twist when the pose is the odometry's; the true pose's change over
    the last tick for a simulated rover's sim/truth (it has no twist)."""
    from stack.messages.convert import pose_in_frame

    node, test = graph
    hits = test.subscribe(SIM_COLLISION, queue_size=10)
    sc = load_scenario(SCENARIO)
    r, c = np.argwhere(sc.grid.occupancy)[0]
    wx, wy = sc.grid.centre((int(r), int(c)))
    free = (2.5, 9.5)
    for k, (xy, vx) in enumerate([(free, 0.3), ((wx, wy), 0.42)]):
        test.publish(ODOM, odometry_from(Pose2D(*xy), Velocity(vx=vx, vy=0.1), 0))
        node.tick(k * 100_000_000)
    (event,) = hits.drain()
    assert event.msg.speed_mps == pytest.approx(math.hypot(0.42, 0.1))
    node.resume()  # sim/truth counts while fresh on the node's clock
    t0 = node.now_ns()
    for k, xy in enumerate([free, (wx - 0.05, wy), free, (wx, wy)]):
        test.publish(SIM_TRUTH, pose_in_frame(Pose2D(*xy), 1))
        node.tick(t0 + k * 100_000_000)
    events = hits.drain()
    assert events, "the true pose went into the wall"
    step = math.hypot(wx - free[0], wy - free[1])
    assert events[-1].msg.speed_mps == pytest.approx(step / 0.1, rel=1e-6)


def test_a_clock_follower_sensor_sim_runs_on_another_masters_clock() -> None:
    """``follow_clock``: the vehicle bridge (or another node) is the clock master; the
    sensor simulator publishes no clock and runs on the clock topic's time."""
    net = MemoryNetwork()
    node = SensorSimNode(InMemoryBus(network=net),
                         SensorSimParams(scenario=SCENARIO, follow_clock=True))
    test = InMemoryBus(network=net)
    seen: list[af.Clock] = []
    test.subscribe(CLOCK, lambda s: seen.append(s.msg))
    node.start()
    node.start_clock_thread()
    assert node.master is None and not node.clock.running
    test.publish(CLOCK, af.Clock(stamp_ns=time.time_ns(), sim_time_ns=7_000_000_000,
                                 rate=5.0))
    node.bus.run_pending()
    assert node.clock.running and 7e9 <= node.now_ns() < 8e9
    test.publish(CLOCK_CONTROL, af.ClockControl(stamp_ns=1, action="pause"))
    node.bus.run_pending()
    time.sleep(0.1)
    assert [c.sim_time_ns for c in seen] == [7_000_000_000], "it publishes no clock"
    node.request_stop()


def test_scene_draws_robot_and_no_scan_without_odometry(graph: Graph) -> None:
    node, test = graph
    scenes = test.subscribe(SCENE)
    scans = test.subscribe(SCAN)
    node.tick(0)
    assert scans.poll() is None and scenes.poll() is None
    test.publish(ODOM, odometry_from(Pose2D(2.5, 9.5), Velocity(), 0))
    node.tick(100_000_000)
    scene = scenes.poll()
    assert scene is not None
    assert "robot" in [e.id for e in scene.msg.entities]


def test_garbage_odometry_is_counted(graph: Graph) -> None:
    node, test = graph
    scans = test.subscribe(SCAN)
    test.publish_raw(test.key(ODOM), b"{]", ODOM.encoding)
    node.tick(0)
    assert node.bus.stats["odom"].decode_errors == 1
    test.publish(ODOM, odometry_from(Pose2D(2.5, 9.5), Velocity(), 0))
    node.tick(100_000_000)
    assert scans.poll() is not None


def test_clock_master_pause_speed_and_follower() -> None:
    master = SimClockMaster(4.0)
    time.sleep(0.05)
    t1 = master.now_ns()
    assert 0.15e9 < t1 < 0.6e9
    master.pause()
    frozen = master.now_ns()
    time.sleep(0.02)
    assert master.now_ns() == frozen and math.isinf(master.wall_s_until(frozen + 1))
    follower = SimClockFollower()
    assert not follower.running and follower.now_ns() == 0
    follower.update(master.message())
    assert not follower.running and follower.now_ns() == frozen
    master.resume()
    follower.update(master.message())
    time.sleep(0.02)
    assert follower.running and follower.now_ns() > frozen
    assert follower.wall_s_until(follower.now_ns() + 400_000_000) == pytest.approx(0.1, abs=0.02)


def test_follower_freezes_when_the_master_goes_silent() -> None:
    follower = SimClockFollower(max_extrapolation_s=0.05)
    follower.update(af.Clock(stamp_ns=time.time_ns(), sim_time_ns=10, rate=1.0))
    time.sleep(0.1)
    a = follower.now_ns()
    time.sleep(0.05)
    assert follower.now_ns() == a <= 10 + 60_000_000


def test_clock_topic_is_published_and_latched(graph: Graph) -> None:
    _node, test = graph
    clock = test.get_latched(CLOCK)
    assert clock is not None and clock.msg.paused and clock.msg.rate == 1.0


def test_clock_control_requests_pause_speed_and_resume_the_master(graph: Graph) -> None:
    node, test = graph
    node.start_clock_thread()
    seen: list[af.Clock] = []
    test.subscribe(CLOCK, lambda s: seen.append(s.msg))

    def request(action: str, speed: float | None = None) -> None:
        test.publish(CLOCK_CONTROL, af.ClockControl(stamp_ns=1, action=action, speed=speed))

    def wait_for(cond: object) -> af.Clock:
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            if seen and cond(seen[-1]):  # type: ignore[operator]
                return seen[-1]
            time.sleep(0.01)
        raise AssertionError(f"no such clock message; last {seen[-1:]}")

    request("resume")
    wait_for(lambda c: not c.paused and c.rate == 1.0)
    request("speed", 3.0)
    wait_for(lambda c: c.rate == 3.0 and not c.paused)
    request("pause")
    frozen = wait_for(lambda c: c.paused).sim_time_ns
    time.sleep(0.05)
    assert node.master.message().sim_time_ns == frozen, "a paused clock stays put"
    assert node.counters["clock_control_pause"] == 1
    assert node.counters["clock_control_speed"] == 1
    node.request_stop()


def test_a_clock_control_with_a_speed_but_the_wrong_action_is_refused() -> None:
    with pytest.raises(ValueError, match="speed is given"):
        af.ClockControl(stamp_ns=1, action="pause", speed=2.0)
    with pytest.raises(ValueError, match="speed is given"):
        af.ClockControl(stamp_ns=1, action="speed")


def test_scans_are_cast_from_sim_truth_and_name_the_odometry_pose(graph: Graph) -> None:
    """With a simulated MAVLink rover the world sees the true pose (sim/truth) and the
    scan message carries the pose the graph believed (odometry); without a fresh truth
    the odometry is both."""
    from stack.messages.convert import pose_in_frame

    node, test = graph
    node.resume()
    truth, believed = Pose2D(3.0, 3.0, 0.5), Pose2D(3.2, 2.9, 0.4)
    test.publish(SIM_TRUTH, pose_in_frame(truth, 1))
    test.publish(ODOM, odometry_from(believed, Velocity(), 1))
    now = node.now_ns()
    assert node.vehicle_poses(now) == (truth, believed)
    got: list[fg.LaserScan] = []
    test.subscribe(SCAN, lambda s: got.append(s.msg))
    node.tick(now)
    assert got, "a scan"
    sp = scan_pose(got[-1])
    assert (sp.x, sp.y, sp.yaw) == pytest.approx((believed.x, believed.y, believed.yaw))
    expected = node.lidar.true_ranges(node.world, truth, now / 1e9)
    ranges = np.asarray(got[-1].ranges)
    ok = np.isfinite(ranges) & np.isfinite(expected)
    assert np.abs(ranges[ok] - expected[ok]).max() < 0.1, "cast from the truth (noise 0.01)"
    stale = now + round(node.params.truth_timeout_s * 1e9) + 1
    assert node.vehicle_poses(stale) == (believed, believed)


def _obstacle_xy(scene: fg.SceneUpdate) -> np.ndarray:
    return np.array([(e.cylinders[0].pose.position.x, e.cylinders[0].pose.position.y)
                     for e in scene.entities if e.id.startswith("obstacle/")])


@pytest.mark.parametrize("world_start", ["path", "clock"])
def test_moving_obstacles_start_with_the_first_path(
    world_start: Literal["path", "clock"],
) -> None:
    """``world_start: path`` (the default) holds the moving obstacles at their start until
    the first global path, then moves them on the time since: the graph's start-up and
    first search (seconds at speed 4) no longer decide where the rover meets them.
    ``clock`` moves them from the clock's 0."""
    net = MemoryNetwork()
    scenario = "scenarios/dynamic.yaml"
    params = SensorSimParams(scenario=scenario, seed=0, world_start=world_start)
    node = SensorSimNode(InMemoryBus(network=net), params,
                         clock=SimClockMaster(1.0, paused=True, start_ns=30_000_000_000))
    node.start()
    test = InMemoryBus(network=net)
    scenes = test.subscribe(SCENE, queue_size=10)
    sc = load_scenario(scenario)
    assert sc.spec is not None
    world = World(sc.grid, sc.spec.world.to_world_spec(0))
    test.publish(ODOM, odometry_from(Pose2D(0.5, 0.5), Velocity(), 0))

    def obstacles_after_tick(now_s: float) -> np.ndarray:
        for _ in range(round(params.scan_rate_hz / params.scene_rate_hz)):
            node.tick(round(now_s * 1e9))
        scene = scenes.drain()[-1]
        return _obstacle_xy(scene.msg)

    before = obstacles_after_tick(25.0)
    test.publish(PATH, path_from([(0.5, 0.5), (19.5, 19.5)], 30_000_000_000,
                                   planner="astar"))  # at 30 s
    after = obstacles_after_tick(42.0)
    if world_start == "path":
        assert np.allclose(before, world.obstacles_at(0.0)[:, :2])
        assert np.allclose(after, world.obstacles_at(12.0)[:, :2])
    else:
        assert np.allclose(before, world.obstacles_at(25.0)[:, :2])
        assert np.allclose(after, world.obstacles_at(42.0)[:, :2])
    assert not np.allclose(world.obstacles_at(12.0), world.obstacles_at(42.0))
    assert not np.allclose(world.obstacles_at(0.0), world.obstacles_at(12.0))
