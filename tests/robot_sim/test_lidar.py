"""LiDAR ray casting against exact geometry, a brute-force ray march and its conventions."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from robot_sim.lidar import Lidar, cast_rays
from robot_sim.world import MovingObstacle, World, WorldSpec
from stack.errors import ConfigError
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D


def _corridor(cols: int = 10) -> GridMap:
    """Three rows; the middle one (y in [1, 2]) is free, the others are walls."""
    occ = np.zeros((3, cols), dtype=bool)
    occ[0, :] = True
    occ[2, :] = True
    return GridMap(occ, name="corridor")


def _disc(id_: str, x: float, y: float, r: float) -> MovingObstacle:
    return MovingObstacle(id=id_, radius_m=r, waypoints=((x, y),), speed_m_s=0.0)


def _march(
    grid: GridMap, x: float, y: float, angles: npt.NDArray[np.float64],
    circles: npt.NDArray[np.float64], range_max: float, h: float,
) -> npt.NDArray[np.float64]:
    """First sample (step h) of each beam inside a blocked cell, a disc or off the map."""
    ts = np.arange(1, int(range_max / h) + 1) * h
    px = x + np.cos(angles)[:, None] * ts
    py = y + np.sin(angles)[:, None] * ts
    col = np.floor((px - grid.origin[0]) / grid.cell_m).astype(int)
    up = np.floor((py - grid.origin[1]) / grid.cell_m).astype(int)
    off = (col < 0) | (col >= grid.cols) | (up < 0) | (up >= grid.rows)
    hit = off.copy()
    hit[~off] = grid.occupancy[grid.rows - 1 - up[~off], col[~off]]
    for cx, cy, r in circles:
        hit |= (px - cx) ** 2 + (py - cy) ** 2 <= r * r
    first = np.where(hit.any(axis=1), ts[np.argmax(hit, axis=1)], np.inf)
    return first


def _slab(
    grid: GridMap, x: float, y: float, angles: npt.NDArray[np.float64],
    circles: npt.NDArray[np.float64], range_max: float,
) -> npt.NDArray[np.float64]:
    """Exact reference: min over every blocked square (slab test), the map box exit and
    every disc, computed independently of any grid traversal."""
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
    a = grid.cell_m
    rr, cc = np.nonzero(grid.occupancy)
    lo = np.stack([grid.origin[0] + a * cc, grid.origin[1] + a * (grid.rows - 1 - rr)], axis=1)
    t1 = (lo[None, :, :] - np.array([x, y])) * inv[:, None, :]
    t2 = (lo[None, :, :] + a - np.array([x, y])) * inv[:, None, :]
    t_in = np.nanmax(np.minimum(t1, t2), axis=2)
    t_out = np.nanmin(np.maximum(t1, t2), axis=2)
    ok = (t_in <= t_out) & (t_out >= 0)
    best = np.where(ok, np.maximum(t_in, 0.0), np.inf).min(axis=1, initial=np.inf)
    p = np.array([x, y])
    box_lo = np.array(grid.origin)
    box_hi = box_lo + np.array([grid.width_m, grid.height_m])
    exits = np.where(d > 0, (box_hi - p) * inv, np.where(d < 0, (box_lo - p) * inv, np.inf))
    best = np.minimum(best, exits.min(axis=1))
    for cx, cy, r in circles:
        f = np.array([x - cx, y - cy])
        b = d @ f
        disc = b * b - (f @ f - r * r)
        t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
        best = np.where((disc >= 0) & (t >= 0), np.minimum(best, t), best)
    return np.where(best <= range_max, best, np.inf)


# --- known geometry ------------------------------------------------------------------------
def test_corridor_exact_ranges() -> None:
    w = World(_corridor())
    lidar = Lidar(beams=8, range_max_m=8.0)
    r = lidar.scan(w, Pose2D(2.5, 1.5, 0.0), 0.0).ranges
    h = math.sqrt(0.5)
    expected = [2.5, h, 0.5, h, 7.5, h, 0.5, h]  # from -pi, every 45 degrees CCW
    np.testing.assert_allclose(r, expected, rtol=1e-6)
    turned = lidar.scan(w, Pose2D(2.5, 1.5, math.pi / 2), 0.0).ranges
    np.testing.assert_allclose(turned[[0, 2, 4, 6]], [0.5, 7.5, 0.5, 2.5], rtol=1e-6)


def test_corridor_with_a_disc_and_range_limits() -> None:
    w = World(_corridor(), WorldSpec(moving=(_disc("d", 6.5, 1.5, 0.25),)))
    r = Lidar(beams=4, range_max_m=8.0).scan(w, Pose2D(2.5, 1.5, 0.0), 0.0).ranges
    assert r[2] == pytest.approx(3.75)
    far = Lidar(beams=4, range_max_m=2.0).scan(w, Pose2D(2.5, 1.5, 0.0), 0.0)
    assert far.ranges[2] == np.inf and far.ranges[0] == np.inf
    assert far.ranges[1] == pytest.approx(0.5)
    near = Lidar(beams=4, range_min_m=0.6).scan(w, Pose2D(2.5, 1.5, 0.0), 0.0).ranges
    assert near[1] == -np.inf and near[3] == -np.inf and near[2] == pytest.approx(3.75)


def test_sensor_inside_an_obstacle_reads_zero() -> None:
    w = World(_corridor(), WorldSpec(moving=(_disc("d", 6.5, 1.5, 0.25),)))
    inside_disc = Lidar(beams=16, range_min_m=0.0).scan(w, Pose2D(6.5, 1.6), 0.0)
    assert (inside_disc.ranges == 0.0).all()
    in_wall = Lidar(beams=16).scan(w, Pose2D(3.5, 0.5), 0.0)
    assert (in_wall.ranges == -np.inf).all()
    off_map = cast_rays(_corridor(), -1.0, 1.5, np.zeros(3), np.empty((0, 3)), 8.0)
    assert (off_map == 0.0).all()


def test_moving_obstacle_seen_where_it_is_at_t() -> None:
    m = MovingObstacle(id="m", radius_m=0.25, waypoints=((9.0, 1.5), (5.0, 1.5)),
                       speed_m_s=1.0, mode="once")
    w = World(_corridor(), WorldSpec(moving=(m,)))
    lidar = Lidar(beams=4)
    for t, x in ((0.0, 9.0), (2.0, 7.0), (3.5, 5.5), (10.0, 5.0)):
        assert lidar.scan(w, Pose2D(2.5, 1.5), t).ranges[2] == pytest.approx(x - 0.25 - 2.5)


# --- against references --------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_brute_force_references(seed: int) -> None:
    rng = np.random.default_rng(seed)
    occ = rng.random((8, 9)) < 0.2
    grid = GridMap(occ, cell_m=0.75, origin=(-1.0, 0.5))
    circles = np.column_stack([
        rng.uniform(-1.0, -1.0 + grid.width_m, 3), rng.uniform(0.5, 0.5 + grid.height_m, 3),
        rng.uniform(0.1, 0.5, 3),
    ])
    angles = rng.uniform(-math.pi, math.pi, 120)
    h = 2e-3
    done = disc_beams = 0
    while done < 6:
        x, y = rng.uniform((-1.0, 0.5), (-1.0 + grid.width_m, 0.5 + grid.height_m))
        r, c = grid.cell_at(x, y)
        if occ[r, c] or (np.hypot(circles[:, 0] - x, circles[:, 1] - y) <= circles[:, 2]).any():
            continue
        got = cast_rays(grid, x, y, angles, circles, 6.0)
        exact = _slab(grid, x, y, angles, circles, 6.0)
        np.testing.assert_allclose(got, exact, rtol=0, atol=1e-9)
        march = _march(grid, x, y, angles, circles, 6.0, h)
        finite = np.isfinite(got)
        np.testing.assert_array_equal(np.isfinite(march[~finite]), False)
        # a march sample can land in an obstacle only after the exact entry
        assert (march[finite] >= got[finite] - 1e-9).all()
        # and, but for a beam grazing a corner by less than h, within one step of it
        assert np.mean(march[finite] <= got[finite] + h + 1e-9) >= 0.98
        disc_beams += int(np.sum(cast_rays(grid, x, y, angles, circles[:0], 6.0) != got))
        done += 1
    assert disc_beams > 20


def test_scan_points_lie_on_obstacle_boundaries() -> None:
    rng = np.random.default_rng(5)
    occ = rng.random((12, 12)) < 0.15
    occ[5:7, 5:7] = False
    spec = WorldSpec(moving=(_disc("a", 3.3, 8.2, 0.4), _disc("b", 9.1, 2.7, 0.6)))
    w = World(GridMap(occ), spec)
    pose = Pose2D(6.0, 6.0, 0.4)
    scan = Lidar(range_max_m=20.0).scan(w, pose, 0.0)
    pts = scan.points(pose)
    assert len(pts) == 360
    for p in pts:
        assert abs(w.clearance((float(p[0]), float(p[1])), 0.0, 0.0)) < 1e-5


# --- noise and layout ----------------------------------------------------------------------
def test_noise_reproducible_by_seed_and_zero_noise_exact() -> None:
    w = World(_corridor(), WorldSpec(moving=(_disc("d", 6.5, 1.5, 0.25),)))
    pose = Pose2D(2.5, 1.5, 0.1)
    a, b, c = (Lidar(noise_std_m=0.05, seed=s) for s in (11, 11, 12))
    for t in (0.0, 0.1, 0.2):
        ra, rb, rc = (lid.scan(w, pose, t).ranges for lid in (a, b, c))
        np.testing.assert_array_equal(ra, rb)
        assert not np.array_equal(ra, rc)
    exact = Lidar(seed=11)
    np.testing.assert_array_equal(
        exact.scan(w, pose, 0.0).ranges, exact.true_ranges(w, pose, 0.0).astype(np.float32)
    )
    noisy = Lidar(noise_std_m=0.05, seed=3).scan(w, pose, 0.0).ranges
    err = noisy.astype(np.float64) - exact.true_ranges(w, pose, 0.0)
    assert 0.03 < float(np.std(err)) < 0.07


def test_beam_layout() -> None:
    full = Lidar()
    assert full.angle_min == -math.pi
    assert full.angle_increment == pytest.approx(2 * math.pi / 360)
    fan = Lidar(beams=181, fov_rad=math.pi)
    assert fan.angle_min == -math.pi / 2
    assert fan.relative_angles[-1] == pytest.approx(math.pi / 2)
    scan = fan.scan(World(_corridor()), Pose2D(2.5, 1.5), 0.0)
    assert scan.ranges.dtype == np.float32 and scan.ranges.shape == (181,)
    assert (scan.angle_min, scan.range_max, scan.range_min) == (-math.pi / 2, 8.0, 0.05)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"beams": 0}, "beams must be >= 1"),
        ({"fov_rad": 7.0}, "fov_rad"),
        ({"range_max_m": -1.0}, "range_max_m"),
        ({"range_min_m": 9.0}, "range_min_m"),
        ({"noise_std_m": -0.1}, "noise_std_m"),
    ],
)
def test_invalid_lidar(kw: dict[str, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Lidar(**kw)  # type: ignore[arg-type]
