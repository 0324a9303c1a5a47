"""Compiled search kernels shared by the exact planners (pure, numba).

Open lists are indexed binary heaps over node ids with decrease-key. Heap order,
fixed for every planner here: smaller f first; on equal f the larger g; then the
smaller sequence number, a counter stamped on a node at each push or key decrease
(so, among full ties, the earliest-inserted node leaves first).

Each ``*_chunk`` kernel runs at most ``budget`` expansions on caller-owned state
and returns FOUND, EXHAUSTED or RUNNING; the Python driver checks the cancel token
before the first chunk and between chunks (Nav2's planners poll ``cancel_checker``
the same way). Costs are in cell units; callers scale by ``cell_m``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from stack.nav.interfaces import CancelToken, check_cancel
from stack.nav.segment import segment_free_kernel

FOUND = 0
EXHAUSTED = 1
RUNNING = 2

SQRT2 = math.sqrt(2.0)
_DR = np.array([-1, -1, 0, 1, 1, 1, 0, -1], dtype=np.int64)
_DC = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
"""8-neighbour expansion order: N, NE, E, SE, S, SW, W, NW (row 0 at the top)."""

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]


@dataclass
class SearchState:
    """Arrays of one search over ``n`` nodes; ``st`` = [heap size, next seq, expanded]."""

    g: F64
    f: F64
    seq: I64
    parent: I64
    closed: U8
    heap: I64
    pos: I64
    st: I64

    @classmethod
    def new(cls, n: int) -> SearchState:
        return cls(
            g=np.full(n, np.inf),
            f=np.full(n, np.inf),
            seq=np.zeros(n, dtype=np.int64),
            parent=np.full(n, -1, dtype=np.int64),
            closed=np.zeros(n, dtype=np.uint8),
            heap=np.zeros(n, dtype=np.int64),
            pos=np.full(n, -1, dtype=np.int64),
            st=np.zeros(3, dtype=np.int64),
        )

    def seed(self, node: int, h: float) -> None:
        """Open the search at node with g = 0 and f = h."""
        self.g[node] = 0.0
        self.f[node] = h
        self.parent[node] = node
        heap_update(self.heap, self.pos, self.st, node, self.f, self.g, self.seq)

    @property
    def expanded(self) -> int:
        return int(self.st[2])

    def chain(self, node: int) -> list[int]:
        """Node ids from the seed to node along parent links."""
        out = [node]
        while int(self.parent[out[-1]]) != out[-1]:
            out.append(int(self.parent[out[-1]]))
        out.reverse()
        return out


def drive(step: Callable[[int], int], budget: int, cancel: CancelToken | None, name: str) -> int:
    """Run a chunked kernel to completion, checking cancel before and between chunks."""
    check_cancel(cancel, name)
    while True:
        status = step(budget)
        if status != RUNNING:
            return status
        check_cancel(cancel, name)


# --- indexed binary heap ---------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")  # type: ignore[misc,unused-ignore]
def _before(a: int, b: int, f: F64, g: F64, seq: I64) -> bool:
    if f[a] != f[b]:
        return bool(f[a] < f[b])
    if g[a] != g[b]:
        return bool(g[a] > g[b])
    return bool(seq[a] < seq[b])


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def _sift_up(heap: I64, pos: I64, i: int, f: F64, g: F64, seq: I64) -> int:
    node = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        if not _before(node, heap[p], f, g, seq):
            break
        heap[i] = heap[p]
        pos[heap[i]] = i
        i = p
    heap[i] = node
    pos[node] = i
    return i


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def _sift_down(heap: I64, pos: I64, n: int, i: int, f: F64, g: F64, seq: I64) -> None:
    node = heap[i]
    while True:
        child = 2 * i + 1
        if child >= n:
            break
        if child + 1 < n and _before(heap[child + 1], heap[child], f, g, seq):
            child += 1
        if not _before(heap[child], node, f, g, seq):
            break
        heap[i] = heap[child]
        pos[heap[i]] = i
        i = child
    heap[i] = node
    pos[node] = i


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def heap_update(heap: I64, pos: I64, st: I64, node: int, f: F64, g: F64, seq: I64) -> None:
    """Push node, or restore heap order after its keys changed; stamps a new seq."""
    seq[node] = st[1]
    st[1] += 1
    i = pos[node]
    if i < 0:
        i = st[0]
        st[0] += 1
        heap[i] = node
        pos[node] = i
    i = _sift_up(heap, pos, i, f, g, seq)
    _sift_down(heap, pos, st[0], i, f, g, seq)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def heap_pop(heap: I64, pos: I64, st: I64, f: F64, g: F64, seq: I64) -> int:
    """Remove and return the first node in heap order."""
    top = heap[0]
    pos[top] = -1
    st[0] -= 1
    n = st[0]
    if n > 0:
        heap[0] = heap[n]
        pos[heap[0]] = 0
        _sift_down(heap, pos, n, 0, f, g, seq)
    return int(top)


# --- geometry --------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")  # type: ignore[misc,unused-ignore]
def diagonal_ok(blocked: U8, r: int, c: int, nr: int, nc: int, rule: int) -> bool:
    """8-neighbour diagonal legality: strict needs both orthogonal cells free,
    no_squeeze one of them, cut_corners none (segment_free_kernel agrees)."""
    a = blocked[r, nc] != 0
    b = blocked[nr, c] != 0
    if rule == 0:
        return not (a or b)
    if rule == 1:
        return not (a and b)
    return True


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def octile(r: int, c: int, gr: int, gc: int) -> float:
    dr = abs(r - gr)
    dc = abs(c - gc)
    lo = min(dr, dc)
    return float(max(dr, dc) - lo) + SQRT2 * lo


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def _blocked_or_out(blocked: U8, r: int, c: int) -> bool:
    rows, cols = blocked.shape
    if r < 0 or c < 0 or r >= rows or c >= cols:
        return True
    return bool(blocked[r, c] != 0)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def open_segment_free(blocked: U8, x0: int, y0: int, x1: int, y1: int) -> bool:
    """Is the closed segment inside the free space (union of free cells' closed squares)?

    Points are in doubled grid coordinates (X = 2 * vertex col, Y = 2 * vertex row;
    a cell centre is odd, odd) and must lie on the map. The segment may touch
    blocked cells' boundaries and corners but enter no blocked interior; a piece
    running along a grid line needs a free cell on at least one side (the map
    border counts as blocked). All tests are exact integer comparisons with y
    scaled by the x extent, as in segment_free_kernel.
    """
    rows = blocked.shape[0]
    if x0 > x1:
        x0, y0, x1, y1 = x1, y1, x0, y0
    dx = x1 - x0
    dy = y1 - y0
    if dx == 0:
        ylo = min(y0, y1)
        yhi = max(y0, y1)
        if x0 % 2 == 0:
            c = x0 // 2
            for k in range(ylo // 2, (yhi + 1) // 2):
                if _blocked_or_out(blocked, k, c - 1) and _blocked_or_out(blocked, k, c):
                    return False
            return True
        c = (x0 - 1) // 2
        for r in range(max(0, ylo // 2 - 1), min(rows, yhi // 2 + 1)):
            if 2 * r < yhi and 2 * r + 2 > ylo and blocked[r, c]:
                return False
        return True
    if dy == 0 and y0 % 2 == 0:
        r = y0 // 2
        for k in range(x0 // 2, (x1 + 1) // 2):
            if _blocked_or_out(blocked, r - 1, k) and _blocked_or_out(blocked, r, k):
                return False
        return True
    for c in range(x0 // 2, (x1 + 1) // 2):
        xa = max(x0, 2 * c)
        xb = min(x1, 2 * c + 2)
        na = y0 * dx + (xa - x0) * dy
        nb = y0 * dx + (xb - x0) * dy
        lo = min(na, nb)
        hi = max(na, nb)
        if dy == 0:
            if blocked[(y0 - 1) // 2, c]:
                return False
            continue
        rlo = max(0, lo // (2 * dx) - 1)
        rhi = min(rows - 1, hi // (2 * dx) + 1)
        for r in range(rlo, rhi + 1):
            if lo < (2 * r + 2) * dx and hi > 2 * r * dx and blocked[r, c]:
                return False
    return True


# --- grid searches ---------------------------------------------------------------------------


MOVE_ORTHOGONAL = 0
"""A unit move along an axis: legal whenever its end cell is free."""
MOVE_DIAGONAL = 1
"""A unit diagonal: legal by :func:`diagonal_ok`."""
MOVE_LONG = 2
"""Any longer move: legal by :func:`segment_free_kernel`."""
H_OCTILE = 0
"""moves_astar_chunk's heuristic: the octile distance (the 8-neighbourhood's exact one)."""
H_EUCLIDEAN = 1
"""moves_astar_chunk's heuristic: the Euclidean distance (consistent on any move set)."""


@dataclass(frozen=True)
class MoveTable:
    """The moves one search expands, in order: (d_row, d_col), cost in cells and kind
    (MOVE_ORTHOGONAL, MOVE_DIAGONAL or MOVE_LONG: which legality test the move needs)."""

    dr: I64
    dc: I64
    cost: F64
    kind: I64

    @classmethod
    def of(cls, moves: tuple[tuple[int, int], ...]) -> MoveTable:
        """Unit moves cost 1 and sqrt2 exactly; longer ones their Euclidean length."""
        dr = np.array([m[0] for m in moves], dtype=np.int64)
        dc = np.array([m[1] for m in moves], dtype=np.int64)
        kind = np.where(np.maximum(abs(dr), abs(dc)) > 1, MOVE_LONG,
                        np.where((dr != 0) & (dc != 0), MOVE_DIAGONAL, MOVE_ORTHOGONAL))
        cost = np.where(kind == MOVE_ORTHOGONAL, 1.0,
                        np.where(kind == MOVE_DIAGONAL, SQRT2, _hypot_of(dr, dc)))
        return cls(dr, dc, cost.astype(np.float64), kind.astype(np.int64))


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def _hypot_of(dr: I64, dc: I64) -> F64:
    """Move lengths by the kernels' own hypot (what the searches have always added)."""
    out = np.empty(dr.shape[0], dtype=np.float64)
    for k in range(dr.shape[0]):
        out[k] = math.hypot(dr[k], dc[k])
    return out


UNIT_MOVES = MoveTable.of(tuple(zip(_DR.tolist(), _DC.tolist(), strict=True)))
"""The 8-neighbourhood in the order N, NE, E, SE, S, SW, W, NW."""


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def moves_astar_chunk(
    blocked: U8,
    goal: int,
    rule: int,
    mdr: I64,
    mdc: I64,
    cost: F64,
    kind: I64,
    h_kind: int,
    h_weight: float,
    g: F64,
    f: F64,
    seq: I64,
    parent: I64,
    closed: U8,
    heap: I64,
    pos: I64,
    st: I64,
    budget: int,
) -> int:
    """A* over the moves of a :class:`MoveTable` (mdr, mdc, cost, kind), each legal under
    rule by the test its kind names, with h = h_weight times the octile (H_OCTILE) or
    Euclidean (H_EUCLIDEAN) distance: on the 8-neighbourhood, octile with weight 1 is
    A* and weight 0 Dijkstra; on larger neighbourhoods Euclidean (consistent, so exact)."""
    rows, cols = blocked.shape
    gr = goal // cols
    gc = goal % cols
    nm = mdr.shape[0]
    done = 0
    while st[0] > 0:
        if done >= budget:
            return RUNNING
        u = heap_pop(heap, pos, st, f, g, seq)
        closed[u] = 1
        st[2] += 1
        done += 1
        if u == goal:
            return FOUND
        r = u // cols
        c = u % cols
        gu = g[u]
        for k in range(nm):
            nr = r + mdr[k]
            nc = c + mdc[k]
            if nr < 0 or nc < 0 or nr >= rows or nc >= cols or blocked[nr, nc]:
                continue
            v = nr * cols + nc
            if closed[v]:
                continue
            ng = gu + cost[k]
            if ng >= g[v]:
                continue
            kk = kind[k]
            if kk == MOVE_DIAGONAL:
                if not diagonal_ok(blocked, r, c, nr, nc, rule):
                    continue
            elif kk == MOVE_LONG and not segment_free_kernel(blocked, r, c, nr, nc, rule):
                continue
            h = octile(nr, nc, gr, gc) if h_kind == H_OCTILE else math.hypot(nr - gr, nc - gc)
            g[v] = ng
            f[v] = ng + h_weight * h
            parent[v] = u
            heap_update(heap, pos, st, v, f, g, seq)
    return EXHAUSTED


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def theta_chunk(
    blocked: U8,
    goal: int,
    rule: int,
    g: F64,
    f: F64,
    seq: I64,
    parent: I64,
    closed: U8,
    heap: I64,
    pos: I64,
    st: I64,
    budget: int,
) -> int:
    """Basic Theta* (Nash et al. 2007): relax a neighbour from the parent of the
    expanded node when the parent sees it, else from the node; Euclidean h."""
    rows, cols = blocked.shape
    gr = goal // cols
    gc = goal % cols
    done = 0
    while st[0] > 0:
        if done >= budget:
            return RUNNING
        u = heap_pop(heap, pos, st, f, g, seq)
        closed[u] = 1
        st[2] += 1
        done += 1
        if u == goal:
            return FOUND
        r = u // cols
        c = u % cols
        p = parent[u]
        pr = p // cols
        pc = p % cols
        for k in range(8):
            nr = r + _DR[k]
            nc = c + _DC[k]
            if nr < 0 or nc < 0 or nr >= rows or nc >= cols or blocked[nr, nc]:
                continue
            v = nr * cols + nc
            if closed[v]:
                continue
            if k % 2 == 1 and not diagonal_ok(blocked, r, c, nr, nc, rule):
                continue
            if p != u and segment_free_kernel(blocked, pr, pc, nr, nc, rule):
                ng = g[p] + math.hypot(nr - pr, nc - pc)
                src = p
            else:
                ng = g[u] + (SQRT2 if k % 2 == 1 else 1.0)
                src = u
            if ng < g[v]:
                g[v] = ng
                f[v] = ng + math.hypot(nr - gr, nc - gc)
                parent[v] = src
                heap_update(heap, pos, st, v, f, g, seq)
    return EXHAUSTED


@numba.njit(cache=True, nogil=True)  # type: ignore[misc,unused-ignore]
def visgraph_chunk(
    blocked: U8,
    px: I64,
    py: I64,
    goal: int,
    mode: int,
    rule: int,
    g: F64,
    f: F64,
    seq: I64,
    parent: I64,
    closed: U8,
    heap: I64,
    pos: I64,
    st: I64,
    budget: int,
    bound: float,
) -> int:
    """A* with Euclidean h over the complete visibility graph of points (px, py) in
    doubled coordinates, visibility tested lazily and only for edges that would
    improve g. mode 0: points are cell centres, segment_free_kernel under rule;
    mode 1: arbitrary points, open_segment_free. ``bound`` (cells; inf for none): an
    edge whose end would get f >= bound is not tested, so only paths shorter than
    bound are found (EXHAUSTED when there is none)."""
    n = px.shape[0]
    gx = px[goal]
    gy = py[goal]
    done = 0
    while st[0] > 0:
        if done >= budget:
            return RUNNING
        u = heap_pop(heap, pos, st, f, g, seq)
        closed[u] = 1
        st[2] += 1
        done += 1
        if u == goal:
            return FOUND
        ux = px[u]
        uy = py[u]
        gu = g[u]
        for v in range(n):
            if closed[v]:
                continue
            ng = gu + 0.5 * math.hypot(px[v] - ux, py[v] - uy)
            if ng >= g[v]:
                continue
            fv = ng + 0.5 * math.hypot(px[v] - gx, py[v] - gy)
            if fv >= bound:
                continue
            if mode == 0:
                ok = segment_free_kernel(
                    blocked, (uy - 1) // 2, (ux - 1) // 2, (py[v] - 1) // 2, (px[v] - 1) // 2, rule
                )
            else:
                ok = open_segment_free(blocked, ux, uy, px[v], py[v])
            if ok:
                g[v] = ng
                f[v] = fv
                parent[v] = u
                heap_update(heap, pos, st, v, f, g, seq)
    return EXHAUSTED
