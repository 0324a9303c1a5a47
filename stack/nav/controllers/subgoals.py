"""Sub-goal manager for path-following local planners (SPEC_NOTES, IAPF).

The global path's nodes are the sub-goals P_stp of the improved repulsive
potential U_rep'. The manager advances from node i to node i+1 when

- the robot is within ``switch_radius_m`` of node i (default 2L = 0.2 m), or
- node i is not the last and a scan point lies within ``blocked_radius_m`` of it
  (an obstacle added after planning sits on it), or
- node i+1 is visible (no scan point within ``clearance_m`` of the straight
  segment robot -> node i+1) and closer along the path: the robot is nearer to
  node i+1 than to node i, or its projection on segment i -> i+1 lies past node i.

When the robot has not moved ``stall_distance_m`` within ``stall_time_s`` it
inserts a temporary escape sub-goal taken from the global path: among points
sampled along the path within ``escape_lookahead_m`` of the robot's projection on
it, each also offset sideways by multiples of ``escape_offset_m``, the visible,
unblocked one farthest along the path (ties: smallest offset). The escape
sub-goal is held until reached or for ``escape_hold_s``, at most ``max_escapes``
times per path. Every loop is bounded by the number of nodes or candidates; time
comes from the caller.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.errors import NoValidCommand
from stack.nav.interfaces import Params

Points = npt.NDArray[np.float64]


class SubgoalParams(Params):
    """Switching, visibility and escape settings; lengths in metres, times in seconds."""

    switch_radius_m: float = Field(default=0.2, gt=0.0)
    skip_visible: bool = True
    clearance_m: float = Field(default=0.3, ge=0.0)
    blocked_radius_m: float = Field(default=0.35, ge=0.0)
    escape: bool = True
    stall_distance_m: float = Field(default=0.3, gt=0.0)
    stall_time_s: float = Field(default=4.0, gt=0.0)
    escape_lookahead_m: float = Field(default=4.0, gt=0.0)
    escape_offset_m: float = Field(default=1.0, gt=0.0)
    escape_lateral_steps: int = Field(default=2, ge=0, le=5)
    escape_spacing_m: float = Field(default=0.25, gt=0.0)
    escape_hold_s: float = Field(default=6.0, gt=0.0)
    max_escapes: int = Field(default=20, ge=0)


def segment_clear(a: Points, b: Points, obstacles: Points, clearance: float) -> bool:
    """True when no obstacle point lies within clearance of the segment a-b."""
    if obstacles.shape[0] == 0:
        return True
    abx, aby = float(b[0] - a[0]), float(b[1] - a[1])
    px = obstacles[:, 0] - a[0]
    py = obstacles[:, 1] - a[1]
    denom = abx * abx + aby * aby
    t = np.clip((px * abx + py * aby) / denom, 0.0, 1.0) if denom > 0.0 else 0.0
    cx = px - t * abx
    cy = py - t * aby
    return bool((cx * cx + cy * cy).min() > clearance * clearance)


def segments_clear(
    a: Points, bs: Points, obstacles: Points, clearance: float
) -> npt.NDArray[np.bool_]:
    """segment_clear for one start a and many ends bs (K, 2) at once."""
    if obstacles.shape[0] == 0:
        return np.ones(len(bs), dtype=bool)
    ab = bs - a
    ap = obstacles - a
    denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    t = np.clip((ab @ ap.T) / denom[:, None], 0.0, 1.0)
    cx = ap[None, :, 0] - t * ab[:, None, 0]
    cy = ap[None, :, 1] - t * ab[:, None, 1]
    return np.asarray((cx * cx + cy * cy).min(axis=1) > clearance * clearance)


def _near(p: Points, obstacles: Points, radius: float) -> bool:
    if obstacles.shape[0] == 0:
        return False
    dx = obstacles[:, 0] - p[0]
    dy = obstacles[:, 1] - p[1]
    return bool((dx * dx + dy * dy).min() <= radius * radius)


class SubgoalManager:
    """Tracks the current sub-goal of a path; ``update`` returns the point to steer to."""

    def __init__(self, params: SubgoalParams | None = None) -> None:
        self.params = params or SubgoalParams()
        self._path: Points = np.zeros((0, 2))
        self._arc: Points = np.zeros(0)
        self.reset()

    def reset(self) -> None:
        """Back to the first node; forget escapes and stall history."""
        self.index = 0
        self.escape_point: Points | None = None
        self._escape_until = -math.inf
        self.escapes = 0
        self._anchor: tuple[float, float, float] | None = None

    def set_path(self, path_m: npt.ArrayLike) -> None:
        """Nodes (N, 2) in world metres, start first; resets the manager."""
        path = np.asarray(path_m, dtype=np.float64).reshape(-1, 2)
        if len(path) == 0:
            raise NoValidCommand("empty path: a local planner needs at least the goal")
        self._path = path
        seg = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.zeros(0)
        self._arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.reset()

    @property
    def path(self) -> Points:
        return self._path

    @property
    def goal(self) -> Points:
        """The final goal (last node)."""
        if len(self._path) == 0:
            raise NoValidCommand("no path set: call set_path first")
        return np.asarray(self._path[-1], dtype=np.float64)

    @property
    def target(self) -> Points:
        """The escape sub-goal if one is active, else the current node."""
        return self.escape_point if self.escape_point is not None else self._path[self.index]

    def update(self, p: Points, t: float, obstacles: Points) -> Points:
        """Advance, handle stalls, and return the current target for robot position p."""
        if len(self._path) == 0:
            raise NoValidCommand("no path set: call set_path first")
        sp = self.params
        if self.escape_point is not None and (
            math.hypot(*(self.escape_point - p)) <= sp.switch_radius_m or t >= self._escape_until
        ):
            self.escape_point = None
        self._advance(p, obstacles)
        self._watch_stall(p, t, obstacles)
        return self.target

    def _advance(self, p: Points, obstacles: Points) -> None:
        sp = self.params
        last = len(self._path) - 1
        for _ in range(last + 1):
            if self.index >= last:
                return
            cur = self._path[self.index]
            nxt = self._path[self.index + 1]
            d_cur = math.hypot(cur[0] - p[0], cur[1] - p[1])
            if d_cur <= sp.switch_radius_m or _near(cur, obstacles, sp.blocked_radius_m):
                self.index += 1
                continue
            if not sp.skip_visible:
                return
            d_nxt = math.hypot(nxt[0] - p[0], nxt[1] - p[1])
            passed = (p[0] - cur[0]) * (nxt[0] - cur[0]) + (p[1] - cur[1]) * (nxt[1] - cur[1]) > 0
            if (d_nxt < d_cur or passed) and segment_clear(p, nxt, obstacles, sp.clearance_m):
                self.index += 1
                continue
            return

    def _watch_stall(self, p: Points, t: float, obstacles: Points) -> None:
        sp = self.params
        x, y = float(p[0]), float(p[1])
        if self._anchor is None or math.hypot(x - self._anchor[0], y - self._anchor[1]) >= (
            sp.stall_distance_m
        ):
            self._anchor = (x, y, t)
            return
        if t - self._anchor[2] < sp.stall_time_s or self.escape_point is not None:
            return
        self._anchor = (x, y, t)
        if sp.escape and self.escapes < sp.max_escapes:
            point = self.escape_candidate(p, obstacles)
            if point is not None:
                self.escape_point = point
                self._escape_until = t + sp.escape_hold_s
                self.escapes += 1

    def arc_position(self, p: Points) -> float:
        """Arc length along the path of the point of the path nearest to p."""
        if len(self._path) < 2:
            return 0.0
        a, b = self._path[:-1], self._path[1:]
        ab = b - a
        denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / denom, 0.0, 1.0)
        gap = p - (a + t[:, None] * ab)
        j = int(np.argmin(np.einsum("ij,ij->i", gap, gap)))
        return float(self._arc[j] + t[j] * math.sqrt(denom[j]))

    def escape_candidate(self, p: Points, obstacles: Points) -> Points | None:
        """The escape sub-goal for a robot stalled at p, or None when nothing is visible."""
        sp = self.params
        s_cur = self.arc_position(p)
        total = float(self._arc[-1])
        lo, hi = max(0.0, s_cur - sp.escape_lookahead_m), min(total, s_cur + sp.escape_lookahead_m)
        count = min(int((hi - lo) / sp.escape_spacing_m) + 1, 400)
        s = np.linspace(lo, hi, max(count, 1))
        if len(self._path) == 1:
            base = np.repeat(self._path[:1], len(s), axis=0)
            tangent = np.repeat(np.array([[1.0, 0.0]]), len(s), axis=0)
        else:
            base = np.stack(
                [
                    np.interp(s, self._arc, self._path[:, 0]),
                    np.interp(s, self._arc, self._path[:, 1]),
                ],
                axis=1,
            )
            seg = np.clip(np.searchsorted(self._arc, s, side="right") - 1, 0, len(self._path) - 2)
            tangent = self._path[seg + 1] - self._path[seg]
            tangent /= np.maximum(np.hypot(*tangent.T), 1e-12)[:, None]
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)
        ks = [0.0]
        for k in range(1, sp.escape_lateral_steps + 1):
            ks += [float(k), float(-k)]
        offsets = np.asarray(ks) * sp.escape_offset_m
        cand = (base[None, :, :] + offsets[:, None, None] * normal[None, :, :]).reshape(-1, 2)
        arc = np.tile(s, len(offsets))
        lateral = np.repeat(np.abs(offsets), len(s))
        far = np.hypot(*(cand - p).T) >= 2.0 * sp.stall_distance_m
        if obstacles.shape[0]:
            d2 = ((cand[:, None, :] - obstacles[None, :, :]) ** 2).sum(axis=2).min(axis=1)
            free = d2 > sp.blocked_radius_m**2
        else:
            free = np.ones(len(cand), dtype=bool)
        ok = far & free
        if not ok.any():
            return None
        idx = np.flatnonzero(ok)
        idx = idx[segments_clear(p, cand[idx], obstacles, sp.clearance_m)]
        if len(idx) == 0:
            return None
        order = np.lexsort((lateral[idx], -arc[idx]))
        return np.asarray(cand[idx[order[0]]], dtype=np.float64)
