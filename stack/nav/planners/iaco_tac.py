"""IACO-TAC: ACO with a turning-angle-constrained heuristic and elitist deposit.

The paper compares against "IACO-TAC" without defining it; this module is this
project's reconstruction (docs/method.md#iaco-tac), not a published algorithm:

- ant system on the 8-neighbourhood with tabu list, evaporation rho, deadlocked
  ants depositing nothing, constant initial pheromone tau0;
- heuristic eta_ij = (1 / d_jE) * 1 / (1 + w * dtheta_ij / 45deg), d_jE the distance
  from j to the goal and dtheta_ij the heading change of the move (0 for the first
  move), so a move's desirability falls with its turning angle; at the goal the
  largest finite candidate heuristic;
- deposit Q / L_k for every arriving ant plus an elitist e * Q / L_ib on the
  iteration-best path.

Node optimisation is off by default and can be enabled.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydantic import Field

from stack.nav.grid import Cell, GridMap, rule_code
from stack.nav.interfaces import CancelToken, PlannerSpec, PlanResult, check_endpoints
from stack.nav.planners import _ants, register
from stack.nav.planners.iaco import goal_distances

NAME = "iaco_tac"


class TacParams(_ants.ColonyParams):
    """IACO-TAC parameters; the shared ones take the paper's table values."""

    tau0: float = Field(1.0, gt=0, description="initial pheromone on every edge")
    turn_weight: float = Field(0.1, ge=0, description="w, desirability loss per 45 deg turn")
    elite_weight: float = Field(5.0, ge=0, description="e, extra deposits on the iteration best")


def turn_table(moves: tuple[Cell, ...], turn_weight: float, beta: float) -> np.ndarray:
    """(m + 1, m) factor (1 / (1 + w dtheta/45deg))^beta; row 0 is the first move."""
    ang = np.array([math.atan2(dr, dc) for dr, dc in moves])
    diff = np.abs((ang[None, :] - ang[:, None] + math.pi) % (2 * math.pi) - math.pi)
    table = np.ones((len(moves) + 1, len(moves)))
    table[1:, :] = (1.0 / (1.0 + turn_weight * diff / (math.pi / 4))) ** beta
    return table


def plan(
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: TacParams,
    rng: np.random.Generator | None,
    cancel: CancelToken | None,
) -> PlanResult:
    """One IACO-TAC run from start to goal."""
    t0 = time.perf_counter()
    check_endpoints(grid, start, goal)
    p = params
    rule = p.corner_rule
    if start == goal:
        return _ants.trivial_result(NAME, grid, start, t0, rule, rng)
    kseed = _ants.kernel_seed_from(rng)
    moves = _ants.UNIT_MOVES
    _ants.check_colony_memory(NAME, grid, len(_ants.UNIT_MOVES), p.ants, p.max_memory_mb)
    offsets, terms = _ants.move_table(moves)
    nbr = _ants.neighbour_table(
        grid.blocked_u8, offsets, np.ones(len(moves), dtype=np.uint8), rule_code(rule)
    )
    eta = np.maximum(goal_distances(grid, goal), 1.0) ** -p.beta
    eta[goal[0] * grid.cols + goal[1]] = -1.0
    outcome = _ants.run_colony(
        grid, start, goal, planner=NAME, nbr=nbr, terms=terms,
        offsets=offsets,
        tau=np.full(nbr.shape, p.tau0), eta_cell=lambda _it: eta,
        eta_move=np.ones(len(moves)), turn=turn_table(moves, p.turn_weight, p.beta),
        iterations=p.iterations, ants=p.ants, alpha=p.alpha, rho=p.rho, q=p.q,
        deposit_mode=_ants.DEPOSIT_ELITIST, elite_weight=p.elite_weight,
        kernel_seed=kseed, cancel=cancel, max_ant_steps=p.max_ant_steps,
    )
    return _ants.colony_result(
        NAME, grid, outcome, t0, rule,
        optimise=p.optimisation_method if p.node_optimisation else None,
        rng=rng, kernel_seed=kseed, corridor_radius=p.corridor_radius,
        corridor_passes=p.corridor_passes,
    )


SPEC = register(
    PlannerSpec(
        name=NAME,
        params=TacParams,
        fn=plan,
        stochastic=True,
        summary="this project's reconstruction of IACO-TAC: turning-angle heuristic, "
        "elitist deposit",
    )
)
