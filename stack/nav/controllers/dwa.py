"""Dynamic window approach (Fox, Burgard, Thrun 1997) on a unicycle model.

Each call:

1. Dynamic window: v in [v0 - a_v T, v0 + a_v T] and w in [w0 - a_w T, w0 + a_w T]
   (T = ``control_period_s``), clipped to the speed and yaw-rate limits, sampled on
   a ``velocity_samples`` x ``yaw_rate_samples`` grid (plus w = 0 and the current w).
2. Each (v, w) is simulated as a circular arc over ``horizon_s`` at
   ``sim_step_s``; ``free arc`` is the arc length before the first sample within
   ``robot_radius_m`` of a scan point (infinite if none). FBT's admissibility: the
   robot, holding (v, w) for one period and then braking at ``max_accel_mps2``,
   stops inside the free arc: v T + v^2 / (2 a_v) <= free arc.
3. Objective G = alpha heading + beta clearance + gamma velocity, each term
   normalised by its largest value over the admissible samples:
   heading = pi - |angle to the target seen from the arc's end pose|,
   clearance = distance of the arc to the nearest scan point, capped at
   ``clearance_cap_m``, velocity = v. FBT's weights alpha = 2, beta = 0.2,
   gamma = 0.2 are the defaults.

The target is the final goal (mode ``final_goal``, default: plain DWA) or the
current sub-goal of the path (``subgoals``: A*-DWA) through
:class:`~stack.nav.controllers.subgoals.SubgoalManager`, escapes off by default.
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
from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams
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
        v, w = self.window(velocity)
        goal_dist = float(np.hypot(*(self.subgoals.goal - p)))
        if goal_dist < pr.goal_slowdown_m:
            v = np.minimum(v, max(goal_dist, 0.05 * pr.max_speed_mps))
        xs, ys, th = rollout(pose, v, w, self._times)
        reach = pr.max_speed_mps * pr.horizon_s + pr.clearance_cap_m + pr.robot_radius_m
        near = obstacles[np.hypot(*(obstacles - p).T) <= reach] if len(obstacles) else obstacles
        dist = _distances(xs - pose.x, ys - pose.y, near - p)
        clearance = dist.min(axis=1)
        hit = dist <= pr.robot_radius_m
        first = np.where(hit.any(axis=1), hit.argmax(axis=1), len(self._times))
        safe_t = np.concatenate([[0.0], self._times])[first]
        free_arc = np.where(first < len(self._times), v * safe_t, np.inf)
        if len(near) and float(np.hypot(*(near - p).T).min()) <= pr.robot_radius_m:
            free_arc[:] = 0.0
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
