"""A bounded occupancy memory of the scans seen so far (docs/method.md#trap-escapes).

A potential field sees only the current scan, and a LiDAR of range R sees only part of
a trap at a time: the back of a U while the robot is inside it, its arms once it has
turned round. Escaping a trap the shortest way needs what was seen before, so the
controller keeps a small occupancy grid in the world frame, built from the scan points
alone (it never reads the map), as a rolling-window local costmap does (Nav2's
obstacle layer, after Elfes' occupancy grids):

- the grid is ``window_m`` square at ``cell_m`` and follows the robot: when the robot
  is more than ``recentre_m`` from the window's centre, the window is moved so that it
  is centred on the robot again and what falls outside is forgotten. Its size is fixed,
  whatever the run's length;
- each cell holds a small evidence count in ``0..max_count``. Every scan first clears
  along every ``clear_stride``-th returned beam, from the sensor to ``clear_margin_m``
  short of the hit (one count per beam that crosses the cell; neighbouring beams of a
  360-beam scan are closer than a cell over most of the range, so a stride of 2 still
  crosses every cell of a disc's old place), then adds ``hit_count`` to the cell of
  each hit. A cell is occupied while its count is at least ``hit_count``. Clearing
  before marking keeps a wall that is hit on every scan occupied even where other
  beams graze it, while a cell that a moving disc has left is cleared by the beams
  that pass through it afterwards;
- cells never seen are free: the escape planner is optimistic about the unknown, as
  D* Lite-style replanning on a partially known map is.

The memory is pure: numpy arrays and one compiled kernel, no clock, no I/O.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt
from pydantic import Field

from stack.nav.interfaces import Params

Points = npt.NDArray[np.float64]


class MemoryParams(Params):
    """Scan memory settings; lengths in metres."""

    cell_m: float = Field(default=0.2, gt=0.0)
    window_m: float = Field(default=32.0, gt=0.0, le=200.0)
    recentre_m: float = Field(default=6.0, ge=0.0)
    clear_margin_m: float = Field(default=0.3, ge=0.0)
    hit_count: int = Field(default=2, ge=1, le=60)
    max_count: int = Field(default=3, ge=1, le=120)
    clear_stride: int = Field(default=2, ge=1, le=64)


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _integrate_kernel(
    grid: npt.NDArray[np.int8], x0: float, y0: float, inv: float, px: float, py: float,
    points: Points, margin: float, hit: int, cap: int, stride: int,
) -> None:
    """Clear along every ``stride``-th beam (p -> point, stopping ``margin`` short, in
    steps of one cell), then mark every hit."""
    n = grid.shape[0]
    step = 1.0 / inv
    for k in range(0, points.shape[0], stride):
        dx = points[k, 0] - px
        dy = points[k, 1] - py
        r = math.sqrt(dx * dx + dy * dy)
        reach = r - margin
        if reach <= 0.0:
            continue
        ux, uy = dx / r, dy / r
        last_i, last_j = -1, -1
        for s in range(int(reach / step) + 1):
            t = s * step
            i = int(math.floor((px + t * ux - x0) * inv))
            j = int(math.floor((py + t * uy - y0) * inv))
            if i == last_i and j == last_j:
                continue
            last_i, last_j = i, j
            if 0 <= i < n and 0 <= j < n and grid[i, j] > 0:
                grid[i, j] -= 1
    for k in range(points.shape[0]):
        i = int(math.floor((points[k, 0] - x0) * inv))
        j = int(math.floor((points[k, 1] - y0) * inv))
        if 0 <= i < n and 0 <= j < n:
            grid[i, j] = min(cap, grid[i, j] + hit)


class ScanMemory:
    """Occupancy remembered from scans, in a window that follows the robot (module doc).

    ``grid[i, j]`` covers x in ``[x0 + i a, x0 + (i+1) a)``, y in ``[y0 + j a, ...)``,
    ``(x0, y0)`` = :attr:`corner`, ``a`` = ``cell_m``; the corner stays on multiples of
    ``a`` so a cell always covers the same patch of the world."""

    def __init__(self, params: MemoryParams | None = None) -> None:
        self.params = params or MemoryParams()
        self.size = max(8, int(math.ceil(self.params.window_m / self.params.cell_m)))
        self._grid = np.zeros((self.size, self.size), dtype=np.int8)
        self.reset()

    def reset(self) -> None:
        """Forget everything; the window is placed at the next update."""
        self._grid[:] = 0
        self._corner: tuple[int, int] | None = None

    @property
    def corner(self) -> tuple[float, float]:
        """World position of the window's lower-left corner (0, 0 before any update)."""
        if self._corner is None:
            return (0.0, 0.0)
        a = self.params.cell_m
        return (self._corner[0] * a, self._corner[1] * a)

    def occupied(self) -> npt.NDArray[np.bool_]:
        """A copy of the occupied cells, ``(size, size)`` indexed ``[i (x), j (y)]``."""
        return np.asarray(self._grid >= self.params.hit_count)

    def occupied_points(self) -> Points:
        """World centres of the occupied cells (for tests and pictures)."""
        i, j = np.nonzero(self.occupied())
        a = self.params.cell_m
        x0, y0 = self.corner
        return np.stack([x0 + (i + 0.5) * a, y0 + (j + 0.5) * a], axis=1)

    def update(self, origin: Points, points: Points) -> None:
        """Add one scan: ``points`` (K, 2) world hits seen from ``origin`` (the sensor)."""
        self._follow(float(origin[0]), float(origin[1]))
        if points.shape[0] == 0:
            return
        pr = self.params
        x0, y0 = self.corner
        _integrate_kernel(
            self._grid, x0, y0, 1.0 / pr.cell_m, float(origin[0]), float(origin[1]),
            np.ascontiguousarray(points, dtype=np.float64), pr.clear_margin_m,
            pr.hit_count, max(pr.max_count, pr.hit_count), pr.clear_stride,
        )

    def _follow(self, x: float, y: float) -> None:
        """Centre the window on (x, y) when the robot has left its central part."""
        a = self.params.cell_m
        half = self.size // 2
        ci, cj = int(math.floor(x / a)) - half, int(math.floor(y / a)) - half
        if self._corner is None:
            self._corner = (ci, cj)
            return
        oi, oj = self._corner
        cx, cy = (oi + half) * a, (oj + half) * a
        if max(abs(x - cx), abs(y - cy)) <= self.params.recentre_m:
            return
        di, dj = ci - oi, cj - oj
        moved = np.zeros_like(self._grid)
        n = self.size
        si, sj = slice(max(di, 0), min(n + di, n)), slice(max(dj, 0), min(n + dj, n))
        ti, tj = slice(max(-di, 0), min(n - di, n)), slice(max(-dj, 0), min(n - dj, n))
        if si.start < si.stop and sj.start < sj.stop:
            moved[ti, tj] = self._grid[si, sj]
        self._grid[:] = moved
        self._corner = (ci, cj)
