"""antfield scenario files: one YAML naming a map, a start and a goal.

Schema (every level frozen, unknown keys refused)::

    name: map1                      # required
    description: "..."              # optional, default ""
    map:                            # exactly one of the five sources
      movingai: movingai/arena.map  #   a MovingAI .map, path relative to this file
      scenario: maps/map1.yaml      #   the (inflated) grid of another scenario file,
                                    #   relative path; start and goal are still given here
      ros: warehouse/map.yaml       #   a ROS map_server map.yaml, relative path
      random: {rows: 20, cols: 20, density: 0.25, seed: 3}
                                    #   stack.nav.mapgen.random_map: start and goal
                                    #   guaranteed 8-connected (strict rule)
      cells:                        #   hand-made; each layer adds obstacles:
        rows: 20                    #     optional when rows_text is given
        cols: 20
        rows_text: ["..#.", ...]    #     '.' free, '#' or '@' blocked, row 0 on top
        obstacles: [[col, row], ...]
        rectangles: [{col: 3, row: 4, width: 5, height: 1}]  # top-left cell + size
    cell_m: 1.0                     # metres per cell; default 1.0, or the ROS
                                    #   resolution (giving a different one is an error)
    inflate_m: 0.0                  # obstacle inflation radius (GridMap.inflated)
    start: [col, row]               # COL,ROW with row 0 at the top (MovingAI, images)
    goal: [col, row]
    # simulation sections, typed in robot_sim.sections (all optional):
    world: {moving: [...], added: [...], start_delay_jitter_s: 0}
    rover: {max_speed_m_s: 0.5, ...}          # robot_sim.rover.RoverLimits
    lidar: {beams: 360, fov_deg: 360, ...}
    controller: {name: iapf, params: {...}}   # checked against the controller registry
    planner: {name: iaco, params: {...}}      # checked against the planner registry
    sim: {dt_s: 0.1, max_time_s: 200, seed: 0, ...}

Errors name the file and the field path (``map1.yaml: map.random.density: must be
in [0, 1)``). Start and goal must be on the map and free after inflation, and no added
obstacle or moving disc may cover them (see :mod:`robot_sim.sections`).
:func:`parse_scenario_spec` is pure; :func:`build_scenario` reads the map files a
spec refers to; :func:`load_scenario` does both.
"""

from __future__ import annotations

from collections.abc import Mapping
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from robot_sim.sections import (
    ControllerSection,
    LidarSection,
    PlannerSection,
    RoverLimits,
    SimSection,
    WorldSection,
    check_against_grid,
)
from stack.errors import AntfieldError, ConfigError, MapFormatError
from stack.maps._validate import check_map_size, safe_load, validation_error, yaml_error
from stack.maps.movingai import load_movingai_map
from stack.maps.ros import load_ros_map
from stack.nav.grid import Cell, GridMap
from stack.nav.mapgen import random_map

ColRow = tuple[int, int]
"""A cell as written in scenario files: ``[col, row]``, row 0 at the top."""

_NESTING: ContextVar[tuple[Path, ...]] = ContextVar("scenario_nesting")

EXTENSION_SECTIONS = ("world", "rover", "lidar", "controller", "planner", "sim")


class _Strict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RandomSource(_Strict):
    """A seeded random map (stack.nav.mapgen.random_map)."""

    rows: int
    cols: int
    density: float
    seed: int = Field(ge=0, description="numpy's generators take only seeds >= 0")

    @field_validator("rows", "cols")
    @classmethod
    def _positive(cls, v: int) -> int:
        if v < 1:
            raise ValueError(f"must be >= 1, got {v}")
        return v

    @model_validator(mode="after")
    def _size(self) -> RandomSource:
        check_map_size(self.rows, self.cols)
        return self

    @field_validator("density")
    @classmethod
    def _density(cls, v: float) -> float:
        if not 0.0 <= v < 1.0:
            raise ValueError(f"must be in [0, 1), got {v}")
        return v


class Rectangle(_Strict):
    """A filled block: top-left cell (col, row) and size in cells."""

    col: int
    row: int
    width: int
    height: int

    @field_validator("width", "height")
    @classmethod
    def _positive(cls, v: int) -> int:
        if v < 1:
            raise ValueError(f"must be >= 1, got {v}")
        return v


class CellsSource(_Strict):
    """A hand-made map: rows_text, then obstacles, then rectangles, all blocked."""

    rows: int | None = None
    cols: int | None = None
    rows_text: list[str] | None = None
    obstacles: list[ColRow] = []
    rectangles: list[Rectangle] = []

    @model_validator(mode="after")
    def _shape(self) -> CellsSource:
        if self.rows_text is not None:
            if not self.rows_text:
                raise ValueError("rows_text must have at least one row")
            widths = {len(r) for r in self.rows_text}
            if len(widths) != 1:
                bad = next(
                    n for n, r in enumerate(self.rows_text) if len(r) != len(self.rows_text[0])
                )
                raise ValueError(
                    f"rows_text row {bad} has {len(self.rows_text[bad])} characters, "
                    f"row 0 has {len(self.rows_text[0])}"
                )
            for n, text in enumerate(self.rows_text):
                for c, ch in enumerate(text):
                    if ch not in ".#@":
                        raise ValueError(
                            f"rows_text row {n} column {c}: unknown character {ch!r} "
                            "(use '.' free, '#' or '@' blocked)"
                        )
            rows, cols = len(self.rows_text), len(self.rows_text[0])
            if self.rows is not None and self.rows != rows:
                raise ValueError(f"rows is {self.rows} but rows_text has {rows} rows")
            if self.cols is not None and self.cols != cols:
                raise ValueError(f"cols is {self.cols} but rows_text has {cols} columns")
        elif self.rows is None or self.cols is None:
            raise ValueError("give rows and cols, or rows_text")
        elif self.rows < 1 or self.cols < 1:
            raise ValueError(f"rows and cols must be >= 1, got {self.rows}x{self.cols}")
        rows, cols = self.shape
        check_map_size(rows, cols)
        for n, (c, r) in enumerate(self.obstacles):
            if not (0 <= c < cols and 0 <= r < rows):
                raise ValueError(f"obstacles[{n}] [{c}, {r}] is outside the {cols}x{rows} map")
        for n, rect in enumerate(self.rectangles):
            if not (
                rect.col >= 0
                and rect.row >= 0
                and rect.col + rect.width <= cols
                and rect.row + rect.height <= rows
            ):
                raise ValueError(
                    f"rectangles[{n}] (col {rect.col}, row {rect.row}, {rect.width}x"
                    f"{rect.height}) does not fit the {cols}x{rows} map"
                )
        return self

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        if self.rows_text is not None:
            return (len(self.rows_text), len(self.rows_text[0]))
        assert self.rows is not None and self.cols is not None
        return (self.rows, self.cols)

    def occupancy(self) -> np.ndarray[Any, np.dtype[np.bool_]]:
        """The blocked cells, row 0 at the top."""
        occ = np.zeros(self.shape, dtype=bool)
        if self.rows_text is not None:
            occ |= np.array([[ch != "." for ch in r] for r in self.rows_text], dtype=bool)
        for c, r in self.obstacles:
            occ[r, c] = True
        for rect in self.rectangles:
            occ[rect.row : rect.row + rect.height, rect.col : rect.col + rect.width] = True
        return occ


class MapSource(_Strict):
    """Where the grid comes from: exactly one of the five keys."""

    movingai: str | None = None
    scenario: str | None = None
    ros: str | None = None
    random: RandomSource | None = None
    cells: CellsSource | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> MapSource:
        keys = ("movingai", "scenario", "ros", "random", "cells")
        given = [k for k in keys if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "give exactly one of movingai, scenario, ros, random, cells"
                + (f"; got {', '.join(given)}" if given else "")
            )
        return self


class ScenarioSpec(_Strict):
    """The validated scenario file. Cells are ``[col, row]`` as written."""

    name: str
    description: str = ""
    map: MapSource
    cell_m: float | None = None
    inflate_m: float = 0.0
    start: ColRow
    goal: ColRow

    # --- simulation sections (robot_sim.sections); defaults when left out ----------
    world: WorldSection = Field(default_factory=WorldSection)
    rover: RoverLimits = Field(default_factory=RoverLimits)
    lidar: LidarSection = Field(default_factory=LidarSection)
    controller: ControllerSection = Field(default_factory=ControllerSection)
    planner: PlannerSection = Field(default_factory=PlannerSection)
    sim: SimSection = Field(default_factory=SimSection)

    @field_validator("name")
    @classmethod
    def _named(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must not be empty")
        return v

    @field_validator("cell_m")
    @classmethod
    def _cell(cls, v: float | None) -> float | None:
        if v is not None and not v > 0:
            raise ValueError(f"must be > 0, got {v}")
        return v

    @field_validator("inflate_m")
    @classmethod
    def _inflate(cls, v: float) -> float:
        if not v >= 0:
            raise ValueError(f"must be >= 0, got {v}")
        return v


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario: the (inflated) grid and numpy ``(row, col)`` start and goal."""

    name: str
    grid: GridMap
    start: Cell
    goal: Cell
    source: Path
    description: str = ""
    spec: ScenarioSpec | None = None
    extensions: Mapping[str, dict[str, Any]] = field(default_factory=dict)
    """The simulation sections the file gave explicitly, as validated mappings."""


def load_yaml(text: str, source: object) -> Any:
    """YAML text to Python data (safe_load); a syntax error names file and line."""
    try:
        return safe_load(text)
    except yaml.YAMLError as err:
        raise yaml_error(source, err) from err


def spec_from_dict(data: Any, source: object = "<string>") -> ScenarioSpec:
    """Validate an already parsed scenario mapping."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a scenario must be a mapping of keys")
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as err:
        raise validation_error(source, err) from None
    period = spec.controller.params.get("control_period_s")
    if period is not None and abs(float(period) - spec.sim.dt_s) > 1e-12:
        raise ConfigError(
            f"{source}: controller.params.control_period_s: {period} must equal sim.dt_s "
            f"({spec.sim.dt_s}): the loop calls the controller once per step"
        )
    return spec


def parse_scenario_spec(text: str, source: object = "<string>") -> ScenarioSpec:
    """Validate the text of a scenario file (pure)."""
    return spec_from_dict(load_yaml(text, source), source)


def _cell(source: object, what: str, col_row: ColRow, grid: GridMap, inflated: bool) -> Cell:
    c, r = col_row
    cell = (r, c)
    if not grid.in_bounds(cell):
        raise ConfigError(
            f"{source}: {what}: [{c}, {r}] (COL,ROW) is outside the {grid.cols}x{grid.rows} map"
        )
    if not grid.is_free(cell):
        after = " after inflation" if inflated else ""
        raise ConfigError(f"{source}: {what}: [{c}, {r}] (COL,ROW) is an obstacle{after}")
    return cell


def _resolve(base_dir: Path, text: str) -> Path:
    p = Path(text)
    return p if p.is_absolute() else base_dir / p


def _file_grid(spec: ScenarioSpec, src: Path, base: Path) -> GridMap:
    """The grid of a movingai or ros source; errors name the scenario and the key."""
    m = spec.map
    key = "movingai" if m.movingai is not None else "ros"
    try:
        if m.movingai is not None:
            return load_movingai_map(_resolve(base, m.movingai), cell_m=spec.cell_m or 1.0)
        assert m.ros is not None
        grid = load_ros_map(_resolve(base, m.ros))
    except ConfigError as err:
        raise ConfigError(f"{src}: map.{key}: {err}") from err
    if spec.cell_m is not None and abs(spec.cell_m - grid.cell_m) > 1e-12:
        raise ConfigError(
            f"{src}: cell_m: {spec.cell_m} differs from the ROS map's resolution "
            f"{grid.cell_m}; leave cell_m out"
        )
    return grid


def _random_grid(spec: ScenarioSpec, rnd: RandomSource, src: Path) -> GridMap:
    probe = GridMap(np.zeros((rnd.rows, rnd.cols), dtype=bool))
    start = _cell(src, "start", spec.start, probe, False)
    goal = _cell(src, "goal", spec.goal, probe, False)
    try:
        return random_map(
            rnd.rows, rnd.cols, rnd.density, rnd.seed, start, goal, cell_m=spec.cell_m or 1.0
        )
    except AntfieldError as err:
        raise ConfigError(f"{src}: map.random: {err}") from err


_MAX_NESTING = 8


def _scenario_grid(spec: ScenarioSpec, text: str, src: Path, base: Path) -> GridMap:
    """The grid of the scenario file a ``map.scenario`` source names (nesting bounded)."""
    path = _resolve(base, text)
    try:
        resolved = path.resolve()
    except (OSError, ValueError) as err:  # ValueError: a NUL in the path
        raise ConfigError(f"{src}: map.scenario: {text!r}: cannot read: {err}") from None
    chain = _NESTING.get(())
    if resolved in chain or len(chain) >= _MAX_NESTING:
        raise ConfigError(f"{src}: map.scenario: {text} refers back to itself (or nests too deep)")
    token = _NESTING.set((*chain, src.resolve(), resolved))
    try:
        grid = load_scenario(path).grid
    except ConfigError as err:
        raise ConfigError(f"{src}: map.scenario: {err}") from err
    finally:
        _NESTING.reset(token)
    if spec.cell_m is not None and abs(spec.cell_m - grid.cell_m) > 1e-12:
        raise ConfigError(
            f"{src}: cell_m: {spec.cell_m} differs from {text}'s {grid.cell_m}; leave cell_m out"
        )
    return grid


def build_scenario(
    spec: ScenarioSpec, source: str | Path, base_dir: Path | None = None
) -> Scenario:
    """Make the grid a spec describes; map paths are relative to base_dir (default:
    the scenario file's folder)."""
    src = Path(source)
    base = base_dir if base_dir is not None else src.parent
    m = spec.map
    if m.random is not None:
        grid = _random_grid(spec, m.random, src)
        grid = grid.with_occupancy(grid.occupancy, name=f"{spec.name} ({grid.name})")
    elif m.cells is not None:
        grid = GridMap(m.cells.occupancy(), spec.cell_m or 1.0, name=spec.name)
    elif m.scenario is not None:
        grid = _scenario_grid(spec, m.scenario, src, base)
    else:
        grid = _file_grid(spec, src, base)
    _cell(src, "start", spec.start, grid, False)
    _cell(src, "goal", spec.goal, grid, False)
    inflated = spec.inflate_m > 0
    if inflated:
        grid = grid.inflated(spec.inflate_m)
    start = _cell(src, "start", spec.start, grid, inflated)
    goal = _cell(src, "goal", spec.goal, grid, inflated)
    check_against_grid(src, spec.world, grid, start, goal)
    extensions = {
        k: getattr(spec, k).model_dump(exclude_unset=True)
        for k in EXTENSION_SECTIONS
        if k in spec.model_fields_set
    }
    return Scenario(spec.name, grid, start, goal, src, spec.description, spec, extensions)


def parse_scenario(text: str, source: str | Path, base_dir: Path | None = None) -> Scenario:
    """Validate scenario text and build its grid (reads the map files it names)."""
    return build_scenario(parse_scenario_spec(text, source), source, base_dir)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario YAML file and build its grid."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(p, "no such file") from None
    except (OSError, ValueError) as err:  # ValueError: undecodable, or a NUL in the path
        raise MapFormatError(p, f"cannot read: {err}") from err
    return parse_scenario(text, p)
