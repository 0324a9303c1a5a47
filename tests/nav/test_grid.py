"""GridMap numbering, coordinates and the exact corner rules against a reference."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stack.errors import ConfigError, OutOfBounds
from stack.nav.grid import GridMap


def _clip(p0: tuple[Fraction, Fraction], p1: tuple[Fraction, Fraction],
          box: tuple[Fraction, Fraction, Fraction, Fraction], closed: bool) -> bool:
    """Liang-Barsky in exact arithmetic: does segment p0-p1 meet the box
    (closed, or open interior)?"""
    x0, y0 = p0
    dx, dy = p1[0] - x0, p1[1] - y0
    xmin, xmax, ymin, ymax = box
    t_lo, t_hi = Fraction(0), Fraction(1)
    for p, q in ((-dx, x0 - xmin), (dx, xmax - x0), (-dy, y0 - ymin), (dy, ymax - y0)):
        if p == 0:
            if q < 0 or (not closed and q == 0):
                return False
            continue
        t = q / p
        if p < 0:
            t_lo = max(t_lo, t)
        else:
            t_hi = min(t_hi, t)
    return t_lo <= t_hi if closed else t_lo < t_hi


def _reference(occ: np.ndarray, a: tuple[int, int], b: tuple[int, int], rule: str) -> bool:
    p0 = (Fraction(2 * a[1] + 1, 2), Fraction(2 * a[0] + 1, 2))
    p1 = (Fraction(2 * b[1] + 1, 2), Fraction(2 * b[0] + 1, 2))
    for r, c in zip(*np.nonzero(occ), strict=True):
        box = (Fraction(int(c)), Fraction(int(c) + 1), Fraction(int(r)), Fraction(int(r) + 1))
        if _clip(p0, p1, box, closed=(rule == "strict")):
            return False
    if rule == "no_squeeze":
        dx, dy = p1[0] - p0[0], p1[1] - p0[1]
        rows, cols = occ.shape
        for vr in range(1, rows):
            for vc in range(1, cols):
                # is vertex (vc, vr) strictly inside the segment?
                if dx * (vr - p0[1]) - dy * (vc - p0[0]) != 0 or dx == 0 or dy == 0:
                    continue
                t = (vc - p0[0]) / dx
                if not 0 < t < 1:
                    continue
                if (dx > 0) == (dy > 0):
                    sides = (occ[vr - 1, vc], occ[vr, vc - 1])
                else:
                    sides = (occ[vr - 1, vc - 1], occ[vr, vc])
                if all(sides):
                    return False
    return True


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(1, 7),
    cols=st.integers(1, 7),
    density=st.floats(0.0, 0.6),
    rule=st.sampled_from(["strict", "no_squeeze", "cut_corners"]),
)
def test_segment_free_matches_exact_reference(
    seed: int, rows: int, cols: int, density: float, rule: str
) -> None:
    rng = np.random.default_rng(seed)
    occ = rng.random((rows, cols)) < density
    grid = GridMap(occ)
    for _ in range(20):
        a = (int(rng.integers(rows)), int(rng.integers(cols)))
        b = (int(rng.integers(rows)), int(rng.integers(cols)))
        want = not occ[a] and not occ[b] and _reference(occ, a, b, rule)
        assert grid.segment_free(a, b, rule) == want, (occ.astype(int), a, b, rule)  # type: ignore[arg-type]


def test_diagonal_rules_on_the_four_cell_cases() -> None:
    one = GridMap(np.array([[0, 1], [0, 0]], dtype=bool))
    two = GridMap(np.array([[0, 1], [1, 0]], dtype=bool))
    assert not one.segment_free((0, 0), (1, 1), "strict")
    assert one.segment_free((0, 0), (1, 1), "no_squeeze")
    assert one.segment_free((0, 0), (1, 1), "cut_corners")
    assert not two.segment_free((0, 0), (1, 1), "no_squeeze")
    assert two.segment_free((0, 0), (1, 1), "cut_corners")


def test_paper_numbering_and_centres_agree() -> None:
    grid = GridMap(np.zeros((3, 5), dtype=bool), cell_m=0.5, origin=(1.0, -2.0))
    for n in range(1, 16):
        cell = grid.cell_of_index(n)
        assert grid.index_of(cell) == n
        assert grid.centre_of_index(n) == pytest.approx(grid.centre(cell))
        x, y = grid.centre(cell)
        assert grid.cell_at(x, y) == cell
    assert grid.centre((0, 0)) == pytest.approx((1.25, -0.75))  # top-left cell is highest y
    assert grid.centres([(2, 4)])[0] == pytest.approx((3.25, -1.75))


def test_out_of_bounds_is_typed_not_wrapped() -> None:
    grid = GridMap(np.zeros((4, 4), dtype=bool))
    assert not grid.in_bounds((-1, 0))
    with pytest.raises(OutOfBounds, match="outside the 4x4"):
        grid.require_in_bounds((0, 4), "goal")
    with pytest.raises(OutOfBounds):
        grid.cell_of_index(17)


def test_inflation_reaches_radius_only() -> None:
    occ = np.zeros((9, 9), dtype=bool)
    occ[4, 4] = True
    grid = GridMap(occ, cell_m=1.0)
    inf = grid.inflated(1.0).occupancy
    # orthogonal neighbours' centres are 0.5 m from the square, diagonals sqrt(0.5)
    assert inf[4, 3] and inf[3, 3] and not inf[4, 2]
    assert grid.inflated(1.6).occupancy[4, 2]
    assert not grid.inflated(1.6).occupancy[2, 2]
    with pytest.raises(ConfigError):
        grid.inflated(-1.0)
    assert math.isclose(grid.density, 1 / 81)
