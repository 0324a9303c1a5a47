"""The one topic registry: name -> model, schema, key expression and quality of service.

Used by the transport (keys, encodings, QoS), the recorder (schemas, channels), replay
and launch validation (``optional``: a subscription to it needs no producer).

Key layout: ``antfield/<namespace>/<topic>``, e.g. ``antfield/default/mission/status``.
The Zenoh encoding names the schema: ``application/json;foxglove.LaserScan``.
Liveliness tokens of nodes live at ``antfield/<namespace>/@node/<name>`` (``@`` chunks
are verbatim in Zenoh, so ``antfield/**`` never matches them).

Quality of service, per topic:

- ``BLOCK`` congestion control (a full queue makes the publisher wait) for everything
  that must arrive: map, path, goal, commands, status, events, clock.
- ``DROP`` for periodic sensor-like streams (scan, odometry, truth, clearance, tf,
  scene): a slow subscriber must never stall the publisher, and the next sample
  supersedes a lost one.

Transport reliability stays ``RELIABLE`` everywhere: over TCP it costs nothing, and
loss is decided by the congestion control instead.

Payload size, per topic (``Topic.max_payload_bytes``): the largest message the graph sends
on it, with room; a subscriber drops a larger payload unread, before any parsing, and
counts it (``too_large`` in the bus's stats). Each limit's reason is written beside it
in the registry below; ``tests/transport/test_payload_limits.py`` builds each reason's
message and checks that it fits.

Decoding (:func:`decode`) costs time bounded by the payload's size, never by how wrong it
is: validation stops at the first bad element of a sequence (pydantic's ``fail_fast``),
and the error is summarised in bounded text from its first error and its count
(:func:`summarize_validation_error`), never ``str(ValidationError)``.
"""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Any, Generic, NamedTuple, TypeVar, overload

from pydantic import ValidationError
from pydantic_core import SchemaValidator

from stack.errors import ConfigError, TransportError, UnknownName
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages import foxglove as fg

M = TypeVar("M", bound=Message)

KEY_ROOT = "antfield"
NODE_CHUNK = "@node"
JSON_ENCODING = "application/json"
DEFAULT_NAMESPACE = "default"

_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


KiB = 1024
MiB = 1024 * KiB


class MessageError(TransportError):
    """A payload is not a valid message of its topic, or a message is not of its topic's type."""

    def __init__(self, topic: str, message: str) -> None:
        self.topic = topic
        super().__init__(f"{topic}: {message}")


class PayloadTooLarge(MessageError):
    """A payload is larger than its topic's ``max_payload_bytes``; it was not parsed."""

    def __init__(self, topic: str, size: int, limit: int) -> None:
        self.size = size
        self.limit = limit
        super().__init__(topic, f"payload of {size} B is over the topic's limit of {limit} B")


class Reliability(StrEnum):
    RELIABLE = "reliable"
    BEST_EFFORT = "best_effort"


class Congestion(StrEnum):
    BLOCK = "block"
    DROP = "drop"


class Priority(IntEnum):
    """Zenoh's priorities, 1 (highest) to 7."""

    REAL_TIME = 1
    INTERACTIVE_HIGH = 2
    INTERACTIVE_LOW = 3
    DATA_HIGH = 4
    DATA = 5
    DATA_LOW = 6
    BACKGROUND = 7


@dataclass(frozen=True)
class Topic(Generic[M]):
    """One registry entry. ``name`` is relative to the namespace (``mission/status``)."""

    name: str
    model: type[M]
    latched: bool = False
    congestion: Congestion = Congestion.BLOCK
    priority: Priority = Priority.DATA
    reliability: Reliability = Reliability.RELIABLE
    express: bool = False
    optional: bool = False
    description: str = ""
    max_payload_bytes: int = 64 * KiB
    """The largest payload a subscriber decodes: a larger one is dropped before any
    parsing and counted as ``too_large``. The largest message the graph sends on the
    topic, with room; the registry writes down why beside each topic."""

    def __post_init__(self) -> None:
        chunks = self.name.split("/")
        if not all(_CHUNK.match(c) for c in chunks):
            raise ValueError(
                f"topic name {self.name!r} must be '/'-separated [A-Za-z0-9_.-] chunks"
            )
        if not self.model.SCHEMA_NAME:
            raise ValueError(f"topic {self.name!r}: model {self.model.__name__} has no SCHEMA_NAME")
        if self.max_payload_bytes < 1:
            raise ValueError(f"topic {self.name!r}: max_payload_bytes must be >= 1")

    @property
    def schema_name(self) -> str:
        return self.model.SCHEMA_NAME

    @property
    def encoding(self) -> str:
        return encoding_for(self)


# --- the registry ----------------------------------------------------------------------------

_BLOCK, _DROP = Congestion.BLOCK, Congestion.DROP

# Payload limits, by what the largest message of the topic holds. "Longest float" is a
# float's longest JSON form (24 characters, ``-2.2250738585072014e-308``).
SMALL_PAYLOAD = 4 * KiB
"""A fixed set of numbers at their longest float and names of up to 64 characters
(pose, twist, clock, goal, a transform, one MAVLink 2 frame of 280 B in base64), with
room for longer names: refusing a payload this size costs microseconds."""
TEXT_PAYLOAD = 16 * KiB
"""As :data:`SMALL_PAYLOAD`, plus a free-text reason of a few lines."""
LISTING_PAYLOAD = 64 * KiB
"""Text and name-value listings: a node status with 1,000 counters, a node's resolved
parameters, a log line with a long traceback, every parameter of an ArduPilot Rover."""
MAX_SCAN_BEAMS = 4096
"""Beams per scan the limit allows: more than a revolution of any 2-D LiDAR (0.1 degree
steps are 3,600), ranges and intensities at the longest float."""
MAX_PATH_POINTS = 16_384
"""Points per path the limit allows: four times the side of the largest map (4096
cells), each coordinate at the longest float."""
MAX_GRID_CELLS = 4096 * 4096
"""Cells of the largest map the map topic carries: the largest map read without
``ANTFIELD_MAX_MAP_CELLS`` (``stack.maps``), one byte a cell, in base64."""
MAX_SCENE_OBSTACLES = 256
"""Moving obstacles a scene holds within its limit, besides the path line and the robot."""

MAP = Topic(
    "map",
    fg.Grid,
    latched=True,
    description="occupancy grid, 0 free / 100 blocked",
    max_payload_bytes=24 * MiB,  # MAX_GRID_CELLS
)
SCAN = Topic(
    "scan",
    fg.LaserScan,
    congestion=_DROP,
    priority=Priority.DATA_HIGH,
    description="2-D LiDAR scan, frame 'map' with the sensor pose",
    max_payload_bytes=256 * KiB,  # MAX_SCAN_BEAMS
)
ODOM = Topic(
    "odom",
    af.Odometry,
    congestion=_DROP,
    priority=Priority.DATA_HIGH,
    description="vehicle pose and twist",
    max_payload_bytes=SMALL_PAYLOAD,
)
CMD_VEL = Topic(
    "cmd_vel",
    af.VelocityCommand,
    priority=Priority.REAL_TIME,
    express=True,
    description="body-frame velocity command",
    max_payload_bytes=SMALL_PAYLOAD,
)
PATH = Topic(
    "path",
    af.GlobalPath,
    latched=True,
    description="current global plan",
    max_payload_bytes=1 * MiB,  # MAX_PATH_POINTS
)
GOAL = Topic(
    "goal",
    af.Goal,
    latched=True,
    priority=Priority.INTERACTIVE_HIGH,
    max_payload_bytes=SMALL_PAYLOAD,
)
MISSION_STATUS = Topic(
    "mission/status",
    af.MissionStatus,
    latched=True,
    optional=True,
    max_payload_bytes=TEXT_PAYLOAD,
)
NODE_STATUS = Topic(
    "node/status",
    af.NodeStatus,
    optional=True,
    priority=Priority.DATA_LOW,
    max_payload_bytes=LISTING_PAYLOAD,
)
NODE_PARAMS = Topic(
    "node/params",
    af.NodeParameters,
    latched=True,
    optional=True,
    priority=Priority.DATA_LOW,
    description="each node's resolved parameters, once at start (every node publishes it)",
    max_payload_bytes=LISTING_PAYLOAD,
)
CLOCK = Topic(
    "clock",
    af.Clock,
    latched=True,
    priority=Priority.REAL_TIME,
    express=True,
    optional=True,
    description="simulation clock; nodes with use_sim_time follow it",
    max_payload_bytes=SMALL_PAYLOAD,
)
CLOCK_CONTROL = Topic(
    "clock/control",
    af.ClockControl,
    priority=Priority.INTERACTIVE_HIGH,
    optional=True,
    description="pause, resume or set the speed of the clock master (antfield clock)",
    max_payload_bytes=SMALL_PAYLOAD,
)
SIM_COLLISION = Topic(
    "sim/collision", af.CollisionEvent, optional=True, max_payload_bytes=SMALL_PAYLOAD
)
SIM_CLEARANCE = Topic(
    "sim/clearance",
    af.Clearance,
    congestion=_DROP,
    optional=True,
    max_payload_bytes=SMALL_PAYLOAD,
)
SIM_TRUTH = Topic(
    "sim/truth",
    fg.PoseInFrame,
    congestion=_DROP,
    optional=True,
    description="ground-truth vehicle pose from the simulator",
    max_payload_bytes=SMALL_PAYLOAD,
)
PATH_BLOCKED = Topic(
    "path/blocked", af.PathBlocked, optional=True, max_payload_bytes=TEXT_PAYLOAD
)
SCENE = Topic(
    "scene",
    fg.SceneUpdate,
    congestion=_DROP,
    priority=Priority.DATA_LOW,
    optional=True,
    description="path line, robot and moving obstacles for Foxglove's 3D panel",
    max_payload_bytes=2 * MiB,  # MAX_PATH_POINTS as a line, MAX_SCENE_OBSTACLES
)
TF = Topic(
    "tf", fg.FrameTransform, congestion=_DROP, optional=True, max_payload_bytes=SMALL_PAYLOAD
)
LOG = Topic(
    "log",
    fg.Log,
    priority=Priority.DATA_LOW,
    optional=True,
    max_payload_bytes=LISTING_PAYLOAD,
)
VEHICLE_STATUS = Topic(
    "vehicle/status", af.VehicleStatus, optional=True, max_payload_bytes=LISTING_PAYLOAD
)
VEHICLE_LIMITS = Topic(
    "vehicle/limits",
    af.VehicleLimits,
    latched=True,
    optional=True,
    description="what the vehicle can do (steering kind, speed, turn radius), from its "
    "parameters",
    max_payload_bytes=LISTING_PAYLOAD,
)
MAVLINK_RAW = Topic(
    "mavlink/raw",
    af.MavlinkRaw,
    priority=Priority.DATA_LOW,
    optional=True,
    description="every MAVLink frame crossing the bridge, for the recording",
    max_payload_bytes=SMALL_PAYLOAD,
)
LAUNCH_EVENT = Topic(
    "launch/event", af.LaunchEvent, optional=True, max_payload_bytes=LISTING_PAYLOAD
)
RECORDER_REJECTED = Topic(
    "recorder/rejected",
    af.RejectedSample,
    priority=Priority.DATA_LOW,
    optional=True,
    description="samples the recorder or the Foxglove viewer refused to give their key's "
    "channel, with the reason (the recorder writes them into its file, `antfield view` "
    "sends them on one live channel; never published on the bus)",
    max_payload_bytes=TEXT_PAYLOAD,  # key, encoding and reason cut to a few hundred chars
)

TOPICS: dict[str, Topic[Any]] = {
    t.name: t
    for t in (
        MAP,
        SCAN,
        ODOM,
        CMD_VEL,
        PATH,
        GOAL,
        MISSION_STATUS,
        NODE_STATUS,
        NODE_PARAMS,
        CLOCK,
        CLOCK_CONTROL,
        SIM_COLLISION,
        SIM_CLEARANCE,
        SIM_TRUTH,
        PATH_BLOCKED,
        SCENE,
        TF,
        LOG,
        VEHICLE_STATUS,
        VEHICLE_LIMITS,
        MAVLINK_RAW,
        LAUNCH_EVENT,
        RECORDER_REJECTED,
    )
}
"""Every topic by name."""

MODELS: dict[str, type[Message]] = {t.schema_name: t.model for t in TOPICS.values()}
"""Schema name -> model, for everything the registry carries."""


def get_topic(name: str | Topic[Any]) -> Topic[Any]:
    """The registered topic called ``name``; UnknownName lists the known ones."""
    if isinstance(name, Topic):
        return name
    try:
        return TOPICS[name]
    except KeyError:
        raise UnknownName("topic", name, list(TOPICS)) from None


# --- keys and encodings --------------------------------------------------------------------


def check_namespace(namespace: str) -> str:
    """A namespace is one key chunk of ``[A-Za-z0-9_.-]``."""
    if not _CHUNK.match(namespace):
        raise TransportError(
            f"namespace {namespace!r} must be one non-empty chunk of letters, digits, '_', '.', '-'"
        )
    return namespace


def key_for(namespace: str, topic: str | Topic[Any]) -> str:
    """``antfield/<namespace>/<topic>``. ``topic`` may be a registered name or any valid
    relative path (a remap target)."""
    name = topic.name if isinstance(topic, Topic) else topic
    if not all(_CHUNK.match(c) for c in name.split("/")):
        raise TransportError(f"topic {name!r} must be '/'-separated [A-Za-z0-9_.-] chunks")
    return f"{KEY_ROOT}/{check_namespace(namespace)}/{name}"


def node_key(namespace: str, node: str) -> str:
    """Liveliness key of a node: ``antfield/<namespace>/@node/<node>``."""
    if not _CHUNK.match(node):
        raise TransportError(f"node name {node!r} must be one chunk of [A-Za-z0-9_.-]")
    return f"{KEY_ROOT}/{check_namespace(namespace)}/{NODE_CHUNK}/{node}"


NODE_WATCH_KEY = f"{KEY_ROOT}/*/{NODE_CHUNK}/*"
"""Liveliness key expression matching every node of every namespace."""


class ParsedKey(NamedTuple):
    namespace: str
    topic: Topic[Any]


def split_key(key: str) -> tuple[str, str]:
    """``antfield/<ns>/<rest>`` -> ``(ns, rest)``; TransportError for other keys."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != KEY_ROOT or not parts[1] or not parts[2]:
        raise TransportError(f"key {key!r} is not of the form {KEY_ROOT}/<namespace>/<topic>")
    return parts[1], parts[2]


def topic_for_key(key: str) -> ParsedKey:
    """The namespace and registered topic of a key; UnknownName if the topic is not registered."""
    namespace, name = split_key(key)
    return ParsedKey(namespace, get_topic(name))


def encoding_for(topic: str | Topic[Any]) -> str:
    """``application/json;<schema name>``, the Zenoh encoding of a topic's payloads."""
    return f"{JSON_ENCODING};{get_topic(topic).schema_name}"


def schema_name_of_encoding(encoding: str) -> str | None:
    """The schema part of ``application/json;<schema>``, or None."""
    base, sep, schema = encoding.partition(";")
    return schema if sep and base == JSON_ENCODING and schema else None


# --- schemas ------------------------------------------------------------------------------


def json_schema(topic_or_schema: str | Topic[Any]) -> dict[str, Any]:
    """JSON schema for a topic or a schema name: Foxglove's hand-written ones for
    ``foxglove.*``, pydantic's for antfield's own."""
    if isinstance(topic_or_schema, Topic):
        name = topic_or_schema.schema_name
    elif topic_or_schema in TOPICS:
        name = TOPICS[topic_or_schema].schema_name
    else:
        name = topic_or_schema
    if name in fg.SCHEMAS:
        return fg.SCHEMAS[name]
    model = MODELS.get(name)
    if model is None or not issubclass(model, af.Stamped):
        raise UnknownName("schema", name, list(MODELS))
    return af.json_schema(model)


def json_schema_bytes(topic_or_schema: str | Topic[Any]) -> bytes:
    """The JSON schema as compact UTF-8 bytes (what an MCAP schema record holds)."""
    return json.dumps(json_schema(topic_or_schema), separators=(",", ":")).encode()


# --- payloads -------------------------------------------------------------------------------


def encode(msg: Message, topic: str | Topic[Any] | None = None) -> bytes:
    """Compact JSON bytes of a message; with ``topic``, checks it is of the topic's model."""
    if topic is not None:
        t = get_topic(topic)
        if not isinstance(msg, t.model):
            raise MessageError(
                t.name, f"expected {t.model.__name__} ({t.schema_name}), got {type(msg).__name__}"
            )
    return msg.model_dump_json().encode()


ERROR_TEXT_MAX = 300
"""Characters of a decoding error's summary, at most."""
_LISTED_ERRORS = 64
"""Errors of one payload up to which the first is named; listing them costs time in
their number (microseconds each), so beyond it only the count is given."""
_FAIL_FAST_TYPES = frozenset({"list", "tuple", "set", "frozenset", "dict"})
_NOT_SCHEMAS = frozenset({"serialization", "metadata"})


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def summarize_validation_error(err: ValidationError, limit: int = ERROR_TEXT_MAX) -> str:
    """``<n> error(s); <where>: <what> [<type>]`` in at most ``limit`` characters, in time
    independent of the payload's size: never ``str(err)``, which renders every error and
    its input. ``errors()`` is called without inputs, URLs or context, and only for a
    payload of at most :data:`_LISTED_ERRORS` errors (fail-fast validation keeps wrong
    sequences to one); beyond that the summary is the count."""
    n = err.error_count()
    if n > _LISTED_ERRORS:
        return _clip(f"{n} errors, too many to list", limit)
    first = err.errors(include_url=False, include_context=False, include_input=False)[0]
    where = ".".join(_clip(str(p), 40) for p in first["loc"]) or "<root>"
    return _clip(f"{n} error(s); {where}: {first['msg']} [{first['type']}]", limit)


def _fail_fast_schema(node: Any, models: set[type]) -> Any:
    """A copy of a pydantic core schema whose sequences and mappings stop validating at
    their first bad item (``fail_fast``); collects the models it contains in ``models``."""
    if isinstance(node, dict):
        out = {k: v if k in _NOT_SCHEMAS else _fail_fast_schema(v, models) for k, v in node.items()}
        kind = out.get("type")
        if isinstance(kind, str):
            if kind in _FAIL_FAST_TYPES:
                out["fail_fast"] = True
            elif kind == "model" and isinstance(out.get("cls"), type):
                models.add(out["cls"])
        return out
    if isinstance(node, list | tuple):
        return type(node)(_fail_fast_schema(v, models) for v in node)
    return node


def _build_validator(model: type[Message]) -> SchemaValidator:
    """The model's validator with fail-fast sequences: the same messages, but a payload
    with a million bad points stops at the first, where pydantic would collect (and
    then list) two errors a point. pydantic-core reuses a complete model's own validator
    for every ``model`` schema (its "prebuilt" shortcut), which would undo the copy, so
    the models are marked incomplete while it is built. Falls back to the model's own
    validator if the schema cannot be rebuilt."""
    models: set[type] = set()
    try:
        schema = _fail_fast_schema(model.__pydantic_core_schema__, models)
        saved = {m: m.__dict__.get("__pydantic_complete__") for m in models}
        try:
            for m in models:
                type.__setattr__(m, "__pydantic_complete__", False)
            return SchemaValidator(schema, schema.get("config"))
        finally:
            for m, was in saved.items():
                if was is None:
                    type.__delattr__(m, "__pydantic_complete__")
                else:
                    type.__setattr__(m, "__pydantic_complete__", was)
    except Exception:  # a pydantic whose schemas look different: correct, only slower
        return model.__pydantic_validator__  # type: ignore[return-value]


_validators_lock = threading.Lock()
_validators: dict[type[Message], SchemaValidator] = {}


def _validator(model: type[Message]) -> SchemaValidator:
    v = _validators.get(model)
    if v is None:
        with _validators_lock:
            v = _validators.get(model)
            if v is None:
                v = _validators[model] = _build_validator(model)
    return v


def check_payload_size(topic: str | Topic[Any], size: int) -> None:
    """PayloadTooLarge if ``size`` bytes are over the topic's ``max_payload_bytes``."""
    t = get_topic(topic)
    if size > t.max_payload_bytes:
        raise PayloadTooLarge(t.name, size, t.max_payload_bytes)


@overload
def decode(topic: Topic[M], payload: bytes | bytearray | memoryview) -> M: ...
@overload
def decode(topic: str, payload: bytes | bytearray | memoryview) -> Message: ...
def decode(topic: str | Topic[Any], payload: bytes | bytearray | memoryview) -> Message:
    """Validate a payload as the topic's model; MessageError names the first problem in
    bounded text. A payload over the topic's ``max_payload_bytes`` is PayloadTooLarge
    before any parsing; any other costs time bounded by its size, however wrong it is."""
    t = get_topic(topic)
    check_payload_size(t, len(payload))
    data = payload if isinstance(payload, bytes | bytearray) else bytes(payload)
    try:
        msg: Message = _validator(t.model).validate_json(data)
    except ValidationError as err:
        # not "from err": a traceback printing the cause would render every error
        raise MessageError(
            t.name, f"invalid {t.schema_name} ({summarize_validation_error(err)})"
        ) from None
    except (ValueError, UnicodeDecodeError) as err:
        raise MessageError(
            t.name, f"undecodable {t.schema_name} payload: {_clip(str(err), ERROR_TEXT_MAX)}"
        ) from None
    return msg


for _model in MODELS.values():  # built at import, not on a node's first message
    _validator(_model)
del _model


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """``old:=new`` pairs (topic names or full keys) -> dict, the one remap syntax of the
    nodes (``--remap``), the launch files and replay; ConfigError for anything else."""
    out: dict[str, str] = {}
    for item in items:
        old, sep, new = item.partition(":=")
        old, new = old.strip(), new.strip()
        if not sep or not old or not new:
            raise ConfigError(f"--remap {item!r}: expected old:=new, e.g. scan:=scan_replayed")
        for side in (old, new):
            if side.startswith("/") or side.endswith("/") or "//" in side or "*" in side:
                raise ConfigError(f"--remap {item!r}: {side!r} is not a topic name or key")
        out[old] = new
    return out
