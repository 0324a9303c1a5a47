"""Maps larger than the limit are refused before anything is allocated for them, in one
line naming the file, the size and the variable that raises the limit; a ROS map.yaml
without its image says so instead of failing as a scenario."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from PIL import Image

from stack.errors import AntfieldError, MapFormatError
from stack.maps._validate import MAX_MAP_CELLS_ENV, max_map_cells
from stack.maps.loader import load_map


def test_a_movingai_header_over_the_limit_is_refused_before_allocation(tmp_path: Path) -> None:
    p = tmp_path / "huge.map"
    p.write_text("type octile\nheight 100000000\nwidth 100000000\nmap\n")
    with pytest.raises(MapFormatError, match=r"huge\.map:4: 100000000x100000000 .* over the "
                       rf"limit .* {MAX_MAP_CELLS_ENV}"):
        load_map(p)


def test_a_random_scenario_map_over_the_limit_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    p.write_text("name: big\nmap: {random: {rows: 100000, cols: 100000, density: 0.2, "
                 "seed: 1}}\nstart: [0, 0]\ngoal: [5, 5]\n")
    with pytest.raises(AntfieldError, match=r"map\.random: 100000x100000"):
        load_map(p)


def test_the_limit_is_configurable_and_checked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    img = tmp_path / "m.png"
    buf = io.BytesIO()
    Image.new("L", (20, 10), 255).save(buf, format="PNG")
    img.write_bytes(buf.getvalue())
    yml = tmp_path / "map.yaml"
    yml.write_text("image: m.png\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\n"
                   "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    grid = load_map(yml).grid
    assert (grid.rows, grid.cols) == (10, 20)
    monkeypatch.setenv(MAX_MAP_CELLS_ENV, "150")
    assert max_map_cells() == 150
    with pytest.raises(MapFormatError, match=r"image 'm\.png': 10x20 = 200 cells"):
        load_map(yml)
    monkeypatch.setenv(MAX_MAP_CELLS_ENV, "lots")
    with pytest.raises(AntfieldError, match="expected a whole number"):
        max_map_cells()


def test_a_ros_map_yaml_without_image_says_so(tmp_path: Path) -> None:
    p = tmp_path / "map.yaml"
    p.write_text("resolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 0.65\n"
                 "free_thresh: 0.196\nnegate: 0\n")
    with pytest.raises(MapFormatError, match=r"ROS map_server map\.yaml .* needs 'image:'"):
        load_map(p)
