"""MovingAI .map / .scen: char mapping, x = col / y = row, round trips, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stack.errors import MapFormatError
from stack.maps.movingai import (
    Problem,
    check_problems,
    format_movingai_map,
    format_scen,
    load_movingai_map,
    load_scen,
    parse_movingai_map,
    parse_scen,
    save_movingai_map,
)
from stack.nav.grid import GridMap
from tests.helpers.movingai import octile_strict

ROOT = Path(__file__).resolve().parents[2]
ARENA = ROOT / "scenarios" / "maps" / "movingai" / "arena.map"

H23 = "type octile\nheight 2\nwidth 3\nmap\n"
SMALL = "type octile\nheight 3\nwidth 4\nmap\n.@G.\nTSWO\n....\n"


def test_char_mapping_and_orientation() -> None:
    grid = parse_movingai_map(SMALL, "small.map")
    assert (grid.rows, grid.cols) == (3, 4)
    expected = np.array(
        [[0, 1, 0, 0], [1, 0, 1, 1], [0, 0, 0, 0]], dtype=bool
    )  # . G S free; @ T W O blocked
    np.testing.assert_array_equal(grid.occupancy, expected)
    assert grid.name == "small"


def test_crlf_and_header_order() -> None:
    text = "type octile\r\nwidth 2\r\nheight 1\r\nmap\r\n.@\r\n"
    np.testing.assert_array_equal(parse_movingai_map(text).occupancy, [[False, True]])


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    grid = GridMap(rng.random((7, 11)) < 0.3, name="r")
    path = tmp_path / "r.map"
    save_movingai_map(grid, path)
    back = load_movingai_map(path)
    np.testing.assert_array_equal(back.occupancy, grid.occupancy)
    assert format_movingai_map(back) == path.read_text()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (H23 + "...\n..\n", r"bad\.map:6: expected 3 columns, got 2"),
        (H23 + "...\n.x.\n", r":6: column 1: unknown map character 'x'"),
        ("type octile\nheight 3\nwidth 3\nmap\n...\n...\n", r"expected 3 map rows"),
        ("type tile\nheight 1\nwidth 1\nmap\n.\n", r":1: map type must be 'octile'"),
        ("type octile\nheight two\nwidth 1\nmap\n.\n", r":2: height must be an integer"),
        ("type octile\nwidth 1\nmap\n.\n", r"no 'height' line"),
        ("type octile\nheight 1\nwidth 1\n", r"header ends before the 'map' line"),
        ("type octile\nheight 1\nwidth 1\nmap\n.\n@\n", r":6: unexpected text after"),
    ],
)
def test_malformed_map(text: str, match: str) -> None:
    with pytest.raises(MapFormatError, match=match):
        parse_movingai_map(text, "bad.map")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match="no such file"):
        load_movingai_map(tmp_path / "nope.map")


def test_scen_x_is_col_y_is_row() -> None:
    text = "version 1\n3\tm.map\t4\t3\t1\t2\t3\t0\t3.41421356\n"
    (p,) = parse_scen(text, "m.scen")
    assert p.start == (2, 1) and p.goal == (0, 3)
    assert p.bucket == 3 and p.map_name == "m.map" and (p.width, p.height) == (4, 3)
    assert p.optimal == pytest.approx(3.41421356)
    assert parse_scen(format_scen([p]), "again") == [p]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r":1: empty scenario file"),
        ("version 2\n", r":1: expected 'version 1'"),
        ("version 1.0\n0\tm.map\t4\t3\t1\t2\t3\n", r":2: expected 9 tab-separated fields, got 7"),
        ("version 1\n0\tm.map\t4\t3\ta\t2\t3\t0\t1\n", r":2: start x must be an integer"),
        ("version 1\n0\tm.map\t4\t3\t4\t2\t3\t0\t1\n", r":2: start x=4 y=2 outside the 4x3 map"),
        ("version 1\n0\tm.map\t4\t3\t1\t2\t3\t0\tfar\n", r":2: optimal length must be a number"),
    ],
)
def test_malformed_scen(text: str, match: str) -> None:
    with pytest.raises(MapFormatError, match=match):
        parse_scen(text, "m.scen")


def test_check_problems() -> None:
    grid = parse_movingai_map(SMALL, "small.map")
    ok = Problem((0, 0), (2, 3), 3.8, 0, "small.map", 4, 3)
    check_problems(grid, [ok], "s.scen")
    with pytest.raises(MapFormatError, match="problem 1: goal x=1 y=0 is blocked"):
        check_problems(grid, [Problem((0, 0), (0, 1), 1, 0, "small.map", 4, 3)], "s.scen")
    with pytest.raises(MapFormatError, match="map size 5x3 differs"):
        check_problems(grid, [Problem((0, 0), (2, 3), 1, 0, "small.map", 5, 3)], "s.scen")


def test_shipped_arena_scen_is_optimal() -> None:
    grid = load_movingai_map(ARENA)
    problems = load_scen(ARENA.with_suffix(".map.scen"))
    assert len(problems) >= 10
    check_problems(grid, problems, "arena.map.scen")
    for p in problems:
        assert p.map_name == "arena.map"
        assert p.bucket == int(p.optimal // 4)
        assert octile_strict(grid.occupancy, p.start, p.goal) == pytest.approx(p.optimal, abs=1e-6)
