"""antfield's own messages, for what Foxglove has no well-known schema for.

Each one has ``stamp_ns`` (integer nanoseconds, wall-clock epoch or simulated time
per the clock in use) and ``frame_id``; units are in the field names. Their JSON
schema is pydantic's (:func:`json_schema`), titled with ``SCHEMA_NAME``.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from stack.messages import Base64Bytes, Message

Point2 = tuple[float, float]
"""A planar point (x, y) in metres, JSON ``[x, y]``."""


class Stamped(Message):
    """Base of antfield's own messages: a time and a frame."""

    stamp_ns: int = Field(ge=0)
    frame_id: str = "map"


class Pose2DMsg(Message):
    """Planar pose: x east, y north (m), yaw from +x (rad, CCW)."""

    x: float
    y: float
    yaw: float = 0.0


class Twist2D(Message):
    """Body-frame velocity: forward vx, lateral vy (m/s), yaw rate wz (rad/s)."""

    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0


class Odometry(Stamped):
    """Pose of ``child_frame_id`` in ``frame_id`` and its body-frame twist."""

    SCHEMA_NAME = "antfield.Odometry"

    child_frame_id: str = "base_link"
    pose: Pose2DMsg
    twist: Twist2D = Field(default_factory=Twist2D)


class VelocityCommand(Stamped):
    """Body-frame velocity set-point from the controller."""

    SCHEMA_NAME = "antfield.VelocityCommand"

    frame_id: str = "base_link"
    vx: float = 0.0
    vy: float = 0.0
    wz: float = 0.0
    odom_stamp_ns: int | None = None
    """The odometry the command was computed from (for re-drive), if any."""
    scan_stamp_ns: int | None = None
    """The scan the command was computed from (for re-drive), if any."""


class GlobalPath(Stamped):
    """A global plan in world metres, start to goal."""

    SCHEMA_NAME = "antfield.GlobalPath"

    points: tuple[Point2, ...]
    planner: str
    length_m: float = Field(ge=0.0)
    seed: int | None = None
    plan_id: int = Field(default=0, ge=0)
    goal_id: int = Field(default=0, ge=0)
    elapsed_s: float = Field(default=0.0, ge=0.0)


class Goal(Stamped):
    """Where to go; ``yaw`` None means any heading."""

    SCHEMA_NAME = "antfield.Goal"

    x: float
    y: float
    yaw: float | None = None
    tolerance_m: float = Field(default=0.5, gt=0.0)
    goal_id: int = Field(default=0, ge=0)


NodeState = Literal["starting", "running", "degraded", "stopping", "stopped", "error"]


class NodeStatus(Stamped):
    """Periodic health of one node: state, topics and drop counters."""

    SCHEMA_NAME = "antfield.NodeStatus"

    frame_id: str = ""
    node: str
    state: NodeState
    message: str = ""
    pid: int | None = None
    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    counters: dict[str, int] = Field(default_factory=dict)


class NodeParameters(Stamped):
    """A node's resolved parameters, published once when it starts (latched): what a
    recording needs to re-drive the node exactly, as data rather than text."""

    SCHEMA_NAME = "antfield.NodeParameters"

    frame_id: str = ""
    node: str
    node_type: str
    params: dict[str, Any] = Field(default_factory=dict)


MissionState = Literal["idle", "planning", "driving", "reached", "failed", "aborted"]


class MissionStatus(Stamped):
    """Where the mission stands; ``outcome`` is set once it is over."""

    SCHEMA_NAME = "antfield.MissionStatus"

    state: MissionState
    distance_remaining_m: float | None = Field(default=None, ge=0.0)
    outcome: Literal["reached", "failed", "aborted"] | None = None
    reason: str = ""
    goal_id: int = Field(default=0, ge=0)
    elapsed_s: float = Field(default=0.0, ge=0.0)
    yielding: bool = False
    """The controller holds back for a moving obstacle predicted to cross its way (its
    ``waiting`` state): a vehicle flying the path in AUTO is stopped meanwhile."""


class Clock(Stamped):
    """The simulation clock: ``sim_time_ns`` advances at ``rate`` x wall time unless paused.

    ``stamp_ns`` is the wall-clock time of publication.
    """

    SCHEMA_NAME = "antfield.Clock"

    frame_id: str = ""
    sim_time_ns: int = Field(ge=0)
    rate: float = Field(default=1.0, ge=0.0)
    paused: bool = False


class ClockControl(Stamped):
    """A request to the clock master (as ``gz world`` pause/step requests): pause, resume,
    or run at real-time factor ``speed``. The master answers on ``clock``."""

    SCHEMA_NAME = "antfield.ClockControl"

    frame_id: str = ""
    action: Literal["pause", "resume", "speed"]
    speed: float | None = Field(default=None, gt=0.0, le=1000.0)

    @model_validator(mode="after")
    def _speed_given(self) -> ClockControl:
        if (self.action == "speed") != (self.speed is not None):
            raise ValueError("speed is given with action 'speed', and only then")
        return self


class CollisionEvent(Stamped):
    """The rover's footprint touched an obstacle."""

    SCHEMA_NAME = "antfield.CollisionEvent"

    x: float
    y: float
    obstacle: str = Field(description="'static' or the id of a moving obstacle")
    speed_mps: float = Field(default=0.0, ge=0.0)


class Clearance(Stamped):
    """Distance from the rover's footprint to the nearest obstacle."""

    SCHEMA_NAME = "antfield.Clearance"

    min_clearance_m: float
    nearest: Point2 | None = None
    obstacle: str = ""


class PathBlocked(Stamped):
    """The controller found the current path blocked and asks for a replan."""

    SCHEMA_NAME = "antfield.PathBlocked"

    plan_id: int = Field(default=0, ge=0)
    at: Point2 | None = None
    reason: str = ""


class RejectedCommand(Message):
    """A command the vehicle refused, with its own reason (its last STATUSTEXT)."""

    operation: str
    command: str
    result: str
    reason: str = ""
    stamp_ns: int = Field(default=0, ge=0)


VehicleLink = Literal["ok", "lost", "connecting"]


class VehicleStatus(Stamped):
    """State of the (MAVLink or direct) vehicle.

    ``link`` is "connecting" until the first HEARTBEAT, then "ok" or "lost" (no
    HEARTBEAT for the link timeout); ``rejected_commands`` are the most recent refusals,
    oldest first; ``counters`` are the link's (bad frames, setpoints sent, link losses).
    """

    SCHEMA_NAME = "antfield.VehicleStatus"

    frame_id: str = "base_link"
    connected: bool
    armed: bool = False
    mode: str = ""
    system_status: str = ""
    battery_v: float | None = None
    heartbeat_age_s: float | None = Field(default=None, ge=0.0)
    link: VehicleLink = "connecting"
    last_statustext: str = ""
    rejected_commands: tuple[RejectedCommand, ...] = ()
    counters: dict[str, int] = Field(default_factory=dict)
    odom_rate_hz: float | None = Field(default=None, ge=0.0)
    """LOCAL_POSITION_NED (odometry) received per second of the vehicle's own time, over
    the last seconds; None before two have come."""
    odom_rate_granted_hz: float | None = Field(default=None, ge=0.0)
    """The LOCAL_POSITION_NED rate the vehicle accepted (after falling back from a
    refused one); None when it accepted none."""


SteeringKind = Literal["ackermann", "skid", "unicycle"]


class VehicleLimits(Stamped):
    """What the vehicle can do, as the vehicle itself says (latched, from its parameters).

    ``steering`` is how it turns: ``ackermann`` (car-like: it cannot turn without forward
    or backward speed, and not tighter than ``min_turn_radius_m``), ``skid`` (skid or
    differential steering: it can pivot in place) or ``unicycle`` (an ideal
    differential drive). A limit of None is one the vehicle did not report.
    ``max_yaw_accel_rad_s2`` is how fast its autopilot ramps a turn-rate target and
    ``latency_s`` how long a setpoint takes to show at all: with the yaw-rate limit they
    say how far the vehicle's turning lags the command (the controller's heading lead,
    docs/method.md#heading-lead).
    ``source`` names where the numbers came from (``vehicle`` parameters, a ``scenario``
    file, or ``default``); ``params`` keeps the raw vehicle parameters they were read
    from (name -> value), so a recording shows exactly what the vehicle said."""

    SCHEMA_NAME = "antfield.VehicleLimits"

    frame_id: str = "base_link"
    steering: SteeringKind
    can_pivot: bool
    max_speed_m_s: float | None = Field(default=None, gt=0.0)
    cruise_speed_m_s: float | None = Field(default=None, gt=0.0)
    max_accel_m_s2: float | None = Field(default=None, gt=0.0)
    max_yaw_rate_rad_s: float | None = Field(default=None, gt=0.0)
    min_turn_radius_m: float | None = Field(default=None, ge=0.0)
    max_yaw_accel_rad_s2: float | None = Field(default=None, gt=0.0)
    latency_s: float | None = Field(default=None, ge=0.0)
    source: Literal["vehicle", "scenario", "default"] = "default"
    params: dict[str, float] = Field(default_factory=dict)


class MavlinkRaw(Stamped):
    """One raw MAVLink frame as it crossed the link (bytes are base64 in JSON)."""

    SCHEMA_NAME = "antfield.MavlinkRaw"

    frame_id: str = ""
    direction: Literal["from_vehicle", "to_vehicle"]
    data: Base64Bytes
    msg_id: int | None = Field(default=None, ge=0)


class LaunchEvent(Stamped):
    """A launcher event: a node started, exited, was restarted; the graph stopped."""

    SCHEMA_NAME = "antfield.LaunchEvent"

    frame_id: str = ""
    event: Literal["start", "exit", "restart", "stop", "error"]
    node: str = ""
    pid: int | None = None
    returncode: int | None = None
    detail: str = ""


REJECTED_HEAD_BYTES = 64
"""Payload bytes a :class:`RejectedSample` keeps: enough to tell what was sent (the first
keys of a JSON document of another type, a binary magic), never the payload itself."""
REJECTED_TEXT_CHARS = 256
"""Characters of a rejected sample's key and encoding, at most (longer ones are cut)."""


class RejectedSample(Stamped):
    """A sample the recorder did not write to its key's channel, and why: over the topic's
    ``max_payload_bytes`` (``counted_as`` ``too_large``), an encoding that is not the
    topic's, or not a valid message (``invalid``). ``stamp_ns`` is when it was received
    (wall clock); ``head`` is at most its first :data:`REJECTED_HEAD_BYTES` bytes."""

    SCHEMA_NAME = "antfield.RejectedSample"

    frame_id: str = ""
    key: str = Field(max_length=REJECTED_TEXT_CHARS)
    encoding: str = Field(max_length=REJECTED_TEXT_CHARS)
    size_bytes: int = Field(ge=0)
    counted_as: Literal["invalid", "too_large"]
    reason: str = Field(max_length=2 * REJECTED_TEXT_CHARS)
    head: Base64Bytes = Field(default=b"", max_length=REJECTED_HEAD_BYTES)


ANTFIELD_MODELS: tuple[type[Stamped], ...] = (
    Odometry,
    VelocityCommand,
    GlobalPath,
    Goal,
    NodeStatus,
    MissionStatus,
    Clock,
    CollisionEvent,
    Clearance,
    PathBlocked,
    VehicleStatus,
    MavlinkRaw,
    LaunchEvent,
    RejectedSample,
)


def json_schema(model: type[Stamped]) -> dict[str, Any]:
    """pydantic's JSON schema of ``model``, titled with its schema name."""
    schema = model.model_json_schema()
    schema["title"] = model.SCHEMA_NAME
    return schema
