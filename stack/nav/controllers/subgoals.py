"""Sub-goal manager for path-following local planners (docs/method.md#sub-goals).

The global path's nodes are the sub-goals P_stp of the improved repulsive
potential U_rep'. The manager advances from node i to node i+1 when

- the robot is within ``switch_radius_m`` of node i (default 2L = 0.2 m), or
- node i is not the last and the scan shows it blocked (an obstacle added after
  planning covers it): a scan point lies within ``blocked_radius_m`` of it, or,
  with the node within ``node_block_check_m``, the line of sight to it ends on a
  surface less than ``node_block_depth_m`` before it (a blocked cell's faces are
  0.5-0.71 cell from its centre), seen by at least two beams; and node i+1 is
  visible from the robot ignoring the scan points within ``node_block_ignore_m``
  of node i (the blocker's own): a moving disc on a node must not send the robot
  straight at the next node through a static corner, or
- node i+1 is visible (no scan point within ``clearance_m`` of the straight
  segment robot -> node i+1) and closer along the path: the robot is nearer to
  node i+1 than to node i, or its projection on segment i -> i+1 lies past node i.

:meth:`SubgoalManager.lookahead` gives the look-ahead point IAPF builds its field
around: on the segment from where the current sub-goal was adopted (``segment_start``)
to the sub-goal, ``lookahead_m`` beyond the robot's projection, never past the
sub-goal, so d(P, P_stp) stays bounded however long the leg is.

Escapes. When the robot has not moved ``stall_distance_m`` within ``stall_time_s``
it inserts a temporary escape sub-goal (at most ``max_escapes`` per path).
``escape_source`` picks where it comes from:

- ``path``: from the global path (docs/method.md#escapes): among points sampled along the path
  within ``escape_lookahead_m`` of the robot's projection on it, each also offset
  sideways by multiples of ``escape_offset_m``, the visible, unblocked one farthest
  along the path (ties: smallest offset); held until reached or ``escape_hold_s``.
- ``scan``: with no useful global path (Table 2 gives only [start, goal]) the
  paper leaves the escape undefined. This project's reading is tangent-bug-like
  boundary following from the LiDAR alone: remember d_stuck, the distance to the
  sub-goal at the stall; pick the side whose free direction (first segment of
  ``follow_lookahead_m`` clear of the scan, sweeping from the sub-goal's bearing) is
  the nearer; then every call the escape sub-goal is ``follow_lookahead_m`` ahead
  along the tangent of the nearest scan point, bent toward or away from it to hold
  ``follow_distance_m``, and rotated away from the obstacle in 15 degree steps (at
  most 12) until its segment is clear. Following ends (leave condition) when the
  robot is ``leave_margin_m`` closer to the sub-goal than d_stuck and the straight
  segment toward it is clear for ``leave_clear_m``; or when no scan point lies within
  ``follow_lost_m``; or after ``follow_max_s``.
- ``auto`` (default): ``path`` for a path with interior nodes, else ``scan``; a
  ``path`` escape that finds no candidate falls back to ``scan``.

Trap escapes (docs/method.md#trap-escapes; ``trap``, ``memory``): every scan also goes
into a bounded :class:`~stack.nav.controllers.scan_memory.ScanMemory`. Every
``trap.replan_period_s``, unless the straight way to the node is clear of it, the
shortest route on the memory (unseen cells free, :func:`~stack.nav.controllers.escape.
plan_escape`) is searched; when it is a long detour (more than ``trap.detour_ratio``
times the straight distance and ``trap.detour_min_m`` longer) the rover is in a trap it
has seen closed, and the route's farthest visible point becomes the escape sub-goal,
refreshed at every search, before any stall. It ends when the route is nearly straight
(``trap.leave_ratio``) and the straight segment is clear for ``trap.leave_clear_m``.
``trap.trigger`` ``auto`` watches only on a path without interior nodes (with a global
path the plan leads round the map's traps, and moving discs in the memory would turn
the detour test into loops round them). After a stall, the memory's route is tried
before boundary following.

While the controller waits for a moving obstacle (``update(..., hold=True)``) the
stall clock stands still, for at most ``max_hold_s`` per stall anchor, so a short
deliberate wait inserts no escape while a robot held longer (a disc shuttling in
front of a dead end) still gets one.

Every loop is bounded by the number of nodes, candidates or rotation steps; time
comes from the caller.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.errors import NoValidCommand
from stack.nav.controllers.escape import EscapeParams, EscapePlan, plan_escape
from stack.nav.controllers.scan_memory import MemoryParams, ScanMemory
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
    escape_source: Literal["auto", "path", "scan"] = "auto"
    node_block_check_m: float = Field(default=2.5, ge=0.0)
    node_block_depth_m: float = Field(default=0.8, ge=0.0)
    node_block_lateral_m: float = Field(default=0.1, gt=0.0)
    node_block_ignore_m: float = Field(default=0.75, ge=0.0)
    follow_distance_m: float = Field(default=0.8, gt=0.0)
    follow_lookahead_m: float = Field(default=1.0, gt=0.0)
    follow_lost_m: float = Field(default=2.5, gt=0.0)
    follow_max_s: float = Field(default=150.0, gt=0.0)
    leave_margin_m: float = Field(default=0.3, ge=0.0)
    leave_clear_m: float = Field(default=3.0, gt=0.0)
    max_hold_s: float = Field(default=15.0, ge=0.0)
    memory: MemoryParams = Field(default_factory=MemoryParams)
    trap: EscapeParams = Field(default_factory=EscapeParams)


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


def line_of_sight_blocked(
    p: Points, node: Points, obstacles: Points, depth: float, lateral: float
) -> bool:
    """True when at least two scan points lie within ``lateral`` of the sight line
    p -> node and less than ``depth`` before the node: a surface hides the node
    just in front of it, as the faces of a blocked cell around its centre do."""
    if obstacles.shape[0] == 0:
        return False
    ux, uy = float(node[0] - p[0]), float(node[1] - p[1])
    dist = math.hypot(ux, uy)
    if dist <= 1e-9:
        return False
    ux, uy = ux / dist, uy / dist
    rx = obstacles[:, 0] - p[0]
    ry = obstacles[:, 1] - p[1]
    along = rx * ux + ry * uy
    across = np.abs(ry * ux - rx * uy)
    hide = (across <= lateral) & (along < dist) & (along > dist - depth)
    return int(np.count_nonzero(hide)) >= 2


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
        self.memory = ScanMemory(self.params.memory)
        self.reset()

    def reset(self) -> None:
        """Back to the first node; forget escapes and stall history."""
        self.index = 0
        self.escape_point: Points | None = None
        self._escape_until = -math.inf
        self.escapes = 0
        self._anchor: tuple[float, float, float] | None = None
        self._held = 0.0
        self._last_t = 0.0
        self.segment_start: Points = (
            np.array(self._path[0], dtype=np.float64) if len(self._path) else np.zeros(2)
        )
        self.following = False
        self._side = 1.0
        self._d_stuck = math.inf
        self.memory.reset()
        self.replanning = False
        self._next_plan_t = -math.inf
        self._replan_until = -math.inf
        self._replan_kept_until = -math.inf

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

    def update(self, p: Points, t: float, obstacles: Points, hold: bool = False) -> Points:
        """Advance, handle stalls, and return the current target for robot position p.

        ``hold``: the robot is waiting for a moving obstacle on purpose, so standing
        still is not a stall (the stall clock restarts; no escape is inserted)."""
        if len(self._path) == 0:
            raise NoValidCommand("no path set: call set_path first")
        sp = self.params
        if self._remembers:
            self.memory.update(p, obstacles)
        if self.following:
            self._follow(p, t, obstacles)
        elif self.escape_point is not None and not self.replanning and (
            math.hypot(*(self.escape_point - p)) <= sp.switch_radius_m or t >= self._escape_until
        ):
            self._end_escape(p)
        self._advance(p, obstacles)
        if hold and self._anchor is not None and self._held < sp.max_hold_s:
            credit = min(max(t - self._last_t, 0.0), sp.max_hold_s - self._held)
            self._held += credit
            self._anchor = (self._anchor[0], self._anchor[1], self._anchor[2] + credit)
        self._last_t = t
        if self._remembers and not self.following:
            self._replan(p, t, hold)
        self._watch_stall(p, t, obstacles)
        return self.target

    @property
    def _remembers(self) -> bool:
        return self.params.escape and self.params.trap.enabled

    @property
    def _watches_traps(self) -> bool:
        """Whether a trap seen in the memory starts an escape before any stall
        (``trap.trigger``; ``auto``: only on a path without interior nodes)."""
        trigger = self.params.trap.trigger
        return trigger == "always" or (trigger == "auto" and len(self._path) <= 2)

    # --- trap escapes planned on the scan memory (escape module) -----------------------------
    def plan(self, p: Points) -> EscapePlan | None:
        """The escape plan from p to the current node on the scan memory (escape module)."""
        mem = self.memory
        return plan_escape(mem.occupied(), mem.corner, mem.params.cell_m, p,
                           self._path[self.index], self.params.trap)

    def _replan(self, p: Points, t: float, hold: bool) -> None:
        """Every ``trap.replan_period_s``: start an escape when the memory shows a trap
        (the route to the node is a long detour), refresh its point, or end it."""
        tp = self.params.trap
        if t < self._next_plan_t or (self.escape_point is not None and not self.replanning):
            return
        if not self.replanning and (hold or not self._watches_traps):
            return
        self._next_plan_t = t + tp.replan_period_s
        if not self.replanning and segment_clear(
            p, self._path[self.index], self.memory.occupied_points(), tp.inflate_m
        ):
            return  # the straight way is open: no trap, and no search
        plan = self.plan(p)
        if self.replanning:
            done = plan is None or t >= self._replan_until or (
                t >= self._replan_kept_until and plan.ratio <= tp.leave_ratio
                and plan.straight_clear
            )
            if done:
                self._end_escape(p)
            elif plan is not None:
                self.escape_point = plan.waypoint
            return
        trapped = plan is not None and plan.ratio > tp.detour_ratio and (
            plan.detour_m > tp.detour_min_m
        )
        if trapped and plan is not None and self.escapes < self.params.max_escapes:
            self._start_replan(plan, t, keep_s=0.0)

    def _start_replan(self, plan: EscapePlan, t: float, keep_s: float) -> None:
        self.replanning = True
        self.escape_point = plan.waypoint
        self._replan_until = t + self.params.trap.max_escape_s
        self._replan_kept_until = t + keep_s
        self.escapes += 1

    def lookahead(self, p: Points, distance: float) -> Points:
        """The look-ahead point (module doc): ``distance`` beyond p's projection on the
        segment segment_start -> target, clipped to the target."""
        b = self.target
        a = p if self.escape_point is not None else self.segment_start
        abx, aby = float(b[0] - a[0]), float(b[1] - a[1])
        length = math.hypot(abx, aby)
        if length <= 1e-9:
            return np.array(b, dtype=np.float64)
        ux, uy = abx / length, aby / length
        s = (float(p[0] - a[0]) * ux + float(p[1] - a[1]) * uy) + distance
        if s >= length:
            return np.array(b, dtype=np.float64)
        s = max(s, 0.0)
        return np.array([a[0] + s * ux, a[1] + s * uy])

    def _end_escape(self, p: Points) -> None:
        self.escape_point = None
        self.following = False
        self.replanning = False
        self.segment_start = np.array(p, dtype=np.float64)

    def _blocked(self, p: Points, node: Points, obstacles: Points) -> bool:
        sp = self.params
        if _near(node, obstacles, sp.blocked_radius_m):
            return True
        if math.hypot(node[0] - p[0], node[1] - p[1]) > sp.node_block_check_m:
            return False
        return line_of_sight_blocked(
            p, node, obstacles, sp.node_block_depth_m, sp.node_block_lateral_m
        )

    def _advance(self, p: Points, obstacles: Points) -> None:
        sp = self.params
        last = len(self._path) - 1
        for _ in range(last + 1):
            if self.index >= last:
                return
            cur = self._path[self.index]
            nxt = self._path[self.index + 1]
            d_cur = math.hypot(cur[0] - p[0], cur[1] - p[1])
            if d_cur <= sp.switch_radius_m or (
                self._blocked(p, cur, obstacles) and self._bypass_clear(p, cur, nxt, obstacles)
            ):
                self._next(p)
                continue
            if not sp.skip_visible:
                return
            d_nxt = math.hypot(nxt[0] - p[0], nxt[1] - p[1])
            passed = (p[0] - cur[0]) * (nxt[0] - cur[0]) + (p[1] - cur[1]) * (nxt[1] - cur[1]) > 0
            if (d_nxt < d_cur or passed) and segment_clear(p, nxt, obstacles, sp.clearance_m):
                self._next(p)
                continue
            return

    def _bypass_clear(self, p: Points, cur: Points, nxt: Points, obstacles: Points) -> bool:
        """Node nxt visible from p, ignoring the points around the blocked node cur."""
        if obstacles.shape[0] == 0:
            return True
        rel = obstacles - cur
        far = obstacles[rel[:, 0] ** 2 + rel[:, 1] ** 2 > self.params.node_block_ignore_m**2]
        return segment_clear(p, nxt, far, self.params.clearance_m)

    def _next(self, p: Points) -> None:
        """Adopt the next node; its look-ahead segment starts at the robot."""
        self.index += 1
        self.segment_start = np.array(p, dtype=np.float64)

    def _watch_stall(self, p: Points, t: float, obstacles: Points) -> None:
        sp = self.params
        x, y = float(p[0]), float(p[1])
        if self._anchor is None or math.hypot(x - self._anchor[0], y - self._anchor[1]) >= (
            sp.stall_distance_m
        ):
            self._anchor = (x, y, t)
            self._held = 0.0
            return
        if t - self._anchor[2] < sp.stall_time_s or (
            self.escape_point is not None and not self.replanning
        ):
            return
        self._anchor = (x, y, t)
        if self.replanning:  # stalled on the memory's route: let the escapes below try
            self._end_escape(p)
        if not sp.escape or self.escapes >= sp.max_escapes:
            return
        source = sp.escape_source
        if source == "auto":
            source = "path" if len(self._path) > 2 else "scan"
        point = self.escape_candidate(p, obstacles) if source == "path" else None
        if point is not None:
            self.escape_point = point
            self._escape_until = t + sp.escape_hold_s
            self.escapes += 1
        elif sp.escape_source != "path" and obstacles.shape[0]:
            plan = self.plan(p) if self._remembers else None
            if plan is not None and math.hypot(*(plan.waypoint - p)) >= 2.0 * sp.stall_distance_m:
                self._start_replan(plan, t, keep_s=sp.escape_hold_s)
            else:
                self._start_follow(p, t, obstacles)

    # --- boundary following (escape_source scan) ---------------------------------------------
    def _start_follow(self, p: Points, t: float, obstacles: Points) -> None:
        sp = self.params
        ref = self._path[self.index]
        self._d_stuck = math.hypot(ref[0] - p[0], ref[1] - p[1])
        bearing = math.atan2(ref[1] - p[1], ref[0] - p[0])
        steps = np.arange(37) * (math.pi / 36.0)
        sweep = []
        for side in (1.0, -1.0):
            ang = bearing + side * steps
            ends = p + sp.follow_lookahead_m * np.stack([np.cos(ang), np.sin(ang)], axis=1)
            ok = np.flatnonzero(segments_clear(p, ends, obstacles, sp.clearance_m))
            sweep.append(int(ok[0]) if ok.size else len(steps))
        self._side = 1.0 if sweep[0] <= sweep[1] else -1.0
        self.following = True
        self._escape_until = t + sp.follow_max_s
        self.escapes += 1
        self.escape_point = np.array(p, dtype=np.float64)
        self._follow(p, t, obstacles)

    def _follow(self, p: Points, t: float, obstacles: Points) -> None:
        """One boundary-following step: leave, or set the escape sub-goal."""
        sp = self.params
        ref = self._path[self.index]
        gx, gy = float(ref[0] - p[0]), float(ref[1] - p[1])
        d_goal = math.hypot(gx, gy)
        if obstacles.shape[0] == 0 or t >= self._escape_until:
            self._end_escape(p)
            return
        rel = obstacles - p
        d2 = rel[:, 0] ** 2 + rel[:, 1] ** 2
        j = int(np.argmin(d2))
        dq = math.sqrt(float(d2[j]))
        if dq > sp.follow_lost_m:
            self._end_escape(p)
            return
        if d_goal < self._d_stuck - sp.leave_margin_m and d_goal > 1e-9:
            reach = min(d_goal, sp.leave_clear_m)
            end = p + (reach / d_goal) * np.array([gx, gy])
            if segment_clear(p, end, obstacles, sp.clearance_m):
                self._end_escape(p)
                return
        nx, ny = -rel[j, 0] / max(dq, 1e-9), -rel[j, 1] / max(dq, 1e-9)
        side = self._side
        tx, ty = -side * ny, side * nx
        bend = max(-1.0, min(1.0, 2.0 * (dq - sp.follow_distance_m)))
        heading = math.atan2(ty - bend * ny, tx - bend * nx)
        step = -side * math.pi / 12.0
        angles = heading + step * np.arange(13)
        ends = p + sp.follow_lookahead_m * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        ok = np.flatnonzero(segments_clear(p, ends, obstacles, sp.clearance_m))
        k = int(ok[0]) if ok.size else 12
        self.escape_point = np.asarray(ends[k], dtype=np.float64)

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
