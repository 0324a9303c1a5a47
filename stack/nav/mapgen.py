"""Seeded map generators (pure): random maps and the map families of the benchmarks.

:func:`random_map`: a map of density p has exactly round(p * rows * cols) blocked
cells, drawn uniformly among the cells other than start and goal. Draws repeat with
the next sub-seed until start and goal are 8-connected under the strict corner rule;
the number of attempts is kept on the map name so a result can be traced to its draw.

:func:`family_map` builds a map of one of :data:`FAMILIES` (random obstacles, rooms,
mazes, warehouse aisles) from a size and a seed, and :func:`far_pairs` draws seeded
start/goal pairs far apart and connected on it. The same arguments always give the
same map and pairs.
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


# --- map families -------------------------------------------------------------------------------
#
# Every generator below is a pure function of its arguments: the same arguments give the
# same occupancy. Start and goal are not part of a family map; far_pairs() draws them
# afterwards among the cells connected to each other under the strict rule.

FAMILIES: tuple[str, ...] = (
    "random10", "random20", "random30", "random40", "rooms", "maze", "warehouse",
)
"""The map families of ``antfield bench families`` (:func:`family_map`)."""


def family_map(family: str, size: int, seed: int, *, cell_m: float = 1.0) -> GridMap:
    """A ``size`` x ``size`` map of one of :data:`FAMILIES`, seeded:

    - ``randomNN``: NN% of the cells blocked uniformly (:func:`random_obstacles`);
    - ``rooms``: a lattice of rooms with one- or two-cell doors, pitch 8 cells up to
      64 x 64 and 16 above (:func:`room_map`);
    - ``maze``: a depth-first maze, corridors 2 cells wide up to 64 x 64 and 4 above,
      10% of the remaining inner walls removed (:func:`maze_map`);
    - ``warehouse``: bands of racks with aisles of 1..3 cells (:func:`warehouse_map`).
    """
    small = size <= 64
    if family.startswith("random") and family[6:].isdigit():
        return random_obstacles(size, size, int(family[6:]) / 100, seed, cell_m=cell_m)
    if family == "rooms":
        return room_map(size, size, seed, pitch=8 if small else 16, cell_m=cell_m)
    if family == "maze":
        return maze_map(size, size, seed, corridor=2 if small else 4, cell_m=cell_m)
    if family == "warehouse":
        return warehouse_map(size, size, seed, cell_m=cell_m)
    raise ConfigError(f"unknown map family {family!r}; use one of {', '.join(FAMILIES)}")


def components(grid: GridMap) -> np.ndarray:
    """Label (rows, cols) of the free cells' components under the strict corner rule,
    -1 on blocked cells, labels 0, 1, ... in row-major order of first cell.

    Under the strict rule a diagonal step needs both orthogonal cells free, so strict
    8-connectivity equals 4-connectivity."""
    occ = grid.occupancy
    rows, cols = occ.shape
    label = np.full((rows, cols), -1, dtype=np.int64)
    nxt = 0
    for r0 in range(rows):
        for c0 in range(cols):
            if occ[r0, c0] or label[r0, c0] >= 0:
                continue
            label[r0, c0] = nxt
            todo: deque[Cell] = deque([(r0, c0)])
            while todo:
                r, c = todo.popleft()
                for nr, nc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                    if 0 <= nr < rows and 0 <= nc < cols and not occ[nr, nc] \
                            and label[nr, nc] < 0:
                        label[nr, nc] = nxt
                        todo.append((nr, nc))
            nxt += 1
    return label


def largest_component(grid: GridMap) -> np.ndarray:
    """Boolean (rows, cols) mask of the largest strict-rule component (lowest label on
    ties); all False on a fully blocked map."""
    label = components(grid)
    if not (label >= 0).any():
        return np.zeros(label.shape, dtype=bool)
    counts = np.bincount(label[label >= 0])
    mask: np.ndarray = label == int(np.argmax(counts))
    return mask


def far_pairs(
    grid: GridMap, count: int, seed: int, *, min_fraction: float = 0.5,
    max_attempts: int = 10_000,
) -> list[tuple[Cell, Cell]]:
    """``count`` seeded (start, goal) pairs, both in the largest strict-rule component
    (so connected), start != goal, their centres at least ``min_fraction`` of the map
    diagonal apart. Draw i uses ``default_rng([seed, i])``; a draw that finds no such
    pair in ``max_attempts`` tries raises ConfigError."""
    mask = largest_component(grid)
    free = np.argwhere(mask)
    if free.shape[0] < 2:
        raise ConfigError(f"map {grid.name!r}: fewer than two connected free cells")
    need = min_fraction * float(np.hypot(grid.rows - 1, grid.cols - 1))
    out: list[tuple[Cell, Cell]] = []
    for i in range(count):
        rng = np.random.default_rng([seed, i])
        for _ in range(max_attempts):
            a, b = free[rng.integers(free.shape[0], size=2)]
            if float(np.hypot(*(a - b))) >= need and (a != b).any():
                out.append(((int(a[0]), int(a[1])), (int(b[0]), int(b[1]))))
                break
        else:
            raise ConfigError(
                f"map {grid.name!r}: no connected pair {min_fraction:g} of the diagonal apart "
                f"in {max_attempts} draws (pair {i}, seed {seed})"
            )
    return out


def random_obstacles(
    rows: int, cols: int, density: float, seed: int, *, cell_m: float = 1.0
) -> GridMap:
    """Exactly round(density * rows * cols) blocked cells drawn uniformly (no start or
    goal kept free: pick pairs with far_pairs)."""
    if not 0.0 <= density < 1.0:
        raise ConfigError(f"density must be in [0, 1), got {density}")
    n = rows * cols
    rng = np.random.default_rng(seed)
    occ = np.zeros(n, dtype=bool)
    occ[rng.choice(n, size=round(density * n), replace=False)] = True
    return GridMap(occ.reshape(rows, cols), cell_m,
                   name=f"random{rows}x{cols}-p{density:g}-s{seed}")


def _lattice(size: int, pitch: int) -> list[int]:
    """Wall lines pitch-1, 2 pitch-1, ... strictly inside 0..size-1 (the map edge is the
    outer wall), the last room at least 2 cells wide."""
    return [k for k in range(pitch - 1, size - 2, pitch)]


def room_map(
    rows: int, cols: int, seed: int, *, pitch: int = 8, extra_doors: float = 0.5,
    max_door: int = 2, cell_m: float = 1.0,
) -> GridMap:
    """Rooms in a lattice (MovingAI's ``room`` maps): one-cell walls every ``pitch`` cells,
    a door of 1..``max_door`` cells at a random place in a wall between two neighbouring
    rooms. The doors of a random spanning tree of the rooms are always cut, so every room
    is reachable; every other wall gets a door with probability ``extra_doors``."""
    if pitch < 3:
        raise ConfigError(f"room pitch must be at least 3, got {pitch}")
    rng = np.random.default_rng(seed)
    occ = np.zeros((rows, cols), dtype=bool)
    wr, wc = _lattice(rows, pitch), _lattice(cols, pitch)
    occ[wr, :] = True
    occ[:, wc] = True
    rb = [-1, *wr, rows]  # room i spans rows rb[i]+1 .. rb[i+1]-1
    cb = [-1, *wc, cols]
    nr, nc = len(rb) - 1, len(cb) - 1
    # walls between neighbouring rooms: (room a, room b, wall cells)
    walls: list[tuple[int, int, list[Cell]]] = []
    for i in range(nr):
        for j in range(nc):
            if j + 1 < nc:  # vertical wall at column cb[j+1], rows of room row i
                walls.append((i * nc + j, i * nc + j + 1,
                              [(r, cb[j + 1]) for r in range(rb[i] + 1, rb[i + 1])]))
            if i + 1 < nr:  # horizontal wall at row rb[i+1], columns of room col j
                walls.append((i * nc + j, (i + 1) * nc + j,
                              [(rb[i + 1], c) for c in range(cb[j] + 1, cb[j + 1])]))
    # spanning tree by randomised Kruskal
    parent = list(range(nr * nc))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for w in rng.permutation(len(walls)):
        a, b, cells = walls[int(w)]
        tree = find(a) != find(b)
        if tree:
            parent[find(a)] = find(b)
        if tree or rng.random() < extra_doors:
            width = int(rng.integers(1, min(max_door, len(cells)) + 1))
            at = int(rng.integers(0, len(cells) - width + 1))
            for r, c in cells[at:at + width]:
                occ[r, c] = False
    return GridMap(occ, cell_m, name=f"rooms{rows}x{cols}-w{pitch}-s{seed}")


def maze_map(
    rows: int, cols: int, seed: int, *, corridor: int = 1, loops: float = 0.1,
    cell_m: float = 1.0,
) -> GridMap:
    """A maze carved by randomised depth-first search: corridors ``corridor`` cells wide,
    walls one cell thick, the outer wall included; then each remaining inner wall
    between two maze cells is removed with probability ``loops`` (0: a perfect maze with
    one way between any two cells). Rows and columns beyond the last whole maze cell
    are blocked."""
    if corridor < 1:
        raise ConfigError(f"maze corridor must be at least 1 cell, got {corridor}")
    rng = np.random.default_rng(seed)
    p = corridor + 1
    mr, mc = (rows - 1) // p, (cols - 1) // p
    if mr < 1 or mc < 1:
        raise ConfigError(f"{rows}x{cols} holds no maze cell of corridor {corridor}")
    occ = np.ones((rows, cols), dtype=bool)

    def room(i: int, j: int) -> tuple[slice, slice]:
        return slice(1 + i * p, 1 + i * p + corridor), slice(1 + j * p, 1 + j * p + corridor)

    def opening(i: int, j: int, di: int, dj: int) -> tuple[slice, slice]:
        r, c = room(i, j)
        if di:  # the wall row below (di=1) cell (i, j)
            return slice(i * p + p, i * p + p + 1), c
        return r, slice(j * p + p, j * p + p + 1)

    seen = np.zeros((mr, mc), dtype=bool)
    stack = [(int(rng.integers(mr)), int(rng.integers(mc)))]
    seen[stack[0]] = True
    occ[room(*stack[0])] = False
    carved: set[tuple[int, int, int, int]] = set()
    while stack:
        i, j = stack[-1]
        nbrs = [(i + di, j + dj) for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1))
                if 0 <= i + di < mr and 0 <= j + dj < mc and not seen[i + di, j + dj]]
        if not nbrs:
            stack.pop()
            continue
        ni, nj = nbrs[int(rng.integers(len(nbrs)))]
        a, b = min((i, j), (ni, nj)), max((i, j), (ni, nj))
        occ[opening(a[0], a[1], b[0] - a[0], b[1] - a[1])] = False
        carved.add((*a, *b))
        occ[room(ni, nj)] = False
        seen[ni, nj] = True
        stack.append((ni, nj))
    for i in range(mr):
        for j in range(mc):
            for di, dj in ((1, 0), (0, 1)):
                if i + di < mr and j + dj < mc and (i, j, i + di, j + dj) not in carved \
                        and rng.random() < loops:
                    occ[opening(i, j, di, dj)] = False
    return GridMap(occ, cell_m, name=f"maze{rows}x{cols}-c{corridor}-s{seed}")


def warehouse_map(
    rows: int, cols: int, seed: int, *, aisle: tuple[int, int] = (1, 3),
    rack: tuple[int, int] = (6, 14), margin: int = 2, pallets: float = 0.01,
    cell_m: float = 1.0,
) -> GridMap:
    """Warehouse aisles: bands of back-to-back racks (2 cells deep) separated by aisles of
    ``aisle`` cells (inclusive range, drawn per aisle), each band cut into racks of
    ``rack`` cells (drawn per rack) with cross-aisles of 1..3 cells between them; a free
    ``margin`` along the walls; then a fraction ``pallets`` of the free cells inside the
    rack area blocked as loose pallets. The racks run along the longer side, or across,
    as the seed draws."""
    rng = np.random.default_rng(seed)
    across = bool(rng.integers(2))
    h, w = (cols, rows) if across else (rows, cols)
    occ = np.zeros((h, w), dtype=bool)
    r = margin
    while r + 2 <= h - margin:
        c = margin + int(rng.integers(0, 3))
        while c < w - margin:
            length = int(rng.integers(rack[0], rack[1] + 1))
            end = min(c + length, w - margin)
            occ[r:r + 2, c:end] = True
            c = end + int(rng.integers(1, 4))
        r += 2 + int(rng.integers(aisle[0], aisle[1] + 1))
    inner = np.zeros_like(occ)
    inner[margin:h - margin, margin:w - margin] = True
    spots = np.flatnonzero(inner & ~occ)
    occ.flat[rng.choice(spots, size=round(pallets * spots.size), replace=False)] = True
    if across:
        occ = occ.T.copy()
    return GridMap(occ, cell_m, name=f"warehouse{rows}x{cols}-s{seed}")


MAP_TRIES = 10


def family_problems(
    family: str, size: int, pairs: int, maps: int, base_seed: int, *,
    min_fraction: float = 0.5,
) -> list[tuple[int, int, GridMap, Cell, Cell]]:
    """``pairs`` seeded problems (map seed, pair index, map, start, goal) over ``maps``
    maps of a family, the first maps taking one more pair when ``pairs`` does not divide
    evenly. Map j is ``family_map(family, size, s)`` with pairs ``far_pairs(map, n_j, s)``
    for the first s in ``base_seed + j + t * maps`` (t = 0, 1, ...) whose map holds far,
    connected pairs (a dense random map may not), at most :data:`MAP_TRIES` tries."""
    maps = max(1, min(maps, pairs))
    out: list[tuple[int, int, GridMap, Cell, Cell]] = []
    for j in range(maps):
        count = pairs // maps + (j < pairs % maps)
        for t in range(MAP_TRIES):
            seed = base_seed + j + t * maps
            grid = family_map(family, size, seed)
            try:
                drawn = far_pairs(grid, count, seed, min_fraction=min_fraction)
            except ConfigError:
                continue
            out += [(seed, k, grid, s, g) for k, (s, g) in enumerate(drawn)]
            break
        else:
            raise ConfigError(f"{family} {size}x{size}: no map among {MAP_TRIES} seeds from "
                              f"{base_seed + j} holds {count} far, connected pairs")
    return out

