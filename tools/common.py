"""Small helpers shared by the subcommands: cell and ``key=value`` parsing, JSON output."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterable
from typing import Any

import numpy as np
import yaml

from stack.errors import ConfigError
from stack.nav.grid import Cell
from stack.nav.interfaces import PlanResult


def parse_cell(text: str, what: str) -> Cell:
    """``COL,ROW`` (row 0 at the top, as in MovingAI files and images) -> (row, col)."""
    parts = text.replace(" ", "").split(",")
    if len(parts) != 2 or not all(p.lstrip("-").isdigit() for p in parts):
        raise ConfigError(f"--{what} {text!r}: expected COL,ROW as two integers, e.g. 0,19")
    col, row = (int(p) for p in parts)
    return (row, col)


def parse_sets(items: Iterable[str] | None) -> dict[str, Any]:
    """``--set key=value`` pairs; values are read as YAML scalars (3, 0.5, true, name)."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected key=value, e.g. --set ants=50")
        out[key.strip()] = yaml.safe_load(value) if value.strip() else ""
    return out


def cell_text(cell: Cell) -> str:
    return f"{cell[1]},{cell[0]}"


def plan_json(result: PlanResult, map_name: str, start: Cell, goal: Cell) -> dict[str, Any]:
    """The one-object form of ``antfield plan --json``."""
    return {
        "planner": result.planner,
        "map": map_name,
        "start": [start[1], start[0]],
        "goal": [goal[1], goal[0]],
        "seed": result.seed,
        "corner_rule": result.corner_rule,
        "length_m": result.length_m,
        "turning_points": result.turning_points,
        "iterations": result.iterations,
        "elapsed_s": result.elapsed_s,
        "path_cells": [[c, r] for r, c in result.cells],
        "path_m": np.round(result.path_m, 6).tolist(),
    }


def print_json(obj: Any) -> None:
    json.dump(obj, sys.stdout, separators=(",", ":"))
    sys.stdout.write("\n")
