"""Dynamic window approach (Fox, Burgard, Thrun 1997) on a unicycle model.

Each call:

1. Dynamic window: v in [v0 - a_v T, v0 + a_v T] and w in [w0 - a_w T, w0 + a_w T]
   (T = ``control_period_s``), clipped to the speed and yaw-rate limits, sampled on
   a ``velocity_samples`` x ``yaw_rate_samples`` grid (plus w = 0 and the current w).
2. Each (v, w) is simulated as a circular arc over ``horizon_s`` at
   ``sim_step_s``; ``free arc`` is the arc length before the first sample within
   ``robot_radius_m`` of a scan point (infinite if none). ``robot_radius_m`` is the
   rover's radius plus a safety margin (0.25 m for the 0.2 m rover); a robot already
   inside that margin (the sampled arcs and the vehicle's own response differ a
   little) counts a sample as a hit only when it is ``margin_slack_m`` nearer than the
   robot is now, and always within ``min_radius_ratio`` of ``robot_radius_m`` (the
   rover's own radius for the defaults), so arcs along or away from the obstacle stay
   admissible and it does not freeze where it stands. FBT's admissibility: the
   robot, holding (v, w) for one period and then braking at ``max_accel_mps2``,
   stops inside the free arc: v T + v^2 / (2 a_v) <= free arc.
3. Objective G = alpha heading + beta clearance + gamma velocity, each term
   normalised by its largest value over the admissible samples:
   heading = pi - |angle to the target seen from the arc's end pose|,
   clearance = distance of the arc to the nearest scan point, capped at
   ``clearance_cap_m``, velocity = v. FBT's weights alpha = 2, beta = 0.2,
   gamma = 0.2 are the defaults.

The target is the final goal (mode ``final_goal``, default: plain DWA) or, with
``subgoals`` (A*-DWA), a point on the global path (``target``):

- ``lookahead`` (default): the carrot of pure pursuit and of the A*-DWA papers, the
  farthest path point at most ``lookahead_m`` beyond the robot's progress along the
  path that the robot sees: every path point from the progress up to it (in
  ``carrot_step_m`` steps) has a straight segment from the robot clear of the scan by
  ``robot_radius_m`` (or by what is left, inside that margin, see 2.). The progress
  is the arc length of the path point nearest the robot, searched only from the last
  progress on (``progress_window_m`` ahead, never back), so a path that folds back
  does not make the target jump. A carrot beyond a
  corner pulls the heading term across the corner, and FBT's admissibility lets the
  robot drive on until it must stop there, a local minimum; a visible carrot does not.
  An obstacle added on the path hides the path behind it, so the carrot stops in front
  of it: DWA has no way round an obstacle its target lies behind (module doc of
  :mod:`robot_sim.run`: replanning is the remedy a stack adds).
- ``node``: the current node of the path through
  :class:`~stack.nav.controllers.subgoals.SubgoalManager` (its switching rules).

Escapes of the sub-goal manager are off by default (FBT's DWA has none).

With no admissible sample (the robot cannot stop in time, or already touches an
obstacle) it brakes as hard as the window allows, turning as the slowest sample
with the longest free arc does (FBT's emergency stop), and reports ``stalled``.
``state.stalled`` is also true when the chosen speed is below
``stall_speed_ratio`` of the maximum (turning in place).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.controllers import ControllerSpec, ScanProjector, register
from stack.nav.controllers.checkers import ControllerState
from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams, segments_clear
from stack.nav.interfaces import Params, Pose2D, ScanClock, ScanData, Velocity

Points = npt.NDArray[np.float64]


class DwaParams(Params):
    """Unicycle limits, sampling, horizon and FBT objective weights (SI units)."""

    mode: Literal["final_goal", "subgoals"] = "final_goal"
    max_speed_mps: float = Field(default=0.5, gt=0.0)
    min_speed_mps: float = Field(default=0.0)
    max_yaw_rate_rps: float = Field(default=1.5, gt=0.0)
    max_accel_mps2: float = Field(default=1.0, gt=0.0)
    max_yaw_accel_rps2: float = Field(default=3.0, gt=0.0)
    control_period_s: float = Field(default=0.1, gt=0.0)
    velocity_samples: int = Field(default=7, ge=1, le=101)
    yaw_rate_samples: int = Field(default=15, ge=1, le=201)
    horizon_s: float = Field(default=2.0, gt=0.0)
    sim_step_s: float = Field(default=0.2, gt=0.0)
    robot_radius_m: float = Field(default=0.25, ge=0.0)
    clearance_cap_m: float = Field(default=1.0, gt=0.0)
    heading_weight: float = Field(default=2.0, ge=0.0)
    clearance_weight: float = Field(default=0.2, ge=0.0)
    velocity_weight: float = Field(default=0.2, ge=0.0)
    goal_slowdown_m: float = Field(default=0.5, ge=0.0)
    stall_speed_ratio: float = Field(default=0.1, ge=0.0)
    margin_slack_m: float = Field(default=0.01, ge=0.0)
    min_radius_ratio: float = Field(default=0.8, gt=0.0, le=1.0)
    target: Literal["lookahead", "node"] = "lookahead"
    lookahead_m: float = Field(default=1.5, gt=0.0)
    progress_window_m: float = Field(default=2.0, gt=0.0)
    carrot_step_m: float = Field(default=0.1, gt=0.0)
    subgoals: SubgoalParams = Field(default_factory=lambda: SubgoalParams(escape=False))


def rollout(pose: Pose2D, v: Points, w: Points, times: Points) -> tuple[Points, Points, Points]:
    """Arc positions x, y (S, T) and yaw (S, T) of constant (v, w) from pose."""
    th = pose.yaw + w[:, None] * times[None, :]
    straight = np.abs(w) < 1e-6
    w_safe = np.where(straight, 1.0, w)[:, None]
    s0, c0 = math.sin(pose.yaw), math.cos(pose.yaw)
    arc_x = np.where(
        straight[:, None], v[:, None] * times * c0, v[:, None] / w_safe * (np.sin(th) - s0)
    )
    arc_y = np.where(
        straight[:, None], v[:, None] * times * s0, v[:, None] / w_safe * (c0 - np.cos(th))
    )
    return pose.x + arc_x, pose.y + arc_y, th


class DwaController:
    """FBT dynamic window approach toward the final goal or the current sub-goal."""

    name = "dwa"

    def __init__(self, params: DwaParams | None = None) -> None:
        self.params = params or DwaParams()
        self.subgoals = SubgoalManager(self.params.subgoals)
        self._project = ScanProjector()
        n = max(1, math.ceil(self.params.horizon_s / self.params.sim_step_s - 1e-9))
        self._times = np.linspace(self.params.horizon_s / n, self.params.horizon_s, n)
        self.clock = ScanClock(self.params.control_period_s)
        self.reset()

    def set_path(self, path_m: npt.NDArray[np.float64]) -> None:
        path = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
        self.subgoals.set_path(path[-1:] if self.params.mode == "final_goal" else path)
        self.reset()

    def reset(self) -> None:
        self.subgoals.reset()
        self.clock.reset()
        self.state = ControllerState()
        self.progress_m = 0.0
        """Arc length along the path of the robot's progress (``target: lookahead``)."""

    def carrot(self, p: Points, obstacles: Points) -> Points:
        """The look-ahead point for robot position p (module doc, ``target``)."""
        pr = self.params
        path = self.subgoals.path
        if len(path) < 2:
            return np.asarray(path[-1], dtype=np.float64)
        seg = np.hypot(*np.diff(path, axis=0).T)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        total = float(arc[-1])
        lo, hi = self.progress_m, min(total, self.progress_m + pr.progress_window_m)
        n = min(int((hi - lo) / 0.05) + 2, 2000)
        s = np.linspace(lo, hi, n)
        pts = np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=1)
        self.progress_m = float(s[int(np.argmin(np.hypot(*(pts - p).T)))])
        steps = max(1, math.ceil(pr.lookahead_m / pr.carrot_step_m - 1e-9))
        ahead = np.minimum(self.progress_m + pr.lookahead_m * np.arange(1, steps + 1) / steps,
                           total)
        cand = np.stack([np.interp(ahead, arc, path[:, 0]),
                         np.interp(ahead, arc, path[:, 1])], axis=1)
        near = obstacles[np.hypot(*(obstacles - p).T) <= pr.lookahead_m + pr.robot_radius_m] \
            if obstacles.shape[0] else obstacles
        now = float(np.hypot(*(near - p).T).min()) if near.shape[0] else math.inf
        seen = segments_clear(p, cand, near, self._hit_radius(now))
        hidden = np.flatnonzero(~seen)
        k = steps - 1 if hidden.size == 0 else max(int(hidden[0]) - 1, 0)
        return np.asarray(cand[k], dtype=np.float64)

    def _hit_radius(self, now: float) -> float:
        """The distance from a scan point at which a sample counts as a hit, the robot
        being ``now`` from the nearest one: ``robot_radius_m``, or inside that margin
        ``margin_slack_m`` less than now, never below ``min_radius_ratio`` of it."""
        pr = self.params
        return max(min(pr.robot_radius_m, now - pr.margin_slack_m),
                   pr.min_radius_ratio * pr.robot_radius_m)

    def window(self, velocity: Velocity) -> tuple[Points, Points]:
        """Sampled (v, w) pairs, flattened, inside the dynamic window."""
        pr = self.params
        dv = pr.max_accel_mps2 * pr.control_period_s
        dw = pr.max_yaw_accel_rps2 * pr.control_period_s
        v_lo = max(pr.min_speed_mps, velocity.vx - dv)
        v_hi = max(v_lo, min(pr.max_speed_mps, velocity.vx + dv))
        w_lo = max(-pr.max_yaw_rate_rps, velocity.wz - dw)
        w_hi = max(w_lo, min(pr.max_yaw_rate_rps, velocity.wz + dw))
        vs = np.linspace(v_lo, v_hi, pr.velocity_samples)
        ws = np.linspace(w_lo, w_hi, pr.yaw_rate_samples)
        extra = [w for w in (0.0, velocity.wz) if w_lo <= w <= w_hi]
        ws = np.unique(np.concatenate([ws, extra]))
        vv, ww = np.meshgrid(vs, ws, indexing="ij")
        return vv.ravel(), ww.ravel()

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        """The best admissible (v, w) of the dynamic window."""
        pr = self.params
        p = np.array([pose.x, pose.y])
        obstacles = self._project(scan, pose)
        t = self.clock.tick(scan)
        target = self.subgoals.update(p, t, obstacles)
        if pr.target == "lookahead" and pr.mode == "subgoals":
            target = self.carrot(p, obstacles)
        v, w = self.window(velocity)
        goal_dist = float(np.hypot(*(self.subgoals.goal - p)))
        if goal_dist < pr.goal_slowdown_m:
            v = np.minimum(v, max(goal_dist, 0.05 * pr.max_speed_mps))
        xs, ys, th = rollout(pose, v, w, self._times)
        reach = pr.max_speed_mps * pr.horizon_s + pr.clearance_cap_m + pr.robot_radius_m
        near = obstacles[np.hypot(*(obstacles - p).T) <= reach] if len(obstacles) else obstacles
        dist = _distances(xs - pose.x, ys - pose.y, near - p)
        clearance = dist.min(axis=1)
        now = float(np.hypot(*(near - p).T).min()) if len(near) else math.inf
        hit = dist <= self._hit_radius(now)
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(self._times))
        safe_t = np.concatenate([[0.0], self._times])[first]
        free_arc = np.where(first < len(self._times), v * safe_t, np.inf)
        ok = v * pr.control_period_s + v * v / (2.0 * pr.max_accel_mps2) <= free_arc
        ok &= free_arc > 0.0
        if not ok.any():
            return self._emergency(pose, velocity, v, w, free_arc, target)
        bearing = np.arctan2(target[1] - ys[:, -1], target[0] - xs[:, -1])
        err = np.abs((bearing - th[:, -1] + math.pi) % (2.0 * math.pi) - math.pi)
        heading = math.pi - err
        clear = np.clip(clearance - pr.robot_radius_m, 0.0, pr.clearance_cap_m)
        score = (
            pr.heading_weight * _normalised(heading, ok)
            + pr.clearance_weight * _normalised(clear, ok)
            + pr.velocity_weight * _normalised(v, ok)
        )
        score[~ok] = -np.inf
        best = int(np.argmax(score))
        cmd = Velocity(vx=float(v[best]), wz=float(w[best]))
        self.state = ControllerState(
            target=(float(target[0]), float(target[1])),
            target_index=-1 if self.subgoals.escape_point is not None else self.subgoals.index,
            stalled=cmd.vx < pr.stall_speed_ratio * pr.max_speed_mps,
            escapes=self.subgoals.escapes,
        )
        return cmd

    def _emergency(
        self,
        pose: Pose2D,
        velocity: Velocity,
        v: Points,
        w: Points,
        free: Points,
        target: Points,
    ) -> Velocity:
        """FBT's fallback with no admissible sample: brake as hard as the window allows,
        turning as the slowest sample with the most free arc does."""
        slowest = np.flatnonzero(v == v.min())
        best = int(slowest[np.argmax(free[slowest])])
        self.state = ControllerState(
            target=(float(target[0]), float(target[1])),
            target_index=-1 if self.subgoals.escape_point is not None else self.subgoals.index,
            stalled=True,
            escapes=self.subgoals.escapes,
        )
        return Velocity(vx=float(v[best]), wz=float(w[best]))


def _distances(xs: Points, ys: Points, obstacles: Points) -> Points:
    """For every trajectory point (xs, ys: (S, T)), the distance to the nearest obstacle.

    Uses |a - b|^2 = |a|^2 + |b|^2 - 2 a.b with one matrix product, coordinates
    relative to the robot so the expansion loses no precision that matters."""
    if obstacles.shape[0] == 0:
        return np.full(xs.shape, np.inf)
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    g = -2.0 * (pts @ obstacles.T)
    g += np.einsum("ij,ij->i", obstacles, obstacles)[None, :]
    d2 = g.min(axis=1) + np.einsum("ij,ij->i", pts, pts)
    return np.asarray(np.sqrt(np.maximum(d2.reshape(xs.shape), 0.0)))


def _normalised(x: Points, ok: npt.NDArray[np.bool_]) -> Points:
    top = float(np.max(x[ok]))
    return np.asarray(x / top if top > 0.0 else np.zeros_like(x), dtype=np.float64)


register(
    ControllerSpec(
        name="dwa",
        params=DwaParams,
        factory=DwaController,
        summary="Fox-Burgard-Thrun dynamic window (final goal, or sub-goals = A*-DWA)",
    )
)
