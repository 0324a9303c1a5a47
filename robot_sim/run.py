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

One seed (default ``sim.seed``) feeds the ant planners, the LiDAR noise and the
obstacle timing, so a run is reproduced by its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from robot_sim.sections import NO_PLANNER, ControllerSection, local_planner_params
from robot_sim.sim import SimResult, VehicleModel, simulate
from robot_sim.world import World
from stack.errors import ConfigError
from stack.maps.scenario import Scenario
from stack.nav.controllers import get_controller
from stack.nav.controllers.checkers import GoalCheckerParams
from stack.nav.interfaces import PlanResult, Pose2D
from stack.nav.planners import get_planner, run_planner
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

    @property
    def label(self) -> str:
        if self.global_planner == NO_PLANNER:
            return self.local_planner.upper()
        return f"{self.global_planner.upper()}-{self.local_planner.upper()}"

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
        }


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
) -> SimRun:
    """Plan, drive and measure one run of scenario (module doc, steps 1-3). ``vehicle``
    moves the rover instead of the scenario's rate-limited kinematics
    (:class:`robot_sim.sim.VehicleModel`)."""
    spec = _spec(scenario)
    gname = global_planner or spec.planner.name
    lname = local_planner or spec.controller.name
    run_seed = spec.sim.seed if seed is None else int(seed)
    grid = scenario.grid
    start_xy, goal_xy = grid.centre(scenario.start), grid.centre(scenario.goal)

    plan: PlanResult | None = None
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
    )
    return SimRun(
        scenario, gname, lname, run_seed, plan, np.asarray(route, dtype=np.float64), world,
        start_xy, goal_xy, spec.rover.radius_m, result,
    )
