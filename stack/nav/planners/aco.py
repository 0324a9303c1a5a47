"""Classic ant system (Dorigo) on the 8-neighbourhood: the paper's ACO baseline.

Transition P_ij = tau^alpha eta^beta / sum over the feasible unvisited neighbours A_k
(tabu list, no revisits), eta_ij = 1 / d_ij; evaporation tau <- (1 - rho) tau + sum_k
Q / L_k on the edges of every ant that reached the goal; deadlocked ants deposit
nothing. Pheromone starts at the constant tau0 on every directed edge. Parameters
are the paper's table (K=100, M=50, Q=1, alpha=0.9, beta=9, rho=0.3). Node
optimisation is off by default (the paper's ACO has none) and can be enabled.

Option ``heuristic="goal_distance"`` uses eta_ij = 1 / d_jE instead (the form of
many grid-ACO codes; at the goal the largest finite candidate heuristic): with the
default 1 / d_ij the ants have no sense of the goal and on 30x30 maps at 30% often
none arrives in K iterations.
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import Field

from stack.nav.grid import Cell, GridMap, rule_code
from stack.nav.interfaces import CancelToken, PlannerSpec, PlanResult, check_endpoints
from stack.nav.planners import _ants, register
from stack.nav.planners.iaco import goal_distances

NAME = "aco"


class AcoParams(_ants.ColonyParams):
    """Ant-system parameters (paper's Table 1 values)."""

    tau0: float = Field(1.0, gt=0, description="initial pheromone on every edge")
    heuristic: Literal["move_length", "goal_distance"] = "move_length"


def plan(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: AcoParams,
    rng: np.random.Generator | None,
    cancel: CancelToken | None,
) -> PlanResult:
    """One ant-system run from start to goal."""
    t0 = time.perf_counter()
    check_endpoints(grid, start, goal)
    rule = params.corner_rule
    if start == goal:
        return _ants.trivial_result(NAME, grid, start, t0, rule, rng)
    kseed = _ants.kernel_seed_from(rng)
    _ants.check_colony_memory(NAME, grid, len(_ants.UNIT_MOVES), params.ants, params.max_memory_mb)
    offsets, terms = _ants.move_table(_ants.UNIT_MOVES)
    nm = len(_ants.UNIT_MOVES)
    nbr = _ants.neighbour_table(
        grid.blocked_u8, offsets, np.ones(nm, dtype=np.uint8), rule_code(rule)
    )
    if params.heuristic == "move_length":
        eta_move = (1.0 / _ants.move_lengths(terms)) ** params.beta
        eta_cell = np.ones(grid.rows * grid.cols, dtype=np.float64)
    else:
        eta_move = np.ones(nm)
        eta_cell = np.maximum(goal_distances(grid, goal), 1.0) ** -params.beta
        eta_cell[goal[0] * grid.cols + goal[1]] = -1.0
    outcome = _ants.run_colony(
        grid, start, goal, planner=NAME, nbr=nbr, terms=terms,
        offsets=offsets,
        tau=np.full(nbr.shape, params.tau0, dtype=np.float64),
        eta_cell=lambda _it: eta_cell, eta_move=eta_move, turn=_ants.unit_turn_table(nm),
        iterations=params.iterations, ants=params.ants, alpha=params.alpha, rho=params.rho,
        q=params.q, deposit_mode=_ants.DEPOSIT_ANT_SYSTEM, elite_weight=0.0,
        kernel_seed=kseed, cancel=cancel, max_ant_steps=params.max_ant_steps,
    )
    return _ants.colony_result(
        NAME, grid, outcome, t0, rule,
        optimise=params.optimisation_method if params.node_optimisation else None,
        rng=rng, kernel_seed=kseed, corridor_radius=params.corridor_radius,
        corridor_passes=params.corridor_passes,
    )


SPEC = register(
    PlannerSpec(
        name=NAME,
        params=AcoParams,
        fn=plan,
        stochastic=True,
        summary="classic ant system, 8-neighbourhood, eta = 1/d_ij (paper's ACO baseline)",
    )
)
