"""Planner node on an in-memory bus: goal -> path, typed failures, replans, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stack.messages import antfield as af
from stack.messages.convert import goal_from, grid_from, odometry_from
from stack.messages.topics import GOAL, MAP, NODE_STATUS, ODOM, PATH, PATH_BLOCKED
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.base import parse_params, run_node
from stack.nodes.clock import ManualClock
from stack.nodes.planner import PlannerNode, PlannerNodeParams
from stack.transport.memory import InMemoryBus, MemoryNetwork

ROWS = [
    "..........",
    "..........",
    "...####...",
    "......#...",
    "......#...",
    "..........",
]


def _grid() -> GridMap:
    occ = np.array([[ch == "#" for ch in row] for row in ROWS], dtype=bool)
    return GridMap(occ, cell_m=1.0, name="t")

Graph = tuple[PlannerNode, InMemoryBus, ManualClock]


@pytest.fixture
def graph() -> Graph:
    net = MemoryNetwork()
    test = InMemoryBus("t", network=net)
    clock = ManualClock(1_000_000)
    node = PlannerNode(
        InMemoryBus("t", network=net), PlannerNodeParams(planner="astar"), clock=clock
    )
    node.start()
    return node, test, clock


def _inputs(test: InMemoryBus, grid: GridMap, start: tuple[int, int], goal: tuple[int, int],
            goal_id: int = 1) -> tuple[tuple[float, float], tuple[float, float]]:
    sxy, gxy = grid.centre(start), grid.centre(goal)
    test.publish(MAP, grid_from(grid, 0))
    test.publish(ODOM, odometry_from(Pose2D(*sxy), Velocity(), 0))
    test.publish(GOAL, goal_from(gxy, 0, goal_id=goal_id))
    return sxy, gxy


def test_goal_is_answered_with_a_path_between_robot_and_goal(graph: Graph) -> None:
    node, test, clock = graph
    paths = test.subscribe(PATH)
    sxy, gxy = _inputs(test, _grid(), (5, 0), (0, 9))
    node.tick(clock.now_ns())
    sample = paths.poll()
    assert sample is not None
    path = sample.msg
    assert path.points[0] == pytest.approx(sxy) and path.points[-1] == pytest.approx(gxy)
    assert path.planner == "astar" and path.goal_id == 1 and path.plan_id == 0
    assert path.length_m >= np.hypot(gxy[0] - sxy[0], gxy[1] - sxy[1])
    node.tick(clock.now_ns())
    assert paths.poll() is None, "the same goal is planned once"


def test_path_blocked_and_new_goal_replan(graph: Graph) -> None:
    node, test, clock = graph
    paths = test.subscribe(PATH)
    grid = _grid()
    _inputs(test, grid, (5, 0), (0, 9))
    node.tick(clock.now_ns())
    assert paths.poll() is not None
    test.publish(PATH_BLOCKED, af.PathBlocked(stamp_ns=1, plan_id=0, reason="test"))
    node.tick(clock.now_ns())
    replan = paths.poll()
    assert replan is not None and replan.msg.plan_id == 1
    test.publish(GOAL, goal_from(grid.centre((5, 9)), 2, goal_id=2))
    node.tick(clock.now_ns())
    new = paths.poll()
    assert new is not None and new.msg.goal_id == 2
    assert new.msg.points[-1] == pytest.approx(grid.centre((5, 9)))


def test_planning_failure_is_a_typed_status_not_a_crash(graph: Graph) -> None:
    node, test, clock = graph
    statuses = test.subscribe(NODE_STATUS)
    paths = test.subscribe(PATH)
    _inputs(test, _grid(), (5, 0), (2, 4))  # goal on a wall cell
    node.tick(clock.now_ns())
    assert paths.poll() is None
    assert node.state == "degraded" and node.message.startswith("GoalOccupied")
    assert node.counters["plan_failures"] == 1
    last = statuses.drain()[-1].msg
    assert last.state == "degraded" and "GoalOccupied" in last.message


def test_garbage_payloads_are_counted_and_dropped(graph: Graph) -> None:
    node, test, clock = graph
    paths = test.subscribe(PATH)
    for topic in (MAP, ODOM, GOAL, PATH_BLOCKED):
        test.publish_raw(test.key(topic), b"\x00garbage{", topic.encoding)
    node.tick(clock.now_ns())
    _inputs(test, _grid(), (5, 0), (0, 9))
    node.tick(clock.now_ns())
    assert paths.poll() is not None
    status = node.status()
    for name in ("map", "odom", "goal", "path/blocked"):
        assert status.counters[f"{name}.decode_errors"] == 1


def test_parameters_errors_name_node_and_field(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(Exception, match="node planner: parameter timeout_s"):
        parse_params(PlannerNodeParams, json.dumps({"timeout_s": -1}), "planner")
    code = run_node(PlannerNode, ["--params-json", '{"planner": "nope"}'], bus=InMemoryBus())
    assert code == 2
    err = capsys.readouterr().err
    assert "node planner: parameter planner" in err and "astar" in err
    assert run_node(PlannerNode, ["--params-json", '{"bogus": 1}'], bus=InMemoryBus()) == 2
    assert "unknown parameter" in capsys.readouterr().err


def test_scenario_supplies_planner_and_seed() -> None:
    node = PlannerNode(InMemoryBus(), PlannerNodeParams(scenario="scenarios/static_0.yaml"))
    assert (node.planner, node.seed) == ("iaco_paper", 0)  # the paper's experiment
    node = PlannerNode(
        InMemoryBus(), PlannerNodeParams(scenario="scenarios/static_0.yaml", planner="astar")
    )
    assert node.planner == "astar"


def test_the_first_odometry_after_the_goal_plans_at_once_not_on_the_timer() -> None:
    """The timer ticks at 1 Hz (a fallback); map, goal, path/blocked and the first
    odometry tick the planner at once, so a goal that came before any odometry is
    planned as soon as the pose arrives, not up to a second later."""
    import threading
    import time

    net = MemoryNetwork()
    node = PlannerNode(InMemoryBus("t", network=net, synchronous=False),
                       PlannerNodeParams(planner="astar"))
    assert node.rate_hz == 1.0
    goal_ticked = threading.Event()
    tick = node.tick

    def tick_and_tell(now_ns: int) -> None:
        tick(now_ns)
        if node.goal.msg is not None:
            goal_ticked.set()

    node.tick = tick_and_tell  # type: ignore[method-assign]
    test = InMemoryBus("t", network=net)
    paths = test.subscribe(PATH)
    node.start()
    thread = threading.Thread(target=node.spin, daemon=True)
    thread.start()
    try:
        grid = _grid()
        test.publish(MAP, grid_from(grid, 0))
        test.publish(GOAL, goal_from(grid.centre((0, 9)), 0, goal_id=1))
        assert goal_ticked.wait(2.0), "the goal did not tick the planner"
        assert paths.get(0.05) is None, "no pose yet: no path"
        t0 = time.monotonic()
        test.publish(ODOM, odometry_from(Pose2D(*grid.centre((5, 0))), Velocity(), 0))
        path = paths.get(0.5)
        assert path is not None, "planned on the timer, not on the odometry"
        assert time.monotonic() - t0 < 0.5
    finally:
        node.request_stop()
        thread.join(2.0)
        node.close()
    assert not thread.is_alive()
