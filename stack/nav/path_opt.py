"""Path node optimisation (docs/method.md#path-node-optimisation).

For consecutive nodes A-B-C the paper computes

    theta = arccos(AB . BC / (|AB| |BC|)) * 180 / pi

and removes B when A, B, C are collinear; otherwise it removes B when segment A-C
passes obstacle detection. ``greedy`` (default, as that section reads the paper) repeats that
sweep until no node is removed. ``visibility`` is an exact-er option: the shortest
path from first to last node over the visibility graph of the path's own nodes
(edges: corner-rule-legal segments), which the greedy sweep can miss because it
only ever joins a node to the nodes that follow it in order.

``corridor`` (not in the paper) is exact inside a corridor: the shortest path from
first to last node whose vertices are free cell centres within Chebyshev distance
``radius`` of the path (of the cells its segments pass), joined by segments legal under
the rule, i.e. ``centre_visibility`` restricted to that corridor; the pass repeats
around its own result until the length stops falling (at most ``passes`` times). The
path's own nodes lie in the corridor, so it never lengthens the path either.

All three never lengthen a path (triangle inequality) and keep every segment legal
under the rule given. Generic: any planner's cell path can be passed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt

from stack.nav.grid import Cell, CornerRule, GridMap, rule_code
from stack.nav.interfaces import path_length_cells
from stack.nav.planners._search import FOUND, SearchState, visgraph_chunk
from stack.nav.segment import segment_free_kernel

OptimiseMethod = Literal["greedy", "visibility", "corridor"]
OPTIMISE_METHODS: tuple[OptimiseMethod, ...] = ("greedy", "visibility", "corridor")

IntArr = npt.NDArray[np.int64]


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _collinear(p: IntArr, a: int, b: int, c: int) -> bool:
    abr = p[b, 0] - p[a, 0]
    abc = p[b, 1] - p[a, 1]
    bcr = p[c, 0] - p[b, 0]
    bcc = p[c, 1] - p[b, 1]
    return bool(abr * bcc - abc * bcr == 0)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def greedy_kernel(blocked: npt.NDArray[np.uint8], p: IntArr, rule: int) -> IntArr:
    """Indices of the nodes kept by the paper's sweep, repeated until no change."""
    keep = np.arange(p.shape[0])
    changed = True
    while changed:
        changed = False
        out = np.empty_like(keep)
        n = keep.shape[0]
        out[0] = keep[0]
        n_out = 1
        a = keep[0]
        j = 1
        while j < n - 1:
            b = keep[j]
            c = keep[j + 1]
            if _collinear(p, a, b, c) or segment_free_kernel(
                blocked, p[a, 0], p[a, 1], p[c, 0], p[c, 1], rule
            ):
                changed = True
            else:
                out[n_out] = b
                n_out += 1
                a = b
            j += 1
        if n > 1:
            out[n_out] = keep[n - 1]
            n_out += 1
        keep = out[:n_out].copy()
    return keep


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def visibility_kernel(blocked: npt.NDArray[np.uint8], p: IntArr, rule: int) -> IntArr:
    """Indices of the shortest first-to-last path over the path nodes' visibility
    graph (dense Dijkstra; nodes in path order are always joined)."""
    n = p.shape[0]
    dist = np.full(n, np.inf)
    prev = np.full(n, -1, dtype=np.int64)
    done = np.zeros(n, dtype=np.uint8)
    dist[0] = 0.0
    for _ in range(n):
        u = -1
        for v in range(n):
            if not done[v] and (u < 0 or dist[v] < dist[u]):
                u = v
        if u < 0 or not math.isfinite(dist[u]):
            break
        done[u] = 1
        if u == n - 1:
            break
        for v in range(n):
            if done[v]:
                continue
            dr = p[v, 0] - p[u, 0]
            dc = p[v, 1] - p[u, 1]
            d = dist[u] + math.sqrt(dr * dr + dc * dc)
            if d >= dist[v]:
                continue
            if v == u + 1 or segment_free_kernel(blocked, p[u, 0], p[u, 1], p[v, 0], p[v, 1], rule):
                dist[v] = d
                prev[v] = u
    count = 0
    v = n - 1
    while v >= 0:
        count += 1
        v = prev[v]
    out = np.empty(count, dtype=np.int64)
    v = n - 1
    for i in range(count - 1, -1, -1):
        out[i] = v
        v = prev[v]
    return out


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def corridor_mask(blocked: npt.NDArray[np.uint8], p: IntArr, radius: int) -> npt.NDArray[np.uint8]:
    """1 on the free cells within Chebyshev distance ``radius`` of the polyline through
    the cell centres ``p`` (sampled at quarter-cell steps, every node included)."""
    rows, cols = blocked.shape
    out = np.zeros((rows, cols), dtype=np.uint8)
    n = p.shape[0]
    for i in range(max(n - 1, 1)):
        r0, c0 = p[i, 0], p[i, 1]
        r1, c1 = p[min(i + 1, n - 1), 0], p[min(i + 1, n - 1), 1]
        steps = 4 * max(abs(r1 - r0), abs(c1 - c0)) + 1
        for s in range(steps + 1):
            t = s / steps
            rc = int(math.floor(r0 + (r1 - r0) * t + 0.5))
            cc = int(math.floor(c0 + (c1 - c0) * t + 0.5))
            for r in range(max(0, rc - radius), min(rows, rc + radius + 1)):
                for c in range(max(0, cc - radius), min(cols, cc + radius + 1)):
                    if not blocked[r, c]:
                        out[r, c] = 1
    return out


def _corridor_pass(
    grid: GridMap, pts: list[Cell], code: int, radius: int, bound: float
) -> list[Cell]:
    """One exact centre-visibility search over the corridor around pts for a path shorter
    than ``bound`` cells (edges that cannot lead to one are not tested); pts when there is
    none."""
    start, goal = pts[0], pts[-1]
    mask = corridor_mask(grid.blocked_u8, np.asarray(pts, dtype=np.int64), radius).astype(bool)
    mask[start] = mask[goal] = False
    fr, fc = np.nonzero(mask)
    rr = np.concatenate([[start[0], goal[0]], fr]).astype(np.int64)
    cc = np.concatenate([[start[1], goal[1]], fc]).astype(np.int64)
    px, py = 2 * cc + 1, 2 * rr + 1
    state = SearchState.new(rr.shape[0])
    state.seed(0, math.hypot(goal[0] - start[0], goal[1] - start[1]))
    status = visgraph_chunk(grid.blocked_u8, px, py, 1, 0, code, state.g, state.f, state.seq,
                            state.parent, state.closed, state.heap, state.pos, state.st,
                            2**62, bound)
    if status != FOUND:  # no path shorter than pts in the corridor
        return pts
    return [(int(rr[i]), int(cc[i])) for i in state.chain(1)]


def corridor_optimise(
    grid: GridMap, cells: Sequence[Cell], rule: CornerRule = "strict", *, radius: int = 2,
    passes: int = 2, bound: float | None = None,
) -> tuple[Cell, ...]:
    """The ``corridor`` method of :func:`optimise_nodes` (module docstring).

    ``bound`` (cells): look only for paths shorter than this; when the corridor holds
    none the result is the greedy sweep's (a caller comparing paths passes the length
    to beat, and the search stops early)."""
    pts = [(int(r), int(c)) for r, c in cells]
    if len(pts) < 2 or pts[0] == pts[-1]:
        return tuple(pts[:1])
    code = rule_code(rule)
    best = greedy_collapse(grid, pts, code)
    best_len = path_length_cells(best)
    for _ in range(passes):
        limit = best_len - 1e-9 if bound is None else min(best_len - 1e-9, bound)
        new = _corridor_pass(grid, best, code, radius, limit)
        new_len = path_length_cells(new)
        if not new_len < best_len - 1e-9:
            break
        best, best_len = new, new_len
    return tuple(greedy_collapse(grid, best, code))


def greedy_collapse(grid: GridMap, pts: list[Cell], code: int) -> list[Cell]:
    """pts with consecutive duplicates and collinear or removable nodes dropped."""
    if len(pts) < 3:
        return pts
    p = np.asarray(pts, dtype=np.int64)
    return [pts[int(i)] for i in greedy_kernel(grid.blocked_u8, p, code)]


def optimise_nodes(
    grid: GridMap,
    cells: Sequence[Cell],
    rule: CornerRule = "strict",
    method: OptimiseMethod = "greedy",
    *,
    corridor_radius: int = 2,
    corridor_passes: int = 2,
    corridor_bound: float | None = None,
) -> tuple[Cell, ...]:
    """Drop redundant nodes of a legal cell path; endpoints are kept.

    ``cells`` must be legal under ``rule`` between consecutive nodes (the result then
    is too). Consecutive duplicates are dropped first.
    """
    pts: list[Cell] = []
    for r, c in cells:
        if not pts or pts[-1] != (int(r), int(c)):
            pts.append((int(r), int(c)))
    if len(pts) < 3:
        return tuple(pts)
    p = np.asarray(pts, dtype=np.int64)
    code = rule_code(rule)
    if method == "corridor":
        return corridor_optimise(grid, pts, rule, radius=corridor_radius,
                                 passes=corridor_passes, bound=corridor_bound)
    if method == "greedy":
        idx = greedy_kernel(grid.blocked_u8, p, code)
    elif method == "visibility":
        idx = visibility_kernel(grid.blocked_u8, p, code)
    else:
        raise ValueError(f"unknown node optimisation {method!r}; use one of {OPTIMISE_METHODS}")
    return tuple(pts[int(i)] for i in idx)
