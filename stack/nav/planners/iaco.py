"""The paper's improved ant colony (IACO), each improvement switchable for ablation.

On top of the ant system of :mod:`stack.nav.planners.aco` (tabu list, deadlocked ants
deposit nothing, evaporation rho), with the reading of each gap in docs/method.md#iaco:

1. ``extended_moves``: 24 neighbours, step lengths {1, sqrt2, 2, sqrt5, 2 sqrt2}. The
   8 unit moves are always offered; the 16 jump moves only when their direction lies
   in the goal quadrant R_s, from the paper's case table on start S and goal E in the
   paper's axes (x = column, y up = -row). ``quadrant_includes_axes`` (default) counts
   the two bounding axes as part of the quadrant; off, a move's quadrant is given by
   the same half-open case table. Every move must pass the corner rule.
2. ``distance_pheromone_init``: tau_ij(0) = c + 1/d(i,j), d the move length (default)
   or, with ``pheromone_init_distance="goal"``, the distance from j to the goal
   (clipped at 1 cell). Off: tau_ij(0) = c.
3. ``reward_penalty``: the paper's four-case increment Delta tau^k (see
   :func:`stack.nav.planners._ants.reward_penalty_deposit`). Off: Q / L_k.
4. ``adaptive_heuristic``: eta_ij = 1 / d_jE^sigma, sigma = exp(-3 K_c / K), K_c the
   1-based iteration; at the goal the largest finite candidate heuristic. Off:
   eta_ij = 1 / d_ij.
5. ``node_optimisation``: after the run, the best ant path is shortened by
   :func:`stack.nav.path_opt.optimise_nodes` (``greedy``, the paper's sweep, by
   default). The reported length is the optimised one; the raw ant path is kept in
   ``PlanResult.raw_cells``.
   Option ``select_optimised`` (off by default, not in the paper): every arriving
   ant's path is node-optimised and the run keeps the shortest optimised path
   instead of optimising only the shortest raw path; ``convergence`` then records
   optimised lengths.
   Option ``deadlock_backtrack`` (the rule of docs/method.md#deadlock stops the ant): a
   stuck ant steps back instead, the dead end staying tabu. Large maps need it: on
   256x256 at 20% no ant of the paper's colony reaches the goal.

Three registry names (docs/method.md#iaco-as-shipped): ``iaco`` (the default) and its
alias ``iaco_general`` add three decisions beyond the paper so that it holds on maps it
was not tuned on: ``deadlock_backtrack=true``, ``optimisation_method="corridor"`` (an
exact centre-visibility search inside a corridor around the path,
:func:`stack.nav.path_opt.corridor_optimise`) and ``exact_candidate="astar32"`` (the
shortest path over the 32-neighbourhood, never longer than A*'s, optimised the same way,
competes with the ants' path; the shorter is reported, ``extra["final_source"]`` says
whose). ``iaco_paper`` is the paper as written (greedy sweep, stuck ants stop, nothing
but the ants' path): the paper's experiments use it. All take every parameter; only the
defaults differ.

Pheromone is per directed edge (cell, move index).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Literal

import numpy as np
from pydantic import Field

from stack.nav.grid import Cell, CornerRule, GridMap, rule_code
from stack.nav.interfaces import (
    CancelToken,
    GlobalPlanner,
    PlannerSpec,
    PlanResult,
    check_endpoints,
    path_length_cells,
)
from stack.nav.path_opt import OptimiseMethod, optimise_nodes
from stack.nav.planners import _ants, register
from stack.nav.planners.astar import GridSearchParams, astar, neighbourhood_astar

ExactCandidate = Literal["none", "astar", "astar16", "astar32"]

NAME = "iaco"
PAPER_NAME = "iaco_paper"
GENERAL_NAME = "iaco_general"


class IacoParams(_ants.ColonyParams):
    """IACO parameters: the paper's table values, one switch per improvement, and the
    three decisions beyond the paper, on (docs/method.md#iaco-as-shipped)."""

    pheromone_c: float = Field(1.0, gt=0, description="c in tau_ij(0) = c + 1/d(i,j)")
    extended_moves: bool = True
    quadrant_includes_axes: bool = True
    distance_pheromone_init: bool = True
    pheromone_init_distance: Literal["move", "goal"] = "move"
    reward_penalty: bool = True
    adaptive_heuristic: bool = True
    node_optimisation: bool = True
    optimisation_method: OptimiseMethod = "corridor"
    select_optimised: bool = False
    deadlock_backtrack: bool = True
    exact_candidate: ExactCandidate = Field(
        "astar32", description="with node_optimisation: the path of this exact search (A* "
        "on the 8-, 16- or 32-neighbourhood), optimised the same way, competes with the "
        "ants' best; the shorter is reported")


class IacoPaperParams(IacoParams):
    """The paper as written: greedy node sweep, stuck ants stop, the ants' path only."""

    optimisation_method: OptimiseMethod = "greedy"
    deadlock_backtrack: bool = False
    exact_candidate: ExactCandidate = "none"


class IacoGeneralParams(IacoParams):
    """``iaco_general``: the default's parameters under the name earlier releases gave
    the decisions beyond the paper (docs/method.md#iaco-as-shipped)."""


def goal_quadrant(start: Cell, goal: Cell) -> int:
    """R_s (1..4) by the paper's case table, 0 when goal equals start.

    Paper axes: E_x - S_x = goal col - start col; E_y - S_y = start row - goal row
    (grid rows grow downward, the paper's y grows upward).
    """
    dx = goal[1] - start[1]
    dy = start[0] - goal[0]
    if dx > 0 and dy >= 0:
        return 1
    if dx <= 0 and dy > 0:
        return 2
    if dx < 0 and dy <= 0:
        return 3
    if dx >= 0 and dy < 0:
        return 4
    return 0


def move_in_quadrant(move: Cell, quadrant: int, *, include_axes: bool = True) -> bool:
    """True when a (d_row, d_col) move's direction lies in the paper's quadrant."""
    if not include_axes:
        return goal_quadrant((0, 0), move) == quadrant
    mx, my = move[1], -move[0]
    sx = 1 if quadrant in (1, 4) else -1
    sy = 1 if quadrant in (1, 2) else -1
    return quadrant != 0 and mx * sx >= 0 and my * sy >= 0


def move_set(
    start: Cell, goal: Cell, *, extended: bool, include_axes: bool
) -> tuple[tuple[Cell, ...], np.ndarray]:
    """Moves (d_row, d_col) and the 0/1 mask of those offered (docs/method.md#extended-moves)."""
    if not extended:
        return _ants.UNIT_MOVES, np.ones(len(_ants.UNIT_MOVES), dtype=np.uint8)
    quad = goal_quadrant(start, goal)
    moves = _ants.UNIT_MOVES + _ants.LONG_MOVES
    mask = [1] * len(_ants.UNIT_MOVES) + [
        int(move_in_quadrant(m, quad, include_axes=include_axes)) for m in _ants.LONG_MOVES
    ]
    return moves, np.array(mask, dtype=np.uint8)


def goal_distances(grid: GridMap, goal: Cell) -> np.ndarray:
    """Euclidean distance in cells from every flat cell to the goal (one float a cell,
    no index temporaries)."""
    r = np.arange(grid.rows, dtype=np.float64)[:, None] - goal[0]
    c = np.arange(grid.cols, dtype=np.float64)[None, :] - goal[1]
    d: np.ndarray = np.hypot(r, c).ravel()
    return d


def adaptive_sigma(k_c: int, k_max: int) -> float:
    """sigma = exp(-3 K_c / K)."""
    return math.exp(-3.0 * k_c / k_max)


def _optimised_length(
    grid: GridMap, rule: CornerRule, p: IacoParams
) -> Callable[[tuple[Cell, ...]], float]:
    def score(cells: tuple[Cell, ...]) -> float:
        opt = optimise_nodes(grid, cells, rule, p.optimisation_method,
                             corridor_radius=p.corridor_radius, corridor_passes=p.corridor_passes)
        return path_length_cells(opt) * grid.cell_m

    return score


def _entry(name: str) -> GlobalPlanner:
    """The registry's plan function of ``name``: one IACO run, reported under that name
    (the three names differ only in their parameter defaults)."""

    def plan(
        grid: GridMap,
        start: Cell,
        goal: Cell,
        *,
        params: IacoParams,
        rng: np.random.Generator | None,
        cancel: CancelToken | None,
    ) -> PlanResult:
        return _plan(name, grid, start, goal, params, rng, cancel)

    plan.__doc__ = f"One IACO run from start to goal (registry name ``{name}``)."
    return plan


def _plan(
    name: str,
    grid: GridMap,
    start: Cell,
    goal: Cell,
    p: IacoParams,
    rng: np.random.Generator | None,
    cancel: CancelToken | None,
) -> PlanResult:
    t0 = time.perf_counter()
    check_endpoints(grid, start, goal)
    rule = p.corner_rule
    if start == goal:
        return _ants.trivial_result(name, grid, start, t0, rule, rng)
    kseed = _ants.kernel_seed_from(rng)
    all_moves, allowed = move_set(
        start, goal, extended=p.extended_moves, include_axes=p.quadrant_includes_axes
    )
    moves = _ants.offered(all_moves, allowed)
    _ants.check_colony_memory(name, grid, len(moves), p.ants, p.max_memory_mb)
    offsets, terms = _ants.move_table(moves)
    nbr = _ants.neighbour_table(grid.blocked_u8, offsets, np.ones(len(moves), dtype=np.uint8),
                                rule_code(rule))
    step = _ants.move_lengths(terms)
    d_goal = goal_distances(grid, goal)
    np.maximum(d_goal, 1.0, out=d_goal)  # clipped at one cell, as both uses need it
    g_flat = goal[0] * grid.cols + goal[1]

    tau = np.empty(nbr.shape)
    if not p.distance_pheromone_init:
        tau[:] = p.pheromone_c
    elif p.pheromone_init_distance == "move":
        tau[:] = p.pheromone_c + 1.0 / step
    else:
        for mi in range(nbr.shape[1]):  # one column at a time: no (n, m) temporaries
            to = nbr[:, mi]
            tau[:, mi] = p.pheromone_c + 1.0 / d_goal[np.where(to >= 0, to, 0)]

    if p.adaptive_heuristic:
        log_d = np.log(d_goal, out=d_goal)
        k_max = p.iterations
        eta: np.ndarray = np.empty_like(log_d)

        def eta_cell(k_c: int) -> np.ndarray:
            np.multiply(log_d, -adaptive_sigma(k_c, k_max) * p.beta, out=eta)
            np.exp(eta, out=eta)
            eta[g_flat] = -1.0
            return eta

        eta_move = np.ones(len(moves))
    else:
        del d_goal
        ones = np.ones(grid.rows * grid.cols)

        def eta_cell(k_c: int) -> np.ndarray:
            return ones

        eta_move = (1.0 / step) ** p.beta

    outcome = _ants.run_colony(
        grid, start, goal, planner=name, nbr=nbr, terms=terms, offsets=offsets, tau=tau,
        eta_cell=eta_cell, eta_move=eta_move, turn=_ants.unit_turn_table(len(moves)),
        iterations=p.iterations, ants=p.ants, alpha=p.alpha, rho=p.rho, q=p.q,
        deposit_mode=_ants.DEPOSIT_REWARD_PENALTY if p.reward_penalty
        else _ants.DEPOSIT_ANT_SYSTEM,
        elite_weight=0.0, kernel_seed=kseed, cancel=cancel,
        rescore=_optimised_length(grid, rule, p)
        if p.node_optimisation and p.select_optimised else None,
        backtrack=p.deadlock_backtrack, max_ant_steps=p.max_ant_steps,
    )
    del nbr, tau  # the colony's tables, before the exact search allocates its own
    candidates: list[tuple[str, tuple[Cell, ...]]] = []
    if p.exact_candidate != "none" and p.node_optimisation:
        if p.exact_candidate == "astar":
            exact = astar(grid, start, goal, params=GridSearchParams(corner_rule=rule),
                          cancel=cancel)
        else:
            exact = neighbourhood_astar(grid, start, goal, moves=int(p.exact_candidate[5:]),
                                        corner_rule=rule, cancel=cancel)
        candidates.append((p.exact_candidate, exact.cells))
    return _ants.colony_result(
        name, grid, outcome, t0, rule,
        optimise=p.optimisation_method if p.node_optimisation else None,
        rng=rng, kernel_seed=kseed, corridor_radius=p.corridor_radius,
        corridor_passes=p.corridor_passes, candidates=candidates,
    )


SPEC = register(
    PlannerSpec(
        name=NAME,
        params=IacoParams,
        fn=_entry(NAME),
        stochastic=True,
        summary="IACO with backtracking ants, a corridor centre-visibility node "
        "optimisation and the 32-neighbourhood A* path as a competing candidate",
    )
)
GENERAL_SPEC = register(
    PlannerSpec(
        name=GENERAL_NAME,
        params=IacoGeneralParams,
        fn=_entry(GENERAL_NAME),
        stochastic=True,
        summary="the default iaco under its earlier name: backtracking ants, corridor "
        "optimisation, the 32-neighbourhood A* path as a competing candidate",
    )
)
PAPER_SPEC = register(
    PlannerSpec(
        name=PAPER_NAME,
        params=IacoPaperParams,
        fn=_entry(PAPER_NAME),
        stochastic=True,
        summary="the paper's improved ACO as written: jump moves, distance pheromone init, "
        "reward-penalty deposit, adaptive heuristic, greedy node optimisation",
    )
)
