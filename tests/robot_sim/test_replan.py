"""robot_sim.run: replanning on the scan's marks (the Table 3 row "A*-DWA, replanning")."""

from __future__ import annotations

import numpy as np

from robot_sim.lidar import Lidar
from robot_sim.run import ScanReplanner, run_scenario
from robot_sim.world import World
from stack.maps.scenario import load_scenario
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D
from stack.nav.planners import run_planner


def corridor() -> tuple[GridMap, np.ndarray]:
    """10 x 5 cells, free; the added cell (row 2, col 5) sits on the straight route."""
    static = np.zeros((5, 10), dtype=bool)
    truth = static.copy()
    truth[2, 5] = True
    return GridMap(static, 1.0), truth


def replanner(grid: GridMap, budget: int = 2) -> ScanReplanner:
    plan = run_planner("astar", grid, (2, 0), (2, 9))
    return ScanReplanner(grid, "astar", {}, None, (2, 9), plan.path_m, budget, 2.5)


def test_a_route_crossing_a_seen_obstacle_is_replanned_round_it() -> None:
    grid, truth = corridor()
    rp = replanner(grid)
    pose = Pose2D(3.5, 2.5, 0.0)
    scan = Lidar(beams=360, range_max_m=8.0).scan(World(GridMap(truth, 1.0)), pose, 0.0)
    route = rp(pose, scan, 0.0, False)
    assert route is not None and len(rp.plans) == 1
    cells = {grid.cell_at(float(x), float(y)) for x, y in route}
    assert (2, 5) not in cells
    assert grid.cell_at(float(route[0, 0]), float(route[0, 1])) == (2, 3)  # from the robot
    assert rp(pose, scan, 0.1, False) is None  # the new route is clear: no second plan


def test_no_plan_without_a_blocked_route_or_a_stall_and_never_past_the_budget() -> None:
    grid, _ = corridor()
    rp = replanner(grid, budget=1)
    pose = Pose2D(0.5, 2.5, 0.0)
    free = Lidar(beams=360, range_max_m=8.0).scan(World(grid), pose, 0.0)
    assert rp(pose, free, 0.0, False) is None and not rp.plans
    assert rp(pose, free, 1.0, True) is not None  # a stall asks anyway
    assert rp(pose, free, 2.0, True) is None and len(rp.plans) == 1


def test_astar_dwa_replans_round_the_added_cell_of_static_1() -> None:
    sc = load_scenario("scenarios/static_1.yaml")
    run = run_scenario(sc, global_planner="astar", local_planner="dwa", max_replans=5)
    assert run.result.replans == len(run.replanned) >= 1
    added = (9, 9)  # COL,ROW [9, 9] of the scenario file is (row 9, col 9)
    for plan in run.replanned:
        assert added not in {tuple(c) for c in plan.cells}
    assert run.summary()["replans"] == run.result.replans
    single = run_scenario(sc, global_planner="astar", local_planner="dwa")
    assert single.result.replans == 0 and single.replanned == ()
