"""One-process run of a scenario file: plan globally, build the controller, simulate.

What ``antfield sim``, the paper experiments and the benchmarks run (pure: no
transport, no plotting):

1. Global plan with the scenario's ``planner`` (or the one named) on the static map,
   seeded with the run's seed; ``none`` gives the controller ``[start, goal]`` (the
   sub-goal is the final goal). Added obstacles are not in the planner's map.
2. The controller (the scenario's ``controller`` or the one named) gets the plan's
   nodes; its defaults are completed from the scenario: ``control_period_s`` =
   ``sim.dt_s``, the speed, yaw-rate and acceleration limits from ``rover``, and
   ``mode: subgoals`` when there is a global plan (A*-DWA, ACO-APF, IACO-IAPF), the
   controller's own default (classic: final goal) without one. Parameters in the file
   apply only when the file's controller/planner is the one run.
3. :func:`robot_sim.sim.simulate` drives the rover in the world (added obstacles,
   moving discs with the seeded start-delay jitter) sensing with the seeded LiDAR.

4. With ``max_replans`` (the Table 3 row "A*-DWA, replanning"; 0, the default, is the
   paper's single plan) a drive that stalls asks for a new plan, as the controller node
   asks the planner on ``path/blocked``, and so does a route ahead that crosses a cell
   the scan has marked (Nav2's ``navigate_w_replanning_only_if_path_becomes_invalid``
   behaviour tree): the same planner, from the robot's cell, on the static map plus the
   cells the scan's returns fall in within ``replan_mark_range_m``
   (:func:`stack.nav.costmap.mark_scan`, Nav2's obstacle layer over its static layer;
   marks are kept for the rest of the run), plan n seeded ``seed + n``, up to
   ``max_replans`` times.

One seed (default ``sim.seed``) feeds the ant planners, the LiDAR noise and the
obstacle timing, so a run is reproduced by its seed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from robot_sim.sections import NO_PLANNER, ControllerSection, local_planner_params
from robot_sim.sim import SimResult, VehicleModel, simulate
from robot_sim.world import World
from stack.errors import ConfigError, PlanningError
from stack.maps.scenario import Scenario
from stack.nav.controllers import ScanProjector, get_controller
from stack.nav.controllers.checkers import GoalCheckerParams
from stack.nav.costmap import mark_scan
from stack.nav.grid import Cell, CornerRule, GridMap
from stack.nav.interfaces import PlanResult, Pose2D, ScanData
from stack.nav.planners import get_planner, make_params, run_planner
from stack.nav.trajectory import count_loops


@dataclass(frozen=True)
class SimRun:
    """One scenario run: names, seed, the global plan (None for ``none``), the route
    the controller followed, the world it drove in and the simulation result."""

    scenario: Scenario
    global_planner: str
    local_planner: str
    seed: int
    plan: PlanResult | None
    route_m: npt.NDArray[np.float64]
    world: World
    start_xy: tuple[float, float]
    goal_xy: tuple[float, float]
    robot_radius_m: float
    result: SimResult
    replanned: tuple[PlanResult, ...] = ()
    """The plans of the replans (``max_replans``), in order."""
    max_replans: int = 0

    @property
    def label(self) -> str:
        if self.global_planner == NO_PLANNER:
            return self.local_planner.upper()
        text = f"{self.global_planner.upper()}-{self.local_planner.upper()}"
        return f"{text}, replanning" if self.max_replans else text

    @property
    def loops(self) -> int:
        """Self-crossings of the driven path around more than 1.5 m of it
        (:func:`stack.nav.trajectory.count_loops`)."""
        return count_loops(self.result.trajectory[:, 1:3])

    @property
    def final_distance_m(self) -> float:
        x, y = self.result.trajectory[-1, 1:3]
        return math.hypot(self.goal_xy[0] - x, self.goal_xy[1] - y)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object."""
        r = self.result
        return {
            "scenario": self.scenario.name,
            "global": self.global_planner,
            "local": self.local_planner,
            "seed": self.seed,
            "outcome": r.outcome,
            "reached": r.reached,
            "path_length_m": r.path_length_m,
            "travel_time_s": r.travel_time_s,
            "min_clearance_m": r.min_clearance_m,
            "loops": self.loops,
            "collisions": len(r.collisions),
            "collision_events": [
                {"t": c.t, "x": c.x, "y": c.y, "what": c.what} for c in r.collisions
            ],
            "steps": r.steps,
            "wall_time_s": r.elapsed_s,
            "real_time_factor": r.travel_time_s / r.elapsed_s if r.elapsed_s > 0 else None,
            "final_distance_m": self.final_distance_m,
            "failure_point": list(r.failure_point) if r.failure_point else None,
            "failure_time_s": r.failure_time_s,
            "message": r.message,
            "escapes": r.escapes,
            "global_length_m": self.plan.length_m if self.plan else None,
            "global_nodes": len(self.route_m),
            "global_planner_s": self.plan.elapsed_s if self.plan else 0.0,
            "replans": r.replans,
        }


class ScanReplanner:
    """The one-process side of ``path/blocked`` (module doc, step 4): every scan marks
    the costmap; a new plan from the robot's cell when the route ahead crosses a marked
    cell (Nav2's replanning only if the path becomes invalid) or the drive stalled."""

    def __init__(self, grid: GridMap, planner: str, params: dict[str, Any], seed: int | None,
                 goal: Cell, route: npt.NDArray[np.float64], max_replans: int,
                 mark_range_m: float) -> None:
        self.grid, self.planner, self.params, self.seed = grid, planner, params, seed
        self.goal, self.max_replans, self.mark_range_m = goal, max_replans, mark_range_m
        self.rule: CornerRule = getattr(make_params(planner, params), "corner_rule", "strict")
        self.occupancy = np.array(grid.occupancy, dtype=bool)
        self.route = np.asarray(route, dtype=np.float64)
        self.plans: list[PlanResult] = []
        self._project = ScanProjector()

    def __call__(self, pose: Pose2D, scan: ScanData, t: float,
                 stalled: bool) -> npt.NDArray[np.float64] | None:
        if len(self.plans) >= self.max_replans:
            return None
        sensor = scan.sensor_pose(pose)
        marked = mark_scan(self.grid, self.occupancy, self._project(scan, pose),
                           (sensor.x, sensor.y), max_range_m=self.mark_range_m)
        if not stalled and (not marked or self.route_clear(pose)):
            return None
        start = self.grid.cell_at(pose.x, pose.y)
        if not self.grid.in_bounds(start):
            return None
        occ = self.occupancy.copy()
        occ[start] = occ[self.goal] = False  # the robot's own cell, the goal: never marked
        seed = None if self.seed is None else self.seed + len(self.plans) + 1
        try:
            plan = run_planner(self.planner, self.grid.with_occupancy(occ), start, self.goal,
                               params=self.params, seed=seed)
        except PlanningError:
            return None
        self.plans.append(plan)
        self.route = plan.path_m
        return plan.path_m

    def route_clear(self, pose: Pose2D) -> bool:
        """Whether the route from the node nearest the robot on is legal on the marked
        grid (under the planner's corner rule)."""
        pts = self.route
        i = max(int(np.argmin(np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y))) - 1, 0)
        grid = self.grid.with_occupancy(self.occupancy.copy())
        cells = [grid.cell_at(float(x), float(y)) for x, y in pts[i:]]
        return all(grid.segment_free(a, b, self.rule) for a, b in itertools.pairwise(cells))


def _spec(scenario: Scenario) -> Any:
    if scenario.spec is None:
        raise ConfigError(f"{scenario.source}: not built from a scenario file")
    return scenario.spec


def run_scenario(
    scenario: Scenario,
    *,
    global_planner: str | None = None,
    local_planner: str | None = None,
    seed: int | None = None,
    planner_params: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
    max_time_s: float | None = None,
    vehicle: VehicleModel | None = None,
    max_replans: int = 0,
    replan_mark_range_m: float = 2.5,
) -> SimRun:
    """Plan, drive and measure one run of scenario (module doc, steps 1-4). ``vehicle``
    moves the rover instead of the scenario's rate-limited kinematics
    (:class:`robot_sim.sim.VehicleModel`)."""
    spec = _spec(scenario)
    gname = global_planner or spec.planner.name
    lname = local_planner or spec.controller.name
    run_seed = spec.sim.seed if seed is None else int(seed)
    grid = scenario.grid
    start_xy, goal_xy = grid.centre(scenario.start), grid.centre(scenario.goal)

    plan: PlanResult | None = None
    replanner: ScanReplanner | None = None
    if gname == NO_PLANNER:
        route = np.array([start_xy, goal_xy], dtype=np.float64)
    else:
        pspec = get_planner(gname)
        params = dict(spec.planner.params) if gname == spec.planner.name else {}
        params.update(planner_params or {})
        plan = run_planner(
            gname, grid, scenario.start, scenario.goal, params=params,
            seed=run_seed if pspec.stochastic else None,
        )
        route = plan.path_m
        if max_replans > 0:
            replanner = ScanReplanner(
                grid, gname, params, run_seed if pspec.stochastic else None, scenario.goal,
                route, max_replans, replan_mark_range_m,
            )

    get_controller(lname)
    given = dict(spec.controller.params) if lname == spec.controller.name else {}
    given.update(controller_params or {})
    try:
        section = ControllerSection(name=lname, params=given)
    except ValidationError as err:
        raise ConfigError(
            f"controller {lname!r}: " + "; ".join(str(e["msg"]) for e in err.errors())
        ) from None
    controller = get_controller(lname).factory(local_planner_params(
        lname, section.params, period_s=spec.sim.dt_s, rover=spec.rover,
        subgoals=plan is not None,
    ))

    nxt = route[1] if len(route) > 1 else np.asarray(goal_xy)
    yaw = spec.sim.start_yaw_rad
    if yaw is None:
        yaw = math.atan2(float(nxt[1]) - start_xy[1], float(nxt[0]) - start_xy[0])
    world = World(grid, spec.world.to_world_spec(run_seed))
    result = simulate(
        world,
        Pose2D(start_xy[0], start_xy[1], yaw),
        goal_xy,
        None if plan is None else plan.path_m,
        controller,
        spec.lidar.build(run_seed),
        spec.rover,
        dt=spec.sim.dt_s,
        max_time_s=max_time_s or spec.sim.max_time_s,
        goal=GoalCheckerParams(tolerance_m=spec.sim.goal_tolerance_m),
        on_collision=spec.sim.on_collision,
        vehicle=vehicle,
        replan=replanner,
    )
    return SimRun(
        scenario, gname, lname, run_seed, plan, np.asarray(route, dtype=np.float64), world,
        start_xy, goal_xy, spec.rover.radius_m, result,
        tuple(replanner.plans) if replanner is not None else (), max_replans,
    )
