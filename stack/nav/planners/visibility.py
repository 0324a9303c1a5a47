"""Exact shortest paths over visibility graphs: the lower bounds for every length.

``visibility``: the shortest path in the continuous free space, the union of the
free cells' closed squares with the map border as a wall. It is a continuous-space
bound that may touch obstacle corners and edges (cut_corners semantics between
arbitrary points). A shortest path in a polygonal domain bends only at reflex
vertices of the domain, so the graph's vertices are the start and goal centres and
the grid vertices where the blocked region (border included) has a convex corner:
exactly one of the four cells around the vertex blocked, or two diagonally
opposite ones. An edge is a segment inside the free space, tested exactly by
:func:`stack.nav.planners._search.open_segment_free`. Its result has
``cells = (start, goal)`` and the polyline in ``path_m``; grid vertex (vr, vc)
maps to x = origin_x + vc * cell_m, y = origin_y + (rows - vr) * cell_m.

``centre_visibility``: the shortest path whose vertices are free cell centres and
whose segments are legal under the corner rule (default strict), over the
complete visibility graph of free centres: the best any node-optimised grid path
(such as the ant planners' after node optimisation) can reach.

Both run A* with the Euclidean heuristic (consistent, so exact), testing an edge
lazily only when it would lower its end's g. Tie-breaking as in
:mod:`stack.nav.planners._search`; the cancel token is checked before the search
and every ``cancel_check_expansions`` expansions.
"""

from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np
import numpy.typing as npt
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
from stack.nav.planners._search import FOUND, SearchState, drive, visgraph_chunk


class VisibilityParams(Params):
    """Parameters of the continuous bound; its corner rule is cut_corners by definition."""

    corner_rule: Literal["cut_corners"] = "cut_corners"
    cancel_check_expansions: int = Field(default=256, gt=0)


class CentreVisibilityParams(Params):
    """Parameters of the centre-vertex visibility search."""

    corner_rule: CornerRule = "strict"
    cancel_check_expansions: int = Field(default=256, gt=0)


def convex_corners(grid: GridMap) -> npt.NDArray[np.int64]:
    """Grid vertices (vr, vc), 0 <= vr <= rows, 0 <= vc <= cols, at convex corners of
    the blocked region (the border counts as blocked), in row-major order."""
    pad = np.ones((grid.rows + 2, grid.cols + 2), dtype=bool)
    pad[1:-1, 1:-1] = grid.occupancy
    nw = pad[:-1, :-1]
    ne = pad[:-1, 1:]
    sw = pad[1:, :-1]
    se = pad[1:, 1:]
    count = nw.astype(np.int8) + ne + sw + se
    pinch = (count == 2) & ((nw & se) | (ne & sw))
    vr, vc = np.nonzero((count == 1) | pinch)
    return np.stack([vr, vc], axis=1).astype(np.int64)


def _run(
    name: str,
    grid: GridMap,
    px: npt.NDArray[np.int64],
    py: npt.NDArray[np.int64],
    mode: int,
    rule: CornerRule,
    budget: int,
    cancel: CancelToken | None,
    start: Cell,
    goal: Cell,
) -> tuple[list[int], int]:
    """Search from point 0 to point 1; the vertex ids of the path and the expansions."""
    state = SearchState.new(px.shape[0])
    state.seed(0, 0.5 * math.hypot(px[1] - px[0], py[1] - py[0]))
    blocked = grid.blocked_u8
    code = rule_code(rule)

    def step(b: int) -> int:
        return int(
            visgraph_chunk(
                blocked,
                px,
                py,
                1,
                mode,
                code,
                state.g,
                state.f,
                state.seq,
                state.parent,
                state.closed,
                state.heap,
                state.pos,
                state.st,
                b,
                math.inf,
            )
        )

    status = drive(step, budget, cancel, name)
    if status != FOUND:
        raise NoPathFound(
            f"{name}: goal {goal[1]},{goal[0]} (COL,ROW) is unreachable from start "
            f"{start[1]},{start[0]} under corner rule {rule!r} on map {grid.name!r} "
            f"({state.expanded} vertices searched)"
        )
    return state.chain(1), state.expanded


def visibility(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: VisibilityParams | None = None,
    rng: np.random.Generator | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Exact continuous-space shortest path between the start and goal centres."""
    t0 = time.perf_counter()
    p = params or VisibilityParams()
    check_endpoints(grid, start, goal)
    corners = convex_corners(grid)
    px = np.concatenate([[2 * start[1] + 1, 2 * goal[1] + 1], 2 * corners[:, 1]]).astype(np.int64)
    py = np.concatenate([[2 * start[0] + 1, 2 * goal[0] + 1], 2 * corners[:, 0]]).astype(np.int64)
    if start == goal:
        ids, expanded = [0, 1], 0
    else:
        ids, expanded = _run(
            "visibility",
            grid,
            px,
            py,
            1,
            "cut_corners",
            p.cancel_check_expansions,
            cancel,
            start,
            goal,
        )
    vx = px[ids].astype(np.float64) / 2.0
    vy = py[ids].astype(np.float64) / 2.0
    path_m = np.stack(
        [grid.origin[0] + vx * grid.cell_m, grid.origin[1] + (grid.rows - vy) * grid.cell_m],
        axis=1,
    )
    length_m = float(np.hypot(*np.diff(path_m, axis=0).T).sum())
    return PlanResult(
        planner="visibility",
        cells=(start, goal),
        path_m=path_m,
        length_m=length_m,
        turning_points=len(ids) - 2,
        elapsed_s=time.perf_counter() - t0,
        corner_rule="cut_corners",
        extra={
            "vertices_grid": tuple((float(y), float(x)) for y, x in zip(vy, vx, strict=True)),
            "graph_vertices": int(px.shape[0]),
            "expanded": expanded,
        },
    )


def centre_visibility(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: CentreVisibilityParams | None = None,
    rng: np.random.Generator | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Exact shortest path with free cell centres as vertices, legal under the rule."""
    t0 = time.perf_counter()
    p = params or CentreVisibilityParams()
    check_endpoints(grid, start, goal)
    if start == goal:
        return make_result("centre_visibility", grid, [start], t0, p.corner_rule)
    fr, fc = np.nonzero(~grid.occupancy)
    rest = ~(((fr == start[0]) & (fc == start[1])) | ((fr == goal[0]) & (fc == goal[1])))
    rr = np.concatenate([[start[0], goal[0]], fr[rest]]).astype(np.int64)
    cc = np.concatenate([[start[1], goal[1]], fc[rest]]).astype(np.int64)
    ids, expanded = _run(
        "centre_visibility",
        grid,
        2 * cc + 1,
        2 * rr + 1,
        0,
        p.corner_rule,
        p.cancel_check_expansions,
        cancel,
        start,
        goal,
    )
    cells = [(int(rr[i]), int(cc[i])) for i in ids]
    return make_result(
        "centre_visibility",
        grid,
        cells,
        t0,
        p.corner_rule,
        extra={"graph_vertices": int(rr.shape[0]), "expanded": expanded},
    )


VISIBILITY = register(
    PlannerSpec(
        name="visibility",
        params=VisibilityParams,
        fn=visibility,
        stochastic=False,
        summary="exact continuous any-angle shortest path (corner-touching lower bound)",
    )
)
CENTRE_VISIBILITY = register(
    PlannerSpec(
        name="centre_visibility",
        params=CentreVisibilityParams,
        fn=centre_visibility,
        stochastic=False,
        summary="exact shortest centre-to-centre path legal under the corner rule",
    )
)
