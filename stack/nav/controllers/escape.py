"""Escape sub-goals planned on the scan memory (docs/method.md#trap-escapes).

A potential field is greedy: pulled straight at a goal behind a U it drives into the U
and stops against its back. What the robot has seen of the trap is in its
:class:`~stack.nav.controllers.scan_memory.ScanMemory`; :func:`plan_escape` searches
that memory for the shortest way to the target, treating every cell it has not seen
as free. That is the optimistic assumption of replanning on a partially known map
(D* Lite, Koenig and Likhachev 2002; Nav2's planners on a rolling costmap): the route
leads round what is known to block the way, and when the robot sees more, the next
search corrects it. Its first step is TangentBug's choice (Kamon, Rivlin and Rimon
1998) on a grid: among the cells the robot can see, the one that minimises the
straight distance to it plus the remaining distance to the target.

The search:

- a cell is blocked when a remembered obstacle lies within ``inflate_m`` of its centre
  (the robot's radius and a margin), and moving through a cell closer than
  ``clearance_m`` to one costs up to ``1 + clearance_weight`` times its length, so the
  route keeps the clearance the field's repulsion will want anyway;
- A* on the 8-neighbourhood from the robot's cell to the target's (a target outside the
  window is replaced by the window's point nearest to it on the straight line; a robot
  inside the inflation may only climb out of it, each step farther from the obstacle);
- the escape point is the farthest cell of the route, at most ``lookahead_m`` along it,
  that the robot sees: no remembered obstacle within ``sight_m`` of the straight
  segment to it (the string-pulling of any-angle planners, on the route).

The plan reports the route's length from the robot and the straight distance, so the
caller can tell a trap (a long detour, :attr:`EscapePlan.detour_m`) from an obstacle the
field passes by itself. Pure: arrays in, a frozen result out, compiled kernels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.interfaces import Params

Points = npt.NDArray[np.float64]


class EscapeParams(Params):
    """Trap detection and escape planning on the scan memory; lengths in metres."""

    enabled: bool = True
    trigger: Literal["auto", "always", "stall"] = "auto"
    inflate_m: float = Field(default=0.4, ge=0.0)
    clearance_m: float = Field(default=0.9, ge=0.0)
    clearance_weight: float = Field(default=2.0, ge=0.0)
    sight_m: float = Field(default=0.3, ge=0.0)
    lookahead_m: float = Field(default=3.0, gt=0.0)
    detour_ratio: float = Field(default=1.3, ge=1.0)
    detour_min_m: float = Field(default=2.5, ge=0.0)
    leave_ratio: float = Field(default=1.1, ge=1.0)
    leave_clear_m: float = Field(default=4.0, gt=0.0)
    replan_period_s: float = Field(default=0.5, ge=0.0)
    max_escape_s: float = Field(default=120.0, gt=0.0)


@dataclass(frozen=True)
class EscapePlan:
    """One search: the escape point, the route (world cell centres, robot first), its
    length from the robot and the straight distance to the target searched for."""

    waypoint: Points
    route: Points
    length_m: float
    straight_m: float
    straight_clear: bool
    """The straight segment toward the target is clear for ``leave_clear_m`` (or to it)."""

    @property
    def detour_m(self) -> float:
        """How much longer the route is than the straight line."""
        return self.length_m - self.straight_m

    @property
    def ratio(self) -> float:
        return self.length_m / max(self.straight_m, 1e-9)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _clearance_kernel(occ: npt.NDArray[np.bool_], radius: int) -> npt.NDArray[np.float64]:
    """Distance in cells from each cell centre to the nearest occupied cell centre,
    ``radius + 1`` where none is within ``radius`` cells."""
    n, m = occ.shape
    far = float(radius + 1)
    dist = np.full((n, m), far)
    for i in range(n):
        for j in range(m):
            if not occ[i, j]:
                continue
            for di in range(-radius, radius + 1):
                ii = i + di
                if ii < 0 or ii >= n:
                    continue
                for dj in range(-radius, radius + 1):
                    jj = j + dj
                    if jj < 0 or jj >= m:
                        continue
                    d = math.sqrt(di * di + dj * dj)
                    if d < dist[ii, jj]:
                        dist[ii, jj] = d
    return dist


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _astar_kernel(
    dist: npt.NDArray[np.float64], si: int, sj: int, gi: int, gj: int, block: float,
    soft: float, weight: float,
) -> npt.NDArray[np.int64]:
    """8-neighbour A* (Euclidean heuristic) from (si, sj) to (gi, gj); cells with
    clearance below ``block`` are entered only while climbing out (clearance rising);
    a step's cost grows with ``weight`` inside ``soft``. Returns the route's cells
    (k, 2), start first, or an empty array."""
    n, m = dist.shape
    size = n * m
    g = np.full(size, np.inf)
    parent = np.full(size, -1, dtype=np.int64)
    closed = np.zeros(size, dtype=np.bool_)
    cap = 8 * size + 1
    hk = np.empty(cap)
    hv = np.empty(cap, dtype=np.int64)
    hn = 0
    start = si * m + sj
    goal = gi * m + gj
    g[start] = 0.0
    hk[0] = math.hypot(si - gi, sj - gj)
    hv[0] = start
    hn = 1
    di8 = (-1, -1, -1, 0, 0, 1, 1, 1)
    dj8 = (-1, 0, 1, -1, 1, -1, 0, 1)
    found = False
    span = max(soft - block, 1e-9)
    while hn > 0:
        cur = hv[0]
        hn -= 1
        if hn > 0:  # pop: move the last entry to the root and sift it down
            key, val = hk[hn], hv[hn]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= hn:
                    break
                if c + 1 < hn and hk[c + 1] < hk[c]:
                    c += 1
                if hk[c] >= key:
                    break
                hk[k], hv[k] = hk[c], hv[c]
                k = c
            hk[k], hv[k] = key, val
        if closed[cur]:
            continue
        closed[cur] = True
        if cur == goal:
            found = True
            break
        ci, cj = cur // m, cur % m
        dc = dist[ci, cj]
        for q in range(8):
            ni, nj = ci + di8[q], cj + dj8[q]
            if ni < 0 or ni >= n or nj < 0 or nj >= m:
                continue
            nxt = ni * m + nj
            if closed[nxt]:
                continue
            dn = dist[ni, nj]
            if dn < block and dn <= dc:
                continue
            step = 1.4142135623730951 if di8[q] != 0 and dj8[q] != 0 else 1.0
            if dn < soft:
                step *= 1.0 + weight * min(1.0, (soft - dn) / span)
            cand = g[cur] + step
            if cand < g[nxt]:
                g[nxt] = cand
                parent[nxt] = cur
                key = cand + math.hypot(ni - gi, nj - gj)
                k = hn  # push: append and sift up
                hn += 1
                while k > 0:
                    up = (k - 1) // 2
                    if hk[up] <= key:
                        break
                    hk[k], hv[k] = hk[up], hv[up]
                    k = up
                hk[k], hv[k] = key, nxt
    if not found:
        return np.empty((0, 2), dtype=np.int64)
    count = 1
    c = goal
    while c != start:
        c = parent[c]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    c = goal
    for k in range(count - 1, -1, -1):
        out[k, 0], out[k, 1] = c // m, c % m
        if k:
            c = parent[c]
    return out


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _visible_kernel(
    dist: npt.NDArray[np.float64], ax: float, ay: float, bx: float, by: float, sight: float,
    skip: float,
) -> bool:
    """No cell with clearance below ``sight`` (cells) on the segment a-b (cell units),
    ignoring its first ``skip`` cells (the robot's own, beside a wall)."""
    n, m = dist.shape
    length = math.hypot(bx - ax, by - ay)
    steps = int(length / 0.25) + 1
    for s in range(steps + 1):
        t = s / steps
        if t * length < skip:
            continue
        i = int(math.floor(ax + t * (bx - ax)))
        j = int(math.floor(ay + t * (by - ay)))
        if 0 <= i < n and 0 <= j < m and dist[i, j] < sight:
            return False
    return True


def _inside(cell: tuple[float, float], n: int) -> bool:
    return 0.0 <= cell[0] < n and 0.0 <= cell[1] < n


def plan_escape(
    occupied: npt.NDArray[np.bool_], corner: tuple[float, float], cell_m: float, p: Points,
    target: Points, params: EscapeParams,
) -> EscapePlan | None:
    """The shortest route on the memory from p to target and its escape point (module
    doc), or None when the memory leaves no way (or the target is walled in).

    ``occupied``: the memory's cells ``[i (x), j (y)]``, lower-left corner at
    ``corner``; ``p`` and ``target`` in world metres."""
    n = occupied.shape[0]
    inv = 1.0 / cell_m
    pc = ((float(p[0]) - corner[0]) * inv, (float(p[1]) - corner[1]) * inv)
    tc = ((float(target[0]) - corner[0]) * inv, (float(target[1]) - corner[1]) * inv)
    if not _inside(pc, n):
        return None
    straight = math.hypot(float(target[0] - p[0]), float(target[1] - p[1]))
    proxy = not _inside(tc, n)
    if proxy:  # the window's point nearest the target on the line p-target
        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            q = (pc[0] + mid * (tc[0] - pc[0]), pc[1] + mid * (tc[1] - pc[1]))
            lo, hi = (mid, hi) if _inside(q, n - 1) else (lo, mid)
        tc = (pc[0] + lo * (tc[0] - pc[0]), pc[1] + lo * (tc[1] - pc[1]))
    radius = int(math.ceil(max(params.clearance_m, params.inflate_m, params.sight_m) * inv)) + 1
    dist = _clearance_kernel(np.ascontiguousarray(occupied), radius)
    block = params.inflate_m * inv
    si, sj = int(pc[0]), int(pc[1])
    gi, gj = int(tc[0]), int(tc[1])
    if dist[gi, gj] < block:
        return None
    route = _astar_kernel(dist, si, sj, gi, gj, block, params.clearance_m * inv,
                          params.clearance_weight)
    if route.shape[0] == 0:
        return None
    centres = (route.astype(np.float64) + 0.5) * cell_m + np.asarray(corner)
    centres[0] = p
    if not proxy:
        centres[-1] = target
    steps = np.hypot(*np.diff(centres, axis=0).T)
    along = np.concatenate([[0.0], np.cumsum(steps)])
    far = int(np.searchsorted(along, params.lookahead_m, side="right")) - 1
    pick = 0
    for k in range(max(far, 1), 0, -1):
        c = (centres[k] - np.asarray(corner)) * inv
        if _visible_kernel(dist, pc[0], pc[1], float(c[0]), float(c[1]),
                           params.sight_m * inv, 1.0):
            pick = k
            break
    pick = max(pick, 1) if len(centres) > 1 else 0
    waypoint = np.array(centres[pick], dtype=np.float64)
    length = math.hypot(*(waypoint - p)) + float(along[-1] - along[pick])
    if proxy:  # the rest, beyond the window, as the crow flies
        length += math.hypot(*(np.asarray(target) - centres[-1]))
    reach = min(1.0, params.leave_clear_m / max(straight, 1e-9))
    clear = _visible_kernel(dist, pc[0], pc[1], pc[0] + reach * (tc[0] - pc[0]),
                            pc[1] + reach * (tc[1] - pc[1]), params.sight_m * inv, 1.0)
    return EscapePlan(waypoint=waypoint, route=centres, length_m=length, straight_m=straight,
                      straight_clear=clear)
