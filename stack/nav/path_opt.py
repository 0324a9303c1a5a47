"""Path node optimisation (docs/method.md#path-node-optimisation).

For consecutive nodes A-B-C the paper computes

    theta = arccos(AB . BC / (|AB| |BC|)) * 180 / pi

and removes B when A, B, C are collinear; otherwise it removes B when segment A-C
passes obstacle detection. ``greedy`` (default, as that section reads the paper) repeats that
sweep until no node is removed. ``visibility`` is an exact-er option: the shortest
path from first to last node over the visibility graph of the path's own nodes
(edges: corner-rule-legal segments), which the greedy sweep can miss because it
only ever joins a node to the nodes that follow it in order.

Both never lengthen a path (triangle inequality) and keep every segment legal under
the rule given. Generic: any planner's cell path can be passed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt

from stack.nav.grid import Cell, CornerRule, GridMap, rule_code
from stack.nav.segment import segment_free_kernel

OptimiseMethod = Literal["greedy", "visibility"]
OPTIMISE_METHODS: tuple[OptimiseMethod, ...] = ("greedy", "visibility")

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


def optimise_nodes(
    grid: GridMap,
    cells: Sequence[Cell],
    rule: CornerRule = "strict",
    method: OptimiseMethod = "greedy",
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
    if method == "greedy":
        idx = greedy_kernel(grid.blocked_u8, p, code)
    elif method == "visibility":
        idx = visibility_kernel(grid.blocked_u8, p, code)
    else:
        raise ValueError(f"unknown node optimisation {method!r}; use one of {OPTIMISE_METHODS}")
    return tuple(pts[int(i)] for i in idx)
