"""Global planners, chosen by name (Nav2's planner_plugins).

Each module registers one or more :class:`~stack.nav.interfaces.PlannerSpec` with
:func:`register`; :func:`get_planner` looks one up and :func:`run_planner` validates
parameters, seeds the generator and calls it.
"""

from __future__ import annotations

import importlib
import secrets
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import ValidationError

from stack.errors import ConfigError, UnknownName
from stack.nav.grid import Cell, GridMap
from stack.nav.interfaces import CancelToken, Params, PlannerSpec, PlanResult

_REGISTRY: dict[str, PlannerSpec] = {}
_MODULES = ("astar", "theta_star", "visibility", "aco", "iaco", "iaco_tac")
_loaded = False


def register(spec: PlannerSpec) -> PlannerSpec:
    """Add a planner to the registry; a name is registered once."""
    if spec.name in _REGISTRY and _REGISTRY[spec.name] is not spec:
        raise ConfigError(f"planner {spec.name!r} registered twice")
    _REGISTRY[spec.name] = spec
    return spec


def _load() -> None:
    global _loaded
    if not _loaded:
        for mod in _MODULES:
            importlib.import_module(f"stack.nav.planners.{mod}")
        _loaded = True


def planners() -> dict[str, PlannerSpec]:
    """Every registered planner by name."""
    _load()
    return dict(_REGISTRY)


def get_planner(name: str) -> PlannerSpec:
    """The planner called name, or UnknownName listing the known ones."""
    _load()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise UnknownName("planner", name, list(_REGISTRY)) from None


def make_params(name: str, overrides: Mapping[str, Any] | None = None) -> Params:
    """Validated parameters of planner name; unknown keys and bad values are ConfigError."""
    spec = get_planner(name)
    try:
        return spec.params.model_validate(dict(overrides or {}))
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(
            f"planner {name!r} parameters: {problems} "
            f"(known: {', '.join(spec.params.model_fields)})"
        ) from None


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
