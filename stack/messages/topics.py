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
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum, StrEnum
from typing import Any, Generic, NamedTuple, TypeVar, overload

from pydantic import ValidationError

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


class MessageError(TransportError):
    """A payload is not a valid message of its topic, or a message is not of its topic's type."""

    def __init__(self, topic: str, message: str) -> None:
        self.topic = topic
        super().__init__(f"{topic}: {message}")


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

    def __post_init__(self) -> None:
        chunks = self.name.split("/")
        if not all(_CHUNK.match(c) for c in chunks):
            raise ValueError(
                f"topic name {self.name!r} must be '/'-separated [A-Za-z0-9_.-] chunks"
            )
        if not self.model.SCHEMA_NAME:
            raise ValueError(f"topic {self.name!r}: model {self.model.__name__} has no SCHEMA_NAME")

    @property
    def schema_name(self) -> str:
        return self.model.SCHEMA_NAME

    @property
    def encoding(self) -> str:
        return encoding_for(self)


# --- the registry ----------------------------------------------------------------------------

_BLOCK, _DROP = Congestion.BLOCK, Congestion.DROP

MAP = Topic("map", fg.Grid, latched=True, description="occupancy grid, 0 free / 100 blocked")
SCAN = Topic(
    "scan",
    fg.LaserScan,
    congestion=_DROP,
    priority=Priority.DATA_HIGH,
    description="2-D LiDAR scan, frame 'map' with the sensor pose",
)
ODOM = Topic(
    "odom",
    af.Odometry,
    congestion=_DROP,
    priority=Priority.DATA_HIGH,
    description="vehicle pose and twist",
)
CMD_VEL = Topic(
    "cmd_vel",
    af.VelocityCommand,
    priority=Priority.REAL_TIME,
    express=True,
    description="body-frame velocity command",
)
PATH = Topic("path", af.GlobalPath, latched=True, description="current global plan")
GOAL = Topic("goal", af.Goal, latched=True, priority=Priority.INTERACTIVE_HIGH)
MISSION_STATUS = Topic("mission/status", af.MissionStatus, latched=True, optional=True)
NODE_STATUS = Topic("node/status", af.NodeStatus, optional=True, priority=Priority.DATA_LOW)
NODE_PARAMS = Topic(
    "node/params",
    af.NodeParameters,
    latched=True,
    optional=True,
    priority=Priority.DATA_LOW,
    description="each node's resolved parameters, once at start (every node publishes it)",
)
CLOCK = Topic(
    "clock",
    af.Clock,
    latched=True,
    priority=Priority.REAL_TIME,
    express=True,
    optional=True,
    description="simulation clock; nodes with use_sim_time follow it",
)
CLOCK_CONTROL = Topic(
    "clock/control",
    af.ClockControl,
    priority=Priority.INTERACTIVE_HIGH,
    optional=True,
    description="pause, resume or set the speed of the clock master (antfield clock)",
)
SIM_COLLISION = Topic("sim/collision", af.CollisionEvent, optional=True)
SIM_CLEARANCE = Topic("sim/clearance", af.Clearance, congestion=_DROP, optional=True)
SIM_TRUTH = Topic(
    "sim/truth",
    fg.PoseInFrame,
    congestion=_DROP,
    optional=True,
    description="ground-truth vehicle pose from the simulator",
)
PATH_BLOCKED = Topic("path/blocked", af.PathBlocked, optional=True)
SCENE = Topic(
    "scene",
    fg.SceneUpdate,
    congestion=_DROP,
    priority=Priority.DATA_LOW,
    optional=True,
    description="path line, robot and moving obstacles for Foxglove's 3D panel",
)
TF = Topic("tf", fg.FrameTransform, congestion=_DROP, optional=True)
LOG = Topic("log", fg.Log, priority=Priority.DATA_LOW, optional=True)
VEHICLE_STATUS = Topic("vehicle/status", af.VehicleStatus, optional=True)
VEHICLE_LIMITS = Topic(
    "vehicle/limits",
    af.VehicleLimits,
    latched=True,
    optional=True,
    description="what the vehicle can do (steering kind, speed, turn radius), from its "
    "parameters",
)
MAVLINK_RAW = Topic(
    "mavlink/raw",
    af.MavlinkRaw,
    priority=Priority.DATA_LOW,
    optional=True,
    description="every MAVLink frame crossing the bridge, for the recording",
)
LAUNCH_EVENT = Topic("launch/event", af.LaunchEvent, optional=True)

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


@overload
def decode(topic: Topic[M], payload: bytes | bytearray | memoryview) -> M: ...
@overload
def decode(topic: str, payload: bytes | bytearray | memoryview) -> Message: ...
def decode(topic: str | Topic[Any], payload: bytes | bytearray | memoryview) -> Message:
    """Validate a payload as the topic's model; MessageError names the first problem."""
    t = get_topic(topic)
    model: type[Message] = t.model
    try:
        return model.model_validate_json(bytes(payload))
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "<root>"
        raise MessageError(
            t.name,
            f"invalid {t.schema_name} ({err.error_count()} error(s)); {where}: {first['msg']}",
        ) from err
    except (ValueError, UnicodeDecodeError) as err:
        raise MessageError(t.name, f"undecodable {t.schema_name} payload: {err}") from err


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
