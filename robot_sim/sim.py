"""The one-process simulation loop: world, LiDAR, controller and rover at a fixed step (pure).

Each step at time t = k dt, driven by the same :class:`~stack.nav.controllers.drive.Driver`
as the controller node: the progress and goal checks at the pose reached; then, unless
the robot is in contact or the time is up, a scan of the world and the controller's
command; move the rover over dt (its :class:`VehicleModel`: by default the rate-limited
kinematics of :func:`robot_sim.rover.step_state`; a caller may give another model, such
as ArduPilot Rover's GUIDED response, so the same run shows how the controller drives a
real vehicle's dynamics); test the
straight move for contact with :meth:`robot_sim.world.World.first_contact` (skipped when
the clearance at the step's start exceeds what the robot and the fastest obstacle can
close in dt, clearance being 1-Lipschitz). The run ends as

- ``reached``: within the goal tolerance of ``goal_xy``;
- ``Collision``: the first contact, when ``on_collision="stop"`` (default: the robot
  would be touching an obstacle, so the rest of the run would be fiction); with
  ``"continue"`` every entry into contact is recorded and the run goes on (Table 3
  counts collisions), the outcome then is the outcome of the rest of the run;
- ``LocalMinimum`` / ``NoProgress``: raised by the
  :class:`~stack.nav.controllers.checkers.ProgressChecker`, which is told when the
  controller reports ``waiting`` for a moving obstacle (a bounded pause of its window);
- ``NoValidCommand``: the controller found no admissible command;
- ``Timeout``: ``max_time_s`` used up.

With a ``replan`` callback (:class:`Replanner`) the callback sees every scan before
the command, and may return a new route (its own test that the route ahead is
blocked); a drive that fails on a stall (LocalMinimum, NoProgress, NoValidCommand) is
not the end either: the callback is asked with ``stalled`` and may return a new route,
as the controller node asks the planner on ``path/blocked`` (up to its
``max_replans``). A new route gets a new Driver from where the robot is; the callback
keeps the budget. Without one, nothing changes.

Collisions are always listed in the result, never hidden. ``seed`` (when given)
seeds a fresh LiDAR of the same configuration, so a run does not depend on how the
given sensor was used before; the loop is otherwise deterministic. Every loop is
capped: ``ceil(max_time_s / dt)`` steps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import numpy.typing as npt

from robot_sim.lidar import Lidar
from robot_sim.rover import RoverLimits, RoverState, step_state
from robot_sim.world import CollisionEvent, World
from stack.errors import ConfigError
from stack.nav.controllers import Controller
from stack.nav.controllers.checkers import GoalCheckerParams, ProgressCheckerParams
from stack.nav.controllers.drive import Driver
from stack.nav.controllers.outcomes import Collision, RunFailure, Timeout
from stack.nav.interfaces import Pose2D, ScanData, Velocity

OnCollision = Literal["stop", "continue"]


class VehicleModel(Protocol):
    """How the rover answers a command: the state ``dt`` after ``state`` under the
    body-frame ``command`` (pure, deterministic; it may keep its own internal state,
    such as an autopilot's filters and integrators, so one model drives one run)."""

    def step(self, state: RoverState, command: Velocity, dt: float) -> RoverState: ...


class Replanner(Protocol):
    """A new route (N, 2 world metres) for the robot at ``pose`` at time ``t`` seeing
    ``scan``, its drive ``stalled`` or not; None: keep the route (a stalled run then
    ends with the stall)."""

    def __call__(
        self, pose: Pose2D, scan: ScanData, t: float, stalled: bool
    ) -> npt.NDArray[np.float64] | None: ...


@dataclass(frozen=True)
class Kinematic:
    """The default vehicle: :func:`robot_sim.rover.step_state` within ``limits``."""

    limits: RoverLimits

    def step(self, state: RoverState, command: Velocity, dt: float) -> RoverState:
        return step_state(state, command, dt, self.limits)


@dataclass(frozen=True)
class SimResult:
    """One simulated run. ``trajectory`` is (steps + 1, 6): t, x, y, yaw and the body
    velocity v (forward, m/s) and w (yaw rate, rad/s) the rover had at each step."""

    outcome: str
    path_length_m: float
    travel_time_s: float
    min_clearance_m: float
    collisions: tuple[CollisionEvent, ...]
    steps: int
    trajectory: npt.NDArray[np.float64]
    failure_point: tuple[float, float] | None
    failure_time_s: float | None
    message: str
    seed: int | None
    escapes: int
    elapsed_s: float
    replans: int = 0
    """How many new routes a :class:`Replanner` gave the run."""

    @property
    def reached(self) -> bool:
        return self.outcome == "reached"


def _fresh_lidar(lidar: Lidar, seed: int | None) -> Lidar:
    if seed is None:
        return lidar
    return Lidar(
        beams=lidar.beams,
        fov_rad=lidar.fov_rad,
        range_max_m=lidar.range_max_m,
        range_min_m=lidar.range_min_m,
        noise_std_m=lidar.noise_std_m,
        seed=seed,
    )


def _route(
    start: Pose2D, goal_xy: tuple[float, float], path: npt.ArrayLike | None
) -> npt.NDArray[np.float64]:
    goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
    if path is None:
        return np.array([[start.x, start.y], goal])
    route = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(route) == 0 or not np.allclose(route[-1], goal, atol=1e-9):
        route = np.vstack([route, goal])
    return route


def simulate(
    world: World,
    start_pose: Pose2D,
    goal_xy: tuple[float, float],
    global_path_m: npt.ArrayLike | None,
    controller: Controller,
    lidar: Lidar,
    rover_limits: RoverLimits | None = None,
    *,
    dt: float = 0.1,
    max_time_s: float = 120.0,
    seed: int | None = None,
    goal: GoalCheckerParams | None = None,
    progress: ProgressCheckerParams | None = None,
    on_collision: OnCollision = "stop",
    vehicle: VehicleModel | None = None,
    replan: Replanner | None = None,
) -> SimResult:
    """Drive controller from start_pose toward goal_xy in world; see the module doc.
    ``vehicle`` moves the rover (default :class:`Kinematic` with ``rover_limits``; the
    footprint is ``rover_limits.radius_m`` either way).

    The path (N, 2 world metres) is given to the controller, with goal_xy appended
    when it does not end there; without one the controller gets [start, goal].
    """
    t_wall = time.perf_counter()
    limits = rover_limits or RoverLimits()
    model = vehicle or Kinematic(limits)
    if not (math.isfinite(dt) and dt > 0):
        raise ConfigError(f"simulate: dt must be positive, got {dt}")
    if not (math.isfinite(max_time_s) and max_time_s > 0):
        raise ConfigError(f"simulate: max_time_s must be positive, got {max_time_s}")
    period = getattr(getattr(controller, "params", None), "control_period_s", dt)
    if not math.isclose(float(period), dt, rel_tol=1e-9):
        raise ConfigError(
            f"simulate: controller control_period_s={period} must equal the step dt={dt}"
        )
    sensor = _fresh_lidar(lidar, seed)
    driver = Driver(controller, _route(start_pose, goal_xy, global_path_m), goal=goal,
                    progress=progress)

    max_steps = math.ceil(max_time_s / dt - 1e-9)
    radius = limits.radius_m
    closing = limits.max_speed_m_s * math.sqrt(2.0) + world.max_obstacle_speed_m_s
    state = RoverState(start_pose, Velocity(), 0.0)
    traj = np.empty((max_steps + 1, 6))
    traj[0] = (0.0, start_pose.x, start_pose.y, start_pose.yaw, 0.0, 0.0)
    collisions: list[CollisionEvent] = []
    length = 0.0
    clearance = world.clearance(start_pose, radius, 0.0)
    min_clear = clearance
    in_contact = clearance <= 0.0
    if in_contact:
        hit = world.collision_at(start_pose, radius, 0.0)
        if hit is not None:
            collisions.append(hit)
    outcome, message = "Timeout", ""
    failure: RunFailure | None = None
    end: tuple[float, float, float] | None = None
    steps = 0
    replans = 0

    def replanned(pose: Pose2D, scan: ScanData, t: float, stalled: bool) -> Driver | None:
        """A driver on the replanner's new route, or None (no replanner, or no new route)."""
        nonlocal replans
        route = replan(pose, scan, t, stalled) if replan is not None else None
        if route is None:
            return None
        replans += 1
        return Driver(controller, _route(pose, goal_xy, route), goal=goal, progress=progress)

    for k in range(max_steps + 1):
        pose, t = state.pose, k * dt
        final = driver.check(pose, state.t)
        if final is not None and final.failure is not None and replan is not None:
            fresh = replanned(pose, sensor.scan(world, pose, t), t, True)
            if fresh is not None:
                driver, final = fresh, None
        if final is not None:
            if isinstance(final.failure, RunFailure):
                failure = final.failure
            else:
                outcome = "reached"
            break
        if in_contact and on_collision == "stop":
            failure = Collision(f"collision with {collisions[-1].what}", (pose.x, pose.y), t)
            break
        if k == max_steps:
            failure = Timeout(f"goal not reached within {max_time_s:g} s", (pose.x, pose.y), t)
            break
        scan = sensor.scan(world, pose, t)
        fresh = replanned(pose, scan, t, False)
        if fresh is not None:
            driver = fresh
        tick = driver.command(pose, state.velocity, scan)
        if not tick.driving:
            fresh = replanned(pose, scan, t, True)
            if fresh is not None:
                driver = fresh
                tick = driver.command(pose, state.velocity, scan)
        if not tick.driving:
            outcome, message = "NoValidCommand", str(tick.failure)
            end = (pose.x, pose.y, t)
            break
        new = model.step(state, tick.command, dt)
        step_len = math.hypot(new.pose.x - pose.x, new.pose.y - pose.y)
        hit = None
        if clearance <= step_len + closing * dt + 1e-3:
            hit = world.first_contact(pose, new.pose, t, t + dt, radius)
        clearance = world.clearance(new.pose, radius, t + dt)
        min_clear = min(min_clear, clearance, hit.clearance_m if hit else math.inf)
        if hit is not None and not in_contact:
            collisions.append(hit)
        in_contact = hit is not None or clearance <= 0.0
        length += step_len
        state = new
        steps = k + 1
        traj[steps] = (new.t, new.pose.x, new.pose.y, new.pose.yaw, new.velocity.vx,
                       new.velocity.wz)
    if failure is not None:
        outcome, message = type(failure).__name__, str(failure)
        end = (failure.where[0], failure.where[1], failure.when)
    return _result(
        outcome,
        message,
        length,
        steps * dt,
        min_clear,
        collisions,
        traj[: steps + 1],
        end,
        seed,
        controller,
        t_wall,
        replans,
    )


def _result(
    outcome: str,
    message: str,
    length: float,
    t_end: float,
    min_clear: float,
    collisions: list[CollisionEvent],
    traj: npt.NDArray[np.float64],
    end: tuple[float, float, float] | None,
    seed: int | None,
    controller: Controller,
    t_wall: float,
    replans: int = 0,
) -> SimResult:
    return SimResult(
        outcome=outcome,
        path_length_m=length,
        travel_time_s=t_end,
        min_clearance_m=min_clear,
        collisions=tuple(collisions),
        steps=len(traj) - 1,
        trajectory=traj.copy(),
        failure_point=None if end is None else (end[0], end[1]),
        failure_time_s=None if end is None else end[2],
        message=message,
        seed=seed,
        escapes=controller.state.escapes,
        elapsed_s=time.perf_counter() - t_wall,
        replans=replans,
    )
