"""Planner and controller interfaces (Nav2's nav2_core split, in Python).

A global planner makes one plan per call: ``plan(grid, start, goal, *, params, rng,
cancel) -> PlanResult``. A local planner computes one command per call:
``set_path``, ``compute_command(pose, velocity, scan) -> VelocityCommand``, ``reset``.
The node that hosts either owns the rate. Failures are typed exceptions from
:mod:`stack.errors`, never an empty path.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict

from stack.errors import GoalOccupied, PlannerTimedOut, StartOccupied
from stack.nav.grid import Cell, CornerRule, GridMap


class Params(BaseModel):
    """Base of every algorithm's parameters: frozen, unknown keys refused."""

    model_config = ConfigDict(frozen=True, extra="forbid")


class CancelToken(Protocol):
    """Anything with ``is_set()``: a ``threading.Event`` or a :class:`Deadline`."""

    def is_set(self) -> bool: ...


class Deadline:
    """A cancel token that trips after ``budget_s`` seconds of wall time."""

    def __init__(self, budget_s: float) -> None:
        self.budget_s = budget_s
        self._end = time.perf_counter() + budget_s

    def is_set(self) -> bool:
        return time.perf_counter() >= self._end


def check_cancel(cancel: CancelToken | None, planner: str) -> None:
    """Raise PlannerTimedOut when the token is set."""
    if cancel is not None and cancel.is_set():
        raise PlannerTimedOut(f"{planner}: cancelled or out of time")


@dataclass(frozen=True)
class PlanResult:
    """One global plan. ``cells`` run from start to goal; lengths are metres."""

    planner: str
    cells: tuple[Cell, ...]
    path_m: npt.NDArray[np.float64]
    length_m: float
    turning_points: int
    elapsed_s: float
    corner_rule: CornerRule
    seed: int | None = None
    iterations: int | None = None
    convergence: tuple[float, ...] = ()
    raw_cells: tuple[Cell, ...] = ()
    raw_length_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def path_length_cells(cells: Sequence[Cell]) -> float:
    """Euclidean length of a cell path in cell units."""
    if len(cells) < 2:
        return 0.0
    a = np.asarray(cells, dtype=np.float64)
    return float(np.hypot(*(a[1:] - a[:-1]).T).sum())


def turning_points(cells: Sequence[Cell]) -> int:
    """Interior nodes where the heading changes (docs/method.md#reported-statistics)."""
    if len(cells) < 3:
        return 0
    a = np.asarray(cells, dtype=np.int64)
    d = a[1:] - a[:-1]
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = (d[:-1] * d[1:]).sum(axis=1)
    return int(np.count_nonzero((cross != 0) | (dot < 0)))


def check_endpoints(grid: GridMap, start: Cell, goal: Cell) -> None:
    """Raise OutOfBounds, StartOccupied or GoalOccupied, naming the cell as COL,ROW."""
    grid.require_in_bounds(start, "start")
    grid.require_in_bounds(goal, "goal")
    if not grid.is_free(start):
        raise StartOccupied(f"start {start[1]},{start[0]} (COL,ROW) is inside an obstacle")
    if not grid.is_free(goal):
        raise GoalOccupied(f"goal {goal[1]},{goal[0]} (COL,ROW) is inside an obstacle")


def make_result(
    planner: str,
    grid: GridMap,
    cells: Sequence[Cell],
    t0: float,
    rule: CornerRule,
    **kw: Any,
) -> PlanResult:
    """Build a PlanResult, computing metres, length and turning points from the cells."""
    cells_t = tuple((int(r), int(c)) for r, c in cells)
    raw = kw.pop("raw_cells", ())
    raw_t = tuple((int(r), int(c)) for r, c in raw)
    return PlanResult(
        planner=planner,
        cells=cells_t,
        path_m=grid.centres(cells_t),
        length_m=path_length_cells(cells_t) * grid.cell_m,
        turning_points=turning_points(cells_t),
        elapsed_s=time.perf_counter() - t0,
        corner_rule=rule,
        raw_cells=raw_t,
        raw_length_m=path_length_cells(raw_t) * grid.cell_m if raw_t else None,
        **kw,
    )


class GlobalPlanner(Protocol):
    """The call every registered planner answers."""

    def __call__(
        self,
        grid: GridMap,
        start: Cell,
        goal: Cell,
        *,
        params: Any,
        rng: np.random.Generator | None,
        cancel: CancelToken | None,
    ) -> PlanResult: ...


@dataclass(frozen=True)
class PlannerSpec:
    """Registry entry: name, parameter model, function, and whether it is stochastic."""

    name: str
    params: type[Params]
    fn: GlobalPlanner
    stochastic: bool
    summary: str


# --- local planning types ------------------------------------------------------------------


@dataclass(frozen=True)
class Pose2D:
    """Planar pose in the map frame: x east, y north (m), yaw from +x (rad, CCW)."""

    x: float
    y: float
    yaw: float = 0.0


@dataclass(frozen=True)
class Velocity:
    """Body-frame velocity: forward vx, lateral vy (m/s, holonomic only), yaw rate wz."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0


VelocityCommand = Velocity
"""The command a controller returns, in the body frame."""


@dataclass(frozen=True)
class ScanData:
    """A 2-D LiDAR scan shaped like the scan message: beams from angle_min, CCW,
    relative to the sensor heading; ranges above range_max mean no return."""

    ranges: npt.NDArray[np.float32]
    angle_min: float
    angle_increment: float
    range_max: float
    range_min: float = 0.0
    stamp_s: float | None = None
    """When the scan was taken (s, the caller's clock); None: one control period after
    the previous scan (see :class:`ScanClock`)."""
    origin: Pose2D | None = None
    """The sensor pose the ranges were measured from; None: the pose the caller gives.
    A controller in a process graph gets its scan and its odometry at different times
    (the scan is up to one scan period older): beams are projected from here."""

    def sensor_pose(self, pose: Pose2D) -> Pose2D:
        """Where the beams start: :attr:`origin`, else ``pose``."""
        return self.origin if self.origin is not None else pose

    def points(self, pose: Pose2D) -> npt.NDArray[np.float64]:
        """World (x, y) of every beam that returned, for a sensor at pose (or at
        :attr:`origin` when the scan names it)."""
        pose = self.sensor_pose(pose)
        r = np.asarray(self.ranges, dtype=np.float64)
        ang = pose.yaw + self.angle_min + self.angle_increment * np.arange(r.size)
        ok = np.isfinite(r) & (r < self.range_max) & (r >= self.range_min)
        return np.stack(
            [pose.x + r[ok] * np.cos(ang[ok]), pose.y + r[ok] * np.sin(ang[ok])], axis=1
        )


class ScanClock:
    """A controller's time, from the scans it is given: ``stamp_s`` relative to the first
    scan since :meth:`reset`, or ``k * period`` for the k-th unstamped scan (the
    one-process loop's fixed step). A scan with the stamp of the previous one is not
    new: a controller ticking faster than its LiDAR (20 Hz on 10 Hz scans) sees it
    twice, and must not count it as a second observation or as time passing."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.reset()

    def reset(self) -> None:
        self._calls = 0
        self._t0: float | None = None
        self._last: float | None = None
        self.t = 0.0
        self.new = True

    def tick(self, scan: ScanData) -> float:
        """The scan's time; sets :attr:`new`."""
        stamp = scan.stamp_s
        if stamp is None:
            self.t, self.new = self._calls * self.period_s, True
        else:
            if self._t0 is None:
                self._t0 = stamp
            self.new = stamp != self._last
            self._last = stamp
            self.t = stamp - self._t0
        self._calls += 1
        return self.t


def wrap_angle(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi

