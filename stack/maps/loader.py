"""One entry point for every map file: ``load_map(path) -> LoadedMap``.

Dispatch by suffix: ``.map`` is a MovingAI map; ``.yaml`` / ``.yml`` with an
``image:`` key is a ROS map_server map; a ``.yaml`` with map_server's keys but no
``image:`` is a ROS map missing its image (said so, not read as a broken scenario); any
other ``.yaml`` is an antfield scenario.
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
ROS_KEYS = frozenset({"resolution", "origin", "occupied_thresh", "free_thresh", "negate"})
"""Keys of a map_server ``map.yaml`` that a scenario file never has."""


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
    except (OSError, ValueError) as err:  # ValueError: undecodable, or a NUL in the path
        raise MapFormatError(p, f"cannot read: {err}") from err
    data = load_yaml(text, p)
    if isinstance(data, dict) and "image" in data:
        return LoadedMap(load_ros_map(p), None, None, p)
    if isinstance(data, dict) and ROS_KEYS & set(data) and not {"name", "map"} & set(data):
        found = ", ".join(sorted(ROS_KEYS & set(data)))
        raise MapFormatError(p, f"a ROS map_server map.yaml ({found}) needs 'image:', the "
                             "path of its .pgm or .png, relative to this file")
    scenario = build_scenario(spec_from_dict(data, p), p)
    return LoadedMap(scenario.grid, scenario.start, scenario.goal, p, scenario)
