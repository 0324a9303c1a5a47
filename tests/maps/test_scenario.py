"""Scenario YAML: schema, field-path errors, relative paths, load_map dispatch, shipped maps."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from stack.errors import ConfigError, MapFormatError
from stack.maps.loader import load_map
from stack.maps.movingai import save_movingai_map
from stack.maps.ros import save_ros_map
from stack.maps.scenario import load_scenario, parse_scenario, parse_scenario_spec
from stack.nav.grid import GridMap
from stack.nav.mapgen import connected
from tests.helpers.movingai import octile_strict

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "scenarios" / "maps"

CELLS = """\
name: t
map:
  cells:
    rows: 4
    cols: 5
    obstacles: [[1, 0]]
    rectangles: [{col: 2, row: 1, width: 2, height: 3}]
start: [0, 3]
goal: [4, 0]
"""


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_cells_map_col_row_convention(tmp_path: Path) -> None:
    sc = load_scenario(_write(tmp_path / "s.yaml", CELLS))
    expected = np.zeros((4, 5), dtype=bool)
    expected[0, 1] = True  # obstacle [col 1, row 0]
    expected[1:4, 2:4] = True
    np.testing.assert_array_equal(sc.grid.occupancy, expected)
    assert sc.start == (3, 0) and sc.goal == (0, 4)  # (row, col)
    assert sc.name == "t" and sc.source == tmp_path / "s.yaml" and sc.extensions == {}


def test_rows_text_with_overlays() -> None:
    text = (
        "name: r\nmap:\n  cells:\n    rows_text: ['..#', '@..']\n    obstacles: [[2, 1]]\n"
        "start: [0, 0]\ngoal: [1, 1]\n"
    )
    sc = parse_scenario(text, "r.yaml")
    assert sc.grid.occupancy.tolist() == [[False, False, True], [True, False, True]]


def test_random_map_is_seeded_and_connected() -> None:
    text = (
        "name: r\nmap:\n  random: {rows: 12, cols: 12, density: 0.3, seed: 4}\n"
        "cell_m: 0.5\nstart: [0, 11]\ngoal: [11, 0]\n"
    )
    a, b = parse_scenario(text, "r.yaml"), parse_scenario(text, "r.yaml")
    np.testing.assert_array_equal(a.grid.occupancy, b.grid.occupancy)
    assert a.grid.cell_m == 0.5 and a.grid.density == pytest.approx(0.3, abs=0.01)
    assert connected(a.grid, a.start, a.goal)


def test_simulation_sections_are_typed_and_listed_when_given() -> None:
    sc = parse_scenario(CELLS + "rover: {max_speed_m_s: 0.4}\nlidar: {beams: 90}\n", "s.yaml")
    assert sc.extensions == {"rover": {"max_speed_m_s": 0.4}, "lidar": {"beams": 90}}
    assert sc.spec is not None
    assert sc.spec.rover.max_speed_m_s == 0.4 and sc.spec.rover.radius_m == 0.2
    assert sc.spec.lidar.build(3).beams == 90
    assert sc.spec.controller.name == "iapf" and sc.spec.sim.dt_s == 0.1


def test_inflation_and_blocked_after_inflation() -> None:
    text = "name: i\nmap:\n  cells: {rows: 5, cols: 5, obstacles: [[2, 2]]}\n"
    sc = parse_scenario(text + "inflate_m: 0.5\nstart: [0, 0]\ngoal: [4, 4]\n", "i.yaml")
    assert int(sc.grid.occupancy.sum()) == 5  # a plus: diagonal centres are 0.71 m away
    with pytest.raises(ConfigError, match=r"i\.yaml: start: \[1, 2\] .* obstacle after inflation"):
        parse_scenario(text + "inflate_m: 0.5\nstart: [1, 2]\ngoal: [4, 4]\n", "i.yaml")


@pytest.mark.parametrize(
    ("patch", "match"),
    [
        (("name: t", "name: t\ncolour: red"), r"colour: unknown key"),
        (("    rows: 4", "    rows: 4\n    depth: 3"), r"map\.cells\.depth: unknown key"),
        (("start: [0, 3]\n", ""), r"start: required key is missing"),
        (("  cells:", "  movingai: a.map\n  cells:"), r"map: give exactly one of movingai"),
        (("width: 2,", "width: 0,"), r"map\.cells\.rectangles\.0\.width: must be >= 1"),
        (("width: 2,", "width: 4,"), r"map\.cells: rectangles\[0\] .* does not fit the 5x4 map"),
        (("[[1, 0]]", "[[1, 9]]"), r"map\.cells: obstacles\[0\] \[1, 9\] is outside"),
        (("start: [0, 3]", "start: [0, 4]"), r"start: \[0, 4\] \(COL,ROW\) is outside the 5x4 map"),
        (("goal: [4, 0]", "goal: [1, 0]"), r"goal: \[1, 0\] \(COL,ROW\) is an obstacle"),
        (("goal: [4, 0]", "goal: [4, 0]\ninflate_m: -1"), r"inflate_m: must be >= 0"),
        (("goal: [4, 0]", "goal: [4, 0, 1]"), r"goal"),
    ],
)
def test_invalid_scenarios(patch: tuple[str, str], match: str) -> None:
    text = CELLS.replace(*patch)
    assert text != CELLS
    with pytest.raises(ConfigError, match=r"s\.yaml: .*" + match):
        parse_scenario(text, "s.yaml")


def test_random_density_error_names_field() -> None:
    text = "name: r\nmap:\n  random: {rows: 5, cols: 5, density: 1.0, seed: 1}\n"
    with pytest.raises(ConfigError, match=r"map1\.yaml: map\.random\.density: must be in \[0, 1\)"):
        parse_scenario_spec(text + "start: [0, 0]\ngoal: [1, 1]\n", "map1.yaml")


def test_map_paths_relative_to_scenario(tmp_path: Path) -> None:
    grid = GridMap(np.array([[False, True], [False, False]]), name="m")
    (tmp_path / "maps").mkdir()
    save_movingai_map(grid, tmp_path / "maps" / "m.map")
    save_ros_map(GridMap(grid.occupancy, 0.1, (2.0, 3.0)), tmp_path / "maps" / "map.yaml")
    body = "start: [0, 0]\ngoal: [1, 1]\n"
    mv = load_scenario(
        _write(
            tmp_path / "sc" / "a.yaml",
            "name: a\nmap: {movingai: ../maps/m.map}\n" + "cell_m: 0.2\n" + body,
        )
    )
    np.testing.assert_array_equal(mv.grid.occupancy, grid.occupancy)
    assert mv.grid.cell_m == 0.2
    ros = load_scenario(
        _write(tmp_path / "sc" / "b.yaml", "name: b\nmap: {ros: ../maps/map.yaml}\n" + body)
    )
    assert ros.grid.cell_m == pytest.approx(0.1) and ros.grid.origin == (2.0, 3.0)
    bad = _write(
        tmp_path / "sc" / "c.yaml", "name: c\nmap: {ros: ../maps/map.yaml}\ncell_m: 1\n" + body
    )
    with pytest.raises(ConfigError, match=r"c\.yaml: cell_m: 1.0 differs from the ROS map"):
        load_scenario(bad)
    missing = _write(tmp_path / "sc" / "d.yaml", "name: d\nmap: {movingai: m.map}\n" + body)
    with pytest.raises(ConfigError, match=r"d\.yaml: map\.movingai: .*sc/m\.map: no such file"):
        load_scenario(missing)


def test_yaml_syntax_error_names_line() -> None:
    with pytest.raises(MapFormatError, match=r"s\.yaml:2: invalid YAML"):
        parse_scenario_spec("name: s\nmap: : x\n", "s.yaml")


def test_load_map_dispatch(tmp_path: Path) -> None:
    grid = GridMap(np.array([[False, True]]), name="m")
    save_movingai_map(grid, tmp_path / "m.map")
    save_ros_map(grid, tmp_path / "map.yaml")
    _write(tmp_path / "s.yaml", CELLS)
    a = load_map(tmp_path / "m.map")
    b = load_map(tmp_path / "map.yaml")
    c = load_map(tmp_path / "s.yaml")
    assert a.start is None and b.goal is None and c.start == (3, 0) and c.goal == (0, 4)
    assert a.grid.occupancy.tolist() == b.grid.occupancy.tolist() == [[False, True]]
    assert c.scenario is not None and c.source == tmp_path / "s.yaml"
    with pytest.raises(ConfigError, match=r"unknown map format '\.png'"):
        load_map(tmp_path / "m.png")
    with pytest.raises(MapFormatError, match=r"nope\.yaml: no such file"):
        load_map(tmp_path / "nope.yaml")


SCENARIOS = sorted(SHIPPED.glob("*.yaml"))


def test_expected_scenarios_are_shipped() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {"map1", "map2", "u_trap", "rooms", "maze", "warehouse"} <= names
    assert (SHIPPED / "warehouse" / "map.pgm").is_file()
    assert (SHIPPED / "movingai" / "arena.map.scen").is_file()


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_shipped_scenario_loads_connected(path: Path) -> None:
    loaded = load_map(path)
    assert loaded.start is not None and loaded.goal is not None
    assert loaded.grid.is_free(loaded.start) and loaded.grid.is_free(loaded.goal)
    assert connected(loaded.grid, loaded.start, loaded.goal)


def test_table1_maps_match_the_paper() -> None:
    m1, m2 = load_scenario(SHIPPED / "map1.yaml"), load_scenario(SHIPPED / "map2.yaml")
    assert (m1.grid.rows, m1.grid.cols, m1.start, m1.goal) == (20, 20, (19, 0), (0, 19))
    assert (m2.grid.rows, m2.grid.cols, m2.start, m2.goal) == (30, 30, (29, 0), (0, 29))
    assert m1.grid.density == pytest.approx(0.25) and m2.grid.density == pytest.approx(0.30)


def test_u_trap_blocks_the_straight_line() -> None:
    sc = load_scenario(SHIPPED / "u_trap.yaml")
    (r, c0), (_, c1) = sc.start, sc.goal
    assert sc.start[0] == sc.goal[0]
    line = sc.grid.occupancy[r, c0 : c1 + 1]
    assert line.any()  # the U's back cuts the start-goal line
    first = c0 + int(np.argmax(line))
    # the cells just before the back are enclosed above and below by the arms
    assert sc.grid.occupancy[:r, first - 1].any() and sc.grid.occupancy[r + 1 :, first - 1].any()


@pytest.mark.parametrize("name", ["map1", "map2"])
def test_random_maps_match_their_recorded_length(name: str) -> None:
    """Pins the seeded draw: if random_map changes, the recorded seed no longer
    gives the map its file describes (rerun tools/gen_maps.py)."""
    path = SHIPPED / f"{name}.yaml"
    recorded = float(re.search(r"here ([0-9.]+) m", path.read_text()).group(1))  # type: ignore[union-attr]
    sc = load_scenario(path)
    assert octile_strict(sc.grid.occupancy, sc.start, sc.goal) == pytest.approx(
        recorded, abs=0.006
    )


SIM_BASE = (
    "name: s\nmap:\n  cells: {rows: 10, cols: 10, obstacles: [[5, 5]]}\n"
    "start: [0, 9]\ngoal: [9, 0]\n"
)


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ("rover: {max_speed_m_s: -1}", "rover.max_speed_m_s: max_speed_m_s must be > 0"),
        ("controller: {name: nope}", "controller.name: unknown controller 'nope'"),
        ("controller: {name: iapf, params: {gain: 1}}", "controller.params: gain: unknown"),
        ("planner: {name: astar, params: {ants: 3}}", "planner.params: ants: unknown"),
        ("planner: {name: bogus}", "planner.name: unknown planner 'bogus'"),
        (
            "world: {moving: [{id: a, radius_m: 0.3, waypoints: [], speed_m_s: 0.2}]}",
            "world.moving.0.waypoints: waypoints must hold at least one",
        ),
        (
            "world: {moving: [{id: a, radius_m: 0.3, waypoints: [[1, 1], [3, 3]], "
            "speed_m_s: -0.2}]}",
            "world.moving.0.speed_m_s: speed_m_s must be >= 0",
        ),
        (
            "world: {moving: [{id: a, radius_m: 0.8, waypoints: [[9.5, 9.5]], speed_m_s: 0}]}",
            "world.moving.0: obstacle 'a' covers the goal at t=0",
        ),
        ("world: {added: [{cells: [[0, 9]]}]}", "world.added.0.cells.0: [0, 9] (COL,ROW) covers"),
        ("world: {added: [{cells: [[2, 2], [20, 9]]}]}", "world.added.0.cells.1: [20, 9]"),
        ("world: {added: [{cells: []}]}", "world.added.0.cells: give at least one"),
        ("sim: {dt_s: 0.1, bogus: 1}", "sim.bogus: unknown key"),
        ("lidar: {range_max_m: 2, range_min_m: 3}", "lidar.range_min_m: must be below"),
        (
            "controller: {name: iapf, params: {control_period_s: 0.2}}",
            "controller.params.control_period_s: 0.2 must equal sim.dt_s",
        ),
    ],
)
def test_bad_simulation_sections_name_file_and_field(section: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_scenario(SIM_BASE + section + "\n", "bad.yaml")
    text = str(info.value)
    assert text.startswith("bad.yaml: ") and message in text and "\n" not in text


def test_start_inside_an_obstacle_names_the_field() -> None:
    with pytest.raises(ConfigError, match=r"bad.yaml: start: \[5, 5\] \(COL,ROW\) is an obstacle"):
        parse_scenario(SIM_BASE.replace("start: [0, 9]", "start: [5, 5]"), "bad.yaml")


def test_seeded_start_delay_jitter_is_reproducible_and_bounded() -> None:
    text = SIM_BASE + (
        "world:\n  start_delay_jitter_s: 4\n  moving:\n"
        "    - {id: a, radius_m: 0.3, waypoints: [[3, 3], [3, 7]], speed_m_s: 0.2}\n"
        "    - {id: b, radius_m: 0.3, waypoints: [[6, 3], [6, 7]], speed_m_s: 0.2, "
        "start_delay_s: 1}\n"
    )
    sc = parse_scenario(text, "j.yaml")
    assert sc.spec is not None
    w = sc.spec.world
    a, b = w.to_world_spec(7), w.to_world_spec(7)
    assert a == b and a != w.to_world_spec(8)
    delays = [m.start_delay_s for m in a.moving]
    assert 0.0 <= delays[0] <= 4.0 and 1.0 <= delays[1] <= 5.0
    assert [m.start_delay_s for m in w.to_world_spec(None).moving] == [0.0, 1.0]


def test_a_map_path_with_a_nul_byte_is_one_clear_line(tmp_path: Path) -> None:
    """Found by `antfield bench fuzz`: pathlib raises ValueError for a NUL in a path."""
    for key in ("movingai", "ros", "scenario"):
        text = f'name: s\nmap: {{{key}: "a\\0b"}}\nstart: [0, 0]\ngoal: [1, 0]\n'
        with pytest.raises(ConfigError, match=f"s\\.yaml: map\\.{key}: .*embedded null byte"):
            parse_scenario(text, tmp_path / "s.yaml")


def test_a_negative_random_map_seed_is_one_clear_line(tmp_path: Path) -> None:
    """Found by `antfield bench fuzz`: numpy's ValueError from default_rng(-1) came out."""
    text = ("name: s\nmap: {random: {rows: 5, cols: 5, density: 0.1, seed: -1}}\n"
            "start: [0, 0]\ngoal: [4, 4]\n")
    with pytest.raises(ConfigError, match=r"s\.yaml: map\.random\.seed: .*greater than or"):
        parse_scenario(text, tmp_path / "s.yaml")
