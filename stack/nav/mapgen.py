"""Seeded random maps with start and goal guaranteed connected (pure).

A map of density p has exactly round(p * rows * cols) blocked cells, drawn
uniformly among the cells other than start and goal. Draws repeat with the next
sub-seed until start and goal are 8-connected under the strict corner rule; the
number of attempts is kept on the map name so a result can be traced to its draw.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stack.errors import ConfigError
from stack.nav.grid import Cell, GridMap

MAX_ATTEMPTS = 1000


def connected(grid: GridMap, start: Cell, goal: Cell) -> bool:
    """Breadth-first search over 8-neighbour moves legal under the strict rule."""
    if not (grid.is_free(start) and grid.is_free(goal)):
        return False
    occ = grid.occupancy
    rows, cols = occ.shape
    seen = np.zeros_like(occ)
    seen[start] = True
    todo: deque[Cell] = deque([start])
    while todo:
        r, c = todo.popleft()
        if (r, c) == goal:
            return True
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if not (0 <= nr < rows and 0 <= nc < cols) or seen[nr, nc] or occ[nr, nc]:
                    continue
                if dr and dc and (occ[r, nc] or occ[nr, c]):
                    continue
                seen[nr, nc] = True
                todo.append((nr, nc))
    return False


def random_map(
    rows: int,
    cols: int,
    density: float,
    seed: int,
    start: Cell,
    goal: Cell,
    *,
    cell_m: float = 1.0,
    name: str | None = None,
) -> GridMap:
    """A seeded random map at the given density in which goal is reachable from start."""
    if not 0.0 <= density < 1.0:
        raise ConfigError(f"density must be in [0, 1), got {density}")
    n = rows * cols
    k = round(density * n)
    probe = GridMap(np.zeros((rows, cols), dtype=bool), cell_m)
    probe.require_in_bounds(start, "start")
    probe.require_in_bounds(goal, "goal")
    if (start == goal and k > n - 1) or k > n - 2:
        raise ConfigError(f"density {density} leaves no room for start and goal")
    keep = {start[0] * cols + start[1], goal[0] * cols + goal[1]}
    candidates = np.array([i for i in range(n) if i not in keep], dtype=np.int64)
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([seed, attempt])
        occ = np.zeros(n, dtype=bool)
        occ[rng.choice(candidates, size=k, replace=False)] = True
        grid = GridMap(
            occ.reshape(rows, cols),
            cell_m,
            name=name or f"random{rows}x{cols}-p{density:g}-s{seed}-a{attempt}",
        )
        if connected(grid, start, goal):
            return grid
    raise ConfigError(
        f"no connected {rows}x{cols} map at density {density} in {MAX_ATTEMPTS} draws "
        f"from seed {seed}; lower the density"
    )
