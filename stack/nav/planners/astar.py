"""A* and Dijkstra on the 8-neighbourhood (docs/method.md#a-star-and-dijkstra), and A*
on the larger 2^k neighbourhoods (:func:`neighbourhood_astar`).

Moves cost 1 (orthogonal) and sqrt2 (diagonal) times ``cell_m``; a diagonal is legal
by the corner rule (strict: both orthogonal cells free; no_squeeze: one of them;
cut_corners: always, as :func:`stack.nav.segment.segment_free_kernel` decides for
adjacent centres). A* uses the octile heuristic, Dijkstra none; both return an
optimal path. Tie-breaking, fixed: smaller f, then larger g, then earlier
insertion; neighbours are generated N, NE, E, SE, S, SW, W, NW. The cancel token is
checked before the search and every ``cancel_check_expansions`` expansions.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydantic import Field

from stack.errors import NoPathFound
from stack.nav.grid import Cell, CornerRule, GridMap, rule_code
from stack.nav.interfaces import (
    CancelToken,
    Params,
    PlannerSpec,
    PlanResult,
    check_endpoints,
    make_result,
)
from stack.nav.planners import register
from stack.nav.planners._search import (
    FOUND,
    H_EUCLIDEAN,
    H_OCTILE,
    UNIT_MOVES,
    MoveTable,
    SearchState,
    drive,
    moves_astar_chunk,
    octile,
)


class GridSearchParams(Params):
    """Parameters of the exact 8-neighbour searches."""

    corner_rule: CornerRule = "strict"
    cancel_check_expansions: int = Field(default=65536, gt=0)


def _search(
    name: str,
    grid: GridMap,
    start: Cell,
    goal: Cell,
    params: GridSearchParams,
    cancel: CancelToken | None,
    h_weight: float,
) -> PlanResult:
    t0 = time.perf_counter()
    check_endpoints(grid, start, goal)
    rule = params.corner_rule
    code = rule_code(rule)
    blocked = grid.blocked_u8
    cols = grid.cols
    s_id = start[0] * cols + start[1]
    g_id = goal[0] * cols + goal[1]
    state = SearchState.new(grid.rows * cols)
    state.seed(s_id, h_weight * octile(start[0], start[1], goal[0], goal[1]))

    mv = UNIT_MOVES

    def step(budget: int) -> int:
        return int(
            moves_astar_chunk(
                blocked,
                g_id,
                code,
                mv.dr,
                mv.dc,
                mv.cost,
                mv.kind,
                H_OCTILE,
                h_weight,
                state.g,
                state.f,
                state.seq,
                state.parent,
                state.closed,
                state.heap,
                state.pos,
                state.st,
                budget,
            )
        )

    status = drive(step, params.cancel_check_expansions, cancel, name)
    if status != FOUND:
        raise NoPathFound(
            f"{name}: goal {goal[1]},{goal[0]} (COL,ROW) is unreachable from start "
            f"{start[1]},{start[0]} under corner rule {rule!r} on map {grid.name!r} "
            f"({state.expanded} cells searched)"
        )
    cells = [(i // cols, i % cols) for i in state.chain(g_id)]
    return make_result(name, grid, cells, t0, rule, extra={"expanded": state.expanded})


def astar(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: GridSearchParams | None = None,
    rng: np.random.Generator | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Optimal 8-neighbour path by A* with the octile heuristic."""
    return _search("astar", grid, start, goal, params or GridSearchParams(), cancel, 1.0)


def dijkstra(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: GridSearchParams | None = None,
    rng: np.random.Generator | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Optimal 8-neighbour path by Dijkstra (A* with a zero heuristic)."""
    return _search("dijkstra", grid, start, goal, params or GridSearchParams(), cancel, 0.0)


def neighbourhood(n: int) -> tuple[tuple[int, int], ...]:
    """The 2^k neighbourhood with n = 8, 16 or 32 moves (Rivera, Hernandez, Hormazabal,
    Baier, "The 2^k Neighborhoods for Grid Path Planning", JAIR 67, 2020): the moves
    (d_row, d_col) with max(|d_row|, |d_col|) <= 1, 2 or 3 whose components have no
    common divisor, so no move is a repeat of a shorter one."""
    reach = {8: 1, 16: 2, 32: 3}.get(n)
    if reach is None:
        raise ValueError(f"neighbourhood of {n} moves: use 8, 16 or 32")
    return tuple((dr, dc) for dr in range(-reach, reach + 1) for dc in range(-reach, reach + 1)
                 if (dr, dc) != (0, 0) and math.gcd(dr, dc) == 1)


def neighbourhood_astar(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    moves: int = 16,
    corner_rule: CornerRule = "strict",
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Shortest path over the ``moves``-neighbourhood (8, 16 or 32), each move costing
    its Euclidean length and legal when its segment is under the corner rule; A* with the
    Euclidean heuristic, so exact. It contains the 8 unit moves, so it is never longer
    than A*'s path."""
    t0 = time.perf_counter()
    check_endpoints(grid, start, goal)
    mv = MoveTable.of(neighbourhood(moves))
    code = rule_code(corner_rule)
    blocked = grid.blocked_u8
    cols = grid.cols
    s_id = start[0] * cols + start[1]
    g_id = goal[0] * cols + goal[1]
    state = SearchState.new(grid.rows * cols)
    state.seed(s_id, math.hypot(goal[0] - start[0], goal[1] - start[1]))
    name = f"astar{moves}"

    def step(budget: int) -> int:
        return int(moves_astar_chunk(blocked, g_id, code, mv.dr, mv.dc, mv.cost, mv.kind,
                                     H_EUCLIDEAN, 1.0, state.g, state.f, state.seq,
                                     state.parent, state.closed, state.heap, state.pos,
                                     state.st, budget))

    if drive(step, 65536, cancel, name) != FOUND:
        raise NoPathFound(
            f"{name}: goal {goal[1]},{goal[0]} (COL,ROW) is unreachable from start "
            f"{start[1]},{start[0]} under corner rule {corner_rule!r} on map {grid.name!r}"
        )
    cells = [(i // cols, i % cols) for i in state.chain(g_id)]
    return make_result(name, grid, cells, t0, corner_rule, extra={"expanded": state.expanded})


ASTAR = register(
    PlannerSpec(
        name="astar",
        params=GridSearchParams,
        fn=astar,
        stochastic=False,
        summary="exact 8-neighbour A*, octile heuristic, corner rule by parameter",
    )
)
DIJKSTRA = register(
    PlannerSpec(
        name="dijkstra",
        params=GridSearchParams,
        fn=dijkstra,
        stochastic=False,
        summary="exact 8-neighbour Dijkstra, corner rule by parameter",
    )
)
