"""Regenerate the shipped maps in scenarios/maps/ (deterministic; run from the repo root).

    .venv/bin/python -m tools.gen_maps [--out scenarios/maps]

Writes map1.yaml / map2.yaml (random maps, seed picked by :func:`pick_seed`), the
MovingAI arena.map + arena.map.scen (optimal lengths from this module's own
Dijkstra, octile costs, strict corner rule: a diagonal only when both orthogonal
cells are free, as in the benchmark), movingai/maze.map and the ROS warehouse map.
Hand-written scenarios (u_trap, rooms, maze, warehouse) are not touched.
"""

from __future__ import annotations

import argparse
import heapq
import math
from pathlib import Path

import numpy as np

from stack.maps.movingai import Problem, save_movingai_map, save_scen
from stack.maps.ros import save_ros_map
from stack.nav.grid import BoolGrid, Cell, GridMap
from stack.nav.mapgen import random_map

SQRT2 = math.sqrt(2.0)


def octile_dijkstra(occ: BoolGrid, start: Cell) -> np.ndarray:
    """Shortest 8-neighbour lengths from start (inf where unreachable), strict rule."""
    rows, cols = occ.shape
    dist = np.full(occ.shape, np.inf)
    dist[start] = 0.0
    heap: list[tuple[float, int, int]] = [(0.0, start[0], start[1])]
    while heap:
        d, r, c = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                nr, nc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= nr < rows and 0 <= nc < cols):
                    continue
                if occ[nr, nc] or (dr and dc and (occ[r, nc] or occ[nr, c])):
                    continue
                nd = d + (SQRT2 if dr and dc else 1.0)
                if nd < dist[nr, nc]:
                    dist[nr, nc] = nd
                    heapq.heappush(heap, (nd, nr, nc))
    return dist


def octile(a: Cell, b: Cell) -> float:
    dr, dc = abs(a[0] - b[0]), abs(a[1] - b[1])
    return SQRT2 * min(dr, dc) + abs(dr - dc)


def pick_seed(n: int, density: float, start: Cell, goal: Cell, target: float) -> int:
    """The seed in 0..199 whose shortest strict-rule path over the obstacle-free octile
    length is closest to target (the paper's A* / free-diagonal ratio); lowest on ties."""
    free = octile(start, goal)

    def miss(seed: int) -> float:
        grid = random_map(n, n, density, seed, start, goal)
        return abs(float(octile_dijkstra(grid.occupancy, start)[goal]) / free - target)

    return min(range(200), key=lambda s: (miss(s), s))


RANDOM_YAML = """\
# Table 1 {label}: random {rows}x{cols} map, {pct}% obstacles. tools/gen_maps.py picked the
# seed in 0..199 whose 8-neighbour strict-rule shortest path over the free diagonal is
# closest to the paper's A* ratio {target:.3f}: here {length:.2f} m vs {free:.2f} m.
name: {name}
description: "Paper Table 1 {label}: {rows}x{cols} cells of 1 m, {pct}% obstacles, seeded"
map:
  random: {{rows: {rows}, cols: {cols}, density: {density}, seed: {seed}}}
cell_m: 1.0
start: [0, {last}]    # COL,ROW: bottom-left
goal: [{lastc}, 0]    # top-right
"""


def write_random(out: Path, name: str, label: str, n: int, density: float, astar: float) -> None:
    """A Table 1 map; astar is the paper's A* length on its map of this size."""
    start, goal = (n - 1, 0), (0, n - 1)
    target = astar / octile(start, goal)
    seed = pick_seed(n, density, start, goal, target)
    grid = random_map(n, n, density, seed, start, goal)
    length = float(octile_dijkstra(grid.occupancy, start)[goal])
    text = RANDOM_YAML.format(
        label=label,
        rows=n,
        cols=n,
        pct=round(density * 100),
        target=target,
        length=length,
        free=octile(start, goal),
        name=name,
        density=density,
        seed=seed,
        last=n - 1,
        lastc=n - 1,
    )
    (out / f"{name}.yaml").write_text(text, encoding="utf-8")


def arena() -> GridMap:
    """A 24x32 arena: walled border, pillars and two long walls with gaps."""
    occ = np.zeros((24, 32), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[6, 4:20] = True
    occ[16, 12:28] = True
    occ[3:12, 25] = True
    for r, c in ((10, 6), (11, 7), (12, 8), (19, 5), (20, 20), (9, 15), (13, 22)):
        occ[r : r + 2, c : c + 2] = True
    return GridMap(occ, name="arena")


def arena_problems(grid: GridMap, count: int, seed: int) -> list[Problem]:
    rng = np.random.default_rng(seed)
    free = np.argwhere(~grid.occupancy)
    problems: list[Problem] = []
    while len(problems) < count:
        a, b = (tuple(int(v) for v in free[i]) for i in rng.choice(len(free), 2, replace=False))
        start, goal = (a[0], a[1]), (b[0], b[1])
        d = float(octile_dijkstra(grid.occupancy, start)[goal])
        if math.isfinite(d):
            problems.append(Problem(start, goal, d, int(d // 4), "arena.map", grid.cols, grid.rows))
    return sorted(problems, key=lambda p: (p.bucket, p.optimal))


def maze(rows: int, cols: int, seed: int) -> GridMap:
    """A perfect maze by seeded depth-first carving; rooms at odd (row, col)."""
    occ = np.ones((2 * rows + 1, 2 * cols + 1), dtype=bool)
    rng = np.random.default_rng(seed)
    seen = np.zeros((rows, cols), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    occ[1, 1] = False
    while stack:
        r, c = stack[-1]
        nexts = [
            (r + dr, c + dc)
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
            if 0 <= r + dr < rows and 0 <= c + dc < cols and not seen[r + dr, c + dc]
        ]
        if not nexts:
            stack.pop()
            continue
        nr, nc = nexts[int(rng.integers(len(nexts)))]
        seen[nr, nc] = True
        occ[2 * nr + 1, 2 * nc + 1] = False
        occ[r + nr + 1, c + nc + 1] = False
        stack.append((nr, nc))
    return GridMap(occ, name="maze")


def warehouse() -> GridMap:
    """A 10 m x 15 m hall at 0.25 m: outer walls, eight shelf blocks, two pallet stacks."""
    occ = np.zeros((40, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for top in (5, 11, 17, 23):
        occ[top : top + 2, 6:26] = True
        occ[top : top + 2, 32:54] = True
    occ[30:34, 8:14] = True  # pallets
    occ[30:34, 44:50] = True
    return GridMap(occ, cell_m=0.25, origin=(-2.0, -1.5), name="warehouse")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("scenarios/maps"))
    args = ap.parse_args(argv)
    out: Path = args.out
    (out / "movingai").mkdir(parents=True, exist_ok=True)
    (out / "warehouse").mkdir(parents=True, exist_ok=True)
    write_random(out, "map1", "Map1", 20, 0.25, astar=29.21)
    write_random(out, "map2", "Map2", 30, 0.30, astar=45.70)
    grid = arena()
    save_movingai_map(grid, out / "movingai" / "arena.map")
    save_scen(arena_problems(grid, 12, seed=2024), out / "movingai" / "arena.map.scen")
    save_movingai_map(maze(10, 10, seed=7), out / "movingai" / "maze.map")
    save_ros_map(warehouse(), out / "warehouse" / "map.yaml")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
