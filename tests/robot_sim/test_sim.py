"""The simulation loop on the paper's U trap (Table 2) and its bookkeeping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot_sim.lidar import Lidar
from robot_sim.rover import RoverLimits
from robot_sim.sim import SimResult, simulate
from robot_sim.world import MovingObstacle, World, WorldSpec
from stack.errors import ConfigError
from stack.nav.controllers import make_controller
from stack.nav.controllers.checkers import ControllerState
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from stack.nav.planners import run_planner

START = (2.5, 10.5)
GOAL = (17.5, 10.5)


def u_trap() -> GridMap:
    """20 x 20 m, 1 m cells; a U opening west toward the start, its back wall on the
    straight line start -> goal."""
    occ = np.zeros((20, 20), dtype=bool)
    occ[5, 7:13] = True  # top arm, y in [14, 15]
    occ[14, 7:13] = True  # bottom arm, y in [5, 6]
    occ[5:15, 12] = True  # back wall, x in [12, 13]
    return GridMap(occ, 1.0, name="u_trap")


@pytest.fixture(scope="module")
def world() -> World:
    return World(u_trap())


@pytest.fixture(scope="module")
def astar_path() -> np.ndarray:
    g = u_trap()
    res = run_planner("astar", g, g.cell_at(*START), g.cell_at(*GOAL))
    return np.asarray(res.path_m)


def run(
    world: World, name: str, path: np.ndarray | None, seed: int = 3, **params: object
) -> SimResult:
    return simulate(
        world,
        Pose2D(*START, 0.0),
        GOAL,
        path,
        make_controller(name, dict(params)),
        Lidar(),
        max_time_s=150.0,
        seed=seed,
    )


def test_u_trap_layout() -> None:
    g = u_trap()
    assert not g.is_free(g.cell_at(12.5, 10.5)) and g.is_free(g.cell_at(11.5, 10.5))
    assert g.is_free(g.cell_at(*START)) and g.is_free(g.cell_at(*GOAL))


def test_apf_toward_the_final_goal_is_trapped(world: World) -> None:
    r = run(world, "apf", None)
    assert r.outcome in ("LocalMinimum", "NoProgress")
    assert r.failure_point is not None and 7.0 < r.failure_point[0] < 12.0
    assert 5.0 < r.failure_point[1] < 15.0  # inside the U
    assert r.collisions == () and r.message


def test_iapf_with_subgoals_reaches_the_goal(world: World, astar_path: np.ndarray) -> None:
    r = run(world, "iapf", astar_path)
    assert r.outcome == "reached", r.message
    assert r.collisions == () and r.min_clearance_m > 0.3
    assert math.hypot(r.trajectory[-1, 1] - GOAL[0], r.trajectory[-1, 2] - GOAL[1]) <= 0.25
    assert 19.0 < r.path_length_m < 30.0
    assert r.travel_time_s == pytest.approx(r.steps * 0.1)
    assert r.failure_point is None and r.failure_time_s is None


def test_iapf_without_escape_is_trapped_too(world: World) -> None:
    """The field alone has the U's local minimum; the escape is what gets IAPF out."""
    r = run(world, "iapf", None, mode="final_goal", subgoals={"escape": False})
    assert r.outcome in ("LocalMinimum", "NoProgress")


def test_iapf_without_a_global_path_escapes_the_u_from_the_scan(world: World) -> None:
    """Regression (Table 2): with [start, goal] only, the old escape sub-goals were
    offsets of the start-goal line, all inside the U, and IAPF ended in LocalMinimum."""
    r = run(world, "iapf", None)
    assert r.outcome == "reached", r.message
    assert r.collisions == () and r.escapes >= 1


def test_dwa_toward_the_final_goal_is_trapped(world: World) -> None:
    """Observed: plain DWA drives into the U and turns in place at its back wall."""
    r = run(world, "dwa", None)
    assert r.outcome == "LocalMinimum"
    assert r.collisions == ()


def test_astar_dwa_reaches_the_goal(world: World, astar_path: np.ndarray) -> None:
    r = run(world, "dwa", astar_path, mode="subgoals")
    assert r.outcome == "reached", r.message
    assert r.collisions == ()


def test_seeded_runs_are_reproducible() -> None:
    spec = WorldSpec(
        moving=(MovingObstacle(id="m", radius_m=0.3, waypoints=((9, 3), (9, 8)), speed_m_s=0.3),)
    )
    w = World(u_trap(), spec)
    noisy = Lidar(noise_std_m=0.02, seed=0)

    def once(seed: int) -> SimResult:
        return simulate(
            w,
            Pose2D(*START),
            GOAL,
            None,
            make_controller("apf"),
            noisy,
            max_time_s=20.0,
            seed=seed,
        )

    a, b, c = once(7), once(7), once(8)
    assert np.array_equal(a.trajectory, b.trajectory) and a.outcome == b.outcome
    assert a.seed == 7
    assert not np.array_equal(a.trajectory, c.trajectory)


class Forward:
    """A controller that drives straight ahead at 0.5 m/s whatever it sees."""

    def __init__(self) -> None:
        self.state = ControllerState()

    def set_path(self, path_m: np.ndarray) -> None:
        pass

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        return Velocity(vx=0.5)

    def reset(self) -> None:
        pass


def test_collision_ends_the_run_by_default(world: World) -> None:
    r = simulate(world, Pose2D(*START), GOAL, None, Forward(), Lidar(), max_time_s=60.0)
    assert r.outcome == "Collision" and len(r.collisions) == 1
    hit = r.collisions[0]
    assert hit.what == "static" and 11.7 < hit.x <= 11.8 and r.min_clearance_m <= 1e-3
    assert r.failure_point is not None and r.failure_point[0] == pytest.approx(hit.x, abs=0.06)


def test_collisions_counted_when_continuing(world: World) -> None:
    r = simulate(
        world,
        Pose2D(*START),
        GOAL,
        None,
        Forward(),
        Lidar(),
        max_time_s=60.0,
        on_collision="continue",
    )
    assert r.outcome == "reached"  # straight through the wall: nothing hidden, counted
    assert len(r.collisions) == 1 and r.collisions[0].what == "static"


def test_timeout_and_bad_step(world: World) -> None:
    r = simulate(
        world, Pose2D(*START), GOAL, None, make_controller("iapf"), Lidar(), max_time_s=3.0
    )
    assert r.outcome == "Timeout" and r.steps == 30 and r.failure_time_s == pytest.approx(3.0)
    with pytest.raises(ConfigError, match="control_period_s"):
        simulate(world, Pose2D(*START), GOAL, None, make_controller("iapf"), Lidar(), dt=0.05)


def test_limits_are_respected(world: World, astar_path: np.ndarray) -> None:
    limits = RoverLimits(max_speed_m_s=0.3)
    r = simulate(
        world,
        Pose2D(*START),
        GOAL,
        astar_path,
        make_controller("iapf"),
        Lidar(),
        limits,
        max_time_s=20.0,
    )
    steps = np.hypot(*np.diff(r.trajectory[:, 1:3], axis=0).T)
    assert steps.max() <= 0.3 * 0.1 + 1e-9


@pytest.mark.parametrize("name", ["static_1", "static_3"])
def test_iaco_iapf_reaches_on_map1_with_added_obstacles(name: str) -> None:
    """Regression (Table 3): IACO-IAPF stalled in the 1 m gap near (2.5, 3.5) on every
    seed; it must now reach with zero collisions, avoiding the added cells locally."""
    from robot_sim.run import run_scenario
    from stack.maps.scenario import load_scenario

    run = run_scenario(load_scenario(f"scenarios/{name}.yaml"), seed=0)
    r = run.result
    assert r.outcome == "reached", r.message
    assert r.collisions == () and r.min_clearance_m > 0.1
    assert r.path_length_m < 1.3 * run.plan.length_m if run.plan else False


@pytest.mark.parametrize("seed", [2, 8, 12, 16])
def test_iaco_iapf_passes_the_moving_discs_of_dynamic(seed: int) -> None:
    """Regression (dynamic, 18/30): m5 (seeds 2, 12) and m3 (16) hit the rover, and the
    rover waiting for m4 on node (15.5, 17.5) ended as LocalMinimum (8). It now tracks
    the discs from the scan, yields along the force, and its waits pause the progress
    window (bounded)."""
    from robot_sim.run import run_scenario
    from stack.maps.scenario import load_scenario

    r = run_scenario(load_scenario("scenarios/dynamic.yaml"), seed=seed).result
    assert r.outcome == "reached", r.message
    assert r.collisions == () and r.min_clearance_m > 0.0
    assert r.travel_time_s < 130.0


def test_tracking_leaves_static_runs_unchanged() -> None:
    """No disc in a static world is taken for a moving one: static_1 drives exactly as
    with ``moving_obstacles: ignore`` (Table 3 unchanged)."""
    from robot_sim.run import run_scenario
    from stack.maps.scenario import load_scenario

    sc = load_scenario("scenarios/static_1.yaml")
    a = run_scenario(sc, seed=0).result
    b = run_scenario(sc, seed=0, controller_params={"moving_obstacles": "ignore"}).result
    assert a.outcome == "reached" and np.array_equal(a.trajectory, b.trajectory)


def test_progress_checker_hears_that_the_controller_waits(world: World) -> None:
    class Waiting(Forward):
        def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
            self.state = ControllerState(waiting=True)
            return Velocity()

    from stack.nav.controllers.checkers import ProgressCheckerParams

    p = ProgressCheckerParams(time_allowance_s=5.0, max_wait_s=20.0)
    r = simulate(world, Pose2D(*START), GOAL, None, Waiting(), Lidar(), max_time_s=60.0,
                 progress=p)
    assert r.outcome == "NoProgress" and r.failure_time_s == pytest.approx(25.0, abs=0.15)
