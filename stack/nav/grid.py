"""Occupancy grid maps and the corner rule ("Environment modeling"; docs/method.md#grid-model).

Cells are numpy ``(row, col)``, row 0 at the top as in MovingAI files and images.
The paper numbers cells ``n = 1 .. Gx*Gy`` from the top-left, row by row, and puts
the centre of cell ``n`` at

    x_n = a (mod(n, Gx) - 0.5)            if mod(n, Gx) != 0, else a (Gx - 0.5)
    y_n = a (Gy - ceil(n / Gx) + 0.5)

(``ceil(n/Gx)``: the paper's ``ceil(n/Gy)`` holds only for square maps,
docs/method.md#cell-numbering).
World coordinates are x east, y north, in metres, offset by ``origin`` (the world
position of the map's bottom-left corner, as in ROS ``map_server``).

Corner rules, for any straight move between two cell centres (named, because
published grid lengths differ by them; every reported length states its rule):

- ``strict`` (default): the closed segment touches no blocked cell, not even at a
  corner point. An 8-neighbour diagonal is then legal only if both orthogonal cells
  are free: the rule of the MovingAI benchmark ``.scen`` optimal lengths.
- ``no_squeeze``: the segment enters no blocked cell's interior and does not pass
  through a grid vertex where two diagonally opposite blocked cells meet.
- ``cut_corners``: the segment enters no blocked cell's interior; touching corners
  is allowed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from stack.errors import ConfigError, OutOfBounds

CornerRule = Literal["strict", "no_squeeze", "cut_corners"]
CORNER_RULES: tuple[CornerRule, ...] = ("strict", "no_squeeze", "cut_corners")
_RULE_CODE: dict[str, int] = {"strict": 0, "no_squeeze": 1, "cut_corners": 2}

Cell = tuple[int, int]
"""A grid cell as numpy ``(row, col)``, row 0 at the top."""

BoolGrid = npt.NDArray[np.bool_]


def rule_code(rule: str) -> int:
    """Integer code of a corner rule for the compiled kernels."""
    try:
        return _RULE_CODE[rule]
    except KeyError:
        raise ConfigError(
            f"unknown corner rule {rule!r}; use one of {', '.join(CORNER_RULES)}"
        ) from None


@dataclass(frozen=True, eq=False)
class GridMap:
    """Boolean occupancy (True = blocked), cell length ``cell_m`` and world origin."""

    occupancy: BoolGrid
    cell_m: float = 1.0
    origin: tuple[float, float] = (0.0, 0.0)
    name: str = "map"
    _blocked_u8: npt.NDArray[np.uint8] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        occ = np.ascontiguousarray(np.asarray(self.occupancy, dtype=bool))
        if occ.ndim != 2 or occ.shape[0] < 1 or occ.shape[1] < 1:
            raise ConfigError(f"map {self.name!r}: occupancy must be a non-empty 2-D array")
        if not (math.isfinite(self.cell_m) and self.cell_m > 0):
            raise ConfigError(f"map {self.name!r}: cell length must be positive, got {self.cell_m}")
        occ.setflags(write=False)
        object.__setattr__(self, "occupancy", occ)
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        u8 = occ.astype(np.uint8)
        u8.setflags(write=False)
        object.__setattr__(self, "_blocked_u8", u8)

    # --- shape -----------------------------------------------------------------------------
    @property
    def rows(self) -> int:
        """Gy, the number of rows."""
        return int(self.occupancy.shape[0])

    @property
    def cols(self) -> int:
        """Gx, the number of columns."""
        return int(self.occupancy.shape[1])

    @property
    def blocked_u8(self) -> npt.NDArray[np.uint8]:
        """Occupancy as a read-only uint8 array, the form the compiled kernels take."""
        return self._blocked_u8

    @property
    def density(self) -> float:
        """Fraction of blocked cells."""
        return float(self.occupancy.mean())

    def in_bounds(self, cell: Cell) -> bool:
        """True when the cell lies on the map (no negative-index wrap-around)."""
        r, c = cell
        return 0 <= r < self.rows and 0 <= c < self.cols

    def is_free(self, cell: Cell) -> bool:
        """True when the cell is on the map and not blocked."""
        return self.in_bounds(cell) and not bool(self.occupancy[cell[0], cell[1]])

    def require_in_bounds(self, cell: Cell, what: str = "cell") -> None:
        """Raise OutOfBounds naming the cell in COL,ROW form and the map size."""
        if not self.in_bounds(cell):
            raise OutOfBounds(
                f"{what} {cell[1]},{cell[0]} (COL,ROW) is outside the {self.cols}x{self.rows} "
                f"map {self.name!r}"
            )

    # --- the paper's numbering -------------------------------------------------------------
    def index_of(self, cell: Cell) -> int:
        """Paper cell number n (1-based, row by row from the top-left)."""
        self.require_in_bounds(cell)
        return cell[0] * self.cols + cell[1] + 1

    def cell_of_index(self, n: int) -> Cell:
        """Inverse of :meth:`index_of`."""
        if not 1 <= n <= self.rows * self.cols:
            raise OutOfBounds(f"cell number {n} is outside 1..{self.rows * self.cols}")
        return ((n - 1) // self.cols, (n - 1) % self.cols)

    def centre_of_index(self, n: int) -> tuple[float, float]:
        """Centre of cell n by the paper's formula (with ceil(n/Gx)), plus the origin."""
        if not 1 <= n <= self.rows * self.cols:
            raise OutOfBounds(f"cell number {n} is outside 1..{self.rows * self.cols}")
        a, gx, gy = self.cell_m, self.cols, self.rows
        m = n % gx
        x = a * (m - 0.5) if m != 0 else a * (gx + m - 0.5)
        y = a * (gy - math.ceil(n / gx) + 0.5)
        return (self.origin[0] + x, self.origin[1] + y)

    # --- world coordinates -----------------------------------------------------------------
    def centre(self, cell: Cell) -> tuple[float, float]:
        """World (x, y) in metres of a cell centre."""
        r, c = cell
        return (
            self.origin[0] + self.cell_m * (c + 0.5),
            self.origin[1] + self.cell_m * (self.rows - r - 0.5),
        )

    def centres(self, cells: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """World (x, y) of an (N, 2) array of (row, col) cells."""
        rc = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        out = np.empty_like(rc)
        out[:, 0] = self.origin[0] + self.cell_m * (rc[:, 1] + 0.5)
        out[:, 1] = self.origin[1] + self.cell_m * (self.rows - rc[:, 0] - 0.5)
        return out

    def cell_at(self, x: float, y: float) -> Cell:
        """The cell containing world point (x, y); may be out of bounds (check it)."""
        c = math.floor((x - self.origin[0]) / self.cell_m)
        r = self.rows - 1 - math.floor((y - self.origin[1]) / self.cell_m)
        return (int(r), int(c))

    @property
    def width_m(self) -> float:
        return self.cols * self.cell_m

    @property
    def height_m(self) -> float:
        return self.rows * self.cell_m

    # --- geometry --------------------------------------------------------------------------
    def segment_free(self, a: Cell, b: Cell, rule: CornerRule = "strict") -> bool:
        """True when the straight move between the centres of a and b is legal under rule."""
        if not (self.in_bounds(a) and self.in_bounds(b)):
            return False
        from stack.nav.segment import segment_free_kernel

        return bool(segment_free_kernel(self._blocked_u8, a[0], a[1], b[0], b[1], rule_code(rule)))

    def path_free(self, cells: list[Cell] | tuple[Cell, ...], rule: CornerRule = "strict") -> bool:
        """True when every consecutive segment of a cell path is legal under rule."""
        if not cells:
            return False
        if len(cells) == 1:
            return self.is_free(cells[0])
        return all(self.segment_free(p, q, rule) for p, q in itertools.pairwise(cells))

    def inflated(self, radius_m: float) -> GridMap:
        """A copy with every cell whose centre is within radius_m of a blocked cell's
        square also blocked (a disc robot reduced to a point)."""
        if radius_m < 0:
            raise ConfigError(f"inflation radius must be >= 0, got {radius_m}")
        if radius_m == 0:
            return self
        reach = int(math.ceil(radius_m / self.cell_m))
        occ = self.occupancy
        out = occ.copy()
        for dr in range(-reach, reach + 1):
            for dc in range(-reach, reach + 1):
                # distance from a cell centre to the nearest point of a square dr, dc away
                gap_r = max(abs(dr) - 0.5, 0.0)
                gap_c = max(abs(dc) - 0.5, 0.0)
                if math.hypot(gap_r, gap_c) * self.cell_m > radius_m or (dr == 0 and dc == 0):
                    continue
                out |= _shift(occ, dr, dc)
        return GridMap(out, self.cell_m, self.origin, f"{self.name}+inflated{radius_m:g}m")

    def with_occupancy(self, occupancy: BoolGrid, name: str | None = None) -> GridMap:
        """The same geometry with other occupancy (for added obstacles)."""
        return GridMap(occupancy, self.cell_m, self.origin, name or self.name)


def _shift(a: BoolGrid, dr: int, dc: int) -> BoolGrid:
    """a shifted by (dr, dc) with False fill: out[r, c] = a[r - dr, c - dc]."""
    out = np.zeros_like(a)
    rows, cols = a.shape
    src_r = slice(max(0, -dr), rows - max(0, dr))
    dst_r = slice(max(0, dr), rows - max(0, -dr))
    src_c = slice(max(0, -dc), cols - max(0, dc))
    dst_c = slice(max(0, dc), cols - max(0, -dc))
    out[dst_r, dst_c] = a[src_r, src_c]
    return out

