"""Moving-obstacle tracking from the LiDAR scan, and a velocity-obstacle speed choice (pure).

The controllers see obstacles only through the scan, so moving discs are found and
followed here, between calls:

1. Detection (:func:`detect_discs`, compiled): the returns within ``track_range_m``
   are split into clusters in beam order wherever consecutive returns are more than
   ``split_m`` apart or a beam without a return lies between them (the scan's seam
   is joined for a full circle). A cluster of at least ``min_points`` returns is a
   disc candidate when an algebraic (Kasa) circle fit has a radius within
   [``min_radius_m``, ``max_radius_m``], an RMS residual at most ``fit_rms_m`` and a
   centre farther from the sensor than the nearest return (convex toward the robot);
   its angular width (returns times the beam increment) is between
   ``width_ratio_min`` and ``width_ratio_max`` times the width 2 asin(r / (d + r)) a
   disc of the fit's radius r at the nearest range d subtends; a cell's straight
   faces and corners fail these tests (measured on map1: 3 of 1800 static clusters
   pass, 94% of the discs' do, at 0.01 m range noise). The candidate's centre is
   taken on the ray through the middle of its arc, at the nearest return's range plus
   the radius (less noisy on a short arc than the fit's centre).
2. Association (:class:`ObstacleTracker`): each candidate goes to the nearest track
   whose constant-velocity prediction lies within ``gate_m`` (greedy, nearest pairs
   first), else starts a track. A track keeps its last ``window`` centres; its
   velocity is their least-squares slope over time, its radius the mean of the fits.
   An established track (``min_observations``) that no candidate matched (its disc
   touches a wall or another disc, so the cluster fails the circle tests) is refit
   from the returns within 0.1 m of its predicted circle, at least ``refit_points`` of
   them, with its radius fixed. A track neither matched nor refit for more than
   ``max_misses`` calls is dropped (it coasts on its velocity until then). A track is
   *moving* once it has ``min_observations`` centres and a speed of at least
   ``moving_speed_mps``.
3. Speed choice (:func:`choose_speed`, compiled): the force-to-command step gives a
   forward speed v along the heading the field asks for. Candidate speeds v * k for
   ``k`` in 1, 0.75, 0.5, 0.25, 0 and then backing speeds -``backoff_fractions`` of the
   maximum speed, then the maximum speed along the field's heading (to clear a lane
   quickly), and last the evasions: full speed on the field's heading turned by
   +-``evade_offsets_rad`` at the maximum yaw rate, are each rolled out over
   ``horizon_s`` (steps of ``horizon_step_s``; the heading turns toward the
   candidate's at its yaw rate) against every moving track's constant-velocity
   prediction; backing and evading rollouts must also keep ``robot_radius +
   contact_margin_m`` from every scan point (the field does not guard them). The
   first candidate, in that order,
   whose clearance to every disc (centre distance minus both radii) stays at least
   ``margin_m`` (or, for a disc already nearer, does not shrink) is sent; when none
   does, the one whose first violation comes latest (time to collision; ties: the
   larger minimum clearance), so a rover in a disc's lane drives out of it rather
   than stopping there. Evasions leave the force direction only when no speed along
   it avoids a predicted collision.
   A speed other than the field's own is a *yield*: the rover waits for (or backs away
   from) a moving obstacle whose predicted path crosses its own. This is a choice of
   speed along the IAPF force direction: the force laws are unchanged.

Every loop is bounded by the beam count, the number of tracks (``max_tracks``),
candidates or horizon steps.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.interfaces import Params, Pose2D, ScanData

Points = npt.NDArray[np.float64]

# Columns of a detection row and of a track row.
DET_CX, DET_CY, DET_R, DET_RMS, DET_N = 0, 1, 2, 3, 4
TRK_X, TRK_Y, TRK_VX, TRK_VY, TRK_R = 0, 1, 2, 3, 4


class TrackingParams(Params):
    """Detection, association and speed-choice settings (module doc); metres, seconds."""

    track_range_m: float = Field(default=5.0, gt=0.0)
    split_m: float = Field(default=0.3, gt=0.0)
    min_points: int = Field(default=4, ge=3, le=360)
    min_radius_m: float = Field(default=0.2, gt=0.0)
    max_radius_m: float = Field(default=0.6, gt=0.0)
    fit_rms_m: float = Field(default=0.015, gt=0.0)
    width_ratio_min: float = Field(default=0.6, gt=0.0)
    width_ratio_max: float = Field(default=1.15, gt=0.0)
    gate_m: float = Field(default=0.4, gt=0.0)
    window: int = Field(default=8, ge=2, le=100)
    max_misses: int = Field(default=10, ge=0, le=100)
    max_tracks: int = Field(default=32, ge=1, le=256)
    min_observations: int = Field(default=4, ge=2, le=100)
    moving_speed_mps: float = Field(default=0.06, ge=0.0)
    horizon_s: float = Field(default=3.5, gt=0.0)
    horizon_step_s: float = Field(default=0.25, gt=0.0)
    margin_m: float = Field(default=0.25, ge=0.0)
    stop_horizon_s: float = Field(default=3.0, ge=0.0)
    backoff_fractions: tuple[float, ...] = (0.25, 0.5)
    evade_offsets_rad: tuple[float, ...] = (math.pi / 4, math.pi / 2, 3 * math.pi / 4)
    contact_margin_m: float = Field(default=0.02, ge=0.0)
    refit_points: int = Field(default=3, ge=1, le=360)
    static_check: Literal["all", "backing_and_evasions"] = "backing_and_evasions"


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _fit(
    xs: Points, ys: Points, n: int, sx: float, sy: float, rmin_i: int, ranges: Points,
    ang: Points, idx: npt.NDArray[np.int64], out: Points, k: int, rmin: float, rmax: float,
    rms_max: float, rsx: float, rsy: float, inc: float, wlo: float, whi: float,
) -> int:
    """Kasa fit of one cluster's n points; writes row k of out when it is a disc."""
    mx, my = sx / n, sy / n
    suu = suv = svv = suuu = svvv = suvv = svuu = 0.0
    for j in range(n):
        u, v = xs[j] - mx, ys[j] - my
        uu, vv = u * u, v * v
        suu += uu
        svv += vv
        suv += u * v
        suuu += uu * u
        svvv += vv * v
        suvv += u * vv
        svuu += v * uu
    det = suu * svv - suv * suv
    if abs(det) < 1e-12:
        return k
    b1 = 0.5 * (suuu + suvv)
    b2 = 0.5 * (svvv + svuu)
    uc = (b1 * svv - b2 * suv) / det
    vc = (suu * b2 - suv * b1) / det
    r = math.sqrt(uc * uc + vc * vc + (suu + svv) / n)
    if r < rmin or r > rmax:
        return k
    res = 0.0
    for j in range(n):
        e = math.hypot(xs[j] - mx - uc, ys[j] - my - vc) - r
        res += e * e
    rms = math.sqrt(res / n)
    if rms > rms_max:
        return k
    near = ranges[idx[rmin_i]]
    if math.hypot(uc + mx - rsx, vc + my - rsy) <= near:
        return k
    width = 2.0 * math.asin(min(1.0, r / (near + r)))
    ratio = n * inc / width
    if ratio < wlo or ratio > whi:
        return k
    mid = 0.5 * (ang[idx[0]] + ang[idx[n - 1]])
    if ang[idx[n - 1]] < ang[idx[0]]:  # across the seam
        mid += math.pi
    out[k, 0] = rsx + (near + r) * math.cos(mid)
    out[k, 1] = rsy + (near + r) * math.sin(mid)
    out[k, 2] = r
    out[k, 3] = rms
    out[k, 4] = n
    return k + 1


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _detect_kernel(
    ranges: Points, ang: Points, px: float, py: float, rlo: float, rhi: float,
    split: float, full: bool, min_pts: int, rmin: float, rmax: float, rms_max: float,
    inc: float, wlo: float, whi: float, out: Points,
) -> int:
    nb = ranges.shape[0]
    ok = np.zeros(nb, dtype=np.bool_)
    xs_all = np.empty(nb)
    ys_all = np.empty(nb)
    for i in range(nb):
        r = ranges[i]
        if r >= rlo and r <= rhi:
            ok[i] = True
            xs_all[i] = px + r * math.cos(ang[i])
            ys_all[i] = py + r * math.sin(ang[i])
    # start after a break so a cluster across the seam is one cluster
    start = 0
    if full:
        start = -1
        for i in range(nb):
            j = i - 1 if i > 0 else nb - 1
            if not ok[j] or not ok[i] or (
                (xs_all[i] - xs_all[j]) ** 2 + (ys_all[i] - ys_all[j]) ** 2 > split * split
            ):
                start = i
                break
        if start < 0:
            return 0
    xs = np.empty(nb)
    ys = np.empty(nb)
    idx = np.empty(nb, dtype=np.int64)
    n = 0
    k = 0
    sx = sy = 0.0
    imin = 0
    for s in range(nb + 1):
        i = (start + s) % nb
        brk = s == nb or not ok[i]
        if not brk and n > 0:
            dx = xs_all[i] - xs[n - 1]
            dy = ys_all[i] - ys[n - 1]
            brk = dx * dx + dy * dy > split * split
            if not full and i == 0:
                brk = True
        if brk and n > 0:
            if n >= min_pts and k < out.shape[0]:
                k = _fit(xs, ys, n, sx, sy, imin, ranges, ang, idx, out, k, rmin, rmax,
                         rms_max, px, py, inc, wlo, whi)
            n = 0
            sx = sy = 0.0
        if s < nb and ok[i]:
            xs[n] = xs_all[i]
            ys[n] = ys_all[i]
            idx[n] = i
            if n == 0 or ranges[i] < ranges[idx[imin]]:
                imin = n
            sx += xs_all[i]
            sy += ys_all[i]
            n += 1
    return k


def detect_discs(scan: ScanData, pose: Pose2D, params: TrackingParams, beam_angles: Points,
                 out: Points) -> Points:
    """Disc candidates (K, 5): centre x, y, radius, fit RMS, returns (module doc, 1).

    ``beam_angles`` are the beams' directions relative to the sensor; ``out`` a
    scratch array of at least (max_tracks, 5)."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    lo = float(scan.range_min)
    hi = min(float(scan.range_max) - 1e-9, params.track_range_m)
    full = abs(scan.angle_increment * r.size - 2.0 * math.pi) < 1e-6
    ang = beam_angles + pose.yaw
    k = _detect_kernel(r, ang, pose.x, pose.y, lo, hi, params.split_m, full,
                       params.min_points, params.min_radius_m, params.max_radius_m,
                       params.fit_rms_m, abs(float(scan.angle_increment)),
                       params.width_ratio_min, params.width_ratio_max, out)
    return out[:k]


@dataclass
class Track:
    """One followed disc: recent (t, x, y) centres, radius fits, misses since last seen."""

    times: deque[float] = field(default_factory=deque)
    xs: deque[float] = field(default_factory=deque)
    ys: deque[float] = field(default_factory=deque)
    radius: float = 0.0
    fits: int = 0
    misses: int = 0
    vx: float = 0.0
    vy: float = 0.0

    def at(self, t: float) -> tuple[float, float]:
        dt = t - self.times[-1]
        return self.xs[-1] + self.vx * dt, self.ys[-1] + self.vy * dt

    def add(self, t: float, x: float, y: float, r: float, window: int) -> None:
        self.times.append(t)
        self.xs.append(x)
        self.ys.append(y)
        if len(self.times) > window:
            self.times.popleft()
            self.xs.popleft()
            self.ys.popleft()
        self.fits += 1
        self.radius += (r - self.radius) / min(self.fits, 20)
        self.misses = 0
        n = len(self.times)
        if n < 2:
            return
        mt = sum(self.times) / n
        mx = sum(self.xs) / n
        my = sum(self.ys) / n
        stt = sxt = syt = 0.0
        for ti, xi, yi in zip(self.times, self.xs, self.ys, strict=True):
            d = ti - mt
            stt += d * d
            sxt += d * (xi - mx)
            syt += d * (yi - my)
        if stt > 0.0:
            self.vx, self.vy = sxt / stt, syt / stt


class ObstacleTracker:
    """Disc tracks across scans (module doc, 2); time comes from the caller."""

    def __init__(self, params: TrackingParams | None = None) -> None:
        self.params = params or TrackingParams()
        self._out = np.zeros((self.params.max_tracks, 5))
        self._angles_key: tuple[int, float, float] | None = None
        self._angles: Points = np.zeros(0)
        self.reset()

    def reset(self) -> None:
        self.tracks: list[Track] = []
        self.t = 0.0

    def update(
        self, scan: ScanData, pose: Pose2D, t: float, points: Points | None = None
    ) -> None:
        """Detect discs in scan at pose and time t; associate, update, drop old tracks.

        ``points``: the scan's returns in the world frame, for the guided refit of
        established tracks that no candidate matched (module doc, 2)."""
        pr = self.params
        n = len(scan.ranges)
        key = (n, float(scan.angle_min), float(scan.angle_increment))
        if key != self._angles_key:
            self._angles_key = key
            self._angles = np.asarray(
                scan.angle_min + scan.angle_increment * np.arange(n), dtype=np.float64
            )
        det = detect_discs(scan, pose, pr, self._angles, self._out)
        self.t = t
        pairs: list[tuple[float, int, int]] = []
        pred = [trk.at(t) for trk in self.tracks]
        rows = det.tolist()
        gate2 = pr.gate_m * pr.gate_m
        for j, row in enumerate(rows):
            for i, (x, y) in enumerate(pred):
                d2 = (row[0] - x) ** 2 + (row[1] - y) ** 2
                if d2 <= gate2:
                    pairs.append((d2, i, j))
        pairs.sort()
        used_t: set[int] = set()
        used_d: set[int] = set()
        for _, i, j in pairs:
            if i in used_t or j in used_d:
                continue
            used_t.add(i)
            used_d.add(j)
            r = rows[j]
            self.tracks[i].add(t, r[0], r[1], r[2], pr.window)
        for i, trk in enumerate(self.tracks):
            if i in used_t:
                continue
            c = self._refit(trk, pred[i], points) if points is not None else None
            if c is None:
                trk.misses += 1
            else:
                trk.add(t, c[0], c[1], trk.radius, pr.window)
        self.tracks = [trk for trk in self.tracks if trk.misses <= pr.max_misses]
        for j, r in enumerate(rows):
            if j not in used_d and len(self.tracks) < pr.max_tracks:
                trk = Track()
                trk.add(t, r[0], r[1], r[2], pr.window)
                self.tracks.append(trk)

    def _refit(
        self, trk: Track, c: tuple[float, float], points: Points
    ) -> tuple[float, float] | None:
        """Centre of an established track's disc from the returns on its predicted
        circle (fixed-radius fit), when its cluster merged with another obstacle."""
        pr = self.params
        if len(trk.times) < pr.min_observations or points.shape[0] == 0:
            return None
        r = trk.radius
        rel = points - c
        d = np.hypot(rel[:, 0], rel[:, 1])
        on = (d >= r - 0.1) & (d <= r + 0.1)
        if int(np.count_nonzero(on)) < pr.refit_points:
            return None
        q = points[on]
        cx, cy = c
        for _ in range(3):
            ux, uy = cx - q[:, 0], cy - q[:, 1]
            n = np.maximum(np.hypot(ux, uy), 1e-9)
            cx = float(np.mean(q[:, 0] + r * ux / n))
            cy = float(np.mean(q[:, 1] + r * uy / n))
        if (cx - c[0]) ** 2 + (cy - c[1]) ** 2 > pr.gate_m * pr.gate_m:
            return None
        return cx, cy

    def moving(self) -> Points:
        """Moving tracks (K, 5) at the last update's time: x, y, vx, vy, radius."""
        pr = self.params
        rows = []
        v2 = pr.moving_speed_mps * pr.moving_speed_mps
        for trk in self.tracks:
            if len(trk.times) >= pr.min_observations and trk.vx * trk.vx + trk.vy * trk.vy >= v2:
                x, y = trk.at(self.t)
                rows.append((x, y, trk.vx, trk.vy, trk.radius))
        if not rows:
            return np.zeros((0, 5))
        return np.asarray(rows, dtype=np.float64)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _speed_kernel(
    px: float, py: float, yaw: float, cands: Points, tracks: Points, statics: Points,
    robot_r: float, contact: float, horizon: float, step: float, margin: float, n_force: int,
    stop_horizon: float,
) -> tuple[int, float, bool]:
    """cands (C, 3): heading error, speed, turn rate. Returns (index, min clearance,
    whether the candidate is free of predicted violations)."""
    steps = max(1, min(int(math.ceil(horizon / step - 1e-9)), 1000))
    nt = tracks.shape[0]
    ns = statics.shape[0]
    limit = np.empty(nt)
    for k in range(nt):
        gap0 = math.hypot(px - tracks[k, 0], py - tracks[k, 1]) - robot_r - tracks[k, 4]
        limit[k] = min(margin, gap0 - 1e-3)
    best, best_t, best_clear = 0, -1.0, -math.inf
    for c in range(cands.shape[0]):
        err, v, turn = cands[c, 0], cands[c, 1], abs(cands[c, 2])
        x, y, h = px, py, yaw
        turned = 0.0
        worst = math.inf
        first = math.inf
        for s in range(1, steps + 1):
            t = s * step
            dturn = min(turn * step, abs(err) - turned)
            if dturn > 0.0:
                turned += dturn
                h += dturn if err > 0.0 else -dturn
            x += v * step * math.cos(h)
            y += v * step * math.sin(h)
            for k in range(nt):
                ox = tracks[k, 0] + tracks[k, 2] * t
                oy = tracks[k, 1] + tracks[k, 3] * t
                gap = math.hypot(x - ox, y - oy) - robot_r - tracks[k, 4]
                if gap < worst:
                    worst = gap
                if gap < limit[k] and t < first:
                    first = t
            if c >= n_force or v < 0.0:
                for j in range(ns):
                    if (x - statics[j, 0]) ** 2 + (y - statics[j, 1]) ** 2 < contact * contact:
                        if t < first:
                            first = t
                        break
            if first < t:
                break
        if first == math.inf:
            # then standing at the end of the rollout: may the robot stop there?
            t_end = steps * step
            extra = max(0, min(int(math.ceil(stop_horizon / step - 1e-9)), 1000))
            for s in range(1, extra + 1):
                t = t_end + s * step
                for k in range(nt):
                    ox = tracks[k, 0] + tracks[k, 2] * t
                    oy = tracks[k, 1] + tracks[k, 3] * t
                    gap = math.hypot(x - ox, y - oy) - robot_r - tracks[k, 4]
                    if gap < limit[k] and t < first:
                        first = t
                if first < t:
                    break
        if first == math.inf:
            return c, worst, True
        if first > best_t or (first == best_t and worst > best_clear):
            best, best_t, best_clear = c, first, worst
    return best, best_clear, False


_SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)


@dataclass(frozen=True)
class SpeedChoice:
    """What :func:`choose_speed` picked: speed, heading offset from the field's, the
    predicted minimum clearance to the moving discs over the horizon, and whether
    the choice is predicted free of collisions (else the latest-colliding one)."""

    speed_mps: float
    offset_rad: float
    clearance_m: float
    safe: bool = True


def speed_candidates(
    v: float, err: float, wz: float, max_speed: float, max_yaw_rate: float,
    params: TrackingParams,
) -> tuple[Points, Points]:
    """Candidates (C, 3: heading error, speed, turn rate) in preference order, and
    their heading offsets (C,) from the field's heading (module doc, 3)."""
    rows = [(err, v * k, wz) for k in _SCALES]
    rows += [(err, -b * max_speed, wz) for b in params.backoff_fractions]
    offs = [0.0] * len(rows)
    rows.append((err, max_speed, max_yaw_rate))
    offs.append(0.0)
    for o in params.evade_offsets_rad:
        for sign in (1.0, -1.0):
            e = math.atan2(math.sin(err + sign * o), math.cos(err + sign * o))
            rows.append((e, max_speed, max_yaw_rate))
            offs.append(sign * o)
    return np.asarray(rows, dtype=np.float64), np.asarray(offs, dtype=np.float64)


def choose_speed(
    pose: Pose2D, v: float, err: float, wz: float, max_speed: float, max_yaw_rate: float,
    tracks: Points, obstacles: Points, robot_radius: float, params: TrackingParams,
) -> SpeedChoice:
    """The command for a rover asked to drive at v with heading error err and yaw rate
    wz among the moving tracks and the scan points obstacles (module doc, 3)."""
    if tracks.shape[0] == 0:
        return SpeedChoice(v, 0.0, math.inf)
    cands, offs = speed_candidates(v, err, wz, max_speed, max_yaw_rate, params)
    reach = max_speed * params.horizon_s + robot_radius
    if obstacles.shape[0]:
        rel = obstacles - (pose.x, pose.y)
        near = obstacles[rel[:, 0] ** 2 + rel[:, 1] ** 2 <= reach * reach]
    else:
        near = obstacles.reshape(0, 2)
    n_force = 0 if params.static_check == "all" else len(_SCALES) + len(params.backoff_fractions)
    i, clear, safe = _speed_kernel(
        pose.x, pose.y, pose.yaw, cands, tracks, np.ascontiguousarray(near), robot_radius,
        robot_radius + params.contact_margin_m, params.horizon_s, params.horizon_step_s,
        params.margin_m, n_force, params.stop_horizon_s,
    )
    return SpeedChoice(float(cands[i, 1]), float(offs[i]), float(clear), bool(safe))
