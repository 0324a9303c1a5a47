"""Sampled velocity obstacles for a unicycle among tracked moving discs (pure;
docs/method.md#velocity-obstacles).

The method is the velocity obstacle of Fiorini and Shiller (1998), truncated at a time
horizon, searched by sampling and scored with the penalty of van den Berg, Lin and
Manocha (2008, reciprocal velocity obstacles): closeness to the preferred velocity plus
a cost inversely proportional to the time to collision. The discs do not react to the
rover, so the obstacles are plain, not reciprocal, velocity obstacles.

For the rover at p with radius r and a disc i at c_i with velocity u_i and radius r_i,
the velocity obstacle truncated at tau is the set of rover velocities that bring the
two within R_i = r + r_i + margin of each other before tau:

    VO_i^tau = { v : |p + v t - (c_i + u_i t)| < R_i for some t in [0, tau] }.

For a rover already driving at v, the time it enters VO_i is the smallest root of
|d - w t| = R_i with d = c_i - p and w = v - u_i:

    t_c(v) = (d.w - sqrt((d.w)^2 - |w|^2 (|d|^2 - R_i^2))) / |w|^2.

A unicycle does not take a velocity at once: it turns at most ``max_yaw_rate`` and
changes speed at most ``accel_mps2`` (its yaw rate is the heading gain times the error
at the heading ``heading_lead_s`` ahead, as the field commands it); a vehicle that
cannot pivot turns at most ``|v| / R_min`` (``min_turn_radius_m``, the bicycle model of
:mod:`stack.nav.controllers.feasible`), so a car's candidates curve as the car can.
So each candidate command is rolled out with that model in steps of ``step_s`` while
the discs move at their tracked velocity,
and t_c is the first time the rollout comes within the margin of a disc (linear between
the steps); for a rover already at the candidate's velocity that is the t_c above. The
margin grows with time, ``margin_m + uncertainty_mps t``, because a tracked velocity is
an estimate (a disc turns, or turns round); for a disc already nearer than that, only a
shrinking clearance counts. Then the rover stands where the rollout ended for
``stop_horizon_s``: a place the rover could not wait at is not a place to go to.
Candidates that leave the field's route also must not come within ``robot_radius +
contact_margin_m`` of a static scan point, or t_c is the time they do.

Candidates, relative to the potential field's preferred velocity
v_pref = v_field (cos theta_f, sin theta_f) (its speed and its force direction):

- ``ROUTE``: v_field times each of ``speed_fractions`` (1 is the field's own command, 0
  waits), rolled out along the route the field leads along (robot, look-ahead point,
  the next path nodes);
- ``HEADING``: each of ``heading_speed_fractions`` of the maximum speed on theta_f
  +- each of ``heading_offsets_rad``, at most pi/2: the rover never heads away from
  where the field leads it, which is what keeps it from circling a disc;
- ``BACK``: -``backoff_fractions`` of the maximum speed, straight back.

The choice is the candidate of least penalty

    J(v) = |v - v_pref| + collision_cost_m / t_c(v) + side_switch_cost_mps [side flip]

(t_c = inf outside every velocity obstacle), where the last term is hysteresis: a
rover that began to pass a disc on one side keeps to that side while it can. Every loop
is bounded by the number of candidates, rollout steps, tracks and points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.interfaces import Params, Pose2D

Points = npt.NDArray[np.float64]

# Track rows as :meth:`stack.nav.controllers.tracking.ObstacleTracker.moving` gives them.
_X, _Y, _VX, _VY, _R = 0, 1, 2, 3, 4

# Kinds of candidate (column 0 of a candidate row; column 1 the speed, m/s, column 2
# the heading offset from the field's direction, rad).
ROUTE, HEADING, BACK = 0, 1, 2

# The per-call inputs of the kernel in one float64 vector: the rover's pose (m, rad),
# its measured forward speed (m/s), the field's speed (m/s) and direction (rad), and
# the previous choice's side (-1, 0, 1).
IN_X, IN_Y, IN_YAW, IN_V0, IN_VF, IN_THETA, IN_SIDE, IN_W0 = range(8)
IN_LEN = 8
# The fixed settings in a second vector: limits (m/s, rad/s, m/s^2, heading gain
# 1/s), radius and static contact distance (m), horizon, step, stop horizon (s),
# margin (m), side switch cost (m/s), collision cost (m), uncertainty (m/s), heading
# lead (s), smallest turn radius (m; 0: the rover pivots).
(CF_MAX_SPEED, CF_MAX_YAW, CF_ACCEL, CF_GAIN, CF_ROBOT_R, CF_CONTACT, CF_HORIZON,
 CF_STEP, CF_STOP, CF_MARGIN, CF_SWITCH, CF_COLLIDE, CF_SIGMA, CF_LEAD, CF_RMIN) = range(15)
CF_LEN = 15


class VelocityObstacleParams(Params):
    """Candidate set, horizons and margins of the velocity-obstacle choice (module doc);
    metres, seconds, radians."""

    horizon_s: float = Field(default=3.5, gt=0.0)
    step_s: float = Field(default=0.25, gt=0.0)
    stop_horizon_s: float = Field(default=3.0, ge=0.0)
    margin_m: float = Field(default=0.25, ge=0.0)
    contact_margin_m: float = Field(default=0.02, ge=0.0)
    speed_fractions: tuple[float, ...] = (1.0, 0.75, 0.5, 0.25, 0.0)
    heading_offsets_rad: tuple[float, ...] = (math.pi / 8, math.pi / 4, 3 * math.pi / 8,
                                              math.pi / 2)
    heading_speed_fractions: tuple[float, ...] = (1.0, 0.5)
    backoff_fractions: tuple[float, ...] = (0.25, 0.5)
    accel_mps2: float = Field(default=1.0, gt=0.0)
    side_switch_cost_mps: float = Field(default=0.1, ge=0.0)
    collision_cost_m: float = Field(default=1.0, ge=0.0)
    uncertainty_mps: float = Field(default=0.1, ge=0.0)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _discs(x: float, y: float, t: float, dt: float, cf: Points, tracks: Points,
           gap0: Points, prev: Points) -> float:
    """Time within (t - dt, t] at which the rover at (x, y) at t entered a disc's
    velocity obstacle (linear between the steps), or inf; prev: each disc's clearance
    at t - dt, updated. The allowed clearance is ``margin + sigma t`` (the disc's
    position grows uncertain), and for a disc already nearer: its clearance now."""
    robot_r, margin, sigma = cf[CF_ROBOT_R], cf[CF_MARGIN], cf[CF_SIGMA]
    first = math.inf
    for k in range(tracks.shape[0]):
        gap = (math.hypot(x - tracks[k, _X] - tracks[k, _VX] * t,
                          y - tracks[k, _Y] - tracks[k, _VY] * t) - robot_r - tracks[k, _R])
        lim = min(margin + sigma * t, gap0[k] - 1e-3)
        if gap < lim:
            g0, l0 = prev[k], min(margin + sigma * (t - dt), gap0[k] - 1e-3)
            f = (g0 - l0) / ((g0 - l0) - (gap - lim)) if g0 - l0 > 0.0 else 0.0
            first = min(first, t - dt + dt * min(max(f, 0.0), 1.0))
        prev[k] = gap
    return first


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _rollout(
    inp: Points, cf: Points, kind: int, s: float, theta: float, tracks: Points,
    gap0: Points, prev: Points, near: Points, route: Points, arc: Points, steps: int,
    extra: int,
) -> float:
    """Time of the candidate's first entry into a velocity obstacle (or a static
    contact), inf when there is none (module doc)."""
    contact, dt = cf[CF_CONTACT], float(cf[CF_STEP])
    max_yaw, gain = cf[CF_MAX_YAW], cf[CF_GAIN]
    dv = cf[CF_ACCEL] * dt
    x, y, h, sp, w = inp[IN_X], inp[IN_Y], inp[IN_YAW], inp[IN_V0], inp[IN_W0]
    lead, r_min = cf[CF_LEAD], cf[CF_RMIN]
    on_route = kind == ROUTE and route.shape[0] >= 2 and s >= 0.0
    check_static = kind != ROUTE
    nr = route.shape[0]
    seg, d = 0, 0.0
    prev[:] = gap0
    for i in range(1, steps + extra + 1):
        t = i * dt
        if i <= steps:
            sp += min(max(s - sp, -dv), dv)
            if on_route:
                d = max(d + sp * dt, 0.0)
                while seg < nr - 2 and arc[seg + 1] < d:
                    seg += 1
                ln = arc[seg + 1] - arc[seg]
                u = min(max((d - arc[seg]) / ln, 0.0), 1.0) if ln > 1e-12 else 1.0
                x = route[seg, 0] + u * (route[seg + 1, 0] - route[seg, 0])
                y = route[seg, 1] + u * (route[seg + 1, 1] - route[seg, 1])
            else:
                if kind == HEADING:
                    e = theta - h - w * lead
                    e = math.atan2(math.sin(e), math.cos(e))
                    w = min(max(gain * e, -max_yaw), max_yaw)
                    if r_min > 0.0:  # a car turns at most |v| / R_min
                        w = min(max(w, -abs(sp) / r_min), abs(sp) / r_min)
                    h += w * dt
                x += sp * dt * math.cos(h)
                y += sp * dt * math.sin(h)
            if check_static:
                for j in range(near.shape[0]):
                    if (x - near[j, 0]) ** 2 + (y - near[j, 1]) ** 2 < contact * contact:
                        return t
        first = _discs(x, y, t, dt, cf, tracks, gap0, prev)
        if first < math.inf:
            return first
    return math.inf


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _choose_kernel(
    inp: Points, cf: Points, cands: Points, tracks: Points, obstacles: Points,
    route: Points, near: Points, arc: Points,
) -> tuple[int, float]:
    """(index of the chosen candidate, its first violation time or inf) (module doc).

    cands rows: kind, speed, offset; near (obstacles' length, 2) and arc (route's
    length): scratch."""
    px, py = inp[IN_X], inp[IN_Y]
    vf, th = inp[IN_VF], inp[IN_THETA]
    robot_r, dt = cf[CF_ROBOT_R], cf[CF_STEP]
    steps = max(1, min(int(math.ceil(cf[CF_HORIZON] / dt - 1e-9)), 1000))
    extra = max(0, min(int(math.ceil(cf[CF_STOP] / dt - 1e-9)), 1000))
    nr = route.shape[0]
    if nr >= 1:
        arc[0] = 0.0
    for j in range(1, nr):
        arc[j] = arc[j - 1] + math.hypot(route[j, 0] - route[j - 1, 0],
                                         route[j, 1] - route[j - 1, 1])
    nt = tracks.shape[0]
    gap0, prev = np.empty(nt), np.empty(nt)
    for k in range(nt):
        gap0[k] = math.hypot(px - tracks[k, _X], py - tracks[k, _Y]) - robot_r - tracks[k, _R]
    reach = cf[CF_MAX_SPEED] * cf[CF_HORIZON] + cf[CF_CONTACT]
    nn = 0
    for j in range(obstacles.shape[0]):
        if (obstacles[j, 0] - px) ** 2 + (obstacles[j, 1] - py) ** 2 <= reach * reach:
            near[nn, 0], near[nn, 1] = obstacles[j, 0], obstacles[j, 1]
            nn += 1
    pvx, pvy = vf * math.cos(th), vf * math.sin(th)
    best, best_j, best_t = 0, math.inf, math.inf
    for c in range(cands.shape[0]):
        kind, s, off = int(cands[c, 0]), cands[c, 1], cands[c, 2]
        theta = inp[IN_YAW] if kind == BACK else th + off
        vx, vy = s * math.cos(theta), s * math.sin(theta)
        pen = math.hypot(vx - pvx, vy - pvy)
        if off * inp[IN_SIDE] < 0.0:
            pen += cf[CF_SWITCH]
        if pen >= best_j:  # the penalty only adds
            continue
        t_c = _rollout(inp, cf, kind, s, theta, tracks, gap0, prev, near[:nn], route, arc,
                       steps, extra)
        if t_c < math.inf:
            pen += cf[CF_COLLIDE] / max(t_c, 1e-3)
        if pen < best_j:
            best, best_j, best_t = c, pen, t_c
    return best, best_t


def candidates(params: VelocityObstacleParams, max_speed: float) -> Points:
    """The candidate rows (kind, speed or speed fraction, offset) of the module doc:
    ``route`` rows hold a fraction of the field's speed, the others a speed in m/s."""
    rows = [(ROUTE, k, 0.0) for k in params.speed_fractions]
    for off in params.heading_offsets_rad:
        for k in params.heading_speed_fractions:
            rows += [(HEADING, k * max_speed, off), (HEADING, k * max_speed, -off)]
    rows += [(BACK, -k * max_speed, 0.0) for k in params.backoff_fractions]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


@dataclass(frozen=True)
class VoChoice:
    """The chosen command: its kind (``ROUTE``, ``HEADING``, ``BACK``), forward speed
    (m/s), heading offset from the field's direction (rad), whether it is outside every
    velocity obstacle, and else its time to the first violation (s)."""

    kind: int
    speed_mps: float
    offset_rad: float
    free: bool
    time_to_violation_s: float = math.inf


class VelocityObstacleChooser:
    """The choice of the module doc, with its candidate rows and scratch space kept."""

    def __init__(self, params: VelocityObstacleParams, max_speed: float, max_yaw_rate: float,
                 heading_gain: float, robot_radius: float, heading_lead_s: float = 0.0,
                 min_turn_radius_m: float = 0.0) -> None:
        self.params = params
        self._cands = candidates(params, max_speed)
        self._scaled = self._cands.copy()
        self._inp = np.zeros(IN_LEN)
        cf = self._cf = np.zeros(CF_LEN)
        cf[CF_MAX_SPEED], cf[CF_MAX_YAW], cf[CF_ACCEL] = max_speed, max_yaw_rate, params.accel_mps2
        cf[CF_GAIN], cf[CF_ROBOT_R] = heading_gain, robot_radius
        cf[CF_CONTACT] = robot_radius + params.contact_margin_m
        cf[CF_HORIZON], cf[CF_STEP], cf[CF_STOP] = params.horizon_s, params.step_s, \
            params.stop_horizon_s
        cf[CF_MARGIN], cf[CF_SWITCH] = params.margin_m, params.side_switch_cost_mps
        cf[CF_COLLIDE], cf[CF_SIGMA] = params.collision_cost_m, params.uncertainty_mps
        cf[CF_LEAD] = heading_lead_s
        cf[CF_RMIN] = min_turn_radius_m
        self._near = np.zeros((0, 2))
        self._arc = np.zeros(8)
        self._none = np.zeros((0, 2))
        self._side = 0.0

    def reset(self) -> None:
        """Forget the side of the last turn."""
        self._side = 0.0

    def __call__(self, pose: Pose2D, v0: float, field_speed: float, field_heading: float,
                 tracks: Points, obstacles: Points, route: Points | None,
                 w0: float = 0.0) -> VoChoice:
        """The command for a rover at pose moving at v0 whose field asks for
        field_speed along field_heading, among the moving tracks (rows x, y, vx, vy, r)
        and the static points obstacles; route: the polyline the field leads along."""
        if route is None or route.shape[0] < 2:
            route = self._none
        if self._arc.shape[0] < route.shape[0]:
            self._arc = np.zeros(route.shape[0])
        if self._near.shape[0] < obstacles.shape[0]:
            self._near = np.zeros((obstacles.shape[0], 2))
        route_rows = self._cands[:, 0] == ROUTE
        self._scaled[route_rows, 1] = self._cands[route_rows, 1] * field_speed
        inp = self._inp
        inp[IN_X], inp[IN_Y], inp[IN_YAW], inp[IN_V0] = pose.x, pose.y, pose.yaw, v0
        inp[IN_VF], inp[IN_THETA], inp[IN_SIDE] = field_speed, field_heading, self._side
        inp[IN_W0] = w0
        obs = np.ascontiguousarray(obstacles, dtype=np.float64) if obstacles.shape[0] \
            else self._none
        c, t_c = _choose_kernel(inp, self._cf, self._scaled, np.ascontiguousarray(tracks),
                                obs, route, self._near, self._arc[: route.shape[0]])
        kind, speed, off = int(self._scaled[c, 0]), float(self._scaled[c, 1]), \
            float(self._scaled[c, 2])
        if off != 0.0:
            self._side = math.copysign(1.0, off)
        return VoChoice(kind, speed, off, t_c == math.inf, float(t_c))
