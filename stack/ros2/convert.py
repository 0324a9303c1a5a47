"""antfield messages <-> ROS 2 messages (pure), with rosbags' Jazzy types, CDR and hashes.

The ROS 2 side is ROS 2 Jazzy's standard interfaces as rosbags ships them
(``Stores.ROS2_JAZZY``): rosbags serialises CDR (little-endian, the 4-byte encapsulation
header included, as rmw_zenoh and rosbag2 carry it) and computes the RIHS01 type hashes
(REP 2016) rmw_zenoh puts in key expressions. Nothing here does I/O.

Frames follow REP 105: ``map`` -> ``odom`` -> ``base_link``. antfield's odometry is in
``map`` and drifts from nothing, so ``map`` -> ``odom`` is the identity and ``/odom``
carries the pose in ``odom``. A scan leaves in the sensor's frame (``base_link`` unless
told otherwise) with angles about its own heading, a beam with no return as ``+inf``
(REP 117). Velocities are body-frame (REP 103: x forward, y left, z up).

:func:`bus_to_ros2` is the conversion a recorder or an exporter calls: (topic, bus
payload) -> (ROS 2 type, message definition, CDR). Topics with no standard ROS 2 type go
as ``std_msgs/msg/String`` carrying the message's JSON, so rosbag2 can read them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import cache
from typing import Any, NamedTuple

import numpy as np
import yaml

from stack.errors import ConfigError
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.topics import decode, get_topic, schema_name_of_encoding
from stack.ros2.names import (
    MAP_QOS,
    RELIABLE_10,
    SENSOR_DATA,
    Durability,
    History,
    QoS,
    Reliability,
)

try:  # rosbags ships its type stores as plain modules
    from rosbags.typesys import Stores, get_typestore
except ImportError as err:  # pragma: no cover - a dependency in pyproject.toml
    raise ImportError("stack.ros2 needs rosbags: pip install -e .") from err

_NS = 1_000_000_000

LASER_SCAN = "sensor_msgs/msg/LaserScan"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
ODOMETRY = "nav_msgs/msg/Odometry"
PATH = "nav_msgs/msg/Path"
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
CLOCK = "rosgraph_msgs/msg/Clock"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"


@cache
def typestore() -> Any:
    """ROS 2 Jazzy's message types (rosbags' ``Stores.ROS2_JAZZY``)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _t(name: str) -> Any:
    return typestore().types[name]


def type_hash(msgtype: str) -> str:
    """The ``RIHS01_<sha256>`` type hash of a ROS 2 type (REP 2016), as rosidl generates it."""
    try:
        return str(typestore().hash_rihs01(msgtype))
    except KeyError:
        raise ConfigError(f"ROS 2 type {msgtype!r}: not a ROS 2 Jazzy type") from None


@cache
def msgdef(msgtype: str) -> str:
    """The ``ros2msg`` definition of a type with its dependencies, ``=====``-separated, as
    rosbag2 writes it into an MCAP schema."""
    return str(typestore().generate_msgdef(msgtype, ros_version=2)[0])


def serialize(msg: Any) -> bytes:
    """CDR (little-endian, with its encapsulation header) of a rosbags message."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))


def deserialize(data: bytes | memoryview, msgtype: str) -> Any:
    """A rosbags message from CDR; ConfigError (one line) for bytes that are not one."""
    try:
        return typestore().deserialize_cdr(data, msgtype)
    except Exception as err:  # rosbags raises struct/index/value errors on junk
        raise ConfigError(f"{msgtype}: not a CDR message of this type: {err}") from None


# --- building blocks ------------------------------------------------------------------------


def ros_time(ns: int) -> Any:
    """``builtin_interfaces/msg/Time`` of integer nanoseconds."""
    ns = max(int(ns), 0)
    return _t("builtin_interfaces/msg/Time")(sec=ns // _NS, nanosec=ns % _NS)


def time_ns(stamp: Any) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def header(stamp_ns: int, frame_id: str) -> Any:
    return _t("std_msgs/msg/Header")(stamp=ros_time(stamp_ns), frame_id=frame_id)


def _quat(yaw: float) -> Any:
    return _t("geometry_msgs/msg/Quaternion")(
        x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0)
    )


def yaw_of(q: Any) -> float:
    """Rotation about +z of a quaternion, in (-pi, pi]."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _pose(x: float, y: float, yaw: float) -> Any:
    return _t("geometry_msgs/msg/Pose")(
        position=_t("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0),
        orientation=_quat(yaw),
    )


def _fg_pose(p: fg.Pose) -> Any:
    o = p.orientation
    return _t("geometry_msgs/msg/Pose")(
        position=_t("geometry_msgs/msg/Point")(x=p.position.x, y=p.position.y, z=p.position.z),
        orientation=_t("geometry_msgs/msg/Quaternion")(x=o.x, y=o.y, z=o.z, w=o.w),
    )


def _vec(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return _t("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _twist(vx: float, vy: float, wz: float) -> Any:
    return _t(TWIST)(linear=_vec(vx, vy), angular=_vec(0.0, 0.0, wz))


# --- antfield -> ROS 2 ----------------------------------------------------------------------


@dataclass(frozen=True)
class Frames:
    """The frame names of REP 105, and the scan's own frame."""

    map: str = "map"
    odom: str = "odom"
    base: str = "base_link"
    laser: str = "base_link"


FRAMES = Frames()


def scan_to_ros(
    msg: fg.LaserScan, *, frame_id: str = "base_link", range_min_m: float = 0.0,
    range_max_m: float = math.inf,
) -> Any:
    """``sensor_msgs/msg/LaserScan`` in the sensor's frame: the Foxglove scan's angles are
    already about the sensor's heading; no return stays ``+inf`` (REP 117), as does any
    range at or beyond ``range_max_m``."""
    ranges = np.asarray(msg.ranges, dtype=np.float32)
    ranges = np.where(np.isfinite(ranges) & (ranges < range_max_m), ranges, np.float32(np.inf))
    n = int(ranges.size)
    inc = (msg.end_angle - msg.start_angle) / (n - 1) if n > 1 else 0.0
    return _t(LASER_SCAN)(
        header=header(msg.stamp_ns, frame_id),
        angle_min=float(msg.start_angle),
        angle_max=float(msg.end_angle),
        angle_increment=float(inc),
        time_increment=0.0,
        scan_time=0.0,
        range_min=float(range_min_m),
        range_max=float(range_max_m),
        ranges=ranges.astype(np.float32),
        intensities=np.asarray(msg.intensities, dtype=np.float32),
    )


def grid_to_ros(msg: fg.Grid) -> Any:
    """``nav_msgs/msg/OccupancyGrid``: both start at the bottom-left cell, row-major along
    +x; the first (uint8) field's 0..100 are kept, anything above 100 is unknown (-1)."""
    if not msg.fields or msg.fields[0].type != fg.NumericType.UINT8:
        raise ConfigError(f"grid: the first field must be UINT8 (occupancy), got {msg.fields}")
    cols, stride, cell = msg.column_count, msg.row_stride, msg.cell_stride
    rows = len(msg.data) // stride if stride else 0
    if cols <= 0 or rows <= 0 or cell < 1 or stride < cols * cell:
        raise ConfigError("grid: inconsistent column_count/row_stride/cell_stride or no data")
    raw = np.frombuffer(msg.data, dtype=np.uint8, count=rows * stride).reshape(rows, stride)
    off = msg.fields[0].offset
    values = raw[:, off : off + cols * cell : cell].astype(np.int16)
    data = np.where(values > 100, -1, values).astype(np.int8).reshape(-1)
    info = _t("nav_msgs/msg/MapMetaData")(
        map_load_time=ros_time(msg.stamp_ns),
        resolution=float(msg.cell_size.x),
        width=cols,
        height=rows,
        origin=_fg_pose(msg.pose),
    )
    return _t(OCCUPANCY_GRID)(header=header(msg.stamp_ns, msg.frame_id), info=info, data=data)


def odom_to_ros(msg: af.Odometry, frames: Frames = FRAMES) -> Any:
    """``nav_msgs/msg/Odometry``: pose in ``odom`` (= ``map``), body twist in ``base_link``;
    covariances zero (unknown)."""
    zeros = np.zeros(36, dtype=np.float64)
    p, tw = msg.pose, msg.twist
    return _t(ODOMETRY)(
        header=header(msg.stamp_ns, frames.odom),
        child_frame_id=frames.base,
        pose=_t("geometry_msgs/msg/PoseWithCovariance")(
            pose=_pose(p.x, p.y, p.yaw), covariance=zeros
        ),
        twist=_t("geometry_msgs/msg/TwistWithCovariance")(
            twist=_twist(tw.vx, tw.vy, tw.wz), covariance=zeros.copy()
        ),
    )


def _transform(stamp_ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    return _t("geometry_msgs/msg/TransformStamped")(
        header=header(stamp_ns, parent),
        child_frame_id=child,
        transform=_t("geometry_msgs/msg/Transform")(translation=_vec(x, y), rotation=_quat(yaw)),
    )


def tf_of_odom(msg: af.Odometry, frames: Frames = FRAMES) -> Any:
    """``tf2_msgs/msg/TFMessage`` of REP 105's chain at the odometry's time:
    ``map`` -> ``odom`` (identity) and ``odom`` -> ``base_link`` (the pose)."""
    p = msg.pose
    return _t(TF_MESSAGE)(transforms=[
        _transform(msg.stamp_ns, frames.map, frames.odom, 0.0, 0.0, 0.0),
        _transform(msg.stamp_ns, frames.odom, frames.base, p.x, p.y, p.yaw),
    ])


def path_to_ros(msg: af.GlobalPath) -> Any:
    """``nav_msgs/msg/Path``: each pose faces the next point (the last faces as the one
    before it), as Nav2's planners orient their plans."""
    pts = msg.points
    poses = []
    yaw = 0.0
    for i, (x, y) in enumerate(pts):
        if i + 1 < len(pts):
            nx, ny = pts[i + 1]
            if (nx, ny) != (x, y):
                yaw = math.atan2(ny - y, nx - x)
        hdr = header(msg.stamp_ns, msg.frame_id)
        poses.append(_t(POSE_STAMPED)(header=hdr, pose=_pose(x, y, yaw)))
    return _t(PATH)(header=header(msg.stamp_ns, msg.frame_id), poses=poses)


def cmd_to_ros(msg: af.VelocityCommand, *, stamped: bool = True) -> Any:
    """``geometry_msgs/msg/TwistStamped`` (in ``base_link``) or bare ``Twist``."""
    twist = _twist(msg.vx, msg.vy, msg.wz)
    if not stamped:
        return twist
    return _t(TWIST_STAMPED)(header=header(msg.stamp_ns, msg.frame_id), twist=twist)


def clock_to_ros(msg: af.Clock) -> Any:
    """``rosgraph_msgs/msg/Clock`` of the simulation time."""
    return _t(CLOCK)(clock=ros_time(msg.sim_time_ns))


def goal_to_ros(msg: af.Goal) -> Any:
    """``geometry_msgs/msg/PoseStamped`` of a goal (heading 0 when any heading will do)."""
    return _t(POSE_STAMPED)(
        header=header(msg.stamp_ns, msg.frame_id), pose=_pose(msg.x, msg.y, msg.yaw or 0.0)
    )


def pose_in_frame_to_ros(msg: fg.PoseInFrame) -> Any:
    return _t(POSE_STAMPED)(header=header(msg.stamp_ns, msg.frame_id), pose=_fg_pose(msg.pose))


def frame_transform_to_ros(msg: fg.FrameTransform) -> Any:
    """One ``foxglove.FrameTransform`` as a ``TFMessage`` of one transform."""
    r = msg.rotation
    tr = _t("geometry_msgs/msg/TransformStamped")(
        header=header(msg.stamp_ns, msg.parent_frame_id),
        child_frame_id=msg.child_frame_id,
        transform=_t("geometry_msgs/msg/Transform")(
            translation=_vec(msg.translation.x, msg.translation.y, msg.translation.z),
            rotation=_t("geometry_msgs/msg/Quaternion")(x=r.x, y=r.y, z=r.z, w=r.w),
        ),
    )
    return _t(TF_MESSAGE)(transforms=[tr])


def json_string(msg: Message) -> Any:
    """``std_msgs/msg/String`` carrying the message's JSON (the bus's own encoding)."""
    return _t(STRING)(data=msg.model_dump_json())


# --- ROS 2 -> antfield ----------------------------------------------------------------------


class FrameMismatch(ConfigError):
    """An inbound message is in a frame the bridge cannot place."""


def goal_of_ros(
    msg: Any, *, goal_id: int, tolerance_m: float, frames: Frames = FRAMES, stamp_ns: int = 0,
) -> af.Goal:
    """The mission goal of a ``geometry_msgs/msg/PoseStamped`` (rviz2's "2D Goal Pose"
    sends one in its fixed frame, ``map`` by default; ``odom`` is the same frame here).
    FrameMismatch for any other frame, ConfigError for a position or orientation that is
    not finite. ``stamp_ns`` replaces a header stamp that is zero or negative."""
    frame = msg.header.frame_id or frames.map
    if frame not in (frames.map, frames.odom):
        raise FrameMismatch(
            f"goal_pose in frame {frame!r}: send it in {frames.map!r} (rviz2's Fixed Frame)"
        )
    p = msg.pose.position
    if not (math.isfinite(p.x) and math.isfinite(p.y)):
        raise ConfigError(f"goal_pose at ({p.x}, {p.y}): the position must be finite")
    yaw = yaw_of(msg.pose.orientation)
    if not math.isfinite(yaw):
        raise ConfigError("goal_pose: the orientation must be a finite quaternion")
    stamp = time_ns(msg.header.stamp)
    return af.Goal(
        stamp_ns=stamp if stamp > 0 else max(stamp_ns, 0), frame_id=frames.map, x=float(p.x),
        y=float(p.y), yaw=yaw, tolerance_m=tolerance_m, goal_id=goal_id,
    )


def command_of_ros(msg: Any, *, stamp_ns: int, frames: Frames = FRAMES) -> af.VelocityCommand:
    """The body-frame command of a ``Twist`` or ``TwistStamped`` (teleop_twist_keyboard
    sends either, ``stamped:=true`` for the latter); ``stamp_ns`` is the bridge's time."""
    twist = msg.twist if hasattr(msg, "twist") else msg
    vx, vy, wz = float(twist.linear.x), float(twist.linear.y), float(twist.angular.z)
    if not all(math.isfinite(v) for v in (vx, vy, wz)):
        raise ConfigError(f"cmd_vel ({vx}, {vy}, {wz}): velocities must be finite")
    return af.VelocityCommand(stamp_ns=stamp_ns, frame_id=frames.base, vx=vx, vy=vy, wz=wz)


# --- the topic table ------------------------------------------------------------------------


@dataclass(frozen=True)
class RosTopic:
    """One ROS 2 topic the bridge or the exporter speaks: its name, type and QoS, and the
    antfield topic it mirrors."""

    name: str
    msgtype: str
    qos: QoS
    antfield: str

    @property
    def type_hash(self) -> str:
        return type_hash(self.msgtype)


ROS_NAMES: dict[str, str] = {"path": "plan", "goal": "goal_pose"}
"""antfield topic -> ROS 2 name where they differ (Nav2's ``/plan``, rviz2's ``/goal_pose``);
every other topic keeps its name under ``/``."""

OUTBOUND: tuple[RosTopic, ...] = (
    RosTopic("/map", OCCUPANCY_GRID, MAP_QOS, "map"),
    RosTopic("/scan", LASER_SCAN, SENSOR_DATA, "scan"),
    RosTopic("/odom", ODOMETRY, RELIABLE_10, "odom"),
    RosTopic("/plan", PATH, RELIABLE_10, "path"),
    RosTopic("/cmd_vel", TWIST_STAMPED, RELIABLE_10, "cmd_vel"),
    RosTopic("/tf", TF_MESSAGE, QoS(depth=100), "odom"),
    RosTopic("/clock", CLOCK, QoS(depth=1), "clock"),
)
"""What the bridge publishes (``/tf`` from odometry; ``/clock`` only on sim time).
QoS as ROS 2's own publishers of these topics: map_server's for ``/map``, sensor data for
``/scan``, ``tf2_ros``' depth 100 for ``/tf``."""

GOAL_POSE = RosTopic("/goal_pose", POSE_STAMPED, RELIABLE_10, "goal")
TELEOP_TWIST = RosTopic("/cmd_vel", TWIST, RELIABLE_10, "cmd_vel")
TELEOP_TWIST_STAMPED = RosTopic("/cmd_vel", TWIST_STAMPED, RELIABLE_10, "cmd_vel")


class Ros2Message(NamedTuple):
    """One message as rosbag2 stores it: type name, ``ros2msg`` definition, CDR bytes
    (a tuple: ``msgtype, msgdef, cdr = bus_to_ros2(topic, payload)``)."""

    msgtype: str
    msgdef: str
    cdr: bytes


def ros2_name(topic: str) -> str:
    """The ROS 2 topic name of an antfield topic (``path`` -> ``/plan``, ``scan`` -> ``/scan``)."""
    return "/" + ROS_NAMES.get(topic, topic)


def ros2_of_message(topic: str, msg: Message, frames: Frames = FRAMES) -> Any:
    """The ROS 2 message of one antfield message of ``topic``; a String of its JSON for
    a topic with no standard type."""
    if isinstance(msg, fg.LaserScan):
        return scan_to_ros(msg, frame_id=frames.laser)
    if isinstance(msg, fg.Grid):
        return grid_to_ros(msg)
    if isinstance(msg, af.Odometry):
        return odom_to_ros(msg, frames)
    if isinstance(msg, af.GlobalPath):
        return path_to_ros(msg)
    if isinstance(msg, af.VelocityCommand):
        return cmd_to_ros(msg)
    if isinstance(msg, af.Clock):
        return clock_to_ros(msg)
    if isinstance(msg, af.Goal):
        return goal_to_ros(msg)
    if isinstance(msg, fg.PoseInFrame):
        return pose_in_frame_to_ros(msg)
    if isinstance(msg, fg.FrameTransform):
        return frame_transform_to_ros(msg)
    del topic
    return json_string(msg)


ROS2_TYPES: dict[type[Message], str] = {
    fg.LaserScan: LASER_SCAN, fg.Grid: OCCUPANCY_GRID, af.Odometry: ODOMETRY,
    af.GlobalPath: PATH, af.VelocityCommand: TWIST_STAMPED, af.Clock: CLOCK,
    af.Goal: POSE_STAMPED, fg.PoseInFrame: POSE_STAMPED, fg.FrameTransform: TF_MESSAGE,
}
"""Bus message type -> the ROS 2 type :func:`ros2_of_message` makes of it; every other
type becomes ``std_msgs/msg/String``."""


def ros2_type(topic: str) -> str:
    """The ROS 2 type every message of a registered topic becomes (what a channel of it
    declares before its first message)."""
    return ROS2_TYPES.get(get_topic(topic).model, STRING)


def bus_to_ros2(
    topic: str, payload: bytes | memoryview, encoding: str | None = None
) -> Ros2Message:
    """(antfield topic, bus payload) -> the ROS 2 message rosbag2 would store: what a
    recorder's ``ros2`` profile or ``antfield export --profile ros2`` writes. ``topic`` is
    a registered topic name; MessageError (a TransportError) for a payload that is not
    a valid message of it; ConfigError for an unregistered topic or an encoding of
    another schema."""
    t = get_topic(topic)
    if encoding is not None:
        schema = schema_name_of_encoding(encoding)
        if schema is not None and schema != t.schema_name:
            raise ConfigError(f"{topic}: encoding {encoding!r} is not the topic's {t.schema_name}")
    msg = decode(t, bytes(payload))
    ros = ros2_of_message(t.name, msg)
    return Ros2Message(ros.__msgtype__, msgdef(ros.__msgtype__), serialize(ros))


# --- rosbag2 channel metadata ---------------------------------------------------------------

_INFINITE = {"sec": 9223372036, "nsec": 854775807}
"""``RMW_DURATION_INFINITE``, as rosbag2 writes an unset deadline, lifespan and lease."""
QOS_METADATA = "offered_qos_profiles"
"""The channel metadata key rosbag2 reads a topic's QoS from."""


def offered_qos_yaml(qos: QoS) -> str:
    """rosbag2's ``offered_qos_profiles`` (version 9: names, not numbers) for one publisher."""
    return yaml.safe_dump([{
        "history": History(qos.history).name.lower(),
        "depth": qos.depth,
        "reliability": Reliability(qos.reliability).name.lower(),
        "durability": Durability(qos.durability).name.lower(),
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }], sort_keys=False).strip()


QOS_OF: dict[str, QoS] = {t.name: t.qos for t in (*OUTBOUND, GOAL_POSE)}
"""ROS 2 topic -> the QoS its publisher offers (the bridge's); reliable depth 10 otherwise."""


def offered_qos(ros_topic: str) -> str:
    """The ``offered_qos_profiles`` YAML of a ROS 2 topic, as export and the ``ros2``
    recording profile write it into the channel's metadata."""
    return offered_qos_yaml(QOS_OF.get(ros_topic, QoS()))


# --- ROS 2 -> the bus (reading a rosbag2 recording back) -------------------------------------

EXACT: frozenset[str] = frozenset({"tf", "sim/truth"})
"""Standard-typed antfield topics whose ROS 2 message holds every field of the bus's: they
come back byte for byte (as do the topics carried as ``std_msgs/msg/String``). ``map``
does too for antfield's own grids (one uint8 ``occupancy`` field, 0..100)."""

LOST_ON_THE_WAY: dict[str, str] = {
    "map": "a grid's fields other than the first, its name and cell layout; values above "
           "100 come back as 255",
    "scan": "the sensor pose and frame (the ROS scan is in the sensor's frame, base_link), "
            "float64 ranges (float32 in ROS), ranges at or past range_max (+inf)",
    "odom": "the last bits of yaw (through a quaternion); the frame comes back as map",
    "cmd_vel": "odom_stamp_ns and scan_stamp_ns",
    "path": "planner, length_m (recomputed), seed, plan_id, goal_id, elapsed_s",
    "goal": "tolerance_m, goal_id, and a goal without a heading (comes back as 0)",
    "clock": "stamp_ns (comes back as the sim time), rate, paused",
}
"""antfield topic -> what its standard ROS 2 type does not carry, so a recording in ROS 2
types gives it back without (documented in docs/recording.md)."""


def _fg_time(stamp: Any) -> fg.Time:
    return fg.Time(sec=int(stamp.sec), nsec=int(stamp.nanosec))


def _fg_pose_of(p: Any) -> fg.Pose:
    o = p.orientation
    return fg.Pose(
        position=fg.Vector3(x=float(p.position.x), y=float(p.position.y), z=float(p.position.z)),
        orientation=fg.Quaternion(x=float(o.x), y=float(o.y), z=float(o.z), w=float(o.w)),
    )


def _scan_of_ros(msg: Any) -> fg.LaserScan:
    return fg.LaserScan(
        timestamp=_fg_time(msg.header.stamp), frame_id=msg.header.frame_id, pose=fg.Pose(),
        start_angle=float(msg.angle_min), end_angle=float(msg.angle_max),
        ranges=tuple(float(r) for r in msg.ranges),
        intensities=tuple(float(v) for v in msg.intensities),
    )


def _grid_of_ros(msg: Any) -> fg.Grid:
    info = msg.info
    cells = np.asarray(msg.data, dtype=np.int8).view(np.uint8)
    return fg.Grid(
        timestamp=_fg_time(msg.header.stamp), frame_id=msg.header.frame_id,
        pose=_fg_pose_of(info.origin), column_count=int(info.width),
        cell_size=fg.Vector2(x=float(info.resolution), y=float(info.resolution)),
        row_stride=int(info.width), cell_stride=1,
        fields=(fg.PackedElementField(name="occupancy", offset=0, type=fg.NumericType.UINT8),),
        data=cells.tobytes(),
    )


def _odom_of_ros(msg: Any, frames: Frames = FRAMES) -> af.Odometry:
    p, tw = msg.pose.pose, msg.twist.twist
    return af.Odometry(
        stamp_ns=time_ns(msg.header.stamp), frame_id=frames.map,
        child_frame_id=msg.child_frame_id,
        pose=af.Pose2DMsg(x=float(p.position.x), y=float(p.position.y),
                          yaw=yaw_of(p.orientation)),
        twist=af.Twist2D(vx=float(tw.linear.x), vy=float(tw.linear.y), wz=float(tw.angular.z)),
    )


def _path_of_ros(msg: Any) -> af.GlobalPath:
    pts = tuple((float(s.pose.position.x), float(s.pose.position.y)) for s in msg.poses)
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(pts))
    return af.GlobalPath(stamp_ns=time_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                         points=pts, planner="", length_m=length)


def _cmd_of_ros(msg: Any) -> af.VelocityCommand:
    tw = msg.twist
    return af.VelocityCommand(stamp_ns=time_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                              vx=float(tw.linear.x), vy=float(tw.linear.y),
                              wz=float(tw.angular.z))


def _clock_of_ros(msg: Any) -> af.Clock:
    t = time_ns(msg.clock)
    return af.Clock(stamp_ns=t, sim_time_ns=t)


def _goal_of_ros(msg: Any) -> af.Goal:
    p = msg.pose.position
    return af.Goal(stamp_ns=time_ns(msg.header.stamp), frame_id=msg.header.frame_id,
                   x=float(p.x), y=float(p.y), yaw=yaw_of(msg.pose.orientation))


def _pose_in_frame_of_ros(msg: Any) -> fg.PoseInFrame:
    return fg.PoseInFrame(timestamp=_fg_time(msg.header.stamp), frame_id=msg.header.frame_id,
                          pose=_fg_pose_of(msg.pose))


def _frame_transform_of_ros(msg: Any) -> fg.FrameTransform:
    if len(msg.transforms) != 1:
        raise ValueError(f"a TFMessage of {len(msg.transforms)} transforms, not the one an "
                         "antfield tf message becomes")
    tr = msg.transforms[0]
    t, r = tr.transform.translation, tr.transform.rotation
    return fg.FrameTransform(
        timestamp=_fg_time(tr.header.stamp), parent_frame_id=tr.header.frame_id,
        child_frame_id=tr.child_frame_id,
        translation=fg.Vector3(x=float(t.x), y=float(t.y), z=float(t.z)),
        rotation=fg.Quaternion(x=float(r.x), y=float(r.y), z=float(r.z), w=float(r.w)),
    )


_OF_ROS: dict[str, Any] = {
    LASER_SCAN: _scan_of_ros,
    OCCUPANCY_GRID: _grid_of_ros,
    ODOMETRY: _odom_of_ros,
    PATH: _path_of_ros,
    TWIST_STAMPED: _cmd_of_ros,
    CLOCK: _clock_of_ros,
    TF_MESSAGE: _frame_transform_of_ros,
}


def ros2_to_bus(topic: str, msgtype: str, cdr: bytes | memoryview) -> bytes:
    """The bus payload of one ROS 2 message that :func:`bus_to_ros2` made of ``topic``'s
    message: the reverse conversion, reading a ``ros2`` recording back. ``std_msgs/msg/String``
    gives its JSON back as it was; the standard types give back what they hold
    (:data:`LOST_ON_THE_WAY` says what they do not). ConfigError for a type ``topic``'s
    messages never become, or bytes that are not a valid message of it."""
    t = get_topic(topic)
    msg = deserialize(cdr, msgtype)
    try:
        if msgtype == STRING:
            text: str = decode(t, str(msg.data).encode()).model_dump_json()
            return text.encode()
        if msgtype == POSE_STAMPED:
            out: Message = (_goal_of_ros(msg) if t.model is af.Goal
                            else _pose_in_frame_of_ros(msg))
        else:
            convert = _OF_ROS.get(msgtype)
            if convert is None:
                raise ConfigError(f"{topic}: no conversion from ROS 2 type {msgtype}")
            out = convert(msg)
    except ConfigError:
        raise
    except Exception as err:  # pydantic's ValidationError, ValueError, the bus's MessageError
        raise ConfigError(f"{topic}: {msgtype} is not a valid message of the topic: "
                          f"{str(err).splitlines()[0][:200]}") from None
    if not isinstance(out, t.model):
        raise ConfigError(f"{topic}: {msgtype} gives {type(out).__name__}, not the topic's "
                          f"{t.model.__name__}")
    dumped: str = out.model_dump_json()
    return dumped.encode()
