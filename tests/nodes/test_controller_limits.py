"""The controller node follows the vehicle's limits on ``vehicle/limits``: a car-like
rover (it cannot pivot) gets only commands it can follow, and reaches a goal a
turn-in-place command would leave it circling or stuck in front of; without the topic
(the direct rover graph) nothing changes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_sim.lidar import Lidar
from robot_sim.world import World
from stack.messages import antfield as af
from stack.messages.convert import goal_from, odometry_from, path_from, scan_from, velocity_of
from stack.messages.topics import CMD_VEL, GOAL, ODOM, PATH, SCAN, VEHICLE_LIMITS
from stack.nav.controllers.feasible import SteeringLimits, is_feasible
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.clock import ManualClock
from stack.nodes.controller import ControllerNode, ControllerNodeParams
from stack.transport.memory import InMemoryBus, MemoryNetwork

RATE = 10.0
DT = 1.0 / RATE
R_MIN = 0.9  # ArduPilot's stock `rover` SITL: TURN_RADIUS 0.9 m

CAR = af.VehicleLimits(
    stamp_ns=0, steering="ackermann", can_pivot=False, max_speed_m_s=16.7,
    cruise_speed_m_s=5.0, max_accel_m_s2=1.0, max_yaw_rate_rad_s=math.radians(120.0),
    min_turn_radius_m=R_MIN, source="vehicle", params={"TURN_RADIUS": 0.9},
)
SKID = CAR.model_copy(update={"steering": "skid", "can_pivot": True, "min_turn_radius_m": 0.0})

# open ground; the goal lies behind the rover's start heading, so the local planner's
# first wish is to turn round where it stands
START = Pose2D(2.0, 4.0, 0.0)
GOAL_XY = (1.0, 4.0)


def car_step(pose: Pose2D, cmd: Velocity, dt: float) -> Pose2D:
    """A car-like rover following ``cmd``: the yaw rate it gets is at most |v| / R_min
    (bicycle model), none at all standing still; exact arc integration."""
    v = cmd.vx
    w = max(-abs(v) / R_MIN, min(abs(v) / R_MIN, cmd.wz))
    if abs(w) < 1e-12:
        return Pose2D(pose.x + v * dt * math.cos(pose.yaw), pose.y + v * dt * math.sin(pose.yaw),
                      pose.yaw)
    yaw = pose.yaw + w * dt
    r = v / w
    return Pose2D(pose.x + r * (math.sin(yaw) - math.sin(pose.yaw)),
                  pose.y - r * (math.cos(yaw) - math.cos(pose.yaw)), yaw)


class CarLoop:
    """The node between a test bus and a car-like rover in an empty 8 m x 8 m world."""

    def __init__(self, limits: af.VehicleLimits | None, goal: tuple[float, float] = GOAL_XY,
                 **params: object) -> None:
        self.goal = goal
        net = MemoryNetwork()
        self.clock = ManualClock(0)
        self.test = InMemoryBus(network=net)
        if limits is not None:  # latched, as the bridge publishes it once connected
            self.test.publish(VEHICLE_LIMITS, limits)
        self.node = ControllerNode(
            InMemoryBus(network=net),
            ControllerNodeParams.model_validate({
                "controller": "iapf", "rate_hz": RATE,
                # with reverse off the field never reverses, so it
                # turns in place toward a goal behind
                "params": {"reverse": False}, **params}),
            clock=self.clock,
        )
        self.node.start()
        self.cmds = self.test.subscribe(CMD_VEL, queue_size=10_000)
        self.world = World(GridMap(np.zeros((8, 8), dtype=bool), cell_m=1.0, name="open"))
        self.lidar = Lidar(seed=0)
        self.pose = START
        self.velocity = Velocity()
        self.sent: list[Velocity] = []

    def publish_goal(self) -> None:
        self.test.publish(GOAL, goal_from(self.goal, 0, tolerance_m=0.25, goal_id=1))
        self.test.publish(PATH, path_from([(START.x, START.y), self.goal], 0, planner="astar",
                                          goal_id=1))

    def step(self) -> None:
        now = self.clock.now_ns()
        self.test.publish(ODOM, odometry_from(self.pose, self.velocity, now))
        scan = self.lidar.scan(self.world, self.pose, now / 1e9)
        self.test.publish(SCAN, scan_from(scan, now, sensor_pose=self.pose))
        self.node.tick(now)
        got = self.cmds.drain()
        cmd = velocity_of(got[-1].msg) if got else Velocity()
        self.sent.append(cmd)
        self.pose = car_step(self.pose, cmd, DT)
        self.velocity = Velocity(cmd.vx, 0.0, cmd.wz)
        self.clock.advance_s(DT)

    def drive(self, steps: int) -> None:
        self.publish_goal()
        for _ in range(steps):
            self.step()
            if self.node.mission in ("reached", "failed"):
                return


def test_a_car_reaches_a_goal_behind_it_with_the_limits() -> None:
    loop = CarLoop(CAR, yaw_rate_cap="radius")  # the bicycle model's rule in full
    loop.drive(600)
    assert loop.node.mission == "reached", (loop.node.reason, loop.pose)
    steering = SteeringLimits(can_pivot=False, min_turn_radius_m=R_MIN,
                              max_yaw_rate_rps=math.radians(120.0))
    assert all(is_feasible(c, steering) for c in loop.sent)
    assert loop.node.status().counters["cmd_shaped"] > 0
    assert loop.node.counters["vehicle_limits"] == 1


def test_a_goal_just_beside_the_car_is_reached_by_backing_up_first() -> None:
    # 0.6 m to the left: inside the 0.9 m turning circle, no forward arc gets there
    loop = CarLoop(CAR, goal=(START.x, START.y + 0.6))
    loop.drive(300)
    assert loop.node.mission == "reached", (loop.node.reason, loop.pose)
    assert loop.sent[0].vx < 0.0 < loop.sent[0].wz  # backs up, turning toward the goal
    assert any(c.vx > 0.0 for c in loop.sent)


def test_the_same_car_without_the_limits_turns_in_place_and_gets_nowhere() -> None:
    loop = CarLoop(None)
    loop.drive(600)
    assert loop.node.mission != "reached"
    assert math.hypot(loop.pose.x - START.x, loop.pose.y - START.y) < 0.3
    assert "cmd_shaped" not in loop.node.counters


def test_the_planner_is_built_with_the_limits_and_a_pivoting_vehicle_changes_nothing() -> None:
    car = CarLoop(CAR)
    car.drive(1)
    vehicle = car.node.controller.params.vehicle  # type: ignore[union-attr]
    assert (vehicle.can_pivot, vehicle.min_turn_radius_m, vehicle.creep_speed_mps,
            vehicle.yaw_rate_cap) == (False, R_MIN, 0.2, "asked")
    skid, none = CarLoop(SKID), CarLoop(None)
    skid.drive(40)
    none.drive(40)
    assert skid.node.controller.params == none.node.controller.params  # type: ignore[union-attr]
    assert skid.sent == none.sent
    assert "cmd_shaped" not in skid.node.counters


def test_a_planner_without_the_parameter_has_its_commands_shaped_by_the_node() -> None:
    loop = CarLoop(CAR, controller="dwa", params={}, yaw_rate_cap="radius")
    loop.drive(60)
    steering = SteeringLimits(can_pivot=False, min_turn_radius_m=R_MIN,
                              max_yaw_rate_rps=math.radians(120.0))
    assert all(is_feasible(c, steering) for c in loop.sent)
    assert loop.node.counters.get("cmd_shaped", 0) > 0


def test_limits_that_arrive_while_driving_apply_at_once() -> None:
    loop = CarLoop(None, yaw_rate_cap="radius")
    loop.publish_goal()
    for _ in range(3):
        loop.step()
    assert any(abs(c.wz) > 0.5 and abs(c.vx) < 0.05 for c in loop.sent)  # turning in place
    loop.test.publish(VEHICLE_LIMITS, CAR)
    loop.sent.clear()
    for _ in range(5):
        loop.step()
    steering = SteeringLimits(can_pivot=False, min_turn_radius_m=R_MIN)
    assert all(is_feasible(c, steering) for c in loop.sent)
    assert loop.sent[-1].vx == pytest.approx(0.2) or loop.sent[-1].vx == pytest.approx(-0.2)


def test_asked_yaw_rates_still_creep_and_reach_the_goal() -> None:
    loop = CarLoop(CAR)  # the node's default
    loop.drive(600)
    assert loop.node.mission == "reached", (loop.node.reason, loop.pose)
    assert all(c.vx != 0.0 for c in loop.sent if c.wz != 0.0)  # never a turn standing still
    assert any(abs(c.wz) > abs(c.vx) / R_MIN + 0.1 for c in loop.sent)  # full-lock setpoints


def test_a_vehicle_that_lags_gets_a_heading_lead_and_explicit_parameters_win() -> None:
    """A vehicle that reports how fast its autopilot ramps a turn (ATC_STR_ACC_MAX) and
    its loop latency gets the heading lead of that lag (docs/method.md#heading-lead):
    latency + min(w_planner, w_vehicle) / (2 a). A vehicle that reports neither (the
    scenario's kinematic rover, SKID above) drives with the plain law; a lead set in the
    launch file is kept."""
    accel = math.radians(120.0)
    lagging = SKID.model_copy(update={"max_yaw_accel_rad_s2": accel, "latency_s": 0.06})
    loop = CarLoop(lagging)
    loop.drive(1)
    planner = loop.node.controller.params  # type: ignore[union-attr]
    expected = 0.06 + min(planner.max_yaw_rate_rps, math.radians(120.0)) / (2 * accel)
    assert planner.heading_lead_s == pytest.approx(expected)
    plain = CarLoop(SKID)
    plain.drive(1)
    assert plain.node.controller.params.heading_lead_s == 0.0  # type: ignore[union-attr]
    explicit = CarLoop(lagging, params={"heading_lead_s": 0.1})
    explicit.drive(1)
    assert explicit.node.controller.params.heading_lead_s == 0.1  # type: ignore[union-attr]
