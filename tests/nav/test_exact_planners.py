"""Exact planners against independent references (networkx graphs, exact rationals)."""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Callable
from fractions import Fraction

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

import stack.nav.planners as registry
from stack.errors import GoalOccupied, NoPathFound, OutOfBounds, PlannerTimedOut, StartOccupied
from stack.nav.grid import Cell, CornerRule, GridMap
from stack.nav.interfaces import PlanResult
from stack.nav.planners._search import open_segment_free
from stack.nav.planners.astar import ASTAR, DIJKSTRA, GridSearchParams, astar, dijkstra
from stack.nav.planners.theta_star import THETA_STAR, ThetaStarParams, theta_star
from stack.nav.planners.visibility import (
    CENTRE_VISIBILITY,
    VISIBILITY,
    CentreVisibilityParams,
    VisibilityParams,
    centre_visibility,
    convex_corners,
    visibility,
)

RULES: tuple[CornerRule, ...] = ("strict", "no_squeeze", "cut_corners")
SQRT2 = math.sqrt(2.0)
FAST = settings(max_examples=40, deadline=None, derandomize=True)


def _random_case(seed: int, lo: int = 3, hi: int = 14) -> tuple[GridMap, Cell, Cell]:
    """A raw random map (maybe disconnected) with two distinct, preferably distant, free cells."""
    rng = np.random.default_rng(seed)
    while True:
        rows, cols = (int(v) for v in rng.integers(lo, hi + 1, 2))
        occ = rng.random((rows, cols)) < rng.uniform(0.0, 0.45)
        free = np.argwhere(~occ)
        if len(free) >= 2:
            break
    pairs = [rng.choice(len(free), 2, replace=False) for _ in range(4)]
    i, j = max(pairs, key=lambda ij: float(np.abs(free[ij[0]] - free[ij[1]]).sum()))
    cell_m = float(rng.choice([0.25, 1.0, 2.0]))
    origin = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5)))
    grid = GridMap(occ, cell_m, origin, name=f"test-s{seed}")
    return grid, (int(free[i][0]), int(free[i][1])), (int(free[j][0]), int(free[j][1]))


def _polyline_length(path_m: np.ndarray) -> float:
    return float(np.hypot(*np.diff(path_m, axis=0).T).sum())


# --- references --------------------------------------------------------------------------


def _nx_grid_length(grid: GridMap, s: Cell, t: Cell, rule: CornerRule) -> float | None:
    """8-neighbour shortest length with move legality from grid.segment_free only."""
    g = nx.Graph()
    for r, c in zip(*np.nonzero(~grid.occupancy), strict=True):
        a = (int(r), int(c))
        g.add_node(a)
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            b = (a[0] + dr, a[1] + dc)
            if grid.is_free(b) and grid.segment_free(a, b, rule):
                g.add_edge(a, b, weight=math.hypot(dr, dc))
    try:
        return float(nx.shortest_path_length(g, s, t, weight="weight")) * grid.cell_m
    except nx.NetworkXNoPath:
        return None


def _nx_centre_length(grid: GridMap, s: Cell, t: Cell, rule: CornerRule) -> float | None:
    """Complete visibility graph over free centres, edges from grid.segment_free."""
    cells = [(int(r), int(c)) for r, c in zip(*np.nonzero(~grid.occupancy), strict=True)]
    g = nx.Graph()
    g.add_nodes_from(cells)
    for i, a in enumerate(cells):
        for b in cells[i + 1 :]:
            if grid.segment_free(a, b, rule):
                g.add_edge(a, b, weight=math.hypot(a[0] - b[0], a[1] - b[1]))
    try:
        return float(nx.shortest_path_length(g, s, t, weight="weight")) * grid.cell_m
    except nx.NetworkXNoPath:
        return None


Pt = tuple[Fraction, Fraction]


def _in_free_space(occ: np.ndarray, p: Pt) -> bool:
    """Is point p = (row, col) in some free cell's closed square?"""
    rows, cols = occ.shape
    y, x = p
    for r in {math.floor(y), math.ceil(y) - 1}:
        for c in {math.floor(x), math.ceil(x) - 1}:
            if 0 <= r < rows and 0 <= c < cols and not occ[r, c]:
                return True
    return False


def _ref_segment_free(occ: np.ndarray, p: Pt, q: Pt) -> bool:
    """Split the segment at every grid-line crossing; each piece lies in one closed
    cell (or on a line), so it is free iff its midpoint is."""
    ts = {Fraction(0), Fraction(1)}
    for a, b in ((p[0], q[0]), (p[1], q[1])):
        if a != b:
            lo, hi = min(a, b), max(a, b)
            for k in range(math.ceil(lo), math.floor(hi) + 1):
                ts.add((k - a) / (b - a))
    order = sorted(ts)
    for t0, t1 in itertools.pairwise(order):
        t = (t0 + t1) / 2
        if not _in_free_space(occ, (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]))):
            return False
    return True


def _ref_visibility_length(grid: GridMap, s: Cell, t: Cell) -> float | None:
    """Continuous shortest path over every grid vertex (not only convex corners)."""
    occ = grid.occupancy
    pts: list[Pt] = [
        (Fraction(2 * s[0] + 1, 2), Fraction(2 * s[1] + 1, 2)),
        (Fraction(2 * t[0] + 1, 2), Fraction(2 * t[1] + 1, 2)),
    ]
    pts += [(Fraction(r), Fraction(c)) for r in range(grid.rows + 1) for c in range(grid.cols + 1)]
    g = nx.Graph()
    g.add_nodes_from(range(len(pts)))
    for i, a in enumerate(pts):
        for j in range(i + 1, len(pts)):
            b = pts[j]
            if _ref_segment_free(occ, a, b):
                g.add_edge(i, j, weight=math.hypot(a[0] - b[0], a[1] - b[1]))
    try:
        return float(nx.shortest_path_length(g, 0, 1, weight="weight")) * grid.cell_m
    except nx.NetworkXNoPath:
        return None


# --- exactness ---------------------------------------------------------------------------


@pytest.mark.parametrize("rule", RULES)
def test_astar_and_dijkstra_match_networkx(rule: CornerRule) -> None:
    params = GridSearchParams(corner_rule=rule)
    unreachable = 0
    for seed in range(60):
        grid, s, t = _random_case(seed)
        want = _nx_grid_length(grid, s, t, rule)
        if want is None:
            unreachable += 1
            for fn in (astar, dijkstra):
                with pytest.raises(NoPathFound, match="unreachable"):
                    fn(grid, s, t, params=params)
            continue
        a = astar(grid, s, t, params=params)
        d = dijkstra(grid, s, t, params=params)
        assert a.length_m == pytest.approx(want, abs=1e-9)
        assert d.length_m == pytest.approx(want, abs=1e-9)
        assert a.corner_rule == rule and a.iterations is None
    assert 0 < unreachable < 60


@pytest.mark.parametrize("rule", RULES)
def test_centre_visibility_matches_networkx(rule: CornerRule) -> None:
    params = CentreVisibilityParams(corner_rule=rule)
    for seed in range(20):
        grid, s, t = _random_case(1000 + seed, 3, 8)
        want = _nx_centre_length(grid, s, t, rule)
        if want is None:
            with pytest.raises(NoPathFound, match="unreachable"):
                centre_visibility(grid, s, t, params=params)
            continue
        got = centre_visibility(grid, s, t, params=params).length_m
        assert got == pytest.approx(want, abs=1e-9)


def test_visibility_matches_exact_all_vertex_reference() -> None:
    for seed in range(12):
        grid, s, t = _random_case(2000 + seed, 2, 5)
        want = _ref_visibility_length(grid, s, t)
        if want is None:
            with pytest.raises(NoPathFound, match="unreachable"):
                visibility(grid, s, t)
            continue
        assert visibility(grid, s, t).length_m == pytest.approx(want, abs=1e-9)


def test_open_segment_free_matches_exact_reference() -> None:
    rng = np.random.default_rng(5)
    for _ in range(30):
        rows, cols = (int(v) for v in rng.integers(2, 6, 2))
        occ = rng.random((rows, cols)) < 0.4
        blocked = occ.astype(np.uint8)
        for _ in range(40):
            # doubled coordinates: vertices (even) and free cell centres (odd)
            pts = []
            for _ in range(2):
                if rng.random() < 0.5:
                    pts.append(
                        (2 * int(rng.integers(0, rows + 1)), 2 * int(rng.integers(0, cols + 1)))
                    )
                else:
                    r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
                    pts.append((2 * r + 1, 2 * c + 1))
            (y0, x0), (y1, x1) = pts
            if (y0, x0) == (y1, x1) or any(y % 2 and occ[y // 2, x // 2] for y, x in pts):
                continue
            want = _ref_segment_free(
                occ, (Fraction(y0, 2), Fraction(x0, 2)), (Fraction(y1, 2), Fraction(x1, 2))
            )
            assert bool(open_segment_free(blocked, x0, y0, x1, y1)) == want, (occ, pts)


# --- properties --------------------------------------------------------------------------


@FAST
@given(seed=st.integers(0, 10**6), rule=st.sampled_from(RULES))
def test_grid_paths_are_legal_and_measured(seed: int, rule: CornerRule) -> None:
    grid, s, t = _random_case(seed, 2, 12)
    results: dict[str, PlanResult] = {}
    try:
        results["astar"] = astar(grid, s, t, params=GridSearchParams(corner_rule=rule))
    except NoPathFound:
        return
    results["dijkstra"] = dijkstra(grid, s, t, params=GridSearchParams(corner_rule=rule))
    results["theta"] = theta_star(grid, s, t, params=ThetaStarParams(corner_rule=rule))
    results["centre"] = centre_visibility(
        grid,
        s,
        t,
        params=CentreVisibilityParams(corner_rule=rule),
    )
    for res in results.values():
        assert res.cells[0] == s and res.cells[-1] == t
        assert grid.path_free(list(res.cells), rule)
        assert res.length_m == pytest.approx(_polyline_length(res.path_m), abs=1e-9)
        assert np.allclose(res.path_m[0], grid.centre(s)) and np.allclose(
            res.path_m[-1], grid.centre(t)
        )
        assert res.corner_rule == rule
    for name in ("astar", "dijkstra"):
        steps = np.abs(np.diff(np.asarray(results[name].cells), axis=0))
        assert steps.max() == 1
    assert results["astar"].length_m == pytest.approx(results["dijkstra"].length_m, abs=1e-9)

    bound = visibility(grid, s, t)
    assert bound.length_m == pytest.approx(_polyline_length(bound.path_m), abs=1e-9)
    eps = 1e-9
    assert bound.length_m <= results["centre"].length_m + eps
    assert results["centre"].length_m <= results["theta"].length_m + eps
    assert results["theta"].length_m <= results["astar"].length_m + eps
    assert results["centre"].length_m <= results["astar"].length_m + eps


@FAST
@given(seed=st.integers(0, 10**6))
def test_visibility_polyline_stays_out_of_blocked_interiors(seed: int) -> None:
    grid, s, t = _random_case(seed, 2, 12)
    try:
        res = visibility(grid, s, t)
    except NoPathFound:
        return
    assert res.cells == (s, t) and res.corner_rule == "cut_corners"
    assert np.allclose(res.path_m[0], grid.centre(s)) and np.allclose(
        res.path_m[-1], grid.centre(t)
    )
    verts = np.asarray(res.extra["vertices_grid"])
    assert res.turning_points == len(verts) - 2
    world = np.stack(
        [
            grid.origin[0] + verts[:, 1] * grid.cell_m,
            grid.origin[1] + (grid.rows - verts[:, 0]) * grid.cell_m,
        ],
        axis=1,
    )
    assert np.allclose(world, res.path_m)
    u = np.linspace(0.0, 1.0, 401)[:, None]
    occ = grid.occupancy
    for a, b in itertools.pairwise(verts):
        pts = a + u * (b - a)
        cell = np.floor(pts).astype(int)
        inside = (pts - cell > 1e-9).all(axis=1) & (cell + 1 - pts > 1e-9).all(axis=1)
        ok = (cell >= 0).all(axis=1) & (cell[:, 0] < grid.rows) & (cell[:, 1] < grid.cols)
        assert ok.all() or not inside[~ok].any()
        hit = inside & ok
        assert not occ[cell[hit, 0], cell[hit, 1]].any()
    fr = [(Fraction(y).limit_denominator(2), Fraction(x).limit_denominator(2)) for y, x in verts]
    assert all(_ref_segment_free(occ, p, q) for p, q in itertools.pairwise(fr))


# --- hand cases --------------------------------------------------------------------------


def test_visibility_around_a_single_block() -> None:
    occ = np.zeros((3, 3), dtype=bool)
    occ[1, 1] = True
    grid = GridMap(occ, cell_m=2.0, origin=(10.0, -4.0))
    res = visibility(grid, (1, 0), (1, 2))
    assert res.length_m == pytest.approx(2.0 * (1.0 + SQRT2))
    assert res.turning_points == 2
    # corner (vr, vc) = (1, 1): x = 10 + 1 * 2, y = -4 + (3 - 1) * 2
    assert tuple(res.path_m[1]) in {(12.0, 0.0), (12.0, -2.0)}
    assert res.extra["vertices_grid"][1][1] == 1.0


def test_pinch_point_depends_on_rule() -> None:
    grid = GridMap(np.array([[0, 1], [1, 0]], dtype=bool))
    assert visibility(grid, (0, 0), (1, 1)).length_m == pytest.approx(SQRT2)
    cut = GridSearchParams(corner_rule="cut_corners")
    assert astar(grid, (0, 0), (1, 1), params=cut).length_m == pytest.approx(SQRT2)
    for rule in ("strict", "no_squeeze"):
        with pytest.raises(NoPathFound, match=rf"corner rule '{rule}'"):
            astar(grid, (0, 0), (1, 1), params=GridSearchParams(corner_rule=rule))
        with pytest.raises(NoPathFound, match="unreachable"):
            theta_star(grid, (0, 0), (1, 1), params=ThetaStarParams(corner_rule=rule))


def test_grid_line_between_blocked_cells_is_not_free_space() -> None:
    blocked = np.array([[0, 1, 0], [0, 1, 0]], dtype=np.uint8)
    assert not open_segment_free(blocked, 2, 2, 4, 2)  # shared edge of the two blocks
    assert open_segment_free(blocked, 0, 2, 2, 2)  # edge between two free cells
    assert open_segment_free(blocked, 0, 0, 2, 0)  # border beside a free cell
    assert not open_segment_free(blocked, 2, 0, 4, 0)  # border beside a block
    assert open_segment_free(blocked, 2, 0, 2, 4)  # side of the blocks
    corners = {tuple(v) for v in convex_corners(GridMap(blocked.astype(bool)))}
    assert corners == set()  # the wall spans the map: no convex corner inside


def test_empty_map_paths_and_tie_breaking() -> None:
    grid = GridMap(np.zeros((4, 6), dtype=bool))
    a = astar(grid, (0, 0), (3, 5))
    assert a.cells == astar(grid, (0, 0), (3, 5)).cells
    assert a.length_m == pytest.approx(2 + 3 * SQRT2)
    assert theta_star(grid, (0, 0), (3, 5)).cells == ((0, 0), (3, 5))
    assert centre_visibility(grid, (0, 0), (3, 5)).cells == ((0, 0), (3, 5))
    assert visibility(grid, (0, 0), (3, 5)).length_m == pytest.approx(math.hypot(3, 5))
    for fn in (astar, dijkstra, theta_star, centre_visibility):
        same = fn(grid, (2, 2), (2, 2))
        assert same.cells == ((2, 2),) and same.length_m == 0.0
    assert visibility(grid, (2, 2), (2, 2)).length_m == 0.0


# --- errors, cancellation, registry ------------------------------------------------------

PLANNERS = (astar, dijkstra, theta_star, centre_visibility, visibility)


@pytest.mark.parametrize("fn", PLANNERS, ids=lambda f: f.__name__)
def test_typed_endpoint_errors(fn: Callable[..., PlanResult]) -> None:
    occ = np.zeros((5, 5), dtype=bool)
    occ[2, :] = True
    occ[0, 4] = True
    grid = GridMap(occ, name="wall")
    with pytest.raises(StartOccupied, match=r"start 4,0 \(COL,ROW\)"):
        fn(grid, (0, 4), (4, 4))
    with pytest.raises(GoalOccupied, match=r"goal 1,2 \(COL,ROW\)"):
        fn(grid, (0, 0), (2, 1))
    with pytest.raises(OutOfBounds, match="outside the 5x5 map"):
        fn(grid, (0, 0), (5, 0))
    with pytest.raises(OutOfBounds, match="start -1,0"):
        fn(grid, (0, -1), (0, 0))
    with pytest.raises(NoPathFound, match=r"goal 0,4 \(COL,ROW\) is unreachable .* map 'wall'"):
        fn(grid, (0, 0), (4, 0))


class _TripAfter:
    """A cancel token that is set from its n-th query on."""

    def __init__(self, n: int) -> None:
        self.n = n

    def is_set(self) -> bool:
        self.n -= 1
        return self.n < 0


@pytest.mark.parametrize("fn", PLANNERS, ids=lambda f: f.__name__)
def test_cancel_raises_timed_out(fn: Callable[..., PlanResult]) -> None:
    grid = GridMap(np.zeros((30, 30), dtype=bool))
    event = threading.Event()
    event.set()
    with pytest.raises(PlannerTimedOut, match="cancelled"):
        fn(grid, (0, 0), (29, 29), cancel=event)
    spec = {
        "astar": GridSearchParams,
        "dijkstra": GridSearchParams,
        "theta_star": ThetaStarParams,
        "centre_visibility": CentreVisibilityParams,
        "visibility": VisibilityParams,
    }[fn.__name__]
    occ = np.zeros((30, 30), dtype=bool)
    occ[15, 1:] = True
    with pytest.raises(PlannerTimedOut):
        fn(
            GridMap(occ),
            (0, 29),
            (29, 29),
            params=spec(cancel_check_expansions=1),
            cancel=_TripAfter(3),
        )


def test_registered_specs_and_params() -> None:
    specs = (ASTAR, DIJKSTRA, THETA_STAR, VISIBILITY, CENTRE_VISIBILITY)
    assert [s.name for s in specs] == [
        "astar",
        "dijkstra",
        "theta_star",
        "visibility",
        "centre_visibility",
    ]
    for spec in specs:
        assert registry.get_planner(spec.name) is spec
        assert not spec.stochastic and spec.summary
        assert spec.params().model_dump()["corner_rule"] in RULES
    with pytest.raises(ValidationError):
        GridSearchParams(corner_rule="diagonal")
    with pytest.raises(ValidationError):
        VisibilityParams(corner_rule="strict")
    with pytest.raises(ValidationError):
        GridSearchParams(cancel_check_expansions=0)
    with pytest.raises(ValidationError):
        GridSearchParams(heuristic="euclid")  # type: ignore[call-arg]
