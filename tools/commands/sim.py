"""``antfield sim SCENARIO``: plan globally, drive with a local planner, print the outcome.

A thin shell over :func:`run_scenario`, which the paper experiments
(``tools/experiments/table2.py``, ``table3.py``, ``dynamic.py``) call too:

1. Global plan with the scenario's ``planner`` (or ``--global``) on the static map,
   seeded with the run's seed; ``none`` gives the controller ``[start, goal]`` (the
   sub-goal is the final goal). Added obstacles are not in the planner's map.
2. The controller (``controller`` or ``--local``) gets the plan's nodes; its defaults
   are completed from the scenario: ``control_period_s`` = ``sim.dt_s``, the speed,
   yaw-rate and acceleration limits from ``rover``, and ``mode: subgoals`` when there is
   a global plan (A*-DWA, ACO-APF, IACO-IAPF), the controller's own default (classic:
   final goal) without one. Parameters in the file apply only when the file's
   controller/planner is the one run.
3. :func:`robot_sim.sim.simulate` drives the rover in the world (added obstacles,
   moving discs with the seeded start-delay jitter) sensing with the seeded LiDAR.

One seed (``--seed``, default ``sim.seed``) feeds the ant planners, the LiDAR noise
and the obstacle timing, so a run is reproduced by its seed.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from robot_sim.sim import SimResult, simulate
from robot_sim.world import World
from stack.errors import ConfigError
from stack.maps.scenario import Scenario, load_scenario
from stack.maps.sim_sections import NO_PLANNER, ControllerSection, controller_limits
from stack.nav.controllers import controllers, get_controller
from stack.nav.controllers.checkers import GoalCheckerParams
from stack.nav.interfaces import PlanResult, Pose2D
from stack.nav.planners import get_planner, planners, run_planner
from tools.common import parse_sets, print_json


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
) -> SimRun:
    """Plan, drive and measure one run of scenario (module doc, steps 1-3)."""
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
    defaults: dict[str, Any] = {"control_period_s": spec.sim.dt_s}
    defaults.update(controller_limits(spec.rover))
    if plan is not None:
        defaults["mode"] = "subgoals"
    controller = get_controller(lname).factory(section.make_params(**defaults))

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
    )
    return SimRun(
        scenario, gname, lname, run_seed, plan, np.asarray(route, dtype=np.float64), world,
        start_xy, goal_xy, spec.rover.radius_m, result,
    )


def summary_line(run: SimRun) -> str:
    """One human line: who, what happened, the numbers."""
    r = run.result
    head = f"{run.scenario.name}: {run.label} (seed {run.seed}): {r.outcome}"
    if run.plan is not None:
        head += f"; global {run.plan.length_m:.2f} m in {run.plan.elapsed_s * 1e3:.0f} ms"
    rtf = r.travel_time_s / r.elapsed_s if r.elapsed_s > 0 else math.inf
    text = (
        f"{head}; drove {r.path_length_m:.2f} m in {r.travel_time_s:.1f} s, min clearance "
        f"{r.min_clearance_m:.3f} m, {len(r.collisions)} collisions, {r.steps} steps, "
        f"{r.elapsed_s:.2f} s wall ({rtf:.0f}x real time)"
    )
    if not r.reached:
        text += f"; {r.message or r.outcome}"
    return text


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "sim",
        help="simulate one scenario: global plan, local planner, rover, LiDAR",
        description="Plan globally on the scenario's static map, then drive the simulated "
        "rover with the local planner at a fixed step, sensing moving and added obstacles "
        "with the LiDAR only. Prints a summary, or one JSON object with --json.",
        epilog=f"global planners: none, {', '.join(sorted(planners()))}; local planners: "
        f"{', '.join(sorted(controllers()))}. Example: antfield sim scenarios/static_1.yaml "
        "--global iaco --local iapf --seed 3 --plot run.png",
    )
    p.add_argument("scenario", type=Path, help="scenario .yaml (e.g. scenarios/u_trap.yaml)")
    p.add_argument("--global", dest="global_planner", metavar="NAME",
                   help="global planner, or none (default: the scenario's planner)")
    p.add_argument("--local", dest="local_planner", metavar="NAME",
                   help="local planner (default: the scenario's controller)")
    p.add_argument("--seed", type=int, help="seed of planner, LiDAR and obstacle timing")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="controller parameter, repeatable (e.g. --set goal_distance_exponent=1)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="PNG", type=Path, help="draw the run to PNG")
    p.add_argument("--gif", metavar="GIF", type=Path, help="animate the run to GIF")
    p.add_argument("--gif-frames", type=int, default=100, metavar="N",
                   help="at most N GIF frames, every k-th step (default 100)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    result = run_scenario(
        scenario,
        global_planner=args.global_planner,
        local_planner=args.local_planner,
        seed=args.seed,
        controller_params=parse_sets(args.set),
    )
    written = []
    if args.plot or args.gif:
        from tools.sim_plot import save_run_gif, save_run_png

        if args.plot:
            save_run_png(args.plot, result)
            written.append(args.plot)
        if args.gif:
            save_run_gif(args.gif, result, max_frames=max(args.gif_frames, 2))
            written.append(args.gif)
    if args.json:
        print_json(result.summary())
    else:
        print(summary_line(result))
        for f in written:
            print(f"wrote {f}")
    return 0
