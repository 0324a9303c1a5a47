"""A simulated 2-D LiDAR: exact ray casting against grid cells and moving discs (pure).

Beams follow the scan-message convention of :class:`stack.nav.interfaces.ScanData`:
angles relative to the sensor heading (``pose.yaw``), counter-clockwise, from
``angle_min = -fov/2``. A full circle (``fov = 2 pi``) has ``increment = fov / beams``, so
no beam is repeated at +pi; a partial fan has ``increment = fov / (beams - 1)`` and ends
at ``+fov/2``. The sensor sits at the robot centre.

Cells are traversed exactly with the Amanatides-Woo grid walk (1987, "A fast voxel
traversal algorithm"), discs by the analytic ray-circle root; the map border is a wall
(as for clearance in :mod:`robot_sim.world`). A sensor inside an obstacle reads 0.

Range conventions (ROS REP 117, as Foxglove shows them): a beam with nothing within
``range_max`` reads ``+inf`` (any value above ``range_max`` means no return); a reading
below ``range_min`` reads ``-inf`` (too close). Gaussian noise of ``noise_std_m`` is added
to returned beams before these rules apply, from the sensor's own seeded
``numpy.random.Generator``, which draws one value per beam on every scan so the stream
does not depend on the geometry.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from robot_sim.world import World
from stack.errors import ConfigError
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData

FloatArray = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def cast_rays_kernel(
    blocked: npt.NDArray[np.uint8],
    cell_m: float,
    ox: float,
    oy: float,
    px: float,
    py: float,
    angles: FloatArray,
    circles: FloatArray,
    range_max: float,
    out: FloatArray,
) -> None:
    """Distance along each beam to the first blocked cell, border or disc; inf if none
    within range_max. ``circles`` is (N, 3) x, y, r; ``out`` receives the ranges."""
    rows, cols = blocked.shape
    gx = (px - ox) / cell_m
    gy = (py - oy) / cell_m
    col0 = math.floor(gx)
    up0 = math.floor(gy)
    inside_map = 0 <= col0 < cols and 0 <= up0 < rows
    start_blocked = (not inside_map) or blocked[rows - 1 - up0, col0] != 0
    n_circ = circles.shape[0]
    for i in range(angles.shape[0]):
        dx = math.cos(angles[i])
        dy = math.sin(angles[i])
        limit = range_max
        best = math.inf
        for j in range(n_circ):
            fx = px - circles[j, 0]
            fy = py - circles[j, 1]
            rad = circles[j, 2]
            c = fx * fx + fy * fy - rad * rad
            if c <= 0.0:
                best = 0.0
                limit = 0.0
                break
            b = fx * dx + fy * dy
            disc = b * b - c
            if b < 0.0 and disc >= 0.0:
                t = c / (-b + math.sqrt(disc))
                if t <= limit:
                    limit = t
                    best = t
        if start_blocked:
            out[i] = 0.0
            continue
        col = col0
        up = up0
        step_c = 1 if dx > 0.0 else -1
        step_u = 1 if dy > 0.0 else -1
        while True:
            if dx != 0.0:
                bx = ox + cell_m * (col + 1 if dx > 0.0 else col)
                tx = (bx - px) / dx
            else:
                tx = math.inf
            if dy != 0.0:
                by = oy + cell_m * (up + 1 if dy > 0.0 else up)
                ty = (by - py) / dy
            else:
                ty = math.inf
            if tx < ty:
                t = tx
                col += step_c
            else:
                t = ty
                up += step_u
            if t > limit:
                break
            if not (0 <= col < cols and 0 <= up < rows) or blocked[rows - 1 - up, col] != 0:
                best = max(t, 0.0)
                break
        out[i] = best


def cast_rays(
    grid: GridMap,
    x: float,
    y: float,
    angles: npt.ArrayLike,
    circles: npt.ArrayLike,
    range_max_m: float,
) -> FloatArray:
    """Exact ranges (m) from (x, y) along world-frame ``angles`` (rad) to the first blocked
    cell, map border or disc of ``circles`` ((N, 3) x, y, r); inf beyond range_max_m."""
    ang = np.ascontiguousarray(angles, dtype=np.float64).reshape(-1)
    circ = np.ascontiguousarray(circles, dtype=np.float64).reshape(-1, 3)
    out = np.empty(ang.shape[0], dtype=np.float64)
    cast_rays_kernel(
        grid.blocked_u8, grid.cell_m, grid.origin[0], grid.origin[1], float(x), float(y),
        ang, circ, float(range_max_m), out,
    )
    return out


class Lidar:
    """A planar scanner with a fixed beam fan and its own seeded noise generator."""

    def __init__(
        self,
        beams: int = 360,
        fov_rad: float = 2.0 * math.pi,
        range_max_m: float = 8.0,
        range_min_m: float = 0.05,
        noise_std_m: float = 0.0,
        seed: int | None = 0,
    ) -> None:
        if beams < 1:
            raise ConfigError(f"lidar beams must be >= 1, got {beams}")
        if not 0.0 < fov_rad <= 2.0 * math.pi + 1e-12:
            raise ConfigError(f"lidar fov_rad must be in (0, 2 pi], got {fov_rad}")
        if not (math.isfinite(range_max_m) and range_max_m > 0):
            raise ConfigError(f"lidar range_max_m must be positive and finite, got {range_max_m}")
        if not 0.0 <= range_min_m < range_max_m:
            raise ConfigError(
                f"lidar range_min_m must be in [0, range_max_m), got {range_min_m}"
            )
        if not (math.isfinite(noise_std_m) and noise_std_m >= 0):
            raise ConfigError(f"lidar noise_std_m must be >= 0, got {noise_std_m}")
        self.beams = int(beams)
        self.fov_rad = float(fov_rad)
        self.range_max_m = float(range_max_m)
        self.range_min_m = float(range_min_m)
        self.noise_std_m = float(noise_std_m)
        self.seed = seed
        full = self.fov_rad >= 2.0 * math.pi - 1e-12
        if self.beams == 1:
            self.angle_min, self.angle_increment = 0.0, 0.0
        else:
            self.angle_min = -math.pi if full else -self.fov_rad / 2.0
            self.angle_increment = self.fov_rad / (self.beams if full else self.beams - 1)
        self._rel: FloatArray = self.angle_min + self.angle_increment * np.arange(
            self.beams, dtype=np.float64
        )
        self._rng = np.random.default_rng(seed)

    @property
    def relative_angles(self) -> FloatArray:
        """Beam angles relative to the sensor heading (rad, CCW)."""
        return self._rel.copy()

    def true_ranges(self, world: World, pose: Pose2D, t: float) -> FloatArray:
        """Exact noiseless distances at time t (inf: nothing within range_max)."""
        return cast_rays(
            world.occupancy_at(t), pose.x, pose.y, pose.yaw + self._rel,
            world.obstacles_at(t), self.range_max_m,
        )

    def scan(self, world: World, pose: Pose2D, t: float) -> ScanData:
        """One scan of the world at time t from pose, with the module's range conventions."""
        r = self.true_ranges(world, pose, t)
        if self.noise_std_m > 0.0:
            r = r + self._rng.normal(0.0, self.noise_std_m, self.beams)
        r[r > self.range_max_m] = np.inf
        r[r < self.range_min_m] = -np.inf
        return ScanData(
            ranges=r.astype(np.float32),
            angle_min=self.angle_min,
            angle_increment=self.angle_increment,
            range_max=self.range_max_m,
            range_min=self.range_min_m,
            stamp_s=t,
            origin=pose,
        )
