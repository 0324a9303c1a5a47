"""Typed simulation sections of a scenario file: world, rover, lidar, controller, planner, sim.

Every model is frozen and refuses unknown keys, so a typo is an error naming the file
and the field path (``dynamic.yaml: world.moving.2.speed_m_s: must be >= 0``). The
world's pydantic specs are reused from :mod:`robot_sim.world` and the rover's limits
from :mod:`robot_sim.rover` rather than duplicated::

    world:
      moving:                       # robot_sim.world.MovingObstacle, world metres
        - {id: m1, radius_m: 0.4, waypoints: [[5, 2], [5, 17]], speed_m_s: 0.3,
           mode: pingpong, start_delay_s: 0}
      added:                        # cells blocked from t_appear_s on, unknown to the plan
        - {id: a1, t_appear_s: 0, cells: [[col, row], ...]}   # COL,ROW like start/goal
      start_delay_jitter_s: 0.0     # a seeded run adds U(0, jitter) to every start_delay_s
    rover: {max_speed_m_s: 0.5, radius_m: 0.2, ...}       # robot_sim.rover.RoverLimits
    lidar: {beams: 360, fov_deg: 360, range_max_m: 8, range_min_m: 0.05,
            noise_std_m: 0.0, seed: null}                   # seed null: the run's seed
    controller: {name: iapf, params: {...}}   # params checked against the registry
    planner: {name: iaco, params: {...}}      # name "none": no global planner
    sim: {dt_s: 0.1, max_time_s: 200, seed: 0, goal_tolerance_m: 0.25,
          on_collision: stop, start_yaw_rad: null}   # null: face the first sub-goal

``added`` cells are written ``[col, row]`` (row 0 at the top) like ``start`` and
``goal`` and converted to :class:`robot_sim.world.AddedObstacle`'s numpy
``(row, col)`` by :meth:`AddedSection.to_obstacle`. The map-dependent checks (cells on
the map, start and goal not covered) are in :func:`check_against_grid`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

from robot_sim.rover import RoverLimits
from robot_sim.world import AddedObstacle, MovingObstacle, WorldSpec
from stack.errors import AntfieldError, ConfigError
from stack.nav.grid import Cell, GridMap
from stack.nav.interfaces import Params

if TYPE_CHECKING:
    from robot_sim.lidar import Lidar

ColRow = tuple[int, int]
"""A cell as written in scenario files: ``[col, row]``, row 0 at the top."""

NO_PLANNER = "none"
"""Planner name meaning no global planner: the controller gets [start, goal]."""


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


def _problems(err: ValidationError) -> str:
    parts = []
    for item in err.errors():
        loc = ".".join(str(p) for p in item["loc"]) or "(root)"
        msg = "unknown parameter" if item["type"] == "extra_forbidden" else str(item["msg"])
        parts.append(f"{loc}: {msg}")
    return "; ".join(parts)


class AddedSection(_Strict):
    """Cells ``[col, row]`` that become blocked at ``t_appear_s`` (the paper's added
    static obstacles, which the global plan did not know)."""

    id: str = "added"
    t_appear_s: float = 0.0
    cells: tuple[ColRow, ...]

    @field_validator("cells")
    @classmethod
    def _some(cls, v: tuple[ColRow, ...]) -> tuple[ColRow, ...]:
        if not v:
            raise ValueError("give at least one [col, row] cell")
        return v

    @field_validator("t_appear_s")
    @classmethod
    def _t(cls, v: float) -> float:
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"must be >= 0 and finite (s), got {v}")
        return v

    def to_obstacle(self) -> AddedObstacle:
        """The robot_sim spec, cells as numpy ``(row, col)``."""
        return AddedObstacle(
            id=self.id, t_appear_s=self.t_appear_s, cells=tuple((r, c) for c, r in self.cells)
        )


class WorldSection(_Strict):
    """Moving discs and added cells; ``start_delay_jitter_s`` varies timing per seed."""

    moving: tuple[MovingObstacle, ...] = ()
    added: tuple[AddedSection, ...] = ()
    start_delay_jitter_s: float = Field(default=0.0, ge=0.0)

    @field_validator("moving")
    @classmethod
    def _unique(cls, v: tuple[MovingObstacle, ...]) -> tuple[MovingObstacle, ...]:
        ids = [m.id for m in v]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"moving obstacle ids must be unique; repeated: {', '.join(dup)}")
        return v

    def to_world_spec(self, seed: int | None = None) -> WorldSpec:
        """The robot_sim WorldSpec; with a seed and a jitter, every moving obstacle's
        start delay grows by an independent U(0, jitter) draw of ``default_rng(seed)``."""
        moving = self.moving
        if seed is not None and self.start_delay_jitter_s > 0 and moving:
            extra = np.random.default_rng(seed).uniform(0.0, self.start_delay_jitter_s, len(moving))
            moving = tuple(
                m.model_copy(update={"start_delay_s": m.start_delay_s + float(e)})
                for m, e in zip(moving, extra, strict=True)
            )
        return WorldSpec(moving=moving, added=tuple(a.to_obstacle() for a in self.added))


class LidarSection(_Strict):
    """The simulated LiDAR (robot_sim.lidar.Lidar); ``seed`` None uses the run's seed."""

    beams: int = Field(default=360, ge=1, le=100_000)
    fov_deg: float = Field(default=360.0, gt=0.0, le=360.0)
    range_max_m: float = Field(default=8.0, gt=0.0)
    range_min_m: float = Field(default=0.05, ge=0.0)
    noise_std_m: float = Field(default=0.0, ge=0.0)
    seed: int | None = None

    @field_validator("range_max_m", "noise_std_m")
    @classmethod
    def _finite(cls, v: float, info: ValidationInfo) -> float:
        if not math.isfinite(v):
            raise ValueError(f"must be finite, got {v}")
        return v

    @field_validator("range_min_m")
    @classmethod
    def _below_max(cls, v: float, info: ValidationInfo) -> float:
        top = info.data.get("range_max_m")
        if top is not None and v >= top:
            raise ValueError(f"must be below range_max_m ({top}), got {v}")
        return v

    def build(self, run_seed: int | None) -> Lidar:
        """A fresh sensor; its noise generator is seeded by ``seed`` or the run's seed."""
        from robot_sim.lidar import Lidar

        return Lidar(
            beams=self.beams,
            fov_rad=math.radians(self.fov_deg),
            range_max_m=self.range_max_m,
            range_min_m=self.range_min_m,
            noise_std_m=self.noise_std_m,
            seed=self.seed if self.seed is not None else run_seed,
        )


class ControllerSection(_Strict):
    """A local planner by registry name; ``params`` are validated by its model."""

    name: str = "iapf"
    params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        from stack.nav.controllers import get_controller

        try:
            get_controller(v)
        except AntfieldError as err:
            raise ValueError(str(err)) from None
        return v

    @field_validator("params")
    @classmethod
    def _valid(cls, v: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        name = info.data.get("name")
        if name is not None:
            from stack.nav.controllers import get_controller

            model = get_controller(name).params
            try:
                model.model_validate(v)
            except ValidationError as err:
                raise ValueError(
                    f"{_problems(err)} (controller {name!r} takes: "
                    f"{', '.join(model.model_fields)})"
                ) from None
        return v



class PlannerSection(_Strict):
    """A global planner by registry name, or ``none`` (the sub-goal is the goal)."""

    name: str = "iaco"
    params: dict[str, Any] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _known(cls, v: str) -> str:
        if v == NO_PLANNER:
            return v
        from stack.nav.planners import get_planner

        try:
            get_planner(v)
        except AntfieldError as err:
            raise ValueError(f"{err} (or {NO_PLANNER!r})") from None
        return v

    @field_validator("params")
    @classmethod
    def _valid(cls, v: dict[str, Any], info: ValidationInfo) -> dict[str, Any]:
        name = info.data.get("name")
        if name == NO_PLANNER and v:
            raise ValueError(f"planner {NO_PLANNER!r} takes no parameters")
        if name is not None and name != NO_PLANNER:
            from stack.nav.planners import get_planner

            model = get_planner(name).params
            try:
                model.model_validate(v)
            except ValidationError as err:
                raise ValueError(
                    f"{_problems(err)} (planner {name!r} takes: {', '.join(model.model_fields)})"
                ) from None
        return v

    def make_params(self) -> Params:
        from stack.nav.planners import make_params

        return make_params(self.name, self.params)


ROVER_TO_CONTROLLER: dict[str, str] = {
    "max_speed_m_s": "max_speed_mps",
    "max_yaw_rate_rad_s": "max_yaw_rate_rps",
    "max_accel_m_s2": "max_accel_mps2",
    "max_yaw_accel_rad_s2": "max_yaw_accel_rps2",
    "holonomic": "holonomic",
    "radius_m": "robot_radius_m",
}
"""RoverLimits field -> the local-planner parameter that models it. The footprint is
the rover's own, as Nav2's ``robot_radius`` is the robot's: a local planner's default
radius stands only when it runs without a rover (tests, the bare controllers)."""


def controller_limits(rover: RoverLimits) -> dict[str, Any]:
    """The local-planner parameters modelling ``rover``'s limits, the same for the
    one-process simulation and the controller node (a controller whose model lacks
    one of them ignores it)."""
    return {param: getattr(rover, field) for field, param in ROVER_TO_CONTROLLER.items()}


def local_planner_params(
    name: str,
    params: Mapping[str, Any],
    *,
    period_s: float,
    rover: RoverLimits | None,
    subgoals: bool,
) -> Params:
    """The parameters of a run's local planner ``name``: ``params`` over the defaults the
    run implies: ``control_period_s`` (the simulation step, or the node's period), the
    rover's limits (:func:`controller_limits`) and ``mode: subgoals`` when it follows a
    global path. Defaults the planner's model lacks are left out. The one rule of the
    one-process simulation and the controller node."""
    from stack.nav.controllers import get_controller, make_params

    fields = get_controller(name).params.model_fields
    merged: dict[str, Any] = {"control_period_s": period_s}
    if rover is not None:
        merged.update(controller_limits(rover))
    if subgoals:
        merged["mode"] = "subgoals"
    merged = {k: v for k, v in merged.items() if k in fields}
    merged.update(params)
    return make_params(name, merged)


class SimSection(_Strict):
    """The loop of robot_sim.sim.simulate: step, time budget, seed, goal, collisions."""

    dt_s: float = Field(default=0.1, gt=0.0, le=10.0)
    max_time_s: float = Field(default=200.0, gt=0.0, le=1e6)
    seed: int = Field(default=0, ge=0)
    goal_tolerance_m: float = Field(default=0.25, gt=0.0)
    on_collision: Literal["stop", "continue"] = "stop"
    start_yaw_rad: float | None = None


def check_against_grid(source: object, world: WorldSection, grid: GridMap, start: Cell,
                       goal: Cell) -> None:
    """Map-dependent checks of the world section: added cells on the map and covering
    neither start nor goal; moving discs not on the start or goal at t = 0 (scripts may
    cross them later: that is the point of a dynamic scenario)."""
    for i, added in enumerate(world.added):
        for j, (c, r) in enumerate(added.cells):
            where = f"{source}: world.added.{i}.cells.{j}"
            if not grid.in_bounds((r, c)):
                raise ConfigError(
                    f"{where}: [{c}, {r}] (COL,ROW) is outside the {grid.cols}x{grid.rows} map"
                )
            for what, cell in (("start", start), ("goal", goal)):
                if (r, c) == cell:
                    raise ConfigError(f"{where}: [{c}, {r}] (COL,ROW) covers the {what}")
    for i, m in enumerate(world.moving):
        x0, y0 = m.position_at(0.0)
        for what, cell in (("start", start), ("goal", goal)):
            cx, cy = grid.centre(cell)
            if math.hypot(cx - x0, cy - y0) <= m.radius_m:
                raise ConfigError(
                    f"{source}: world.moving.{i}: obstacle {m.id!r} covers the {what} at t=0"
                )


__all__ = [
    "NO_PLANNER",
    "ROVER_TO_CONTROLLER",
    "AddedSection",
    "ControllerSection",
    "LidarSection",
    "PlannerSection",
    "RoverLimits",
    "SimSection",
    "WorldSection",
    "check_against_grid",
    "controller_limits",
]
