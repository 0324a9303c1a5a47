"""Classic artificial potential field (paper, "For local path planning") and the
potential-field controller shared with IAPF.

Forces, for robot position P, target P_t and every scan point P_obs with
d = d(P, P_obs) <= d0:

- attractive: U_att = 1/2 eta d(P, P_t)^2, F_att = eta d(P, P_t) toward P_t;
- repulsive: U_rep = 1/2 omega (1/d - 1/d0)^2, F_rep = -grad U_rep
  = omega (1/d - 1/d0) (1/d^2) along (P - P_obs)/d, summed over the points.

Modes (docs/method.md#local-baselines): ``final_goal`` (default) steers to the last
path node only, the classic APF that Table 2 expects to stall in a U trap, with no
escape sub-goals; ``subgoals`` steers along the path nodes through
:class:`~stack.nav.controllers.subgoals.SubgoalManager` (ACO-APF) with the same
sub-goal machinery as IAPF, escapes included, so that ACO-APF and IACO-IAPF differ
only where the paper makes them differ: the plan and the repulsive law.

Obstacle points P_obs (``repulsion_points``, this project's reading of the
paper): the paper sums over obstacles, a 360-beam scan returns dozens of points
per obstacle, and summing them all (``every_point``) multiplies the repulsion by
the beam density, so the attraction (and IAPF's F_rep2) no longer matter.
``nearest_per_obstacle`` (IAPF's default) splits the scan points (in beam order) into
obstacles wherever consecutive points are more than ``obstacle_split_m`` apart,
and keeps each obstacle's nearest point within d0, as if each were one point
obstacle of the paper. ``nearest_per_surface`` (APF's default) also splits each such
obstacle into its locally convex pieces, as Khatib (1986) composes a non-convex
obstacle of convex primitives, each repelling from its own nearest point: a piece
ends at a local maximum of the range (a concave corner seen from the robot) at least
``surface_rise_m`` above the minima on either side, and each piece gives its range
minimum. The walls of a pocket or a corridor meet at its corners and are one obstacle
in beam order; with one point for all of them, classic APF is pushed by whichever wall
is nearest, by up to 80 against an attraction of 5 (ACO-APF's start, a 1 m pocket),
and flips from side to side. IAPF scales that push by d_stp^m and keeps the plainer
selection; the two agree wherever every obstacle is convex.

The force becomes a unicycle command: heading = force direction, yaw rate
``heading_gain`` times the heading error clipped to ``max_yaw_rate_rps``, the error taken
at the heading the rover will have ``heading_lead_s`` from now at its measured yaw rate
(e = psi_force - (psi + w_measured T_lead): a derivative term; docs/method.md#heading-lead;
without it the yaw lag of a real vehicle, its autopilot's rate loop and the link make
the heading overshoot, the force swing behind and the command flip between full turns
either way; 0 by default, the plain law, and set from the vehicle's limits by the
controller node, :func:`stack.nav.controllers.feasible.heading_lead_s`), speed
min(max_speed_mps, step_m / control_period_s) (the paper's step L per control
period) times cos(error) (``reverse``, default: negative, backing away, when the
force points behind; else max(cos(error), 0) and turning in place), slowed to
``goal_slowdown_gain`` times the distance inside ``goal_slowdown_m`` of the final goal. With
``clearance_braking`` (default) the speed is also capped so the rover can stop,
at ``brake_decel_mps2``, short of the nearest scan point in its swept corridor
(``robot_radius_m`` wide each side) ahead, or behind when reversing:
v <= sqrt(2 a (free - margin)). The field alone has no notion of the rover's inertia
or footprint, and a unicycle turning in place in front of an obstacle that drives at
it is hit. ``holonomic`` sends the force direction as (vx, vy) in the body frame
instead. Time is the number of calls times ``control_period_s`` (the node owns the
rate).

A vehicle that cannot pivot (``vehicle``: a car-like rover's
:class:`~stack.nav.controllers.feasible.SteeringLimits`, set by the controller node from
the vehicle's own parameters) gets the command shaped before the yield step and the
braking (docs/method.md#feasible-commands): a turn asked with little or no speed is
driven as a creep on the tightest circle ``|w| <= |v| / R_min``, backing up first when
the final goal is inside that circle (a three-point turn); after braking or yielding the
yaw rate is capped to the slower speed again, so a stopped car waits straight instead
of being told to turn in place. The default (an ideal unicycle) changes nothing.

The controller reports :class:`~stack.nav.controllers.checkers.ControllerState`;
``stalled`` is true when the net force is below ``stall_force_ratio`` of the
attraction, or the unit forces of the last ``oscillation_window`` calls average
to less than ``oscillation_threshold`` (the field flips back and forth).
"""

from __future__ import annotations

import math
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from stack.nav.controllers import ControllerSpec, ScanProjector, register
from stack.nav.controllers.checkers import ControllerState
from stack.nav.controllers.feasible import SteeringLimits, cap_yaw_rate, shape_command
from stack.nav.controllers.subgoals import SubgoalManager, SubgoalParams
from stack.nav.interfaces import Params, Pose2D, ScanClock, ScanData, Velocity, wrap_angle

Points = npt.NDArray[np.float64]
Mode = Literal["final_goal", "subgoals"]
RepulsionPoints = Literal["nearest_per_obstacle", "nearest_per_surface", "every_point"]

_MIN_DIST_M = 1e-3
MAX_HEADING_LEAD_S = 2.0
"""The largest heading lead a field takes (s): a vehicle lagging more is not tracked by
a first-order prediction (docs/method.md#heading-lead)."""


def attractive_force(p: Points, target: Points, eta: float) -> Points:
    """F_att = eta d(P, P_t), pointing from P to the target (negative gradient of U_att)."""
    return np.asarray(eta * (target - p), dtype=np.float64)


def _obstacle_terms(p: Points, obstacles: Points, d0: float) -> tuple[Points, Points, Points]:
    """For points within d0: unit vectors away from them, their distance d, 1/d - 1/d0."""
    dx = p[0] - obstacles[:, 0]
    dy = p[1] - obstacles[:, 1]
    d = np.sqrt(dx * dx + dy * dy)
    keep = np.flatnonzero(d <= d0)
    d = np.maximum(d[keep], _MIN_DIST_M)
    away = np.empty((keep.size, 2))
    away[:, 0] = dx[keep] / d
    away[:, 1] = dy[keep] / d
    return away, d, 1.0 / d - 1.0 / d0


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _nearest_kernel(
    points: Points, px: float, py: float, d0: float, split_m: float, out: Points
) -> int:
    """nearest_per_obstacle, compiled: writes the points to out, returns their count."""
    n = points.shape[0]
    r2 = d0 * d0
    s2 = split_m * split_m
    idx = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        dx = points[i, 0] - px
        dy = points[i, 1] - py
        if dx * dx + dy * dy <= r2:
            idx[m] = i
            m += 1
    if m == 0:
        return 0
    group = np.zeros(m, dtype=np.int64)
    for j in range(1, m):
        a, b = idx[j - 1], idx[j]
        sx = points[b, 0] - points[a, 0]
        sy = points[b, 1] - points[a, 1]
        new = (b - a > 1) or (sx * sx + sy * sy > s2)
        group[j] = group[j - 1] + (1 if new else 0)
    last = group[m - 1]
    if last > 0 and idx[0] == 0 and idx[m - 1] == n - 1:
        sx = points[idx[m - 1], 0] - points[idx[0], 0]
        sy = points[idx[m - 1], 1] - points[idx[0], 1]
        if sx * sx + sy * sy <= s2:
            for j in range(m):
                if group[j] == last:
                    group[j] = 0
    best = np.full(last + 1, -1, dtype=np.int64)
    best_d = np.empty(last + 1)
    for j in range(m):
        g = group[j]
        i = idx[j]
        dx = points[i, 0] - px
        dy = points[i, 1] - py
        d = dx * dx + dy * dy
        if best[g] < 0 or d < best_d[g]:
            best[g] = j
            best_d[g] = d
    k = 0
    for g in range(last + 1):
        if best[g] >= 0:
            out[k, 0] = points[idx[best[g]], 0]
            out[k, 1] = points[idx[best[g]], 1]
            k += 1
    return k


def nearest_per_obstacle(p: Points, points: Points, d0: float, split_m: float) -> Points:
    """The nearest point of each obstacle within d0 of p (module doc, ``repulsion_points``).

    ``points`` are in beam order; a new obstacle starts where consecutive points are
    more than ``split_m`` apart or a point beyond d0 lies between them; the first and
    last run are one obstacle when they meet across the scan's seam. Ties go to the
    earlier point; obstacles come out in beam order (compiled, :func:`_nearest_kernel`)."""
    if points.shape[0] == 0:
        return points
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty((pts.shape[0], 2))
    k = _nearest_kernel(pts, float(p[0]), float(p[1]), float(d0), float(split_m), out)
    return out[:k]


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _surface_kernel(
    points: Points, px: float, py: float, d0: float, split_m: float, rise_m: float,
    out: Points,
) -> int:
    """nearest_per_surface, compiled: writes the points to out, returns their count."""
    n = points.shape[0]
    r2 = d0 * d0
    s2 = split_m * split_m
    idx = np.empty(n, dtype=np.int64)
    rng = np.empty(n)
    m = 0
    for i in range(n):
        dx = points[i, 0] - px
        dy = points[i, 1] - py
        d = dx * dx + dy * dy
        if d <= r2:
            idx[m] = i
            rng[m] = math.sqrt(d)
            m += 1
    if m == 0:
        return 0
    new = np.zeros(m, dtype=np.bool_)
    new[0] = True
    first_break = -1
    for j in range(1, m):
        a, b = idx[j - 1], idx[j]
        sx = points[b, 0] - points[a, 0]
        sy = points[b, 1] - points[a, 1]
        new[j] = (b - a > 1) or (sx * sx + sy * sy > s2)
        if new[j] and first_break < 0:
            first_break = j
    j0 = 0
    if idx[0] == 0 and idx[m - 1] == n - 1 and first_break > 0:
        sx = points[idx[m - 1], 0] - points[idx[0], 0]
        sy = points[idx[m - 1], 1] - points[idx[0], 1]
        if sx * sx + sy * sy <= s2:  # the last run goes on across the seam into the first
            new[0] = False
            j0 = first_break
    k = 0
    cand = -1
    top = 0.0
    looking = True
    for step in range(m):
        j = (j0 + step) % m
        if step == 0 or new[j]:
            if step > 0 and looking and cand >= 0:
                out[k, 0] = points[idx[cand], 0]
                out[k, 1] = points[idx[cand], 1]
                k += 1
            cand = j
            looking = True
            continue
        r = rng[j]
        if looking:
            if r < rng[cand]:
                cand = j
            elif r > rng[cand] + rise_m:
                out[k, 0] = points[idx[cand], 0]
                out[k, 1] = points[idx[cand], 1]
                k += 1
                looking = False
                top = r
        elif r > top:
            top = r
        elif r < top - rise_m:
            looking = True
            cand = j
    if looking and cand >= 0:
        out[k, 0] = points[idx[cand], 0]
        out[k, 1] = points[idx[cand], 1]
        k += 1
    return k


def nearest_per_surface(
    p: Points, points: Points, d0: float, split_m: float, rise_m: float
) -> Points:
    """The nearest point of each locally convex piece of every obstacle within d0 of p
    (module doc, ``repulsion_points``): the obstacles of :func:`nearest_per_obstacle`,
    each split where its range from p, in beam order, has a local maximum at least
    ``rise_m`` above the minima on either side; each piece gives its minimum (compiled,
    :func:`_surface_kernel`)."""
    if points.shape[0] == 0:
        return points
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty((pts.shape[0], 2))
    k = _surface_kernel(pts, float(p[0]), float(p[1]), float(d0), float(split_m),
                        float(rise_m), out)
    return out[:k]


def nearest_per_obstacle_reference(
    p: Points, points: Points, d0: float, split_m: float
) -> Points:
    """The numpy statement of :func:`nearest_per_obstacle`, kept for its tests."""
    if points.shape[0] == 0:
        return points
    dx = points[:, 0] - p[0]
    dy = points[:, 1] - p[1]
    d = dx * dx + dy * dy
    idx = np.flatnonzero(d <= d0 * d0)
    if idx.size <= 1:
        return points[idx]
    q = points[idx]
    step = np.diff(q, axis=0)
    new = (np.diff(idx) > 1) | (step[:, 0] ** 2 + step[:, 1] ** 2 > split_m * split_m)
    group = np.concatenate([[0], np.cumsum(new)])
    if group[-1] > 0 and idx[0] == 0 and idx[-1] == points.shape[0] - 1:
        seam = q[-1] - q[0]
        if float(seam @ seam) <= split_m * split_m:
            group[group == group[-1]] = 0
    dd = d[idx]
    order = np.lexsort((dd, group))
    g = group[order]
    first = np.concatenate([[True], g[1:] != g[:-1]])
    return np.asarray(q[order[first]], dtype=np.float64)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _brake_kernel(
    obstacles: Points, px: float, py: float, c: float, s: float, sign: float, radius: float,
    margin: float, decel: float,
) -> float:
    """Highest speed that stops short of the corridor (half width radius + margin)
    ahead (or behind, sign -1): sqrt(2 a (d - radius - margin)), d the nearest
    point's distance along the heading; inf when the corridor is empty."""
    w = radius + margin
    best = math.inf
    for i in range(obstacles.shape[0]):
        rx = obstacles[i, 0] - px
        ry = obstacles[i, 1] - py
        ahead = (rx * c + ry * s) * sign
        side = abs(ry * c - rx * s)
        if ahead > 0.0 and side < w and ahead < best:
            best = ahead
    if best == math.inf:
        return math.inf
    return math.sqrt(2.0 * decel * max(best - radius - margin, 0.0))


def classic_repulsive_force(p: Points, obstacles: Points, omega: float, d0: float) -> Points:
    """F_rep = sum omega (1/d - 1/d0) / d^2 away from each point within d0 (-grad U_rep)."""
    if obstacles.shape[0] == 0:
        return np.zeros(2)
    away, d, k = _obstacle_terms(p, obstacles, d0)
    return np.asarray((omega * k / (d * d)) @ away, dtype=np.float64)


class FieldParams(Params):
    """Parameters shared by APF and IAPF; the paper's d0, L, eta, omega as defaults."""

    mode: Mode = "subgoals"
    influence_range_m: float = Field(default=1.2, gt=0.0)
    step_m: float = Field(default=0.1, gt=0.0)
    attractive_gain: float = Field(default=5.0, ge=0.0)
    repulsive_gain: float = Field(default=15.0, ge=0.0)
    repulsion_points: RepulsionPoints = "nearest_per_obstacle"
    obstacle_split_m: float = Field(default=0.3, gt=0.0)
    surface_rise_m: float = Field(default=0.1, gt=0.0)
    max_speed_mps: float = Field(default=0.5, gt=0.0)
    max_yaw_rate_rps: float = Field(default=1.5, gt=0.0)
    heading_gain: float = Field(default=2.0, gt=0.0)
    heading_lead_s: float = Field(default=0.0, ge=0.0, le=MAX_HEADING_LEAD_S)
    goal_slowdown_m: float = Field(default=0.5, ge=0.0)
    goal_slowdown_gain: float = Field(default=1.0, gt=0.0)
    predict_s: float = Field(default=0.0, ge=0.0)
    predict_max_m: float = Field(default=0.6, ge=0.0)
    approach_threshold_mps: float = Field(default=0.1, ge=0.0)
    history_steps: int = Field(default=3, ge=1, le=50)
    reverse: bool = True
    clearance_braking: bool = True
    brake_decel_mps2: float = Field(default=0.5, gt=0.0)
    brake_margin_m: float = Field(default=0.05, ge=0.0)
    robot_radius_m: float = Field(default=0.2, ge=0.0)
    holonomic: bool = False
    control_period_s: float = Field(default=0.1, gt=0.0)
    stall_force_ratio: float = Field(default=0.05, ge=0.0)
    oscillation_window: int = Field(default=50, ge=2, le=1000)
    oscillation_threshold: float = Field(default=0.5, ge=0.0, le=1.0)
    subgoals: SubgoalParams = Field(default_factory=SubgoalParams)
    vehicle: SteeringLimits = Field(default_factory=SteeringLimits)


class ApfParams(FieldParams):
    """Classic APF: toward the final goal by default, no escape sub-goals; along a
    path (``subgoals``, ACO-APF) the same sub-goal machinery as IAPF, escapes included,
    unless ``subgoals`` is given. Obstacle points per convex piece (module doc)."""

    mode: Mode = "final_goal"
    repulsion_points: RepulsionPoints = "nearest_per_surface"
    subgoals: SubgoalParams = Field(default_factory=lambda: SubgoalParams(escape=False))

    @model_validator(mode="before")
    @classmethod
    def _path_escapes(cls, data: object) -> object:
        if isinstance(data, dict) and data.get("mode") == "subgoals" and "subgoals" not in data:
            return {**data, "subgoals": SubgoalParams()}
        return data


class PotentialFieldController:
    """A Controller steering along a potential field; subclasses give the repulsion."""

    name = "apf"

    def __init__(self, params: FieldParams | None = None) -> None:
        self.params = params or ApfParams()
        self.subgoals = SubgoalManager(self.params.subgoals)
        self._project = ScanProjector()
        self._unit_hist = np.zeros((self.params.oscillation_window, 2))
        self.clock = ScanClock(self.params.control_period_s)
        self.reset()

    # --- Controller ------------------------------------------------------------------------
    def set_path(self, path_m: npt.NDArray[np.float64]) -> None:
        path = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
        self.subgoals.set_path(path[-1:] if self.params.mode == "final_goal" else path)
        self.reset()

    def reset(self) -> None:
        self.subgoals.reset()
        self.clock.reset()
        self._calls = 0
        self._unit_hist[:] = 0.0
        self._unit_sum = np.zeros(2)
        self.state = ControllerState()
        self.last_force: Points = np.zeros(2)
        self.last_field_target: Points = np.full(2, np.nan)
        self.last_shaped = False
        """Whether the feasibility rule (``vehicle``) changed the last command."""
        self._last_vx = 0.0
        self._history: list[tuple[Points, Points]] = []

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        """One command from the field at the pose, obstacles from the scan."""
        p = np.array([pose.x, pose.y])
        obstacles = self._project(scan, pose)
        t = self.clock.tick(scan)
        self._calls += 1
        self._observe(pose, scan, t, obstacles)
        target = self.subgoals.update(p, t, obstacles, hold=self.state.waiting)
        goal = self.field_target(p, target)
        pr = self.params
        rep_pts = self._repulsion_points(p, obstacles)
        f_att = attractive_force(p, goal, pr.attractive_gain)
        force = f_att + self.repulsion(p, goal, rep_pts)
        self.last_force = force
        self.last_field_target = goal
        self.state = ControllerState(
            target=(float(target[0]), float(target[1])),
            target_index=-1 if self.subgoals.escape_point is not None else self.subgoals.index,
            force_norm=math.hypot(float(force[0]), float(force[1])),
            stalled=self._stalled(force, f_att),
            escapes=self.subgoals.escapes,
        )
        end = self.subgoals.goal
        cmd = self._command(pose, velocity, force, math.hypot(end[0] - pose.x, end[1] - pose.y))
        cmd = self._feasible(pose, cmd)
        cmd = self._adjust(pose, cmd, force, obstacles)
        cmd = self._brake(pose, cmd, obstacles) if pr.clearance_braking else cmd
        if pr.vehicle.shapes:  # slowed for an obstacle: turn less, never in place
            capped = cap_yaw_rate(cmd, pr.vehicle)
            self.last_shaped = self.last_shaped or capped is not cmd
            cmd = capped
        return cmd

    def _feasible(self, pose: Pose2D, cmd: Velocity) -> Velocity:
        """The unicycle command as the vehicle can follow it (``vehicle``; feasible
        module): unchanged for a vehicle that pivots; for one that cannot, a turn in place
        becomes a creep on the tightest circle, and a turn toward a final goal inside
        that circle backs up first (a three-point turn)."""
        self.last_shaped = False
        limits = self.params.vehicle
        if not limits.shapes:
            return cmd
        end = self.subgoals.goal
        dx, dy = float(end[0]) - pose.x, float(end[1]) - pose.y
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        out = shape_command(cmd, limits, goal=(c * dx + s * dy, c * dy - s * dx),
                            last_vx=self._last_vx)
        self.last_shaped = out is not cmd
        self._last_vx = out.vx
        return out

    def _observe(self, pose: Pose2D, scan: ScanData, t: float, obstacles: Points) -> None:
        """Hook before the field: a subclass may follow obstacles across scans."""

    def _adjust(self, pose: Pose2D, cmd: Velocity, force: Points, obstacles: Points) -> Velocity:
        """Hook after the force-to-command step (classic APF: the command unchanged)."""
        return cmd

    def _repulsion_points(self, p: Points, obstacles: Points) -> Points:
        """P_obs for the laws: per obstacle or every point, moved nearer when approaching."""
        pr = self.params
        reach = pr.influence_range_m + (pr.predict_max_m if pr.predict_s > 0.0 else 0.0)
        if pr.repulsion_points == "nearest_per_obstacle":
            pts = nearest_per_obstacle(p, obstacles, reach, pr.obstacle_split_m)
        elif pr.repulsion_points == "nearest_per_surface":
            pts = nearest_per_surface(p, obstacles, reach, pr.obstacle_split_m,
                                      pr.surface_rise_m)
        else:
            rel = obstacles - p
            pts = obstacles[rel[:, 0] ** 2 + rel[:, 1] ** 2 <= reach * reach]
        if pr.predict_s <= 0.0:
            return pts
        self._history.append((p.copy(), pts))
        if len(self._history) > pr.history_steps + 1:
            self._history.pop(0)
        if len(self._history) <= pr.history_steps or pts.shape[0] == 0:
            return pts[np.hypot(*(pts - p).T) <= pr.influence_range_m] if pts.size else pts
        p_old, old = self._history[0]
        rel = pts - p
        d = np.maximum(np.hypot(rel[:, 0], rel[:, 1]), 1e-6)
        u = rel / d[:, None]
        approach = np.zeros(len(pts))
        if old.shape[0]:
            gap = ((pts[:, None, :] - old[None, :, :]) ** 2).sum(axis=2)
            j = np.argmin(gap, axis=1)
            matched = gap[np.arange(len(pts)), j] <= 0.4**2
            dt = pr.history_steps * pr.control_period_s
            d_old = np.hypot(*(old[j] - p_old).T)
            v_p = (p - p_old) / dt
            approach = np.where(matched, (d_old - d) / dt - u @ v_p, 0.0)
        excess = (approach - pr.approach_threshold_mps) * pr.predict_s
        shift = np.clip(excess, 0.0, pr.predict_max_m)
        d_eff = np.maximum(d - shift, 0.05)
        keep = d_eff <= pr.influence_range_m
        return np.asarray(p + u[keep] * d_eff[keep, None], dtype=np.float64)

    def field_target(self, p: Points, target: Points) -> Points:
        """The point the field is built around: the sub-goal itself (classic APF)."""
        return target

    def _brake(self, pose: Pose2D, cmd: Velocity, obstacles: Points) -> Velocity:
        """Cap the forward speed by the stopping distance to the corridor ahead."""
        pr = self.params
        if cmd.vx == 0.0 or obstacles.shape[0] == 0:
            return cmd
        v_max = _brake_kernel(
            obstacles, pose.x, pose.y, math.cos(pose.yaw), math.sin(pose.yaw),
            1.0 if cmd.vx > 0.0 else -1.0, pr.robot_radius_m, pr.brake_margin_m,
            pr.brake_decel_mps2,
        )
        if abs(cmd.vx) <= v_max:
            return cmd
        k = v_max / abs(cmd.vx)
        return Velocity(vx=cmd.vx * k, vy=cmd.vy * k, wz=cmd.wz)

    # --- field -----------------------------------------------------------------------------
    def repulsion(self, p: Points, target: Points, obstacles: Points) -> Points:
        """Classic F_rep (the target does not enter)."""
        pr = self.params
        return classic_repulsive_force(p, obstacles, pr.repulsive_gain, pr.influence_range_m)

    def _stalled(self, force: Points, f_att: Points) -> bool:
        pr = self.params
        norm = math.hypot(float(force[0]), float(force[1]))
        k = self._calls % pr.oscillation_window
        unit = force / norm if norm > 0.0 else np.zeros(2)
        self._unit_sum += unit - self._unit_hist[k]
        self._unit_hist[k] = unit
        weak = norm <= pr.stall_force_ratio * math.hypot(float(f_att[0]), float(f_att[1]))
        if self._calls < pr.oscillation_window:
            return weak
        mean = math.hypot(float(self._unit_sum[0]), float(self._unit_sum[1])) / len(self._unit_hist)
        return weak or mean < pr.oscillation_threshold

    def _command(
        self, pose: Pose2D, velocity: Velocity, force: Points, goal_dist: float
    ) -> Velocity:
        pr = self.params
        if not (force[0] or force[1]):
            return Velocity()
        speed = min(pr.max_speed_mps, pr.step_m / pr.control_period_s)
        if goal_dist < pr.goal_slowdown_m:
            speed = min(speed, pr.goal_slowdown_gain * goal_dist)
        heading = math.atan2(float(force[1]), float(force[0]))
        err = wrap_angle(heading - pose.yaw)
        lead = wrap_angle(err - velocity.wz * pr.heading_lead_s)
        wz = max(-pr.max_yaw_rate_rps, min(pr.max_yaw_rate_rps, pr.heading_gain * lead))
        if pr.holonomic:
            return Velocity(vx=speed * math.cos(err), vy=speed * math.sin(err), wz=wz)
        along = math.cos(err)
        return Velocity(vx=speed * (along if pr.reverse else max(along, 0.0)), wz=wz)


register(
    ControllerSpec(
        name="apf",
        params=ApfParams,
        factory=PotentialFieldController,
        summary="classic artificial potential field (final goal, or sub-goals = ACO-APF)",
    )
)
