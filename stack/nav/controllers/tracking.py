"""Moving-obstacle tracking from the LiDAR scan, and a velocity-obstacle speed choice (pure).

The controllers see obstacles only through the scan, so moving discs are found and
followed here, between calls:

1. Detection (:meth:`ObstacleTracker.detect`, compiled): the returns within
   ``track_range_m`` are split into clusters in beam order wherever consecutive
   returns are more than ``split_m`` apart or a beam without a return lies between
   them (the scan's seam is joined for a full circle). A cluster of at least
   ``min_points`` returns is a disc candidate when an algebraic (Kasa) circle fit has
   a radius within [``min_radius_m``, ``max_radius_m``], an RMS residual at most
   ``fit_rms_m`` and a centre farther from the sensor than the nearest return (convex
   toward the robot), and its angular width (returns times the beam increment) is
   between ``width_ratio_min`` and ``width_ratio_max`` times the width
   2 asin(r / (d + r)) a disc of the fit's radius r at the nearest range d subtends.
   The tests are chosen so that a cell's straight faces and corners fail them. The
   candidate's centre is taken on the ray through the middle of its arc, at the
   nearest return's range plus the radius (less noisy on a short arc than the fit's
   centre).
2. Association (:class:`ObstacleTracker`, compiled): each candidate goes to the
   nearest track whose constant-velocity prediction lies within ``gate_m`` (greedy,
   nearest pairs first), else starts a track (at most ``max_tracks``). A track keeps
   its last ``window`` centres; its velocity is their least-squares slope over time,
   its radius the running mean of the fits. An established track
   (``min_observations`` centres) that no candidate matched (its disc touches a wall
   or another disc, so the cluster fails the circle tests) is refit from the returns
   within 0.1 m of its predicted circle, at least ``refit_points`` of them, radius
   fixed. A track neither matched nor refit for more than ``max_misses`` calls is
   dropped (it coasts on its velocity until then). A track is *moving* once it has
   ``min_observations`` centres and a speed of at least ``moving_speed_mps``.
3. Speed choice (:class:`SpeedChooser`, compiled; only with a moving track): the
   force-to-command step asks for a forward speed v along the field's heading. The
   candidates, in preference order:

   a. v * k for k in 1, 0.75, 0.5, 0.25, 0 (the field's own command, slower, stopped);
   b. backing at -``backoff_fractions`` of the maximum speed along the heading;
   c. ``leave_lane``: full speed away from the nearest moving disc's line of motion,
      forward, then backing (a rover inside a disc's lane leaves it sideways);
   d. full speed along the field's heading (to clear a lane quickly);
   e. evasions: full speed on the field's heading turned by +-``evade_offsets_rad``.

   With ``keep_manoeuvre`` the candidate sent last (of b-e) is tried right after a,
   so the rover does not flip between manoeuvres. Each is rolled out over
   ``horizon_s`` in steps of ``horizon_step_s``, its speed ramping from the measured
   one at ``accel_mps2`` (default 2 m/s^2, twice the rover's limit: an optimistic
   ramp, chosen on the dynamic benchmark). a and d follow the route the field
   leads along (``rollout`` ``route``: robot, look-ahead point or escape sub-goal,
   then the path's next nodes; ``heading``: straight on, turning at the commanded yaw
   rate), the others turn toward their heading at the maximum yaw rate. The
   discs move at their tracked velocity. Then the rover stands where the rollout ended
   for ``stop_horizon_s``: a place it could not wait at is not safe to go to. A
   candidate is safe when its clearance to every disc (centre distance minus both
   radii) stays at least ``margin_m`` (for a disc already nearer: does not shrink)
   and, for b, c and e (``static_check`` ``backing_and_evasions``; ``all`` also checks
   a and d, which the field guards already), no scan point comes
   within ``robot_radius + contact_margin_m``. The first safe candidate is sent; when
   none is safe, the one whose first violation comes latest (time to collision;
   ties: the larger minimum clearance).

   Anything but the field's own command is a *yield*: the rover slows, waits for, or
   backs away from a moving obstacle whose predicted path crosses its own. Speeds
   along the force (a, b, d) keep the IAPF force direction; c and e leave it only
   when no speed along it is predicted safe. The force laws are unchanged.

Every loop is bounded by the beam count, the number of tracks (``max_tracks``),
candidates or horizon steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.interfaces import Params, Pose2D, ScanData

Points = npt.NDArray[np.float64]

# Columns of a detection row (:meth:`ObstacleTracker.detect`): centre, radius, fit RMS,
# number of returns.
DET_CX, DET_CY, DET_R, DET_RMS, DET_N = 0, 1, 2, 3, 4
DET_COLS = 5
# Columns of a track row (:attr:`ObstacleTracker.tracks`, :meth:`ObstacleTracker.moving`,
# the tracks the speed choice takes): position, velocity, radius.
TRK_X, TRK_Y, TRK_VX, TRK_VY, TRK_R = 0, 1, 2, 3, 4
TRK_COLS = 5
# A track's state row (the tracker's own array) continues a track row with the number
# of fits, the calls since the last match, the time of the last observation and a live
# flag (1.0, else 0.0). numba reads these module-level ints as compile-time constants.
TRK_FITS, TRK_MISSES, TRK_T, TRK_ALIVE = 5, 6, 7, 8
TRK_STATE_COLS = 9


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
    min_observations: int = Field(default=3, ge=2, le=100)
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
    rollout: Literal["route", "heading"] = "route"
    accel_mps2: float = Field(default=2.0, gt=0.0)
    keep_manoeuvre: bool = True
    leave_lane: bool = True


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
    out[k, DET_CX] = rsx + (near + r) * math.cos(mid)
    out[k, DET_CY] = rsy + (near + r) * math.sin(mid)
    out[k, DET_R] = r
    out[k, DET_RMS] = rms
    out[k, DET_N] = n
    return k + 1


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _detect_kernel(
    ranges: Points, ca: Points, sa: Points, yaw: float, a0: float, px: float, py: float,
    rlo: float,
    rhi: float, split: float, full: bool, min_pts: int, rmin: float, rmax: float,
    rms_max: float, inc: float, wlo: float, whi: float, out: Points, scratch: Points,
    idx: npt.NDArray[np.int64],
) -> int:
    nb = ranges.shape[0]
    cy, sy = math.cos(yaw), math.sin(yaw)
    xs_all, ys_all, ang = scratch[0], scratch[1], scratch[2]
    xs, ys = scratch[3], scratch[4]
    ok = scratch[5]
    for i in range(nb):
        r = ranges[i]
        ang[i] = a0 + i * inc
        if r >= rlo and r <= rhi:
            ok[i] = 1.0
            xs_all[i] = px + r * (cy * ca[i] - sy * sa[i])
            ys_all[i] = py + r * (sy * ca[i] + cy * sa[i])
        else:
            ok[i] = 0.0
    start = 0
    if full:
        start = -1
        for i in range(nb):
            j = i - 1 if i > 0 else nb - 1
            if ok[j] == 0.0 or ok[i] == 0.0 or (
                (xs_all[i] - xs_all[j]) ** 2 + (ys_all[i] - ys_all[j]) ** 2 > split * split
            ):
                start = i
                break
        if start < 0:
            return 0
    n = 0
    k = 0
    sx = sy_ = 0.0
    imin = 0
    for s in range(nb + 1):
        i = (start + s) % nb
        brk = s == nb or ok[i] == 0.0
        if not brk and n > 0:
            dx = xs_all[i] - xs[n - 1]
            dy = ys_all[i] - ys[n - 1]
            brk = dx * dx + dy * dy > split * split
            if not full and i == 0:
                brk = True
        if brk and n > 0:
            if n >= min_pts and k < out.shape[0]:
                k = _fit(xs, ys, n, sx, sy_, imin, ranges, ang, idx, out, k, rmin, rmax,
                         rms_max, px, py, inc, wlo, whi)
            n = 0
            sx = sy_ = 0.0
        if s < nb and ok[i] != 0.0:
            xs[n] = xs_all[i]
            ys[n] = ys_all[i]
            idx[n] = i
            if n == 0 or ranges[i] < ranges[idx[imin]]:
                imin = n
            sx += xs_all[i]
            sy_ += ys_all[i]
            n += 1
    return k


# --- tracks: state in arrays, one compiled step per scan ------------------------------------
@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _add_obs(
    i: int, t: float, x: float, y: float, r: float, ht: Points, hx: Points, hy: Points,
    hn: npt.NDArray[np.int64], hh: npt.NDArray[np.int64], st: Points,
) -> None:
    """Append (t, x, y) to track i's window; radius mean; least-squares velocity."""
    w = ht.shape[1]
    h = hh[i]
    ht[i, h], hx[i, h], hy[i, h] = t, x, y
    hh[i] = (h + 1) % w
    hn[i] = min(hn[i] + 1, w)
    st[i, TRK_FITS] += 1.0
    st[i, TRK_R] += (r - st[i, TRK_R]) / min(st[i, TRK_FITS], 20.0)
    st[i, TRK_MISSES] = 0.0
    st[i, TRK_X], st[i, TRK_Y], st[i, TRK_T] = x, y, t
    n = hn[i]
    if n < 2:
        return
    mt = mx = my = 0.0
    for j in range(n):
        mt += ht[i, j]
        mx += hx[i, j]
        my += hy[i, j]
    mt /= n
    mx /= n
    my /= n
    stt = sxt = syt = 0.0
    for j in range(n):
        d = ht[i, j] - mt
        stt += d * d
        sxt += d * (hx[i, j] - mx)
        syt += d * (hy[i, j] - my)
    if stt > 0.0:
        st[i, TRK_VX] = sxt / stt
        st[i, TRK_VY] = syt / stt


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _refit_kernel(cx: float, cy: float, r: float, pts: Points, min_pts: int,
                  gate: float) -> tuple[bool, float, float]:
    """Fixed-radius circle fit to the returns within 0.1 m of the circle (cx, cy, r)."""
    n = 0
    for j in range(pts.shape[0]):
        d = math.hypot(pts[j, 0] - cx, pts[j, 1] - cy)
        if d >= r - 0.1 and d <= r + 0.1:
            n += 1
    if n < min_pts:
        return False, cx, cy
    x, y = cx, cy
    for _ in range(3):
        ax = ay = 0.0
        for j in range(pts.shape[0]):
            d = math.hypot(pts[j, 0] - cx, pts[j, 1] - cy)
            if d >= r - 0.1 and d <= r + 0.1:
                ux, uy = x - pts[j, 0], y - pts[j, 1]
                m = max(math.hypot(ux, uy), 1e-9)
                ax += pts[j, 0] + r * ux / m
                ay += pts[j, 1] + r * uy / m
        x, y = ax / n, ay / n
    if (x - cx) ** 2 + (y - cy) ** 2 > gate * gate:
        return False, cx, cy
    return True, x, y


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _track_kernel(
    det: Points, nd: int, t: float, pts: Points, ht: Points, hx: Points, hy: Points,
    hn: npt.NDArray[np.int64], hh: npt.NDArray[np.int64], st: Points, gate: float,
    max_misses: int, min_obs: int, refit_pts: int,
) -> None:
    """One association step (module doc, 2); st rows are track state rows (TRK_*)."""
    nt = st.shape[0]
    m = 0
    pd = np.empty(nt * max(nd, 1))
    pi = np.empty(nt * max(nd, 1), dtype=np.int64)
    pj = np.empty(nt * max(nd, 1), dtype=np.int64)
    g2 = gate * gate
    for i in range(nt):
        if st[i, TRK_ALIVE] == 0.0:
            continue
        dt = t - st[i, TRK_T]
        x = st[i, TRK_X] + st[i, TRK_VX] * dt
        y = st[i, TRK_Y] + st[i, TRK_VY] * dt
        for j in range(nd):
            d2 = (det[j, DET_CX] - x) ** 2 + (det[j, DET_CY] - y) ** 2
            if d2 <= g2:
                pd[m], pi[m], pj[m] = d2, i, j
                m += 1
    order = np.argsort(pd[:m])
    used_t = np.zeros(nt, dtype=np.bool_)
    used_d = np.zeros(max(nd, 1), dtype=np.bool_)
    for q in range(m):
        i, j = pi[order[q]], pj[order[q]]
        if used_t[i] or used_d[j]:
            continue
        used_t[i] = True
        used_d[j] = True
        _add_obs(i, t, det[j, DET_CX], det[j, DET_CY], det[j, DET_R], ht, hx, hy, hn, hh, st)
    for i in range(nt):
        if st[i, TRK_ALIVE] == 0.0 or used_t[i]:
            continue
        done = False
        if hn[i] >= min_obs:
            dt = t - st[i, TRK_T]
            ok, x, y = _refit_kernel(
                st[i, TRK_X] + st[i, TRK_VX] * dt, st[i, TRK_Y] + st[i, TRK_VY] * dt,
                st[i, TRK_R], pts, refit_pts, gate,
            )
            if ok:
                _add_obs(i, t, x, y, st[i, TRK_R], ht, hx, hy, hn, hh, st)
                done = True
        if not done:
            st[i, TRK_MISSES] += 1.0
            if st[i, TRK_MISSES] > max_misses:
                st[i, TRK_ALIVE] = 0.0
    for j in range(nd):
        if used_d[j]:
            continue
        for i in range(nt):
            if st[i, TRK_ALIVE] == 0.0:
                st[i, :] = 0.0
                st[i, TRK_ALIVE] = 1.0
                hn[i] = 0
                hh[i] = 0
                _add_obs(i, t, det[j, DET_CX], det[j, DET_CY], det[j, DET_R], ht, hx, hy, hn,
                         hh, st)
                break


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _moving_kernel(st: Points, hn: npt.NDArray[np.int64], t: float, min_obs: int,
                   v_min: float, out: Points) -> int:
    k = 0
    for i in range(st.shape[0]):
        if st[i, TRK_ALIVE] == 0.0 or hn[i] < min_obs:
            continue
        vx, vy = st[i, TRK_VX], st[i, TRK_VY]
        if vx * vx + vy * vy < v_min * v_min:
            continue
        dt = t - st[i, TRK_T]
        out[k, TRK_X] = st[i, TRK_X] + vx * dt
        out[k, TRK_Y] = st[i, TRK_Y] + vy * dt
        out[k, TRK_VX], out[k, TRK_VY], out[k, TRK_R] = vx, vy, st[i, TRK_R]
        k += 1
    return k


class ObstacleTracker:
    """Disc tracks across scans (module doc, 1-2); time comes from the caller."""

    def __init__(self, params: TrackingParams | None = None) -> None:
        self.params = params or TrackingParams()
        pr = self.params
        self._out = np.zeros((pr.max_tracks, DET_COLS))
        self._moving = np.zeros((pr.max_tracks, TRK_COLS))
        self._key: tuple[int, float, float] | None = None
        self._ca: Points = np.zeros(0)
        self._sa: Points = np.zeros(0)
        self._scratch: Points = np.zeros((6, 0))
        self._idx = np.zeros(0, dtype=np.int64)
        self._ht = np.zeros((pr.max_tracks, pr.window))
        self._hx = np.zeros((pr.max_tracks, pr.window))
        self._hy = np.zeros((pr.max_tracks, pr.window))
        self._hn = np.zeros(pr.max_tracks, dtype=np.int64)
        self._hh = np.zeros(pr.max_tracks, dtype=np.int64)
        self._st = np.zeros((pr.max_tracks, TRK_STATE_COLS))
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        self._st[:] = 0.0
        self._hn[:] = 0
        self._hh[:] = 0
        self.t = 0.0

    def detect(self, scan: ScanData, pose: Pose2D) -> Points:
        """Disc candidates (K, DET_COLS): centre x, y, radius, fit RMS, returns (module
        doc, 1)."""
        pr = self.params
        pose = scan.sensor_pose(pose)
        r = np.asarray(scan.ranges, dtype=np.float64)
        key = (r.size, float(scan.angle_min), float(scan.angle_increment))
        if key != self._key:
            self._key = key
            ang = scan.angle_min + scan.angle_increment * np.arange(r.size)
            self._ca, self._sa = np.cos(ang), np.sin(ang)
            self._scratch = np.zeros((6, r.size))
            self._idx = np.zeros(r.size, dtype=np.int64)
        if r.size == 0:
            return self._out[:0]
        hi = min(float(scan.range_max) - 1e-9, pr.track_range_m)
        full = abs(scan.angle_increment * r.size - 2.0 * math.pi) < 1e-6
        k = _detect_kernel(
            r, self._ca, self._sa, pose.yaw, float(scan.angle_min) + pose.yaw, pose.x, pose.y,
            float(scan.range_min), hi,
            pr.split_m, full, pr.min_points, pr.min_radius_m, pr.max_radius_m, pr.fit_rms_m,
            float(scan.angle_increment), pr.width_ratio_min, pr.width_ratio_max, self._out,
            self._scratch, self._idx,
        )
        return self._out[:k]

    def update(
        self, scan: ScanData, pose: Pose2D, t: float, points: Points | None = None
    ) -> None:
        """Detect discs in scan at pose and time t; associate, refit, drop old tracks.

        ``points``: the scan's returns in the world frame, for the guided refit of
        established tracks that no candidate matched (module doc, 2)."""
        pr = self.params
        det = self.detect(scan, pose)
        self.t = t
        pts = points if points is not None and points.shape[0] else np.zeros((0, 2))
        _track_kernel(
            det, det.shape[0], t, np.ascontiguousarray(pts, dtype=np.float64), self._ht,
            self._hx, self._hy, self._hn, self._hh, self._st, pr.gate_m, pr.max_misses,
            pr.min_observations, pr.refit_points,
        )

    @property
    def tracks(self) -> Points:
        """Every live track (K, TRK_COLS) at its last observation: x, y, vx, vy, radius."""
        alive = self._st[:, TRK_ALIVE] != 0.0
        return np.asarray(self._st[alive, :TRK_COLS], dtype=np.float64)

    def moving(self) -> Points:
        """Moving tracks (K, TRK_COLS) at the last update's time: x, y, vx, vy, radius."""
        pr = self.params
        k = _moving_kernel(self._st, self._hn, self.t, pr.min_observations,
                           pr.moving_speed_mps, self._moving)
        return self._moving[:k]


# --- speed choice ---------------------------------------------------------------------------
# The speed choice's inputs travel to its kernel in two float64 vectors. ``rover``, per
# call: the rover's pose (m, rad), the field's command (forward speed m/s, heading error
# rad, yaw rate rad/s) and the measured forward speed (m/s).
ROV_X, ROV_Y, ROV_YAW, ROV_V, ROV_ERR, ROV_WZ, ROV_V0 = 0, 1, 2, 3, 4, 5, 6
ROV_LEN = 7
# ``cfg``: the rover's limits (m/s, rad/s), its radius and the static contact distance
# (radius plus ``contact_margin_m``, m), then the TrackingParams of the speed choice and
# two flags, 1.0 on: static_check ``all``, leave_lane.
(CFG_MAX_SPEED, CFG_MAX_YAW, CFG_ROBOT_R, CFG_CONTACT, CFG_HORIZON, CFG_STEP, CFG_MARGIN,
 CFG_STOP_HORIZON, CFG_ACCEL, CFG_STATIC_ALL, CFG_LEAVE_LANE) = range(11)
CFG_LEN = 11


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _rollout(
    rover: Points, cfg: Points, err: float, v: float, turn: float, check_static: bool,
    steps: int, extra: int, tracks: Points, limit: Points, near: Points, route: Points,
    arc: Points,
) -> tuple[float, float]:
    """(time of the first violation or inf, minimum clearance) of one candidate: along
    the route polyline (arc: its cumulative lengths) when it has two or more vertices,
    else turning toward the heading error err at the turn rate. near: the scan points
    within reach, checked when check_static."""
    robot_r, contact = cfg[CFG_ROBOT_R], cfg[CFG_CONTACT]
    step, accel = cfg[CFG_STEP], cfg[CFG_ACCEL]
    nt = tracks.shape[0]
    x, y, h = rover[ROV_X], rover[ROV_Y], rover[ROV_YAW]
    turned = 0.0
    worst = math.inf
    first = math.inf
    aerr = abs(err)
    nr = route.shape[0]
    seg = 0
    sp = rover[ROV_V0]
    dv = accel * step
    d = 0.0
    for s in range(1, steps + 1):
        t = s * step
        sp += min(max(v - sp, -dv), dv)
        if nr >= 2:
            d = max(d + sp * step, 0.0)
            while seg < nr - 2 and arc[seg + 1] < d:
                seg += 1
            ln = arc[seg + 1] - arc[seg]
            u = min(max((d - arc[seg]) / ln, 0.0), 1.0) if ln > 1e-12 else 1.0
            x = route[seg, 0] + u * (route[seg + 1, 0] - route[seg, 0])
            y = route[seg, 1] + u * (route[seg + 1, 1] - route[seg, 1])
        else:
            dturn = min(turn * step, aerr - turned)
            if dturn > 0.0:
                turned += dturn
                h += dturn if err > 0.0 else -dturn
            x += sp * step * math.cos(h)
            y += sp * step * math.sin(h)
        for k in range(nt):
            ox = tracks[k, TRK_X] + tracks[k, TRK_VX] * t
            oy = tracks[k, TRK_Y] + tracks[k, TRK_VY] * t
            gap = math.hypot(x - ox, y - oy) - robot_r - tracks[k, TRK_R]
            if gap < worst:
                worst = gap
            if gap < limit[k]:
                first = min(first, t)
        if check_static:
            for j in range(near.shape[0]):
                if (x - near[j, 0]) ** 2 + (y - near[j, 1]) ** 2 < contact * contact:
                    first = min(first, t)
                    break
        if first <= t:
            return first, worst
    t_end = steps * step
    for s in range(1, extra + 1):
        t = t_end + s * step
        for k in range(nt):
            ox = tracks[k, TRK_X] + tracks[k, TRK_VX] * t
            oy = tracks[k, TRK_Y] + tracks[k, TRK_VY] * t
            gap = math.hypot(x - ox, y - oy) - robot_r - tracks[k, TRK_R]
            if gap < limit[k]:
                return t, worst
    return math.inf, worst


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _speed_kernel(
    rover: Points, cfg: Points, prev: int, scales: Points, backoff: Points, evade: Points,
    tracks: Points, obstacles: Points, route: Points, near: Points, arc: Points,
) -> tuple[float, float, float, bool, int]:
    """Returns (speed, heading offset, min clearance, safe, candidate) (module doc, 3).

    rover, cfg: the ROV_* and CFG_* vectors; prev: the candidate sent last, or -1;
    scales, backoff, evade: candidates a, b and e; near (obstacles' length, 2) and arc
    (route's length): scratch."""
    px, py, yaw = rover[ROV_X], rover[ROV_Y], rover[ROV_YAW]
    v, err, wz = rover[ROV_V], rover[ROV_ERR], rover[ROV_WZ]
    max_speed, max_yaw = cfg[CFG_MAX_SPEED], cfg[CFG_MAX_YAW]
    robot_r, contact, margin = cfg[CFG_ROBOT_R], cfg[CFG_CONTACT], cfg[CFG_MARGIN]
    horizon, step, stop_horizon = cfg[CFG_HORIZON], cfg[CFG_STEP], cfg[CFG_STOP_HORIZON]
    static_all = cfg[CFG_STATIC_ALL] != 0.0
    steps = max(1, min(int(math.ceil(horizon / step - 1e-9)), 1000))
    extra = max(0, min(int(math.ceil(stop_horizon / step - 1e-9)), 1000))
    if route.shape[0] >= 1:
        arc[0] = 0.0
    for j in range(1, route.shape[0]):
        arc[j] = arc[j - 1] + math.hypot(route[j, 0] - route[j - 1, 0],
                                         route[j, 1] - route[j - 1, 1])
    nt = tracks.shape[0]
    limit = np.empty(nt)
    for k in range(nt):
        gap0 = (math.hypot(px - tracks[k, TRK_X], py - tracks[k, TRK_Y]) - robot_r
                - tracks[k, TRK_R])
        limit[k] = min(margin, gap0 - 1e-3)
    reach = max_speed * horizon + contact
    nn = 0
    for j in range(obstacles.shape[0]):
        if (obstacles[j, 0] - px) ** 2 + (obstacles[j, 1] - py) ** 2 <= reach * reach:
            near[nn, 0], near[nn, 1] = obstacles[j, 0], obstacles[j, 1]
            nn += 1
    best_v, best_o, best_t, best_c, best_i = v, 0.0, -1.0, -math.inf, 0
    # away from the nearest moving disc's line of motion, forward or backing
    kn, dn = 0, math.inf
    for k in range(nt):
        d = math.hypot(px - tracks[k, TRK_X], py - tracks[k, TRK_Y])
        if d < dn:
            kn, dn = k, d
    wx, wy = tracks[kn, TRK_VX], tracks[kn, TRK_VY]
    wn = max(math.hypot(wx, wy), 1e-9)
    wx, wy = wx / wn, wy / wn
    nx, ny = px - tracks[kn, TRK_X], py - tracks[kn, TRK_Y]
    along = nx * wx + ny * wy
    nx, ny = nx - along * wx, ny - along * wy
    if math.hypot(nx, ny) < 1e-3:
        nx, ny = -wy, wx
    away = math.atan2(ny, nx)
    n_threat = 2 if cfg[CFG_LEAVE_LANE] != 0.0 else 0
    n_c = scales.shape[0] + backoff.shape[0] + n_threat + 1 + 2 * evade.shape[0]
    nowhere = route[:0]
    order = np.arange(n_c)
    ns = scales.shape[0]
    if ns <= prev < n_c:  # keep a manoeuvre while it stays safe: no flip-flopping
        for q in range(prev, ns, -1):
            order[q] = order[q - 1]
        order[ns] = prev
    for c in order:
        off = 0.0
        e, turn, static = err, wz, static_all
        follow = True
        if c < scales.shape[0]:
            s = v * scales[c]
        elif c < scales.shape[0] + backoff.shape[0]:
            s = -backoff[c - scales.shape[0]] * max_speed
            static = True
        elif c < scales.shape[0] + backoff.shape[0] + n_threat:
            q = c - scales.shape[0] - backoff.shape[0]
            turn, static, follow = max_yaw, True, False
            if q == 0:
                s = max_speed
                e = math.atan2(math.sin(away - yaw), math.cos(away - yaw))
            else:
                s = -max_speed
                e = math.atan2(math.sin(away + math.pi - yaw), math.cos(away + math.pi - yaw))
            off = math.atan2(math.sin(e - err), math.cos(e - err))
        else:
            q = c - scales.shape[0] - backoff.shape[0] - n_threat
            s, turn, static = max_speed, max_yaw, True
            if q > 0:
                off = evade[(q - 1) // 2] * (1.0 if q % 2 == 1 else -1.0)
                e = math.atan2(math.sin(err + off), math.cos(err + off))
                follow = False
        on_route = follow and s >= 0.0 and route.shape[0] >= 2
        first, worst = _rollout(rover, cfg, e, s, turn, static, steps, extra, tracks, limit,
                                near[:nn], route if on_route else nowhere, arc)
        if first == math.inf:
            return s, off, worst, True, c
        if first > best_t or (first == best_t and worst > best_c):
            best_v, best_o, best_t, best_c, best_i = s, off, first, worst, c
    return best_v, best_o, best_c, False, best_i


_SCALES = np.array([1.0, 0.75, 0.5, 0.25, 0.0])


@dataclass(frozen=True)
class SpeedChoice:
    """What :func:`choose_speed` picked: speed, heading offset from the field's, the
    predicted minimum clearance to the moving discs over the horizon, and whether
    the choice is predicted free of collisions (else the latest-colliding one)."""

    speed_mps: float
    offset_rad: float
    clearance_m: float
    safe: bool = True


class SpeedChooser:
    """:func:`choose_speed` with its parameter arrays and scratch space kept."""

    def __init__(self, params: TrackingParams) -> None:
        self.params = params
        self._backoff = np.asarray(params.backoff_fractions, dtype=np.float64)
        self._evade = np.asarray(params.evade_offsets_rad, dtype=np.float64)
        self._near = np.zeros((0, 2))
        self._prev = -1
        self._none = np.zeros((0, 2))
        self._arc = np.zeros(8)
        self._rover = np.zeros(ROV_LEN)
        self._cfg = np.zeros(CFG_LEN)
        cfg = self._cfg
        cfg[CFG_HORIZON], cfg[CFG_STEP] = params.horizon_s, params.horizon_step_s
        cfg[CFG_MARGIN], cfg[CFG_STOP_HORIZON] = params.margin_m, params.stop_horizon_s
        cfg[CFG_ACCEL] = params.accel_mps2
        cfg[CFG_STATIC_ALL] = 1.0 if params.static_check == "all" else 0.0
        cfg[CFG_LEAVE_LANE] = 1.0 if params.leave_lane else 0.0

    def reset(self) -> None:
        """Forget the previous manoeuvre."""
        self._prev = -1

    def __call__(
        self, pose: Pose2D, v: float, err: float, wz: float, max_speed: float,
        max_yaw_rate: float, tracks: Points, obstacles: Points, robot_radius: float,
        route: Points | None = None, v0: float = 0.0,
    ) -> SpeedChoice:
        """route: the polyline the field will lead along, from the robot; v0: the
        rover's present forward speed (module doc)."""
        pr = self.params
        if tracks.shape[0] == 0:
            self._prev = -1
            return SpeedChoice(v, 0.0, math.inf)
        if route is None or route.shape[0] < 2 or pr.rollout != "route":
            route = self._none
        if self._arc.shape[0] < route.shape[0]:
            self._arc = np.zeros(route.shape[0])
        if self._near.shape[0] < obstacles.shape[0]:
            self._near = np.zeros((obstacles.shape[0], 2))
        obs = obstacles if obstacles.shape[0] else self._none
        rv, cfg = self._rover, self._cfg
        rv[ROV_X], rv[ROV_Y], rv[ROV_YAW] = pose.x, pose.y, pose.yaw
        rv[ROV_V], rv[ROV_ERR], rv[ROV_WZ], rv[ROV_V0] = v, err, wz, v0
        cfg[CFG_MAX_SPEED], cfg[CFG_MAX_YAW] = max_speed, max_yaw_rate
        cfg[CFG_ROBOT_R], cfg[CFG_CONTACT] = robot_radius, robot_radius + pr.contact_margin_m
        speed, off, clear, safe, self._prev = _speed_kernel(
            rv, cfg, self._prev if pr.keep_manoeuvre else -1, _SCALES, self._backoff,
            self._evade, tracks, obs, route, self._near, self._arc[: route.shape[0]],
        )
        return SpeedChoice(float(speed), float(off), float(clear), bool(safe))


def choose_speed(
    pose: Pose2D, v: float, err: float, wz: float, max_speed: float, max_yaw_rate: float,
    tracks: Points, obstacles: Points, robot_radius: float, params: TrackingParams,
    route: Points | None = None,
) -> SpeedChoice:
    """The command for a rover asked to drive at v with heading error err and yaw rate
    wz among the moving tracks and the scan points obstacles (module doc, 3)."""
    return SpeedChooser(params)(
        pose, v, err, wz, max_speed, max_yaw_rate, tracks, obstacles, robot_radius, route
    )
