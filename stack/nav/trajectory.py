"""Measures of a driven path (pure): its length and its loops.

A *loop* is a self-crossing of the driven polyline that encloses more than
``min_loop_m`` of path: the robot came back across its own track, as when it circles
a moving obstacle instead of slowing or passing behind it. Two segments ``i < j`` of
the polyline cross when each one's end points lie strictly on opposite sides of the
other (the orientation test of computational geometry); the path between the crossing
points is at least the arc length from the end of segment ``i`` to the start of
segment ``j``, and the crossing counts as a loop when that exceeds ``min_loop_m``.
Neighbouring segments share a point and never count, nor does a robot that stops and
turns on the spot (no path between).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

LOOP_MIN_M = 1.5
"""Path enclosed by a self-crossing before it is a loop (m)."""


def path_length_m(xy: npt.ArrayLike) -> float:
    """Length of the polyline through the (N, 2) points."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


def _orient(ax: npt.NDArray[np.float64], ay: npt.NDArray[np.float64],
            bx: npt.NDArray[np.float64], by: npt.NDArray[np.float64],
            cx: npt.NDArray[np.float64], cy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def crossings(xy: npt.ArrayLike, min_loop_m: float = LOOP_MIN_M) -> list[tuple[int, int]]:
    """Pairs ``(i, j)`` of crossing segments (segment k joins points k and k + 1) with
    more than ``min_loop_m`` of path between them, in order of ``i``."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    # drop repeated points (a stopped robot): they make zero-length segments
    keep = np.ones(len(p), dtype=bool)
    if len(p) > 1:
        keep[1:] = np.any(np.diff(p, axis=0) != 0.0, axis=1)
    p = p[keep]
    n = len(p) - 1
    if n < 3:
        return []
    seg = np.hypot(*np.diff(p, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])  # path length at each point
    x0, y0, x1, y1 = p[:-1, 0], p[:-1, 1], p[1:, 0], p[1:, 1]
    lo_x, hi_x = np.minimum(x0, x1), np.maximum(x0, x1)
    lo_y, hi_y = np.minimum(y0, y1), np.maximum(y0, y1)
    out: list[tuple[int, int]] = []
    for i in range(n - 2):
        j = np.arange(i + 2, n)
        # the path between them must be long enough, and their boxes must overlap
        j = j[cum[j] - cum[i + 1] > min_loop_m]
        if len(j) == 0:
            continue
        j = j[(lo_x[j] <= hi_x[i]) & (hi_x[j] >= lo_x[i])
              & (lo_y[j] <= hi_y[i]) & (hi_y[j] >= lo_y[i])]
        if len(j) == 0:
            continue
        d1 = _orient(x0[i], y0[i], x1[i], y1[i], x0[j], y0[j])
        d2 = _orient(x0[i], y0[i], x1[i], y1[i], x1[j], y1[j])
        d3 = _orient(x0[j], y0[j], x1[j], y1[j], x0[i], y0[i])
        d4 = _orient(x0[j], y0[j], x1[j], y1[j], x1[i], y1[i])
        hit = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
        out.extend((i, int(k)) for k in j[hit])
    # the original indices of the kept points' segments
    index = np.flatnonzero(keep)
    return [(int(index[i]), int(index[j])) for i, j in out]


def count_loops(xy: npt.ArrayLike, min_loop_m: float = LOOP_MIN_M) -> int:
    """Loops of the driven path: its self-crossings around more than ``min_loop_m`` of
    path (module doc). A robot circling a disc once crosses its track once; circles that
    overlap each other cross more often, and each crossing counts."""
    return len(crossings(xy, min_loop_m))
