"""Global planners, chosen by name (Nav2's planner_plugins).

Each module registers one or more :class:`~stack.nav.interfaces.PlannerSpec` with
:func:`register`; :func:`get_planner` looks one up and :func:`run_planner` validates
parameters, seeds the generator and calls it.
"""

from __future__ import annotations

import secrets
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from stack.nav.grid import Cell, GridMap
from stack.nav.interfaces import CancelToken, Params, PlannerSpec, PlanResult
from stack.nav.registry import Registry

_PLANNERS: Registry[PlannerSpec] = Registry(
    "planner", __name__, ("astar", "theta_star", "visibility", "aco", "iaco", "iaco_tac")
)
register = _PLANNERS.register
planners = _PLANNERS.all
get_planner = _PLANNERS.get
make_params = _PLANNERS.make_params


def run_planner(
    name: str,
    grid: GridMap,
    start: Cell,
    goal: Cell,
    *,
    params: Params | Mapping[str, Any] | None = None,
    seed: int | None = None,
    cancel: CancelToken | None = None,
) -> PlanResult:
    """Plan with the named planner.

    A stochastic planner gets ``default_rng(seed)``; with no seed one is drawn from the
    operating system, and either way the seed is recorded in the result.
    """
    spec = get_planner(name)
    p = params if isinstance(params, Params) else make_params(name, params)
    if not spec.stochastic:
        return spec.fn(grid, start, goal, params=p, rng=None, cancel=cancel)
    if seed is None:
        seed = secrets.randbelow(2**31)
    result = spec.fn(grid, start, goal, params=p, rng=np.random.default_rng(seed), cancel=cancel)
    return replace(result, seed=seed)
