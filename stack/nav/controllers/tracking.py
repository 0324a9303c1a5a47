"""Moving-obstacle tracking from the LiDAR scan (pure).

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
3. What the tracks are for: :meth:`ObstacleTracker.moving` gives the tracks that move
   or have moved (a disc that stops to turn round is still a disc: once a track's speed
   reached ``moving_speed_mps`` it stays in the list while it lives), predicted to the
   last update's time; :func:`outside_tracks` takes their returns out of a scan. IAPF
   avoids these discs with velocity obstacles
   (:mod:`stack.nav.controllers.velocity_obstacle`) and leaves only the rest of the scan
   to its field.

Every loop is bounded by the beam count, the number of tracks (``max_tracks``) or
the number of points.
"""

from __future__ import annotations

import math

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
# of fits, the calls since the last match, the time of the last observation, a live
# flag and a has-moved flag (1.0, else 0.0). numba reads these module-level ints as
# compile-time constants.
TRK_FITS, TRK_MISSES, TRK_T, TRK_ALIVE, TRK_MOVED = 5, 6, 7, 8, 9
TRK_STATE_COLS = 10


class TrackingParams(Params):
    """Detection and association settings (module doc); metres, seconds."""

    track_range_m: float = Field(default=7.0, gt=0.0)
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
    refit_points: int = Field(default=3, ge=1, le=360)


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
    max_misses: int, min_obs: int, refit_pts: int, v_min: float,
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
    for i in range(nt):
        if st[i, TRK_ALIVE] != 0.0 and hn[i] >= min_obs and (
            st[i, TRK_VX] ** 2 + st[i, TRK_VY] ** 2 >= v_min * v_min
        ):
            st[i, TRK_MOVED] = 1.0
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
        if st[i, TRK_MOVED] == 0.0 and vx * vx + vy * vy < v_min * v_min:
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
            pr.min_observations, pr.refit_points, pr.moving_speed_mps,
        )

    @property
    def tracks(self) -> Points:
        """Every live track (K, TRK_COLS) at its last observation: x, y, vx, vy, radius."""
        alive = self._st[:, TRK_ALIVE] != 0.0
        return np.asarray(self._st[alive, :TRK_COLS], dtype=np.float64)

    def moving(self) -> Points:
        """Tracks that move or have moved (K, TRK_COLS), at the last update's time: x, y,
        vx, vy, radius (module doc, 3)."""
        pr = self.params
        k = _moving_kernel(self._st, self._hn, self.t, pr.min_observations,
                           pr.moving_speed_mps, self._moving)
        return self._moving[:k]


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _outside_kernel(points: Points, tracks: Points, pad: float, out: Points) -> int:
    k = 0
    for i in range(points.shape[0]):
        x, y = points[i, 0], points[i, 1]
        inside = False
        for j in range(tracks.shape[0]):
            r = tracks[j, TRK_R] + pad
            if (x - tracks[j, TRK_X]) ** 2 + (y - tracks[j, TRK_Y]) ** 2 <= r * r:
                inside = True
                break
        if not inside:
            out[k, 0], out[k, 1] = x, y
            k += 1
    return k


def outside_tracks(points: Points, tracks: Points, pad_m: float) -> Points:
    """The points (N, 2), in their order, farther than a track's radius plus pad_m from
    every track's centre (rows as :meth:`ObstacleTracker.moving` gives them): the scan
    without the returns of the tracked discs."""
    if tracks.shape[0] == 0 or points.shape[0] == 0:
        return points
    pts = np.ascontiguousarray(points, dtype=np.float64)
    out = np.empty_like(pts)
    k = _outside_kernel(pts, np.ascontiguousarray(tracks, dtype=np.float64), pad_m, out)
    return out[:k]
