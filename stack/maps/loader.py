"""One entry point for every map file: ``load_map(path) -> LoadedMap``.

Dispatch by suffix: ``.map`` is a MovingAI map; ``.yaml`` / ``.yml`` with an
``image:`` key is a ROS map_server map; any other ``.yaml`` is an antfield scenario.
Only scenarios carry a start and goal; the others give ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from stack.errors import ConfigError, MapFormatError
from stack.maps.movingai import load_movingai_map
from stack.maps.ros import load_ros_map
from stack.maps.scenario import Scenario, build_scenario, load_yaml, spec_from_dict
from stack.nav.grid import Cell, GridMap

SUFFIXES = (".map", ".yaml", ".yml")


@dataclass(frozen=True)
class LoadedMap:
    """A grid with the start and goal its file names (numpy ``(row, col)``), if any."""

    grid: GridMap
    start: Cell | None
    goal: Cell | None
    source: Path
    scenario: Scenario | None = None


def load_map(path: str | Path) -> LoadedMap:
    """Load a MovingAI ``.map``, a ROS ``map.yaml`` or a scenario YAML."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in SUFFIXES:
        raise ConfigError(
            f"{p}: unknown map format {p.suffix or '(no suffix)'!r}; "
            "use .map (MovingAI), map.yaml with image: (ROS) or a scenario .yaml"
        )
    if not p.is_file():
        raise MapFormatError(p, "no such file")
    if suffix == ".map":
        return LoadedMap(load_movingai_map(p), None, None, p)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise MapFormatError(p, f"cannot read: {err}") from err
    data = load_yaml(text, p)
    if isinstance(data, dict) and "image" in data:
        return LoadedMap(load_ros_map(p), None, None, p)
    scenario = build_scenario(spec_from_dict(data, p), p)
    return LoadedMap(scenario.grid, scenario.start, scenario.goal, p, scenario)
