"""Compiled kernels shared by the ant-colony planners (aco, iaco, iaco_tac).

A colony lives on a grid of ``n`` cells (flat index ``row * cols + col``) and a move
set of ``m`` offsets, only the moves the planner offers (a move never offered would
cost a column of every table); pheromone is stored per directed edge as an ``(n, m)``
array.
Transition rule (paper, P_ij^k):

    P_ij = tau_ij^alpha * eta_ij^beta / sum_{j in A_k} tau_ij^alpha * eta_ij^beta

with ``eta_ij^beta`` factored as ``eta_cell[j] * eta_move[m] * turn[prev + 1, m]``
(each already raised to beta by the caller). A negative ``eta_cell`` marks the goal:
it gets the largest finite heuristic among the step's candidates (docs/method.md#heuristic).

Evaporation ``tau <- (1 - rho) tau + delta`` scales every edge alike, so pheromone is
kept as ``tau = scale * T`` and only the deposited entries of ``T^alpha`` are
recomputed; the common factor ``scale^alpha`` cancels in P_ij.

Path lengths are kept exactly as ``a + b sqrt2 + c sqrt5`` with integer a, b, c, so
equal lengths compare equal (the reward-penalty cases test ``L_k = L_b``).

Memory is bounded by the map, not by the colony (ants, iterations, walk lengths): the
``(n, m)`` tables (neighbour index, T and T^alpha), a few arrays of one entry a cell, and
one walk store shared by an iteration's ants that keeps a move index (one byte) a step,
at most :data:`WALK_STORE_STEPS_PER_CELL` steps a map cell (and at least
:data:`WALK_STORE_MIN_STEPS`). An ant's cells are its start plus its moves' flat
offsets. :func:`colony_bytes` is the bound; :class:`ColonyTooLarge` refuses a map over
``max_memory_mb`` before anything is allocated. The walk store fills in ant order: an ant
that would walk past its end stops there as deadlocked, counted in
``extra["walk_store_cutoffs"]``. A run walks at most ``max_ant_steps`` ant steps in all;
past that it stops with the best path so far (``extra["stopped"]``), or raises
PlannerTimedOut when no ant has arrived yet.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.errors import ColonyTooLarge, NoPathFound, PlannerTimedOut
from stack.nav.grid import Cell, CornerRule, GridMap
from stack.nav.interfaces import (
    CancelToken,
    Params,
    PlanResult,
    check_cancel,
    make_result,
    path_length_cells,
)
from stack.nav.path_opt import OptimiseMethod, optimise_nodes
from stack.nav.segment import segment_free_kernel


class ColonyParams(Params):
    """What every ant planner shares: the paper's Table 1 values, the corner rule and
    the node optimisation."""

    iterations: int = Field(100, ge=1, le=100_000, description="K, maximum iterations")
    ants: int = Field(50, ge=1, le=10_000, description="M, ants per iteration (their walks "
                      "share one store bounded by the map; bounded so a typo cannot make a "
                      "run endless)")
    q: float = Field(1.0, gt=0, description="Q, deposit constant")
    alpha: float = Field(0.9, ge=0, description="pheromone exponent")
    beta: float = Field(9.0, ge=0, description="heuristic exponent")
    rho: float = Field(0.3, gt=0, lt=1, description="evaporation rate")
    corner_rule: CornerRule = "strict"
    node_optimisation: bool = False
    optimisation_method: OptimiseMethod = "greedy"
    corridor_radius: int = Field(2, ge=0, description="optimisation_method=corridor: cells "
                                 "(Chebyshev) either side of the path the search may use")
    corridor_passes: int = Field(2, ge=1, description="optimisation_method=corridor: at most "
                                 "this many passes, each around the previous result")
    max_ant_steps: int = Field(1_000_000_000, ge=1, description="ant steps (moves and "
                               "backtracks) a run may take in all; past it the run stops "
                               "with the best path so far, or fails if no ant arrived")
    max_memory_mb: int = Field(8192, ge=1, description="the colony's tables and walk store "
                               "(colony_bytes) must fit in this many MiB, else the map is "
                               "refused before anything is allocated")


WALK_STORE_STEPS_PER_CELL = 4
"""Steps the shared walk store holds per map cell (one byte each)."""
WALK_STORE_MIN_STEPS = 1 << 24
"""Steps the walk store holds at least, so a small map's colony is never cut off."""
PER_CELL_BYTES = 8 + 8 + 1 + 4
"""Bytes a cell of the arrays beside the (n, m) tables: the goal distance (log), the
iteration's eta, the tabu marks and the list of marked cells."""
PER_EDGE_BYTES = 4 + 8 + 8
"""Bytes an (n, m) entry: neighbour index (int32), T and T^alpha (float64)."""


def walk_store_steps(n_cells: int, n_free: int, ants: int) -> int:
    """Capacity of the shared walk store: what the ants could use (each at most every free
    cell), at most WALK_STORE_STEPS_PER_CELL a map cell, at least WALK_STORE_MIN_STEPS."""
    return min(ants * max(n_free, 1), max(WALK_STORE_STEPS_PER_CELL * n_cells,
                                          WALK_STORE_MIN_STEPS))


def colony_bytes(n_cells: int, n_moves: int, ants: int, n_free: int | None = None) -> int:
    """Upper bound of the bytes a colony run holds on a map of ``n_cells`` cells with
    ``n_moves`` offered moves: the (n, m) tables, the per-cell arrays, the walk store
    and the per-ant counters. ``n_free`` defaults to every cell free."""
    free = n_cells if n_free is None else n_free
    return (n_cells * (n_moves * PER_EDGE_BYTES + PER_CELL_BYTES)
            + walk_store_steps(n_cells, free, ants) + ants * (8 + 4 + 8))


def check_colony_memory(planner: str, grid: GridMap, n_moves: int, ants: int,
                        max_memory_mb: int) -> None:
    """Raise ColonyTooLarge when :func:`colony_bytes` exceeds ``max_memory_mb`` MiB."""
    n = grid.rows * grid.cols
    need = colony_bytes(n, n_moves, ants)
    if need > max_memory_mb * 2**20:
        raise ColonyTooLarge(
            f"{planner}: a {grid.cols}x{grid.rows} map with {n_moves} moves needs "
            f"{math.ceil(need / 2**20)} MiB for the colony, over max_memory_mb="
            f"{max_memory_mb}; use a smaller map, fewer moves (extended_moves=false) or "
            f"--set max_memory_mb={math.ceil(need / 2**20)} if the machine has the memory"
        )


SQRT2 = math.sqrt(2.0)
SQRT5 = math.sqrt(5.0)

DEPOSIT_ANT_SYSTEM = 0
DEPOSIT_REWARD_PENALTY = 1
DEPOSIT_ELITIST = 2

UNIT_MOVES: tuple[tuple[int, int], ...] = (
    (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1),
)
"""The 8 unit moves as (d_row, d_col), clockwise from north."""

LONG_MOVES: tuple[tuple[int, int], ...] = tuple(
    (dr, dc)
    for dr in range(-2, 3)
    for dc in range(-2, 3)
    if max(abs(dr), abs(dc)) == 2
)
"""The 16 jump moves with max(|d_row|, |d_col|) = 2: lengths 2, sqrt5, 2 sqrt2."""

FloatArr = npt.NDArray[np.float64]
IntArr = npt.NDArray[np.int32]


def move_table(moves: tuple[tuple[int, int], ...]) -> tuple[npt.NDArray[np.int64], IntArr]:
    """Offsets (m, 2) and exact length terms (m, 3) = (a, b, c) with len = a + b sqrt2 + c sqrt5."""
    offs = np.array(moves, dtype=np.int64).reshape(-1, 2)
    terms = np.zeros((len(moves), 3), dtype=np.int32)
    for i, (dr, dc) in enumerate(moves):
        sq = dr * dr + dc * dc
        if sq in (1, 4):
            terms[i, 0] = math.isqrt(sq)
        elif sq in (2, 8):
            terms[i, 1] = 1 if sq == 2 else 2
        elif sq == 5:
            terms[i, 2] = 1
        else:
            raise ValueError(f"move {(dr, dc)} has no exact length term")
    return offs, terms


def offered(moves: tuple[tuple[int, int], ...], allowed: npt.NDArray[np.uint8]
            ) -> tuple[tuple[int, int], ...]:
    """The moves whose mask entry is set, in order (the colony's tables hold only these)."""
    return tuple(m for m, a in zip(moves, allowed, strict=True) if a)


def flat_offsets(offsets: npt.NDArray[np.int64], cols: int) -> npt.NDArray[np.int64]:
    """Each move's change of flat index (d_row * cols + d_col)."""
    out: npt.NDArray[np.int64] = offsets[:, 0] * cols + offsets[:, 1]
    return out


def move_lengths(terms: IntArr) -> FloatArr:
    """Euclidean move lengths in cells from their exact terms."""
    t = terms.astype(np.float64)
    out: FloatArr = t[:, 0] + SQRT2 * t[:, 1] + SQRT5 * t[:, 2]
    return out


def neighbour_table(
    blocked: npt.NDArray[np.uint8],
    offsets: npt.NDArray[np.int64],
    allowed: npt.NDArray[np.uint8],
    rule: int,
) -> IntArr:
    """(n, m) flat index of the cell each move reaches, or -1 when the move is off the
    map, not allowed, or illegal under the corner rule. Allocated here, not in the
    kernel, so that tracemalloc sees it like every other table of the colony."""
    out = np.full((blocked.shape[0] * blocked.shape[1], offsets.shape[0]), -1, dtype=np.int32)
    _fill_neighbours(blocked, offsets, allowed, rule, out)
    return out


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _fill_neighbours(
    blocked: npt.NDArray[np.uint8],
    offsets: npt.NDArray[np.int64],
    allowed: npt.NDArray[np.uint8],
    rule: int,
    out: IntArr,
) -> None:
    rows, cols = blocked.shape
    nm = offsets.shape[0]
    for r in range(rows):
        for c in range(cols):
            if blocked[r, c]:
                continue
            for m in range(nm):
                if not allowed[m]:
                    continue
                r1 = r + offsets[m, 0]
                c1 = c + offsets[m, 1]
                if r1 < 0 or r1 >= rows or c1 < 0 or c1 >= cols:
                    continue
                if segment_free_kernel(blocked, r, c, r1, c1, rule):
                    out[r * cols + c, m] = r1 * cols + c1


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def roulette(weights: FloatArr, n: int) -> int:
    """Index drawn with probability weights[i] / sum(weights[:n]); uniform if the sum
    underflowed or is not finite."""
    total = 0.0
    for i in range(n):
        total += weights[i]
    if not (total > 0.0) or not math.isfinite(total):
        return min(int(np.random.random() * n), n - 1)
    x = np.random.random() * total
    acc = 0.0
    for i in range(n):
        acc += weights[i]
        if x < acc:
            return i
    return n - 1


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def reward_penalty_deposit(lengths: FloatArr, q: float) -> FloatArr:
    """The paper's reward-penalty increment Delta tau^k for every ant.

    Over this iteration's non-deadlock ants (finite length): L_b best, L_w worst,
    L_m mean, L_c their count. Cases: L_k = L_b -> Q/L_k (L_w + L_b)/(3 L_m) L_c;
    L_b < L_k < L_m -> Q/L_k; L_m <= L_k < L_w -> Q/(0.5 L_k L_c); L_k = L_w ->
    Q/(L_k L_c). An ant equal to both L_b and L_w takes the L_b case; deadlocked
    ants (inf) get 0.
    """
    n = lengths.shape[0]
    out = np.zeros(n, dtype=np.float64)
    lb = math.inf
    lw = -math.inf
    total = 0.0
    lc = 0
    for k in range(n):
        lk = lengths[k]
        if math.isfinite(lk):
            lb = min(lb, lk)
            lw = max(lw, lk)
            total += lk
            lc += 1
    if lc == 0:
        return out
    lm = total / lc
    for k in range(n):
        lk = lengths[k]
        if not math.isfinite(lk):
            continue
        if lk == lb:
            out[k] = q / lk * (lw + lb) / (3.0 * lm) * lc
        elif lk == lw:
            out[k] = q / (lk * lc)
        elif lk < lm:
            out[k] = q / lk
        else:
            out[k] = q / (0.5 * lk * lc)
    return out


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _deposits(lengths: FloatArr, q: float, mode: int, elite_weight: float) -> FloatArr:
    n = lengths.shape[0]
    if mode == DEPOSIT_REWARD_PENALTY:
        return reward_penalty_deposit(lengths, q)
    out = np.zeros(n, dtype=np.float64)
    best = -1
    for k in range(n):
        if math.isfinite(lengths[k]):
            out[k] = q / lengths[k]
            if best < 0 or lengths[k] < lengths[best]:
                best = k
    if mode == DEPOSIT_ELITIST and best >= 0:
        out[best] += elite_weight * q / lengths[best]
    return out


WALK_DONE = -1
"""colony_iteration: every ant deadlocked."""
WALK_OVER_BUDGET = -2
"""colony_iteration: the step budget ran out before every ant had walked (nothing deposited)."""


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def colony_iteration(
    nbr: IntArr,
    terms: IntArr,
    flat_off: npt.NDArray[np.int64],
    tau: FloatArr,
    tau_a: FloatArr,
    scale: FloatArr,
    eta_cell: FloatArr,
    eta_move: FloatArr,
    turn: FloatArr,
    start: int,
    goal: int,
    alpha: float,
    rho: float,
    q: float,
    cell_m: float,
    deposit_mode: int,
    elite_weight: float,
    seed: int,
    store: npt.NDArray[np.uint8],
    first: npt.NDArray[np.int64],
    steps: IntArr,
    lengths: FloatArr,
    visited: npt.NDArray[np.uint8],
    touched: IntArr,
    backtrack: bool,
    counters: npt.NDArray[np.int64],
) -> int:
    """Walk every ant once (tabu list, no revisits; an ant with no legal unvisited
    neighbour is deadlocked), evaporate, deposit, and return the iteration-best ant
    (WALK_DONE when every ant deadlocked, WALK_OVER_BUDGET when the step budget ran out:
    then nothing is deposited, and the ants that arrived before it have their lengths,
    the others inf).

    Ant k's moves go to ``store[first[k]:first[k] + steps[k]]`` (its cells are ``start``
    plus the moves' ``flat_off``), its length in metres to ``lengths[k]`` (inf when
    deadlocked). The ants share the store in order; one that reaches its end stops as
    deadlocked. ``counters`` = [steps walked so far, step budget, walk store cut-offs]:
    each move or backtrack counts one step. ``tau`` holds T, ``tau_a`` T^alpha,
    ``scale[0]`` the common factor. With ``backtrack`` a stuck ant steps back to the
    previous cell instead of stopping (the dead end stays on its tabu list); it
    deadlocks only at the start.
    """
    np.random.seed(seed)
    n_ants = first.shape[0]
    cap = store.shape[0]
    n_cells = visited.shape[0]
    nm = nbr.shape[1]
    cand = np.empty(nm, dtype=np.int64)
    w = np.empty(nm, dtype=np.float64)
    walked = counters[0]
    budget = counters[1]
    at = 0
    for k in range(n_ants):
        cur = start
        prev = -1
        visited[cur] = 1
        touched[0] = cur
        n_touched = 1
        first[k] = at
        room = cap - at
        n = 0
        ta = 0
        tb = 0
        tc = 0
        reached = cur == goal
        while not reached and n < n_cells:
            if walked >= budget:
                for i in range(n_touched):
                    visited[touched[i]] = 0
                for kk in range(k, n_ants):  # not walked (or cut short) this iteration
                    lengths[kk] = math.inf
                    steps[kk] = 0
                counters[0] = walked
                return WALK_OVER_BUDGET
            nc = 0
            goal_slot = -1
            best_h = 0.0
            for mi in range(nm):
                j = nbr[cur, mi]
                if j < 0 or visited[j]:
                    continue
                ec = eta_cell[j]
                if ec < 0.0:
                    goal_slot = nc
                    w[nc] = 0.0
                else:
                    h = ec * eta_move[mi] * turn[prev + 1, mi]
                    best_h = max(best_h, h)
                    w[nc] = tau_a[cur, mi] * h
                cand[nc] = mi
                nc += 1
            if nc == 0:
                if not backtrack or n == 0:
                    break
                walked += 1
                n -= 1
                mi = int(store[at + n])
                ta -= terms[mi, 0]
                tb -= terms[mi, 1]
                tc -= terms[mi, 2]
                cur -= flat_off[mi]
                prev = int(store[at + n - 1]) if n > 0 else -1
                continue
            if n >= room:
                counters[2] += 1
                break
            if goal_slot >= 0:
                w[goal_slot] = tau_a[cur, cand[goal_slot]] * (best_h if best_h > 0.0 else 1.0)
            mi = cand[roulette(w, nc)]
            walked += 1
            cur = nbr[cur, mi]
            visited[cur] = 1
            touched[n_touched] = cur
            n_touched += 1
            store[at + n] = mi
            n += 1
            ta += terms[mi, 0]
            tb += terms[mi, 1]
            tc += terms[mi, 2]
            prev = mi
            reached = cur == goal
        steps[k] = n
        at += n
        for i in range(n_touched):
            visited[touched[i]] = 0
        if reached:
            lengths[k] = (ta + tb * SQRT2 + tc * SQRT5) * cell_m
        else:
            lengths[k] = math.inf
    counters[0] = walked
    delta = _deposits(lengths, q, deposit_mode, elite_weight)
    scale[0] *= 1.0 - rho
    s = scale[0]
    best = WALK_DONE
    for k in range(n_ants):
        if not math.isfinite(lengths[k]):
            continue
        if best < 0 or lengths[k] < lengths[best]:
            best = k
        if delta[k] == 0.0:
            continue
        add = delta[k] / s
        c = start
        for i in range(first[k], first[k] + steps[k]):
            mi = int(store[i])
            tau[c, mi] += add
            tau_a[c, mi] = tau[c, mi] ** alpha
            c += flat_off[mi]
    if s < 1e-200:
        for c in range(tau.shape[0]):
            for mi in range(nm):
                tau[c, mi] *= s
                tau_a[c, mi] = tau[c, mi] ** alpha
        scale[0] = 1.0
    return best


@dataclass(frozen=True)
class ColonyOutcome:
    """Best raw ant path of a run, with its convergence record and what bounded it:
    ``walk_store_cutoffs`` ants stopped by the walk store, ``stopped`` "" or why the run
    ended before ``iterations`` iterations, ``ant_steps`` the steps walked."""

    cells: tuple[Cell, ...]
    length_m: float
    iterations: int
    convergence: tuple[float, ...]
    arrivals: int
    walk_store_cutoffs: int = 0
    stopped: str = ""
    ant_steps: int = 0


EtaSchedule = Callable[[int], FloatArr]
"""Iteration K_c (1-based) -> eta_cell^beta per flat cell (negative at the goal)."""


def run_colony(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    planner: str,
    nbr: IntArr,
    terms: IntArr,
    offsets: npt.NDArray[np.int64],
    tau: FloatArr,
    eta_cell: EtaSchedule,
    eta_move: FloatArr,
    turn: FloatArr,
    iterations: int,
    ants: int,
    alpha: float,
    rho: float,
    q: float,
    deposit_mode: int,
    elite_weight: float,
    kernel_seed: int,
    cancel: CancelToken | None,
    rescore: Callable[[tuple[Cell, ...]], float] | None = None,
    backtrack: bool = False,
    max_ant_steps: int = 1_000_000_000,
) -> ColonyOutcome:
    """Run ``iterations`` colony iterations, checking the cancel token between them.

    ``tau`` is the initial pheromone (n, m), taken over and updated in place; ``offsets``
    the (m, 2) moves of ``nbr``'s columns. ``iterations`` in the outcome is the 1-based
    iteration at which the best length reached its final value; ``convergence`` the
    best-so-far length (m) per iteration (inf before any ant arrived). Raises
    NoPathFound when no ant ever arrived, PlannerTimedOut when ``max_ant_steps`` ran out
    before any did (with a path, the run stops there and says so in ``stopped``).
    With ``rescore`` (cells -> length in m, e.g. after node optimisation), every
    arriving ant's distinct path is scored by it and the best-scored one is kept;
    the colony's own deposits still use the raw lengths.
    """
    if nbr.shape[1] > 256:
        raise ValueError(f"{planner}: {nbr.shape[1]} moves; the walk store holds a move in a byte")
    cols = grid.cols
    n_cells = grid.rows * cols
    n_free = int(np.count_nonzero(~grid.occupancy))
    s_flat = start[0] * cols + start[1]
    g_flat = goal[0] * cols + goal[1]
    flat_off = flat_offsets(offsets, cols)
    tau_a = tau**alpha
    scale = np.ones(1, dtype=np.float64)
    store = np.empty(walk_store_steps(n_cells, n_free, ants), dtype=np.uint8)
    first = np.zeros(ants, dtype=np.int64)
    steps = np.zeros(ants, dtype=np.int32)
    lengths = np.empty(ants, dtype=np.float64)
    visited = np.zeros(n_cells, dtype=np.uint8)
    touched = np.empty(n_cells, dtype=np.int32)
    counters = np.array([0, max_ant_steps, 0], dtype=np.int64)
    best_len = math.inf
    best_path: npt.NDArray[np.int64] | None = None
    best_iter = 0
    arrivals = 0
    stopped = ""
    curve: list[float] = []

    def walk_cells(a: int) -> npt.NDArray[np.int64]:
        mv = store[first[a]: first[a] + steps[a]]
        out = np.empty(mv.size + 1, dtype=np.int64)
        out[0] = s_flat
        np.cumsum(flat_off[mv], out=out[1:])
        out[1:] += s_flat
        return out

    for it in range(1, iterations + 1):
        check_cancel(cancel, planner)
        k = colony_iteration(
            nbr, terms, flat_off, tau, tau_a, scale, eta_cell(it), eta_move, turn, s_flat,
            g_flat, alpha, rho, q, grid.cell_m, deposit_mode, elite_weight,
            (kernel_seed * 1_000_003 + it) % (2**32), store, first, steps, lengths, visited,
            touched, backtrack, counters,
        )
        over = k == WALK_OVER_BUDGET
        if over:  # the ants that arrived before the budget ran out still count
            stopped = (f"max_ant_steps={max_ant_steps} ran out in iteration {it} of "
                       f"{iterations}")
            finite = np.flatnonzero(np.isfinite(lengths))
            k = int(finite[np.argmin(lengths[finite])]) if finite.size else WALK_DONE
        if k >= 0:
            arrived = np.flatnonzero(np.isfinite(lengths))
            arrivals += int(arrived.size)
            if rescore is None:
                if lengths[k] < best_len:
                    best_len = float(lengths[k])
                    best_path = walk_cells(k)
                    best_iter = it
            else:
                seen: set[bytes] = set()
                for a in arrived:
                    key = store[first[a]: first[a] + steps[a]].tobytes()
                    if key in seen:
                        continue
                    seen.add(key)
                    flat = walk_cells(int(a))
                    score = rescore(tuple((int(f) // cols, int(f) % cols) for f in flat))
                    if score < best_len:
                        best_len = score
                        best_path = flat
                        best_iter = it
        curve.append(best_len)
        if over:
            break
    if best_path is None:
        where = (f"goal {goal[1]},{goal[0]} (COL,ROW) from start {start[1]},{start[0]}")
        if stopped:
            raise PlannerTimedOut(
                f"{planner}: no ant reached {where} before {stopped} "
                f"({ants} ants); raise max_ant_steps, or lower iterations or ants"
            )
        raise NoPathFound(
            f"{planner}: no ant reached {where} in {iterations} iterations of {ants} ants"
        )
    cells = tuple((int(f) // cols, int(f) % cols) for f in best_path)
    return ColonyOutcome(cells, best_len, best_iter, tuple(curve), arrivals,
                         int(counters[2]), stopped, int(counters[0]))


def kernel_seed_from(rng: np.random.Generator | None) -> int:
    """Seed for the compiled kernels' generator, drawn from the planner's generator."""
    gen = rng if rng is not None else np.random.default_rng()
    return int(gen.integers(2**31))


def user_seed_of(rng: np.random.Generator | None) -> int | None:
    """The integer that seeded rng's SeedSequence (what run_planner got as ``seed``),
    or None. It reproduces the run only when the generator was fresh."""
    if rng is None:
        return None
    seq = getattr(rng.bit_generator, "seed_seq", None)
    entropy = getattr(seq, "entropy", None)
    return entropy if isinstance(entropy, int) else None


def colony_result(
    planner: str,
    grid: GridMap,
    outcome: ColonyOutcome,
    t0: float,
    rule: CornerRule,
    *,
    optimise: OptimiseMethod | None,
    rng: np.random.Generator | None,
    kernel_seed: int,
    corridor_radius: int = 2,
    corridor_passes: int = 2,
    candidates: Sequence[tuple[str, Sequence[Cell]]] = (),
) -> PlanResult:
    """PlanResult of a colony run: optimised (when asked) or raw best path, the raw ant
    path in ``raw_cells``, seeds recorded.

    ``candidates``: (source, legal cell path) pairs beside the ants' best path, optimised
    the same way; the shortest of all is reported (the ants' on ties) and
    ``extra["final_source"]`` says whose it is (``"ants"`` or the source's name). The
    candidates are optimised first; a corridor optimisation of the ants' path then looks
    only for paths at most as long as the best of them, so ``candidate_lengths_m["ants"]``
    is the greedy sweep's length when the ants cannot win."""

    def opt(cells: Sequence[Cell], bound: float | None = None) -> tuple[Cell, ...]:
        if not optimise:
            return tuple(cells)
        return optimise_nodes(grid, cells, rule, optimise, corridor_radius=corridor_radius,
                              corridor_passes=corridor_passes, corridor_bound=bound)

    others = [(name, opt(path)) for name, path in candidates]
    to_beat = min((path_length_cells(o) for _, o in others), default=None)
    cells = opt(outcome.cells, None if to_beat is None else to_beat + 1e-9)
    source = "ants"
    lengths = {"ants": path_length_cells(cells) * grid.cell_m}
    for name, other in others:
        lengths[name] = path_length_cells(other) * grid.cell_m
        if lengths[name] < lengths[source] - 1e-9:
            cells, source = other, name
    extra: dict[str, object] = {}
    if candidates:
        extra = {"final_source": source, "candidate_lengths_m": lengths}
    return make_result(
        planner,
        grid,
        cells,
        t0,
        rule,
        seed=user_seed_of(rng),
        iterations=outcome.iterations,
        convergence=outcome.convergence,
        raw_cells=outcome.cells,
        extra={
            "kernel_seed": kernel_seed,
            "arrivals": outcome.arrivals,
            "ant_steps": outcome.ant_steps,
            "walk_store_cutoffs": outcome.walk_store_cutoffs,
            **({"stopped": outcome.stopped} if outcome.stopped else {}),
            "node_optimisation": optimise or "none",
            **extra,
        },
    )


def trivial_result(
    planner: str, grid: GridMap, start: Cell, t0: float, rule: CornerRule,
    rng: np.random.Generator | None,
) -> PlanResult:
    """The one-cell plan when start equals goal."""
    return make_result(
        planner, grid, (start,), t0, rule, seed=user_seed_of(rng), iterations=0,
        raw_cells=(start,),
    )


def unit_turn_table(n_moves: int) -> FloatArr:
    """A turn factor of 1 everywhere: no heading term."""
    return np.ones((n_moves + 1, n_moves), dtype=np.float64)
