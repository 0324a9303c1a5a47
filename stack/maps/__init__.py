"""Map files: MovingAI ``.map`` / ``.scen``, ROS map_server ``map.yaml``, scenario YAML.

``load_map`` (in :mod:`stack.maps.loader`) picks the format by suffix; each format
module keeps a pure ``parse_*`` (text or bytes in, GridMap out) and thin
``load_*`` / ``save_*`` file wrappers.
"""

from __future__ import annotations

from stack.maps.loader import LoadedMap, load_map
from stack.maps.movingai import (
    Problem,
    format_movingai_map,
    format_scen,
    load_movingai_map,
    load_scen,
    parse_movingai_map,
    parse_scen,
    save_movingai_map,
    save_scen,
)
from stack.maps.ros import (
    RosMapMeta,
    grid_from_image_bytes,
    load_ros_map,
    parse_ros_yaml,
    save_ros_map,
)
from stack.maps.scenario import (
    Scenario,
    ScenarioSpec,
    build_scenario,
    load_scenario,
    parse_scenario,
    parse_scenario_spec,
)

__all__ = [
    "LoadedMap",
    "Problem",
    "RosMapMeta",
    "Scenario",
    "ScenarioSpec",
    "build_scenario",
    "format_movingai_map",
    "format_scen",
    "grid_from_image_bytes",
    "load_map",
    "load_movingai_map",
    "load_ros_map",
    "load_scen",
    "load_scenario",
    "parse_movingai_map",
    "parse_ros_yaml",
    "parse_scen",
    "parse_scenario",
    "parse_scenario_spec",
    "save_movingai_map",
    "save_ros_map",
    "save_scen",
]
