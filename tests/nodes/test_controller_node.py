"""Controller node on an in-memory bus, closed through robot_sim's rover and LiDAR."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest

from robot_sim.lidar import Lidar
from robot_sim.rover import RoverLimits, RoverState, step_state
from robot_sim.world import World
from stack.messages import antfield as af
from stack.messages.convert import (
    goal_from,
    odometry_from,
    path_from,
    scan_from,
    velocity_of,
)
from stack.messages.topics import CMD_VEL, GOAL, MISSION_STATUS, ODOM, PATH, PATH_BLOCKED, SCAN
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.base import Node
from stack.nodes.clock import ManualClock
from stack.nodes.controller import ControllerNode, ControllerNodeParams
from stack.nodes.scheduling import PhaseLocked, Scheduler
from stack.transport.memory import InMemoryBus, MemoryNetwork

RATE = 10.0
DT = 1.0 / RATE


def _world() -> World:
    occ = np.zeros((8, 12), dtype=bool)
    occ[3:8, 6] = True  # a wall to go around, open at the top
    return World(GridMap(occ, cell_m=1.0, name="wall"))


PATH_PTS = [(1.5, 1.5), (4.5, 3.5), (5.5, 6.5), (7.5, 6.5), (10.5, 1.5)]


class Loop:
    """The node between a test bus and a simulated rover: one step per tick."""

    def __init__(self, **params: object) -> None:
        net = MemoryNetwork()
        self.clock = ManualClock(0)
        self.node = ControllerNode(
            InMemoryBus(network=net),
            ControllerNodeParams.model_validate({"controller": "iapf", "rate_hz": RATE, **params}),
            clock=self.clock,
        )
        self.node.start()
        self.test = InMemoryBus(network=net)
        self.cmds = self.test.subscribe(CMD_VEL, queue_size=10_000)
        self.status = self.test.subscribe(MISSION_STATUS, queue_size=10_000)
        self.world = _world()
        self.lidar = Lidar(seed=0)
        self.state = RoverState(Pose2D(1.5, 1.5, 0.5), Velocity())

    def publish_plan(self, goal_id: int = 1) -> None:
        self.test.publish(GOAL, goal_from(PATH_PTS[-1], 0, tolerance_m=0.25, goal_id=goal_id))
        self.test.publish(PATH, path_from(PATH_PTS, 0, planner="astar", goal_id=goal_id))

    def step(self, *, sense: bool = True) -> af.VelocityCommand | None:
        now = self.clock.now_ns()
        pose = self.state.pose
        self.test.publish(ODOM, odometry_from(pose, self.state.velocity, now))
        if sense:
            scan = self.lidar.scan(self.world, pose, now / 1e9)
            self.test.publish(SCAN, scan_from(scan, now, sensor_pose=pose))
        self.node.tick(now)
        got = self.cmds.drain()
        cmd = got[-1].msg if got else None
        self.state = step_state(
            self.state, velocity_of(cmd) if cmd else Velocity(), DT, RoverLimits()
        )
        self.clock.advance_s(DT)
        return cmd


def test_drives_along_the_subgoals_and_stops_on_reached() -> None:
    loop = Loop()
    loop.publish_plan()
    min_gap = [math.inf] * len(PATH_PTS)
    reached_at = None
    for k in range(1200):
        cmd = loop.step()
        assert cmd is not None
        p = loop.state.pose
        for i, (x, y) in enumerate(PATH_PTS):
            min_gap[i] = min(min_gap[i], math.hypot(x - p.x, y - p.y))
        if loop.node.mission == "reached":
            reached_at = k
            break
        assert loop.world.clearance(p, 0.2, 0.0) > 0.0
    assert reached_at is not None, loop.node.reason
    assert max(min_gap[2:]) < 1.0, f"passed near every sub-goal over the wall: {min_gap}"
    for _ in range(5):
        cmd = loop.step()
        assert cmd is not None and (cmd.vx, cmd.vy, cmd.wz) == (0.0, 0.0, 0.0)
    last = loop.status.drain()[-1].msg
    assert last.state == "reached" and last.outcome == "reached"
    assert last.distance_remaining_m == 0.0


def test_mission_status_reports_distance_remaining_while_driving() -> None:
    loop = Loop()
    loop.publish_plan()
    for _ in range(20):
        loop.step()
    driving = [s.msg for s in loop.status.drain() if s.msg.state == "driving"]
    assert driving
    d = [s.distance_remaining_m for s in driving if s.distance_remaining_m is not None]
    total = sum(math.dist(a, b) for a, b in itertools.pairwise(PATH_PTS))
    assert d[-1] < d[0] <= total + 1.0


def test_mission_status_says_at_once_while_the_controller_yields() -> None:
    """A disc crossing just ahead makes IAPF yield: mission/status says ``yielding`` on
    the tick it starts (not at the next status period), and no more once it drives on,
    so a vehicle flying the path in AUTO can be held meanwhile."""
    from robot_sim.world import MovingObstacle, WorldSpec

    loop = Loop()
    grid = loop.world.grid
    disc = MovingObstacle(id="m1", radius_m=0.3, waypoints=((3.4, 0.3), (3.4, 4.0)),
                          speed_m_s=0.4, mode="once", start_delay_s=1.0)
    loop.world = World(grid, WorldSpec(moving=(disc,)))
    loop.publish_plan()
    said: list[tuple[int, bool]] = []
    flips = []
    before = False
    for k in range(300):
        loop.step()
        waiting = bool(loop.node.controller is not None and loop.node.controller.state.waiting)
        for s in loop.status.drain():
            said.append((k, s.msg.yielding))
        if waiting != before:
            flips.append(k)
            assert said and said[-1] == (k, waiting), (k, said[-3:])
        before = waiting
    assert len(flips) >= 2
    flags = [y for _, y in said]
    assert True in flags, "the controller never yielded to the crossing disc"
    first = flags.index(True)
    assert False in flags[first:], "it never drove on"


def test_stale_scan_commands_zero() -> None:
    loop = Loop(input_timeout_s=0.3)
    loop.publish_plan()
    for _ in range(10):
        loop.step()
    assert loop.state.velocity.vx > 0.0
    cmds = [loop.step(sense=False) for _ in range(6)]
    assert all(c is not None for c in cmds)
    assert (cmds[-1].vx, cmds[-1].wz) == (0.0, 0.0)  # type: ignore[union-attr]
    assert loop.node.counters["stale_inputs"] >= 1


def test_no_progress_requests_a_replan_then_fails() -> None:
    loop = Loop(max_replans=1, progress={"time_allowance_s": 1.0, "required_movement_m": 5.0})
    blocked = loop.test.subscribe(PATH_BLOCKED)
    loop.publish_plan()
    for _ in range(30):
        loop.step()
    request = blocked.poll()
    assert request is not None and request.msg.plan_id == 0
    assert loop.node.mission == "planning"
    loop.test.publish(PATH, path_from(PATH_PTS, 1, planner="astar", plan_id=1, goal_id=1))
    for _ in range(30):
        loop.step()
    assert loop.node.outcome == "failed"  # mission is set by ticks
    assert "NoProgress" in loop.node.reason or "LocalMinimum" in loop.node.reason


def test_garbage_on_every_input_is_counted() -> None:
    loop = Loop()
    for topic in (PATH, GOAL, ODOM, SCAN):
        loop.test.publish_raw(loop.test.key(topic), b"\xff\xfe", topic.encoding)
    loop.publish_plan()
    for _ in range(5):
        assert loop.step() is not None
    counters = loop.node.status().counters
    for name in ("path", "goal", "odom", "scan"):
        assert counters[f"{name}.decode_errors"] == 1


def test_rover_limits_reach_the_local_planner() -> None:
    node = ControllerNode(
        InMemoryBus(),
        ControllerNodeParams(controller="dwa", rate_hz=20, rover=RoverLimits(max_speed_m_s=0.3)),
    )
    planner = node.make_local_planner(straight=False)
    params = planner.params  # type: ignore[attr-defined]
    assert params.max_speed_mps == 0.3 and params.control_period_s == pytest.approx(0.05)
    assert params.mode == "subgoals"


# --- the fixed-rate loop: ticks on a grid that locks onto the scans ---------------------------


class _ScriptedClock:
    """Node time that jumps to wherever the loop would sleep until, or to the next
    scripted trigger (which then fires), so ``Node.spin`` runs without real waiting."""

    running = True

    def __init__(self, triggers_ns: list[int], node_ref: list[Node[Any]]) -> None:
        self.t = 0
        self.triggers = sorted(triggers_ns)
        self.node_ref = node_ref

    def now_ns(self) -> int:
        return self.t

    def wall_s_until(self, t_ns: int) -> float:
        if self.triggers and self.triggers[0] <= t_ns:
            self.t = max(self.t, self.triggers.pop(0))
            self.node_ref[0].trigger()
        else:
            self.t = max(self.t, t_ns)
        return 0.0


class _GridNode(Node[ControllerNodeParams]):
    TYPE = "controller"
    PARAMS = ControllerNodeParams

    def make_scheduler(self, period_ns: int) -> Scheduler:
        return PhaseLocked(period_ns, self.counters)  # the controller's

    def __init__(self, clock: _ScriptedClock, end_ns: int) -> None:
        super().__init__(InMemoryBus(), ControllerNodeParams(), clock=clock)
        self.ticks: list[int] = []
        self.end_ns = end_ns

    @property
    def rate_hz(self) -> float:
        return 20.0

    def setup(self) -> None:
        pass

    def tick(self, now_ns: int) -> None:
        self.ticks.append(now_ns)
        if now_ns >= self.end_ns:
            self.request_stop()


def _spin(triggers_ns: list[int], end_s: float = 3.0) -> tuple[_GridNode, list[int]]:
    ref: list[Node[Any]] = []
    clock = _ScriptedClock(triggers_ns, ref)
    node = _GridNode(clock, round(end_s * 1e9))
    ref.append(node)
    node.start()
    node.spin(max_wall_s=10.0)
    return node, node.ticks


PERIOD_NS = 50_000_000


@pytest.mark.parametrize("phase", [0.1, 0.3, 0.45, 0.7])
def test_scans_at_any_phase_lock_the_grid_and_tick_at_once(phase: float) -> None:
    """10 Hz scans against a 20 Hz grid: whatever their phase (0.3 left every scan
    deferred by the first version of the grid), after a second each scan ticks when it
    comes, the periods are regular and no two ticks come within half a period."""
    scans = [round((k + phase) * 2 * PERIOD_NS) for k in range(30)]
    _, ticks = _spin(list(scans))
    assert min(np.diff(ticks)) >= PERIOD_NS // 2
    late = [s for s in scans if s > 1e9 and s < 2.8e9]
    assert all(s in ticks for s in late), "each scan after the lock-in ticks at once"
    periods = np.diff([t for t in ticks if 1e9 <= t <= 2.8e9])
    assert np.all(np.abs(periods - PERIOD_NS) <= 500_000), periods  # the lock converging


@pytest.mark.parametrize("phase", [0.03, 0.1, 0.2, 0.3, 0.45, 0.7, 0.9])
def test_the_first_scan_sets_the_phase_so_the_next_periods_are_regular(phase: float) -> None:
    """The grid starts at an arbitrary phase; the first scan re-bases it, so from there
    on every period is one period (the first version pulled the grid in at a quarter
    of the offset per scan: ten scans, each period off by up to a quarter period)."""
    scans = [round((k + phase) * 2 * PERIOD_NS) for k in range(30)]
    node, ticks = _spin(list(scans))
    # a scan within half a period after the start's tick waits for the next slot; the
    # first one that ticks locks the grid
    first = next(s for s in scans if s in ticks)
    assert first <= scans[1]
    after = [t for t in ticks if first <= t <= scans[-1]]
    assert np.all(np.abs(np.diff(after) - PERIOD_NS) <= 1), np.diff(after)
    assert node.counters.get("rephased", 0) == 0, "the first lock is not a re-phase"


def test_jittered_and_missing_scans_keep_the_grid() -> None:
    """Scans +-1 ms around their slot, one late by 30 ms and one missing: the late one
    is read by the next slot (no double tick), the missing one leaves a timer tick a
    quarter period late, and the grid stays where the scans put it."""
    rng = np.random.default_rng(0)
    scans = [round(k * 2 * PERIOD_NS + rng.uniform(-1e6, 1e6)) for k in range(30)]
    scans[12] += 30_000_000
    del scans[20]
    node, ticks = _spin(scans)
    periods = np.diff([t for t in ticks if t >= 0.5e9])
    assert min(np.diff(ticks)) >= PERIOD_NS // 2
    off = np.abs(periods - PERIOD_NS)
    big = off > 2_500_000
    # only the slots that waited for the late and the missing scan (and for the one
    # after the last), each by the quarter-period hold; elsewhere within the +-1 ms
    assert big.sum() <= 5 and np.all(off[big] == PERIOD_NS // 4), periods[big]
    assert node.counters.get("rephased", 0) == 0


def test_a_paused_clock_pauses_the_grid() -> None:
    ref: list[Node[Any]] = []
    clock = _ScriptedClock([], ref)
    clock.running = False
    node = _GridNode(clock, 10**12)
    ref.append(node)
    node.start()
    node.spin(max_wall_s=0.2)
    assert node.ticks == []
