"""ROS map_server maps: threshold / negate semantics, origin, round trip, key errors."""

from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from stack.errors import ConfigError, MapFormatError
from stack.maps.ros import (
    grid_from_image_bytes,
    load_ros_map,
    occupancy_from_pixels,
    parse_ros_yaml,
    save_ros_map,
)
from stack.nav.grid import GridMap

# p = (255 - v) / 255: 0 -> 1.0 occupied, 100 -> 0.61 and 160 -> 0.37 unknown,
# 210 -> 0.18 and 254 -> 0.004 free (thresholds 0.65 / 0.196)
ROW = [0, 100, 160, 210, 254]
YAML = "image: m.pgm\nresolution: 0.5\norigin: [1.0, -2.0, 0.0]\n"


def _png(pixels: np.ndarray, mode: str = "L") -> bytes:
    buf = io.BytesIO()
    Image.fromarray(pixels.astype(np.uint8), mode=mode).save(buf, format="PNG")
    return buf.getvalue()


def test_threshold_rule_unknown_blocked() -> None:
    meta = parse_ros_yaml(YAML, "m.yaml")
    grid = grid_from_image_bytes(meta, _png(np.array([ROW])), "m.pgm")
    np.testing.assert_array_equal(grid.occupancy, [[True, True, True, False, False]])
    occ = occupancy_from_pixels(np.array([ROW]), meta, unknown_blocked=False)
    np.testing.assert_array_equal(occ, [[True, False, False, False, False]])


def test_negate() -> None:
    meta = parse_ros_yaml(YAML + "negate: 1\n", "m.yaml")
    # p = v / 255: 0 free, 100 / 160 unknown, 210 -> 0.82 and 254 occupied
    occ = occupancy_from_pixels(np.array([ROW]), meta, unknown_blocked=False)
    np.testing.assert_array_equal(occ, [[False, False, False, True, True]])
    occ = occupancy_from_pixels(np.array([ROW]), meta)
    np.testing.assert_array_equal(occ, [[False, True, True, True, True]])


def test_custom_thresholds_and_colour_average() -> None:
    meta = parse_ros_yaml(YAML + "occupied_thresh: 0.5\nfree_thresh: 0.4\n", "m.yaml")
    # RGB (0, 255, 255) averages to 170: p = 0.33 < 0.4 free; (0, 0, 255) -> 85: p = 0.67
    rgb = np.array([[[0, 255, 255], [0, 0, 255]]])
    grid = grid_from_image_bytes(meta, _png(rgb, "RGB"), "m.png")
    np.testing.assert_array_equal(grid.occupancy, [[False, True]])


def test_bottom_row_sits_at_origin() -> None:
    meta = parse_ros_yaml(YAML, "m.yaml")
    pixels = np.array([[0, 0], [254, 254], [254, 0]])  # top row blocked
    grid = grid_from_image_bytes(meta, _png(pixels), "m.png")
    assert grid.cell_m == 0.5 and grid.origin == (1.0, -2.0)
    assert grid.cell_at(1.1, -1.9) == (2, 0)  # just inside the lower-left corner
    assert grid.centre((2, 1)) == pytest.approx((1.75, -1.75))
    assert grid.is_free((2, 0)) and not grid.is_free((2, 1)) and not grid.is_free((0, 0))


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    grid = GridMap(rng.random((9, 13)) < 0.3, cell_m=0.05, origin=(-3.25, 4.5), name="g")
    image = save_ros_map(grid, tmp_path / "map.yaml")
    assert image == tmp_path / "map.pgm" and image.read_bytes().startswith(b"P5")
    back = load_ros_map(tmp_path / "map.yaml")
    np.testing.assert_array_equal(back.occupancy, grid.occupancy)
    assert back.cell_m == grid.cell_m and back.origin == grid.origin
    assert back.name == tmp_path.name  # a map.yaml is named after its folder


def test_image_relative_to_yaml(tmp_path: Path) -> None:
    (tmp_path / "img").mkdir()
    (tmp_path / "img" / "m.png").write_bytes(_png(np.array([[0, 254]])))
    (tmp_path / "m.yaml").write_text(YAML.replace("m.pgm", "img/m.png"))
    assert load_ros_map(tmp_path / "m.yaml").occupancy.tolist() == [[True, False]]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (YAML.replace("0.0]", "0.3]"), r"origin: yaw 0.3 is not supported"),
        ("image: m.pgm\norigin: [0, 0, 0]\n", r"resolution: required key is missing"),
        ("image: m.pgm\nresolution: -1\norigin: [0, 0, 0]\n", r"resolution: must be a positive"),
        ("image: m.pgm\nresolution: 1\norigin: [0, 0]\n", r"origin"),
        (YAML + "occupied_tresh: 0.6\n", r"occupied_tresh: unknown key"),
        (YAML + "free_thresh: 1.5\n", r"free_thresh: must be in \[0, 1\]"),
        (YAML + "free_thresh: 0.9\n", r"free_thresh 0.9 exceeds occupied_thresh 0.65"),
        (YAML + "mode: raw\n", r"mode: 'raw' is not supported"),
        (YAML + "mode: fancy\n", r"mode: "),
        ("- a\n- b\n", r"must be a mapping"),
    ],
)
def test_invalid_yaml_keys(text: str, match: str) -> None:
    with pytest.raises(ConfigError, match=r"m\.yaml: .*" + match):
        parse_ros_yaml(text, "m.yaml")


def test_yaml_syntax_error_names_line() -> None:
    with pytest.raises(MapFormatError, match=r"m\.yaml:2: invalid YAML: mapping values"):
        parse_ros_yaml("image: m.pgm\nresolution: : 0.5\n", "m.yaml")


def test_missing_image_and_bad_image(tmp_path: Path) -> None:
    (tmp_path / "m.yaml").write_text(YAML)
    with pytest.raises(MapFormatError, match=r"image: .*m\.pgm: no such file"):
        load_ros_map(tmp_path / "m.yaml")
    (tmp_path / "m.pgm").write_bytes(b"not an image")
    with pytest.raises(MapFormatError, match="cannot decode image"):
        load_ros_map(tmp_path / "m.yaml")
    with pytest.raises(MapFormatError, match="no such file"):
        load_ros_map(tmp_path / "other.yaml")


@pytest.mark.parametrize("image", [
    b"P5",  # Pillow: "Reached EOF while reading header" (a ValueError)
    b"P5\n3\xa02\n255\n\x00\xfe\xcd\xfe\x00\xfe",  # "invalid literal for int()"
    b"P5\n" + b"1" * 5000,  # "Token too long in file header"
    "broken png",  # Pillow's SyntaxError "broken PNG file" from load()
])
def test_a_broken_image_header_is_a_map_format_error(tmp_path: Path, image: bytes | str) -> None:
    """Found by `antfield bench fuzz`: Pillow reports a broken PGM header with ValueError,
    which came out of load_ros_map as a traceback."""
    if image == "broken png":  # the image data cut in half, then a chunk with a bad name
        png = _png(np.random.default_rng(0).integers(0, 255, (40, 60)))
        at = png.index(b"IDAT")
        half = png[at + 4:at + 4 + int.from_bytes(png[at - 4:at], "big") // 2]
        image = (png[:at - 4] + struct.pack(">I", len(half)) + b"IDAT" + half
                 + struct.pack(">I", zlib.crc32(b"IDAT" + half)) + b"\0\0\0\x10P\x01\0\0"
                 + bytes(40))
    (tmp_path / "m.yaml").write_text(YAML)
    (tmp_path / "m.pgm").write_bytes(image)
    with pytest.raises(MapFormatError, match=r"m\.pgm: cannot decode image 'm\.pgm'"):
        load_ros_map(tmp_path / "m.yaml")


def test_an_image_path_with_a_nul_byte_is_a_map_format_error(tmp_path: Path) -> None:
    """Found by `antfield bench fuzz`: pathlib raises ValueError for a NUL in a path."""
    (tmp_path / "m.yaml").write_text('image: "m\\0.pgm"\nresolution: 0.5\norigin: [0, 0, 0]\n')
    with pytest.raises(MapFormatError, match="cannot read: embedded null byte"):
        load_ros_map(tmp_path / "m.yaml")
