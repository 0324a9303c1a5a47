"""Basic Theta*, any-angle search on the grid (Nash, Daniel, Koenig, Felner, AAAI 2007).

Not in the paper; docs/method.md#any-angle-references lists it with the visibility
bound as a reference for every length. Expansion follows the 8-neighbourhood with
diagonals legal by the corner rule; when the parent of the expanded node sees a neighbour
(:func:`stack.nav.segment.segment_free_kernel` under the same rule) the neighbour is
relaxed from the parent ("path 2"), else from the node. Euclidean heuristic. The
path's vertices are cell centres joined by segments legal under the rule; it is
not guaranteed shortest. Tie-breaking as in :mod:`stack.nav.planners._search`;
the cancel token is checked before the search and every
``cancel_check_expansions`` expansions.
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
from stack.nav.planners._search import FOUND, SearchState, drive, theta_chunk


class ThetaStarParams(Params):
    """Parameters of Theta*."""

    corner_rule: CornerRule = "strict"
    cancel_check_expansions: int = Field(default=16384, gt=0)


def theta_star(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: ThetaStarParams | None = None,
    rng: np.random.Generator | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Any-angle path by basic Theta*; vertices are cell centres."""
    t0 = time.perf_counter()
    p = params or ThetaStarParams()
    check_endpoints(grid, start, goal)
    code = rule_code(p.corner_rule)
    blocked = grid.blocked_u8
    cols = grid.cols
    s_id = start[0] * cols + start[1]
    g_id = goal[0] * cols + goal[1]
    state = SearchState.new(grid.rows * cols)
    state.seed(s_id, math.hypot(goal[0] - start[0], goal[1] - start[1]))

    def step(budget: int) -> int:
        return int(
            theta_chunk(
                blocked,
                g_id,
                code,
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

    status = drive(step, p.cancel_check_expansions, cancel, "theta_star")
    if status != FOUND:
        raise NoPathFound(
            f"theta_star: goal {goal[1]},{goal[0]} (COL,ROW) is unreachable from start "
            f"{start[1]},{start[0]} under corner rule {p.corner_rule!r} on map "
            f"{grid.name!r} ({state.expanded} cells searched)"
        )
    cells = [(i // cols, i % cols) for i in state.chain(g_id)]
    return make_result(
        "theta_star", grid, cells, t0, p.corner_rule, extra={"expanded": state.expanded}
    )


THETA_STAR = register(
    PlannerSpec(
        name="theta_star",
        params=ThetaStarParams,
        fn=theta_star,
        stochastic=False,
        summary="basic Theta* any-angle search, line of sight under the corner rule",
    )
)
