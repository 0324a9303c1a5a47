"""ROS ``map_server`` maps: a ``map.yaml`` plus its greyscale image (.pgm / .png).

Keys, as in ROS map_server / nav2_map_server:

- ``image`` (required): image path, relative to the YAML file unless absolute.
- ``resolution`` (required): metres per pixel, the grid's ``cell_m``.
- ``origin`` (required): ``[x, y, yaw]``, the world pose of the image's lower-left
  pixel, so the bottom image row sits at ``y``. Only ``yaw = 0`` is supported; a
  rotated map is refused rather than silently misplaced.
- ``negate`` (default 0), ``occupied_thresh`` (default 0.65), ``free_thresh``
  (default 0.196), ``mode`` (default ``trinary``; ``scale`` gives the same boolean
  occupancy; ``raw`` is refused). Defaults are map_saver's. Unknown keys are refused.

Occupancy by the map_server rule: a colour pixel is first averaged to grey, then
``p = (255 - v) / 255`` (``p = v / 255`` when ``negate``); ``p > occupied_thresh`` is
occupied, ``p < free_thresh`` free, anything between is unknown. Planning treats
unknown as blocked by default (``unknown_blocked=False`` makes it free). The writer
saves map_saver's trinary values: 0 occupied, 254 free (no unknown cells in a GridMap).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import yaml
from PIL import Image, UnidentifiedImageError
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator, model_validator

from stack.errors import ConfigError, MapFormatError
from stack.maps._validate import check_map_size, safe_load, validation_error, yaml_error
from stack.nav.grid import GridMap

FREE_PIXEL = 254
OCCUPIED_PIXEL = 0


class RosMapMeta(BaseModel):
    """The validated contents of a map_server ``map.yaml``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool = False
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: Literal["trinary", "scale", "raw"] = "trinary"

    @field_validator("image")
    @classmethod
    def _image_named(cls, v: str) -> str:
        if not v.strip():
            raise ValueError("must name an image file")
        return v

    @field_validator("resolution")
    @classmethod
    def _positive(cls, v: float) -> float:
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"must be a positive number of metres per pixel, got {v}")
        return v

    @field_validator("origin")
    @classmethod
    def _yaw_zero(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(math.isfinite(x) for x in v):
            raise ValueError("must be finite [x, y, yaw]")
        if v[2] != 0.0:
            raise ValueError(f"yaw {v[2]} is not supported; only yaw 0 (unrotated maps)")
        return v

    @field_validator("occupied_thresh", "free_thresh")
    @classmethod
    def _unit(cls, v: float) -> float:
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"must be in [0, 1], got {v}")
        return v

    @field_validator("mode")
    @classmethod
    def _not_raw(cls, v: str) -> str:
        if v == "raw":
            raise ValueError("'raw' is not supported; use 'trinary' or 'scale'")
        return v

    @model_validator(mode="after")
    def _ordered(self) -> RosMapMeta:
        if self.free_thresh > self.occupied_thresh:
            raise ValueError(
                f"free_thresh {self.free_thresh} exceeds occupied_thresh {self.occupied_thresh}"
            )
        return self


def parse_ros_yaml(text: str, source: object = "<string>") -> RosMapMeta:
    """Validate the text of a ``map.yaml`` (pure)."""
    try:
        data = safe_load(text)
    except yaml.YAMLError as err:
        raise yaml_error(source, err) from err
    return meta_from_dict(data, source)


def meta_from_dict(data: Any, source: object = "<string>") -> RosMapMeta:
    """Validate an already parsed ``map.yaml`` mapping."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a map.yaml must be a mapping of keys")
    try:
        return RosMapMeta.model_validate(data)
    except ValidationError as err:
        raise validation_error(source, err) from None


def occupancy_from_pixels(
    pixels: npt.ArrayLike, meta: RosMapMeta, *, unknown_blocked: bool = True
) -> npt.NDArray[np.bool_]:
    """Blocked cells of a greyscale (H, W) or colour (H, W, C) 0..255 image by the
    map_server threshold rule; the image's first row is the grid's row 0."""
    a = np.asarray(pixels, dtype=np.float64)
    if a.ndim == 3:
        channels = a.shape[2]
        colour = a[:, :, :3] if channels >= 3 else a[:, :, :1]
        a = colour.mean(axis=2)
    if a.ndim != 2:
        raise ConfigError(f"image must be 2-D greyscale or colour, got shape {a.shape}")
    p = a / 255.0 if meta.negate else (255.0 - a) / 255.0
    occupied = p > meta.occupied_thresh
    if not unknown_blocked:
        return occupied
    free = p < meta.free_thresh
    return ~free


def grid_from_image_bytes(
    meta: RosMapMeta,
    image: bytes,
    source: object = "<string>",
    *,
    name: str = "ros_map",
    unknown_blocked: bool = True,
) -> GridMap:
    """A GridMap from a validated ``map.yaml`` and the bytes of its image (pure)."""
    try:
        with Image.open(io.BytesIO(image)) as img:
            try:
                check_map_size(img.height, img.width)  # from the header, before decoding
            except ValueError as err:
                raise MapFormatError(source, f"image {meta.image!r}: {err}") from None
            img.load()
            mode = img.mode
            if mode not in ("1", "P", "L", "LA", "RGB", "RGBA"):
                raise ConfigError(f"{source}: unsupported image mode {mode!r}; use 8-bit")
            pixels = np.asarray(img.convert("L") if mode in ("1", "P") else img)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError,
            Image.DecompressionBombError) as err:
        # Pillow says a broken header with ValueError ("Reached EOF while reading header",
        # "invalid literal for int()"), a broken PNG chunk with SyntaxError ("broken PNG
        # file") and a huge image with DecompressionBombError
        raise MapFormatError(source, f"cannot decode image {meta.image!r}: {err}") from err
    occ = occupancy_from_pixels(pixels, meta, unknown_blocked=unknown_blocked)
    return GridMap(occ, meta.resolution, (meta.origin[0], meta.origin[1]), name)


def load_ros_map(path: str | Path, *, unknown_blocked: bool = True) -> GridMap:
    """Read a ``map.yaml`` and its image (image path relative to the YAML file)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(p, "no such file") from None
    except (OSError, ValueError) as err:  # ValueError: undecodable, or a NUL in the path
        raise MapFormatError(p, f"cannot read: {err}") from err
    meta = parse_ros_yaml(text, p)
    image_path = Path(meta.image)
    if not image_path.is_absolute():
        image_path = p.parent / image_path
    try:
        data = image_path.read_bytes()
    except FileNotFoundError:
        raise MapFormatError(p, f"image: {image_path}: no such file") from None
    except (OSError, ValueError) as err:  # ValueError: a NUL in the path
        raise MapFormatError(p, f"image: {image_path}: cannot read: {err}") from err
    name = p.parent.name if p.stem == "map" and p.parent.name else p.stem
    return grid_from_image_bytes(meta, data, image_path, name=name, unknown_blocked=unknown_blocked)


def encode_pgm(grid: GridMap) -> bytes:
    """The binary PGM (P5) bytes of a grid: 0 occupied, 254 free, row 0 at the top."""
    pixels = np.where(grid.occupancy, OCCUPIED_PIXEL, FREE_PIXEL).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(pixels, mode="L").save(buf, format="PPM")
    return buf.getvalue()


def format_ros_yaml(grid: GridMap, image: str) -> str:
    """The ``map.yaml`` text for a grid saved as ``image`` (map_saver's thresholds)."""
    data = {
        "image": image,
        "mode": "trinary",
        "resolution": float(grid.cell_m),
        "origin": [float(grid.origin[0]), float(grid.origin[1]), 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def save_ros_map(grid: GridMap, yaml_path: str | Path, image_name: str | None = None) -> Path:
    """Write ``yaml_path`` and its .pgm image beside it; returns the image path."""
    yp = Path(yaml_path)
    image = image_name or f"{yp.stem}.pgm"
    image_path = yp.parent / image
    image_path.write_bytes(encode_pgm(grid))
    yp.write_text(format_ros_yaml(grid, image), encoding="utf-8")
    return image_path
