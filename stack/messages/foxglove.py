"""Foxglove well-known schemas, field for field, so Foxglove draws them without conversion.

Field names, nesting and enum values follow the JSON schemas published by Foxglove
(``foxglove/foxglove-sdk``, ``schemas/jsonschema/*.json``). Only the fields those
schemas require are modelled (the optional ``message_id`` and ``lineage`` are left
out), and unknown fields are refused like every other message.

The matching JSON schemas are written out here by hand (:data:`SCHEMAS`), with the
same titles (``foxglove.Grid``, ...): they describe the bus's JSON (and the recorder's
``json`` profile). Recordings and the live view write these types as protobuf with
foxglove-sdk's own schemas instead (:mod:`stack.messages.foxglove_proto`), since JSON
cannot hold a beam with no return as a number.

Foxglove messages carry ``timestamp {sec, nsec}`` instead of ``stamp_ns``; each one
exposes ``stamp_ns`` as a property, and :meth:`Time.from_ns` builds the timestamp.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any

from pydantic import Field

from stack.messages import Base64Bytes, Message, RangeFloat

# --- building blocks --------------------------------------------------------------------------

_NS = 1_000_000_000


class Time(Message):
    """``time``: seconds and nanoseconds since the epoch (or since simulation start)."""

    sec: int = Field(ge=0)
    nsec: int = Field(ge=0, le=_NS - 1)

    @classmethod
    def from_ns(cls, ns: int) -> Time:
        """Split integer nanoseconds into ``{sec, nsec}``; refuses negative times."""
        if ns < 0:
            raise ValueError(f"timestamp must not be negative, got {ns} ns")
        return cls(sec=ns // _NS, nsec=ns % _NS)

    def to_ns(self) -> int:
        return self.sec * _NS + self.nsec


class Duration(Message):
    """``duration``: signed seconds plus non-negative nanoseconds."""

    sec: int = 0
    nsec: int = Field(default=0, ge=0, le=_NS - 1)

    @classmethod
    def from_ns(cls, ns: int) -> Duration:
        return cls(sec=ns // _NS, nsec=ns % _NS)

    def to_ns(self) -> int:
        return self.sec * _NS + self.nsec


class Vector2(Message):
    x: float
    y: float


class Vector3(Message):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class Point3(Message):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


class Quaternion(Message):
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0

    @classmethod
    def from_yaw(cls, yaw: float) -> Quaternion:
        """Rotation of ``yaw`` radians about +z."""
        return cls(x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))

    def yaw(self) -> float:
        """Rotation about +z, in (-pi, pi]."""
        return math.atan2(
            2.0 * (self.w * self.z + self.x * self.y),
            1.0 - 2.0 * (self.y * self.y + self.z * self.z),
        )


class Pose(Message):
    position: Vector3 = Field(default_factory=Vector3)
    orientation: Quaternion = Field(default_factory=Quaternion)

    @classmethod
    def planar(cls, x: float, y: float, yaw: float = 0.0, z: float = 0.0) -> Pose:
        return cls(position=Vector3(x=x, y=y, z=z), orientation=Quaternion.from_yaw(yaw))


class Color(Message):
    r: float = Field(ge=0.0, le=1.0)
    g: float = Field(ge=0.0, le=1.0)
    b: float = Field(ge=0.0, le=1.0)
    a: float = Field(default=1.0, ge=0.0, le=1.0)


class NumericType(IntEnum):
    UNKNOWN = 0
    UINT8 = 1
    INT8 = 2
    UINT16 = 3
    INT16 = 4
    UINT32 = 5
    INT32 = 6
    FLOAT32 = 7
    FLOAT64 = 8


class PackedElementField(Message):
    name: str
    offset: int = Field(ge=0)
    type: NumericType


class KeyValuePair(Message):
    key: str
    value: str


# --- top-level messages ---------------------------------------------------------------------


class Grid(Message):
    """``foxglove.Grid``: a 2-D grid; ``data`` rows run from the bottom-left corner along +x."""

    SCHEMA_NAME = "foxglove.Grid"

    timestamp: Time
    frame_id: str
    pose: Pose
    column_count: int = Field(ge=0)
    cell_size: Vector2
    row_stride: int = Field(ge=0)
    cell_stride: int = Field(ge=0)
    fields: tuple[PackedElementField, ...]
    data: Base64Bytes

    @property
    def stamp_ns(self) -> int:
        return self.timestamp.to_ns()


class LaserScan(Message):
    """``foxglove.LaserScan``: ranges at equal angles from ``start_angle`` to ``end_angle``
    (both inclusive, CCW about +z of ``pose``). A beam with no return is infinity,
    written as JSON ``null`` on the bus and kept as +inf in protobuf recordings."""

    SCHEMA_NAME = "foxglove.LaserScan"

    timestamp: Time
    frame_id: str
    pose: Pose
    start_angle: float
    end_angle: float
    ranges: tuple[RangeFloat, ...]
    intensities: tuple[float, ...] = ()

    @property
    def stamp_ns(self) -> int:
        return self.timestamp.to_ns()


class PoseInFrame(Message):
    """``foxglove.PoseInFrame``: a timestamped pose in a frame."""

    SCHEMA_NAME = "foxglove.PoseInFrame"

    timestamp: Time
    frame_id: str
    pose: Pose

    @property
    def stamp_ns(self) -> int:
        return self.timestamp.to_ns()


class FrameTransform(Message):
    """``foxglove.FrameTransform``: child frame's pose in the parent frame."""

    SCHEMA_NAME = "foxglove.FrameTransform"

    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion

    @property
    def stamp_ns(self) -> int:
        return self.timestamp.to_ns()

    @property
    def frame_id(self) -> str:
        """The parent frame (the frame the transform is expressed in)."""
        return self.parent_frame_id


class LogLevel(IntEnum):
    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


class Log(Message):
    """``foxglove.Log``: one log line of a node."""

    SCHEMA_NAME = "foxglove.Log"

    timestamp: Time
    level: LogLevel
    message: str
    name: str
    file: str = ""
    line: int = Field(default=0, ge=0)

    @property
    def stamp_ns(self) -> int:
        return self.timestamp.to_ns()


# --- scene ----------------------------------------------------------------------------------


class ArrowPrimitive(Message):
    pose: Pose
    shaft_length: float
    shaft_diameter: float
    head_length: float
    head_diameter: float
    color: Color


class CubePrimitive(Message):
    pose: Pose
    size: Vector3
    color: Color


class SpherePrimitive(Message):
    pose: Pose
    size: Vector3
    color: Color


class CylinderPrimitive(Message):
    pose: Pose
    size: Vector3
    bottom_scale: float = 1.0
    top_scale: float = 1.0
    color: Color


class LineType(IntEnum):
    LINE_STRIP = 0
    LINE_LOOP = 1
    LINE_LIST = 2


class LinePrimitive(Message):
    type: LineType = LineType.LINE_STRIP
    pose: Pose = Field(default_factory=Pose)
    thickness: float
    scale_invariant: bool = False
    points: tuple[Point3, ...]
    color: Color
    colors: tuple[Color, ...] = ()
    indices: tuple[int, ...] = ()


class TriangleListPrimitive(Message):
    pose: Pose = Field(default_factory=Pose)
    points: tuple[Point3, ...]
    color: Color
    colors: tuple[Color, ...] = ()
    indices: tuple[int, ...] = ()


class TextPrimitive(Message):
    pose: Pose
    billboard: bool = True
    font_size: float
    scale_invariant: bool = False
    color: Color
    text: str


class ModelPrimitive(Message):
    pose: Pose
    scale: Vector3
    color: Color
    override_color: bool = False
    url: str = ""
    media_type: str = ""
    data: Base64Bytes = b""


class SceneEntity(Message):
    """One drawable thing (path, robot, an obstacle): primitives sharing a frame."""

    timestamp: Time
    frame_id: str
    id: str
    lifetime: Duration = Field(default_factory=Duration)
    frame_locked: bool = False
    metadata: tuple[KeyValuePair, ...] = ()
    arrows: tuple[ArrowPrimitive, ...] = ()
    cubes: tuple[CubePrimitive, ...] = ()
    spheres: tuple[SpherePrimitive, ...] = ()
    cylinders: tuple[CylinderPrimitive, ...] = ()
    lines: tuple[LinePrimitive, ...] = ()
    triangles: tuple[TriangleListPrimitive, ...] = ()
    texts: tuple[TextPrimitive, ...] = ()
    models: tuple[ModelPrimitive, ...] = ()


class SceneEntityDeletionType(IntEnum):
    MATCHING_ID = 0
    ALL = 1


class SceneEntityDeletion(Message):
    timestamp: Time
    type: SceneEntityDeletionType
    id: str = ""


class SceneUpdate(Message):
    """``foxglove.SceneUpdate``: entities to add or replace, and deletions."""

    SCHEMA_NAME = "foxglove.SceneUpdate"

    deletions: tuple[SceneEntityDeletion, ...] = ()
    entities: tuple[SceneEntity, ...] = ()

    @property
    def stamp_ns(self) -> int:
        """Latest timestamp among entities and deletions; 0 for an empty update."""
        stamps = [e.timestamp.to_ns() for e in self.entities]
        stamps += [d.timestamp.to_ns() for d in self.deletions]
        return max(stamps, default=0)

    @property
    def frame_id(self) -> str:
        """Frame of the first entity ("" when there is none)."""
        return self.entities[0].frame_id if self.entities else ""


# --- hand-written JSON schemas (same titles and fields as Foxglove's) ------------------------


def _obj(
    title: str | None, props: dict[str, Any], required: list[str] | None = None
) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "object"}
    if title is not None:
        out["title"] = title
    out["properties"] = props
    out["required"] = list(props) if required is None else required
    return out


def _enum(title: str, names: type[IntEnum]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": m.name, "const": int(m)} for m in names]}


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


_NUM: dict[str, Any] = {"type": "number"}
_INT: dict[str, Any] = {"type": "integer"}
_UINT: dict[str, Any] = {"type": "integer", "minimum": 0}
_STR: dict[str, Any] = {"type": "string"}
_BOOL: dict[str, Any] = {"type": "boolean"}
_B64: dict[str, Any] = {"type": "string", "contentEncoding": "base64"}
_NSEC: dict[str, Any] = {"type": "integer", "minimum": 0, "maximum": _NS - 1}

_TIME = _obj("time", {"sec": _UINT, "nsec": _NSEC})
_DURATION = _obj("duration", {"sec": _INT, "nsec": _NSEC})
_VECTOR2 = _obj("foxglove.Vector2", {"x": _NUM, "y": _NUM})
_VECTOR3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_POINT3 = _obj("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUATERNION = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VECTOR3, "orientation": _QUATERNION})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_FIELD = _obj(
    "foxglove.PackedElementField",
    {"name": _STR, "offset": _UINT, "type": _enum("foxglove.NumericType", NumericType)},
)
_KV = _obj("foxglove.KeyValuePair", {"key": _STR, "value": _STR})

GRID_SCHEMA = _obj(
    "foxglove.Grid",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "pose": _POSE,
        "column_count": _UINT,
        "cell_size": _VECTOR2,
        "row_stride": _UINT,
        "cell_stride": _UINT,
        "fields": _array(_FIELD),
        "data": _B64,
    },
)
LASER_SCAN_SCHEMA = _obj(
    "foxglove.LaserScan",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "pose": _POSE,
        "start_angle": _NUM,
        "end_angle": _NUM,
        "ranges": _array(_NUM),
        "intensities": _array(_NUM),
    },
)
POSE_IN_FRAME_SCHEMA = _obj(
    "foxglove.PoseInFrame", {"timestamp": _TIME, "frame_id": _STR, "pose": _POSE}
)
FRAME_TRANSFORM_SCHEMA = _obj(
    "foxglove.FrameTransform",
    {
        "timestamp": _TIME,
        "parent_frame_id": _STR,
        "child_frame_id": _STR,
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
)
LOG_SCHEMA = _obj(
    "foxglove.Log",
    {
        "timestamp": _TIME,
        "level": _enum("foxglove.LogLevel", LogLevel),
        "message": _STR,
        "name": _STR,
        "file": _STR,
        "line": _UINT,
    },
)
_SIZED = {"pose": _POSE, "size": _VECTOR3, "color": _COLOR}
_SCENE_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": _STR,
        "id": _STR,
        "lifetime": _DURATION,
        "frame_locked": _BOOL,
        "metadata": _array(_KV),
        "arrows": _array(
            _obj(
                "foxglove.ArrowPrimitive",
                {
                    "pose": _POSE,
                    "shaft_length": _NUM,
                    "shaft_diameter": _NUM,
                    "head_length": _NUM,
                    "head_diameter": _NUM,
                    "color": _COLOR,
                },
            )
        ),
        "cubes": _array(_obj("foxglove.CubePrimitive", dict(_SIZED))),
        "spheres": _array(_obj("foxglove.SpherePrimitive", dict(_SIZED))),
        "cylinders": _array(
            _obj(
                "foxglove.CylinderPrimitive",
                {
                    "pose": _POSE,
                    "size": _VECTOR3,
                    "bottom_scale": _NUM,
                    "top_scale": _NUM,
                    "color": _COLOR,
                },
            )
        ),
        "lines": _array(
            _obj(
                "foxglove.LinePrimitive",
                {
                    "type": _enum("foxglove.LineType", LineType),
                    "pose": _POSE,
                    "thickness": _NUM,
                    "scale_invariant": _BOOL,
                    "points": _array(_POINT3),
                    "color": _COLOR,
                    "colors": _array(_COLOR),
                    "indices": _array(_UINT),
                },
            )
        ),
        "triangles": _array(
            _obj(
                "foxglove.TriangleListPrimitive",
                {
                    "pose": _POSE,
                    "points": _array(_POINT3),
                    "color": _COLOR,
                    "colors": _array(_COLOR),
                    "indices": _array(_UINT),
                },
            )
        ),
        "texts": _array(
            _obj(
                "foxglove.TextPrimitive",
                {
                    "pose": _POSE,
                    "billboard": _BOOL,
                    "font_size": _NUM,
                    "scale_invariant": _BOOL,
                    "color": _COLOR,
                    "text": _STR,
                },
            )
        ),
        "models": _array(
            _obj(
                "foxglove.ModelPrimitive",
                {
                    "pose": _POSE,
                    "scale": _VECTOR3,
                    "color": _COLOR,
                    "override_color": _BOOL,
                    "url": _STR,
                    "media_type": _STR,
                    "data": _B64,
                },
            )
        ),
    },
)
SCENE_UPDATE_SCHEMA = _obj(
    "foxglove.SceneUpdate",
    {
        "deletions": _array(
            _obj(
                "foxglove.SceneEntityDeletion",
                {
                    "timestamp": _TIME,
                    "type": _enum("foxglove.SceneEntityDeletionType", SceneEntityDeletionType),
                    "id": _STR,
                },
            )
        ),
        "entities": _array(_SCENE_ENTITY),
    },
)

SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.Grid": GRID_SCHEMA,
    "foxglove.LaserScan": LASER_SCAN_SCHEMA,
    "foxglove.PoseInFrame": POSE_IN_FRAME_SCHEMA,
    "foxglove.FrameTransform": FRAME_TRANSFORM_SCHEMA,
    "foxglove.Log": LOG_SCHEMA,
    "foxglove.SceneUpdate": SCENE_UPDATE_SCHEMA,
}
"""Foxglove schema name -> JSON schema, for the top-level messages above."""

FOXGLOVE_MODELS: tuple[type[Message], ...] = (
    Grid,
    LaserScan,
    PoseInFrame,
    FrameTransform,
    Log,
    SceneUpdate,
)


# --- scene helpers --------------------------------------------------------------------------


def line_entity(
    entity_id: str,
    points: list[tuple[float, float]] | tuple[tuple[float, float], ...],
    *,
    stamp_ns: int,
    color: Color,
    frame_id: str = "map",
    thickness_m: float = 0.1,
    z: float = 0.05,
) -> SceneEntity:
    """A polyline (a path) as one scene entity."""
    pts = tuple(Point3(x=float(x), y=float(y), z=z) for x, y in points)
    return SceneEntity(
        timestamp=Time.from_ns(stamp_ns),
        frame_id=frame_id,
        id=entity_id,
        lines=(LinePrimitive(thickness=thickness_m, points=pts, color=color),),
    )


def disc_entity(
    entity_id: str,
    x: float,
    y: float,
    radius_m: float,
    *,
    stamp_ns: int,
    color: Color,
    frame_id: str = "map",
    height_m: float = 0.3,
    yaw: float | None = None,
) -> SceneEntity:
    """A vertical cylinder (the robot, a moving obstacle); with ``yaw``, plus a heading arrow."""
    arrows: tuple[ArrowPrimitive, ...] = ()
    if yaw is not None:
        arrows = (
            ArrowPrimitive(
                pose=Pose.planar(x, y, yaw, z=height_m),
                shaft_length=radius_m,
                shaft_diameter=radius_m * 0.2,
                head_length=radius_m * 0.5,
                head_diameter=radius_m * 0.5,
                color=color,
            ),
        )
    return SceneEntity(
        timestamp=Time.from_ns(stamp_ns),
        frame_id=frame_id,
        id=entity_id,
        cylinders=(
            CylinderPrimitive(
                pose=Pose.planar(x, y, 0.0, z=height_m / 2.0),
                size=Vector3(x=2.0 * radius_m, y=2.0 * radius_m, z=height_m),
                color=color,
            ),
        ),
        arrows=arrows,
    )
