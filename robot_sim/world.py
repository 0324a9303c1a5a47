"""The simulated world: a static grid, scripted moving discs and obstacles added later (pure).

Geometry follows :class:`stack.nav.grid.GridMap`: cells are numpy ``(row, col)``, row 0
at the top; world x east, y north in metres; ``origin`` is the bottom-left map corner.
Every query is a deterministic function of the simulation time ``t`` in seconds.

Moving obstacles (the paper's "dynamic environments") are discs of ``radius_m`` moving at
constant speed along straight legs between ``waypoints``; before ``start_delay_s`` they
wait at the first waypoint. Motion modes:

- ``pingpong`` (default): forward along the waypoints, then back the same way, repeated
  (legs ``w0..w{n-1}`` then ``w{n-1}..w0``; the return leg i takes leg i's speed).
- ``loop``: a closed cycle ``w0..w{n-1}, w0``, repeated; one more leg than waypoints - 1.
- ``once``: ``w0..w{n-1}`` once, then stay at the last waypoint.

A zero speed on a leg stops the obstacle at that leg's start for good.

Added obstacles are the paper's static obstacles "randomly added" after the global plan
(Table 3): cells (or inclusive rectangles of cells) that are free before ``t_appear_s``
and blocked from ``t_appear_s`` on (closed at ``t_appear_s``).

Clearance is the Euclidean distance from the robot disc's edge to the nearest blocked cell
square (closed), moving disc or map border (the border is a wall, so the clearance is
negative outside the map): ``min(d) - robot_radius_m``. Zero or less is contact, which
is a collision; nothing here ever moves the robot out of an obstacle.
"""

from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from stack.errors import ConfigError
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D

MotionMode = Literal["loop", "once", "pingpong"]
Point = tuple[float, float]
XY = tuple[float, float] | Pose2D
FloatArray = npt.NDArray[np.float64]


class _Spec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class MovingObstacle(_Spec):
    """A disc moving along scripted waypoints (metres, world frame) at given speeds."""

    id: str
    radius_m: float
    waypoints: tuple[Point, ...]
    speed_m_s: float | tuple[float, ...]
    mode: MotionMode = "pingpong"
    start_delay_s: float = 0.0

    @field_validator("id")
    @classmethod
    def _id_nonempty(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("id must be a non-empty name")
        return v

    @field_validator("radius_m")
    @classmethod
    def _radius_positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"radius_m must be a positive finite number of metres, got {v}")
        return v

    @field_validator("waypoints")
    @classmethod
    def _waypoints_nonempty(cls, v: tuple[Point, ...]) -> tuple[Point, ...]:
        if not v:
            raise ValueError("waypoints must hold at least one (x, y) point")
        for i, (x, y) in enumerate(v):
            if not (math.isfinite(x) and math.isfinite(y)):
                raise ValueError(f"waypoints[{i}] must be finite, got ({x}, {y})")
        return v

    @field_validator("speed_m_s")
    @classmethod
    def _speed_nonnegative(cls, v: float | tuple[float, ...]) -> float | tuple[float, ...]:
        for s in (v,) if isinstance(v, float | int) else v:
            if not (math.isfinite(s) and s >= 0):
                raise ValueError(f"speed_m_s must be >= 0 and finite (m/s), got {s}")
        return v

    @field_validator("start_delay_s")
    @classmethod
    def _delay_nonnegative(cls, v: float) -> float:
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"start_delay_s must be >= 0 and finite (s), got {v}")
        return v

    @model_validator(mode="after")
    def _speeds_match_legs(self) -> MovingObstacle:
        if isinstance(self.speed_m_s, tuple) and len(self.speed_m_s) != self.legs:
            raise ValueError(
                f"speed_m_s has {len(self.speed_m_s)} values but mode {self.mode!r} with "
                f"{len(self.waypoints)} waypoints has {self.legs} legs: give one per leg or "
                f"a single speed"
            )
        return self

    @property
    def legs(self) -> int:
        """Number of distinct legs: n - 1, or n for a ``loop`` of n > 1 waypoints."""
        n = len(self.waypoints)
        return n if self.mode == "loop" and n > 1 else n - 1

    @property
    def max_speed_m_s(self) -> float:
        s = self.speed_m_s
        return float(s) if isinstance(s, float | int) else max(s, default=0.0)

    def position_at(self, t: float) -> Point:
        """Centre (x, y) at time t."""
        return _track(self).position(t)


class AddedObstacle(_Spec):
    """Cells, given as numpy ``(row, col)``, that become blocked at ``t_appear_s``.

    ``rects`` are inclusive ``(row0, col0, row1, col1)`` corner pairs in any order.
    """

    id: str = "added"
    t_appear_s: float
    cells: tuple[tuple[int, int], ...] = ()
    rects: tuple[tuple[int, int, int, int], ...] = ()

    @field_validator("t_appear_s")
    @classmethod
    def _t_nonnegative(cls, v: float) -> float:
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"t_appear_s must be >= 0 and finite (s), got {v}")
        return v

    @model_validator(mode="after")
    def _some_cells(self) -> AddedObstacle:
        if not self.cells and not self.rects:
            raise ValueError(f"added obstacle {self.id!r}: give at least one of cells or rects")
        return self

    def all_cells(self) -> npt.NDArray[np.int64]:
        """Every (row, col) cell, as an (K, 2) array (duplicates possible)."""
        parts = [np.asarray(self.cells, dtype=np.int64).reshape(-1, 2)]
        for r0, c0, r1, c1 in self.rects:
            rr, cc = np.mgrid[min(r0, r1) : max(r0, r1) + 1, min(c0, c1) : max(c0, c1) + 1]
            parts.append(np.stack([rr.ravel(), cc.ravel()], axis=1).astype(np.int64))
        return np.concatenate(parts, axis=0)


class WorldSpec(_Spec):
    """Everything dynamic about a world; the static map is given beside it."""

    moving: tuple[MovingObstacle, ...] = ()
    added: tuple[AddedObstacle, ...] = ()

    @model_validator(mode="after")
    def _unique_ids(self) -> WorldSpec:
        ids = [m.id for m in self.moving]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"moving obstacle ids must be unique; repeated: {', '.join(dup)}")
        return self


@dataclass(frozen=True)
class CollisionEvent:
    """Contact between the robot disc and ``what``: ``static``, ``added``, ``border`` or
    ``moving:<id>``, at time t with the robot centre at (x, y)."""

    t: float
    x: float
    y: float
    what: str
    clearance_m: float = 0.0


@dataclass(frozen=True)
class _Track:
    """Unrolled motion of one obstacle: points along one period and their arrival times."""

    points: tuple[Point, ...]
    times: tuple[float, ...]
    period_s: float
    repeats: bool
    delay_s: float

    def position(self, t: float) -> Point:
        tau = t - self.delay_s
        pts, times = self.points, self.times
        if tau <= 0.0 or len(pts) == 1:
            return pts[0]
        if self.repeats and math.isfinite(self.period_s) and self.period_s > 0:
            tau = math.fmod(tau, self.period_s)
        elif tau >= self.period_s:
            return pts[-1]
        i = min(bisect.bisect_right(times, tau) - 1, len(pts) - 2)
        span = times[i + 1] - times[i]
        f = (tau - times[i]) / span if math.isfinite(span) else 0.0
        (x0, y0), (x1, y1) = pts[i], pts[i + 1]
        return (x0 + f * (x1 - x0), y0 + f * (y1 - y0))


@functools.lru_cache(maxsize=1024)
def _track(ob: MovingObstacle) -> _Track:
    wp = np.asarray(ob.waypoints, dtype=np.float64).reshape(-1, 2)
    n = len(wp)
    speeds = np.broadcast_to(np.asarray(ob.speed_m_s, dtype=np.float64), (max(ob.legs, 1),))
    if ob.mode == "loop" and n > 1:
        pts, sp = np.vstack([wp, wp[:1]]), speeds
    elif ob.mode == "pingpong" and n > 1:
        pts, sp = np.vstack([wp, wp[-2::-1]]), np.concatenate([speeds, speeds[::-1]])
    else:
        pts, sp = wp, speeds[: max(n - 1, 0)]
    lengths = np.hypot(*(pts[1:] - pts[:-1]).T)
    with np.errstate(divide="ignore", invalid="ignore"):
        durations = np.where(lengths == 0.0, 0.0, lengths / sp)
    times = np.concatenate([[0.0], np.cumsum(durations)])
    return _Track(
        tuple((float(x), float(y)) for x, y in pts),
        tuple(float(v) for v in times),
        float(times[-1]),
        ob.mode != "once",
        ob.start_delay_s,
    )


def _xy(p: XY) -> Point:
    if isinstance(p, Pose2D):
        return (p.x, p.y)
    return (float(p[0]), float(p[1]))


class World:
    """A static GridMap plus the dynamic obstacles of a :class:`WorldSpec`."""

    def __init__(self, grid: GridMap, spec: WorldSpec | None = None) -> None:
        self.grid = grid
        self.spec = spec if spec is not None else WorldSpec()
        appear = np.where(grid.occupancy, -np.inf, np.inf)
        for ob in self.spec.added:
            cells = ob.all_cells()
            bad = (cells[:, 0] < 0) | (cells[:, 0] >= grid.rows)
            bad |= (cells[:, 1] < 0) | (cells[:, 1] >= grid.cols)
            if bad.any():
                r, c = cells[np.argmax(bad)]
                raise ConfigError(
                    f"added obstacle {ob.id!r}: cell {c},{r} (COL,ROW) is outside the "
                    f"{grid.cols}x{grid.rows} map {grid.name!r}"
                )
            rr, cc = cells[:, 0], cells[:, 1]
            appear[rr, cc] = np.minimum(appear[rr, cc], ob.t_appear_s)
        appear.setflags(write=False)
        self._appear = appear
        self._tracks = tuple(_track(m) for m in self.spec.moving)
        self._radii = np.array([m.radius_m for m in self.spec.moving], dtype=np.float64)
        self.change_times: tuple[float, ...] = tuple(
            sorted({ob.t_appear_s for ob in self.spec.added})
        )
        self._grids: dict[int, GridMap] = {0: self._make_grid(0)} if not self.change_times else {}

    @property
    def max_obstacle_speed_m_s(self) -> float:
        """The fastest any moving obstacle ever moves (bound for swept checks)."""
        return max((m.max_speed_m_s for m in self.spec.moving), default=0.0)

    def _epoch(self, t: float) -> int:
        return bisect.bisect_right(self.change_times, t)

    def _make_grid(self, epoch: int) -> GridMap:
        if epoch == 0:
            occ = self._appear == -np.inf
        else:
            occ = self._appear <= self.change_times[epoch - 1]
        if epoch == 0 and not self.spec.added:
            return self.grid
        return self.grid.with_occupancy(occ, f"{self.grid.name}@{epoch}")

    def occupancy_at(self, t: float) -> GridMap:
        """Static map plus every added obstacle with ``t_appear_s <= t`` (cached per change)."""
        k = self._epoch(t)
        g = self._grids.get(k)
        if g is None:
            g = self._grids[k] = self._make_grid(k)
        return g

    def obstacles_at(self, t: float) -> FloatArray:
        """Moving discs at time t as an (N, 3) array of x, y, radius (metres)."""
        out = np.empty((len(self._tracks), 3), dtype=np.float64)
        if self._tracks:
            out[:, :2] = [tr.position(t) for tr in self._tracks]
        out[:, 2] = self._radii
        return out

    # --- clearance -------------------------------------------------------------------------
    def _cells_distance(self, x: float, y: float, t: float) -> tuple[float, str]:
        """Exact distance from (x, y) to the nearest blocked cell square and its kind."""
        g = self.occupancy_at(t)
        occ, a, (ox, oy) = g.occupancy, g.cell_m, g.origin
        rows, cols = occ.shape
        r, c = g.cell_at(x, y)
        r = min(max(r, 0), rows - 1)
        c = min(max(c, 0), cols - 1)
        k = 2
        while True:
            r0, r1 = max(r - k, 0), min(r + k + 1, rows)
            c0, c1 = max(c - k, 0), min(c + k + 1, cols)
            rr, cc = np.nonzero(occ[r0:r1, c0:c1])
            best, kind = math.inf, "static"
            if rr.size:
                rr = rr + r0
                cc = cc + c0
                xlo = ox + a * cc
                ylo = oy + a * (rows - 1 - rr)
                dx = np.maximum(np.maximum(xlo - x, x - (xlo + a)), 0.0)
                dy = np.maximum(np.maximum(ylo - y, y - (ylo + a)), 0.0)
                d = np.hypot(dx, dy)
                j = int(np.argmin(d))
                best = float(d[j])
                kind = "static" if self._appear[rr[j], cc[j]] == -np.inf else "added"
            whole = r0 == 0 and c0 == 0 and r1 == rows and c1 == cols
            # every cell outside the window lies beyond one of its inner sides
            reach = min(
                x - (ox + a * c0) if c0 > 0 else math.inf,
                (ox + a * c1) - x if c1 < cols else math.inf,
                (oy + a * (rows - r0)) - y if r0 > 0 else math.inf,
                y - (oy + a * (rows - r1)) if r1 < rows else math.inf,
            )
            if whole or best <= reach:
                return best, kind
            k *= 2

    def _border_distance(self, x: float, y: float) -> float:
        ox, oy = self.grid.origin
        return min(x - ox, ox + self.grid.width_m - x, y - oy, oy + self.grid.height_m - y)

    def nearest(self, pose_xy: XY, robot_radius_m: float, t: float) -> tuple[float, str]:
        """Clearance (m) and what it is measured to: ``static``, ``added``, ``border`` or
        ``moving:<id>``."""
        x, y = _xy(pose_xy)
        best, what = self._cells_distance(x, y, t)
        b = self._border_distance(x, y)
        if b < best:
            best, what = b, "border"
        if self._tracks:
            disc = self.obstacles_at(t)
            d = np.hypot(disc[:, 0] - x, disc[:, 1] - y) - disc[:, 2]
            j = int(np.argmin(d))
            if d[j] < best:
                best, what = float(d[j]), f"moving:{self.spec.moving[j].id}"
        return best - robot_radius_m, what

    def clearance(self, pose_xy: XY, robot_radius_m: float, t: float) -> float:
        """Distance from the robot disc's edge to the nearest obstacle; <= 0 is contact."""
        return self.nearest(pose_xy, robot_radius_m, t)[0]

    def collision_at(
        self, pose_xy: XY, robot_radius_m: float, t: float, tol_m: float = 1e-9
    ) -> CollisionEvent | None:
        """The contact at time t, if clearance <= tol_m (the tolerance only ever adds
        contacts: it absorbs rounding in a touching configuration)."""
        c, what = self.nearest(pose_xy, robot_radius_m, t)
        if c > tol_m:
            return None
        x, y = _xy(pose_xy)
        return CollisionEvent(t, x, y, what, c)

    def first_contact(
        self,
        p0: XY,
        p1: XY,
        t0: float,
        t1: float,
        robot_radius_m: float,
        tol_m: float = 1e-4,
    ) -> CollisionEvent | None:
        """First contact while the robot moves straight from p0 at t0 to p1 at t1.

        Conservative advancement: clearance is 1-Lipschitz in the robot and obstacle
        positions, so a step of ``clearance / (robot speed + fastest obstacle speed)`` can
        not skip a contact; steps stop at every added obstacle's appear time. Reports the
        first sample with clearance <= tol_m. The number of samples is at most
        ``(t1 - t0) * closing_speed / tol_m`` plus the appear times, so it always ends.
        """
        if not t1 >= t0:
            raise ConfigError(f"first_contact: t1 ({t1}) must be >= t0 ({t0})")
        if not tol_m > 0:
            raise ConfigError(f"first_contact: tol_m must be > 0, got {tol_m}")
        (x0, y0), (x1, y1) = _xy(p0), _xy(p1)
        span = t1 - t0
        v_rel = math.hypot(x1 - x0, y1 - y0) / span if span > 0 else 0.0
        v_rel += self.max_obstacle_speed_m_s
        stops = [s for s in self.change_times if t0 < s < t1]
        stops.append(t1)
        t = t0
        while True:
            f = (t - t0) / span if span > 0 else 1.0
            x, y = x0 + f * (x1 - x0), y0 + f * (y1 - y0)
            c, what = self.nearest((x, y), robot_radius_m, t)
            if c <= tol_m:
                return CollisionEvent(t, x, y, what, c)
            if t >= t1:
                return None
            t_next = max(t + c / v_rel, math.nextafter(t, math.inf)) if v_rel > 0 else math.inf
            if t_next >= stops[0]:
                t_next = stops.pop(0)
            t = t_next
