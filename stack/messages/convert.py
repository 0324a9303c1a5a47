"""Messages to and from the pure navigation types (:mod:`stack.nav`), in one place.

Nodes call these at their edges; the planners and controllers never see a message.
Conventions: world x east, y north (m), yaw CCW from +x (rad), integer nanoseconds.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence

import numpy as np
import numpy.typing as npt

from stack.errors import ConfigError
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.nav.grid import GridMap
from stack.nav.interfaces import PlanResult, Pose2D, ScanData, Velocity

OCCUPIED = 100
"""Cell value of a blocked cell in the map grid (free is 0), as in ROS occupancy grids."""
OCCUPIED_THRESHOLD = 50
"""A received cell value at or above this is blocked."""

# --- odometry and commands --------------------------------------------------------------------


def odometry_from(
    pose: Pose2D,
    velocity: Velocity,
    stamp_ns: int,
    *,
    frame_id: str = "map",
    child_frame_id: str = "base_link",
) -> af.Odometry:
    return af.Odometry(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        child_frame_id=child_frame_id,
        pose=af.Pose2DMsg(x=pose.x, y=pose.y, yaw=pose.yaw),
        twist=af.Twist2D(vx=velocity.vx, vy=velocity.vy, wz=velocity.wz),
    )


def pose_of(msg: af.Odometry | fg.PoseInFrame | af.Goal) -> Pose2D:
    """The planar pose of an odometry, a Foxglove pose or a goal (yaw 0 when unset)."""
    if isinstance(msg, af.Odometry):
        return Pose2D(msg.pose.x, msg.pose.y, msg.pose.yaw)
    if isinstance(msg, af.Goal):
        return Pose2D(msg.x, msg.y, 0.0 if msg.yaw is None else msg.yaw)
    p = msg.pose
    return Pose2D(p.position.x, p.position.y, p.orientation.yaw())


def velocity_of(msg: af.Odometry | af.VelocityCommand) -> Velocity:
    """The body-frame velocity of an odometry's twist or of a command."""
    if isinstance(msg, af.Odometry):
        return Velocity(msg.twist.vx, msg.twist.vy, msg.twist.wz)
    return Velocity(msg.vx, msg.vy, msg.wz)


def command_from(
    velocity: Velocity,
    stamp_ns: int,
    *,
    frame_id: str = "base_link",
    odom_stamp_ns: int | None = None,
    scan_stamp_ns: int | None = None,
) -> af.VelocityCommand:
    """The command message; the input stamps say which odometry and scan it came from."""
    return af.VelocityCommand(
        stamp_ns=stamp_ns, frame_id=frame_id, vx=velocity.vx, vy=velocity.vy, wz=velocity.wz,
        odom_stamp_ns=odom_stamp_ns, scan_stamp_ns=scan_stamp_ns,
    )


def goal_from(
    pose: Pose2D | tuple[float, float],
    stamp_ns: int,
    *,
    tolerance_m: float = 0.5,
    goal_id: int = 0,
    frame_id: str = "map",
) -> af.Goal:
    """A goal at a pose (heading kept) or at a point (any heading)."""
    if isinstance(pose, Pose2D):
        x, y, yaw = pose.x, pose.y, pose.yaw
        return af.Goal(
            stamp_ns=stamp_ns,
            frame_id=frame_id,
            x=x,
            y=y,
            yaw=yaw,
            tolerance_m=tolerance_m,
            goal_id=goal_id,
        )
    return af.Goal(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        x=float(pose[0]),
        y=float(pose[1]),
        tolerance_m=tolerance_m,
        goal_id=goal_id,
    )


# --- poses and transforms -------------------------------------------------------------------


def pose_in_frame(pose: Pose2D, stamp_ns: int, *, frame_id: str = "map") -> fg.PoseInFrame:
    return fg.PoseInFrame(
        timestamp=fg.Time.from_ns(stamp_ns),
        frame_id=frame_id,
        pose=fg.Pose.planar(pose.x, pose.y, pose.yaw),
    )


def frame_transform(
    pose: Pose2D, stamp_ns: int, *, parent: str = "map", child: str = "base_link"
) -> fg.FrameTransform:
    """The transform placing ``child`` at ``pose`` in ``parent``."""
    return fg.FrameTransform(
        timestamp=fg.Time.from_ns(stamp_ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fg.Vector3(x=pose.x, y=pose.y, z=0.0),
        rotation=fg.Quaternion.from_yaw(pose.yaw),
    )


# --- scans ----------------------------------------------------------------------------------


def scan_from(
    scan: ScanData,
    stamp_ns: int,
    *,
    sensor_pose: Pose2D | None = None,
    frame_id: str = "map",
) -> fg.LaserScan:
    """A Foxglove scan. With ``sensor_pose`` (the sensor in ``frame_id``), Foxglove draws it
    in place without a transform; beams at or beyond ``range_max`` become no-return (inf)."""
    r = np.asarray(scan.ranges, dtype=np.float64)
    r = np.where(np.isfinite(r) & (r < scan.range_max), r, math.inf)
    n = int(r.size)
    pose = fg.Pose() if sensor_pose is None else fg.Pose.planar(*_xyyaw(sensor_pose))
    end = scan.angle_min + scan.angle_increment * max(n - 1, 0)
    return fg.LaserScan(
        timestamp=fg.Time.from_ns(stamp_ns),
        frame_id=frame_id,
        pose=pose,
        start_angle=float(scan.angle_min),
        end_angle=float(end),
        ranges=tuple(r.tolist()),
    )


def scan_data_of(
    msg: fg.LaserScan, *, range_max: float = math.inf, range_min: float = 0.0
) -> ScanData:
    """The scan as the controllers take it. Foxglove scans carry no range limits: pass the
    sensor's; no-return beams are infinity either way. A scan in the ``map`` frame names
    the sensor pose it was taken from (``origin``); one in the robot's frame does not,
    and is projected from the odometry pose."""
    n = len(msg.ranges)
    inc = (msg.end_angle - msg.start_angle) / (n - 1) if n > 1 else 0.0
    ranges = np.asarray(msg.ranges, dtype=np.float32)
    ranges.setflags(write=False)
    return ScanData(
        ranges=ranges,
        angle_min=msg.start_angle,
        angle_increment=inc,
        range_max=range_max,
        range_min=range_min,
        stamp_s=msg.stamp_ns / 1e9,
        origin=scan_pose(msg) if msg.frame_id == "map" else None,
    )


def scan_pose(msg: fg.LaserScan) -> Pose2D:
    """The sensor pose in the scan's frame."""
    p = msg.pose
    return Pose2D(p.position.x, p.position.y, p.orientation.yaw())


# --- maps -----------------------------------------------------------------------------------


def grid_from(grid: GridMap, stamp_ns: int, *, frame_id: str = "map") -> fg.Grid:
    """A Foxglove grid of one uint8 field ``occupancy`` (0 free, 100 blocked).

    GridMap row 0 is the top; Foxglove's data starts at the bottom-left corner, so rows
    are flipped. The grid's pose is the map origin (its bottom-left corner)."""
    cells = np.where(grid.occupancy[::-1, :], OCCUPIED, 0).astype(np.uint8)
    return fg.Grid(
        timestamp=fg.Time.from_ns(stamp_ns),
        frame_id=frame_id,
        pose=fg.Pose.planar(grid.origin[0], grid.origin[1]),
        column_count=grid.cols,
        cell_size=fg.Vector2(x=grid.cell_m, y=grid.cell_m),
        row_stride=grid.cols,
        cell_stride=1,
        fields=(fg.PackedElementField(name="occupancy", offset=0, type=fg.NumericType.UINT8),),
        data=cells.tobytes(),
    )


def grid_map_of(msg: fg.Grid, *, name: str = "map") -> GridMap:
    """The GridMap of a grid message; ConfigError for grids antfield cannot use
    (non-square cells, rotation, no uint8 first field, short data)."""
    if not msg.fields or msg.fields[0].type != fg.NumericType.UINT8:
        raise ConfigError(f"grid {name!r}: first field must be UINT8, got {msg.fields}")
    if not math.isclose(msg.cell_size.x, msg.cell_size.y, rel_tol=1e-9):
        raise ConfigError(f"grid {name!r}: cells must be square, got {msg.cell_size}")
    if abs(msg.pose.orientation.yaw()) > 1e-9:
        raise ConfigError(f"grid {name!r}: rotated grids are not supported")
    cols = msg.column_count
    if cols <= 0 or msg.row_stride < cols * msg.cell_stride or msg.cell_stride < 1:
        raise ConfigError(f"grid {name!r}: inconsistent column_count/row_stride/cell_stride")
    rows = len(msg.data) // msg.row_stride
    if rows == 0:
        raise ConfigError(f"grid {name!r}: no cell data")
    buf = np.frombuffer(msg.data, dtype=np.uint8, count=rows * msg.row_stride)
    raw = buf.reshape(rows, msg.row_stride)
    off = msg.fields[0].offset
    values = raw[:, off : off + cols * msg.cell_stride : msg.cell_stride]
    blocked = values[::-1, :] >= OCCUPIED_THRESHOLD
    origin = (msg.pose.position.x, msg.pose.position.y)
    return GridMap(blocked, cell_m=msg.cell_size.x, origin=origin, name=name)


# --- paths ----------------------------------------------------------------------------------


def path_from(
    points_m: npt.ArrayLike,
    stamp_ns: int,
    *,
    planner: str,
    length_m: float | None = None,
    seed: int | None = None,
    plan_id: int = 0,
    goal_id: int = 0,
    elapsed_s: float = 0.0,
    frame_id: str = "map",
) -> af.GlobalPath:
    """A path message from (N, 2) world points; the length is computed when not given."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
    if length_m is None:
        length_m = float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0
    return af.GlobalPath(
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        points=tuple((float(x), float(y)) for x, y in pts),
        planner=planner,
        length_m=length_m,
        seed=seed,
        plan_id=plan_id,
        goal_id=goal_id,
        elapsed_s=elapsed_s,
    )


def path_from_plan(
    result: PlanResult, stamp_ns: int, *, plan_id: int = 0, goal_id: int = 0
) -> af.GlobalPath:
    return path_from(
        result.path_m,
        stamp_ns,
        planner=result.planner,
        length_m=result.length_m,
        seed=result.seed,
        plan_id=plan_id,
        goal_id=goal_id,
        elapsed_s=result.elapsed_s,
    )


def path_points(msg: af.GlobalPath) -> npt.NDArray[np.float64]:
    """The path as an (N, 2) float array, what ``LocalPlanner.set_path`` takes."""
    return np.asarray(msg.points, dtype=np.float64).reshape(-1, 2)


# --- logs and scene -------------------------------------------------------------------------

_LEVELS = (
    (logging.CRITICAL, fg.LogLevel.FATAL),
    (logging.ERROR, fg.LogLevel.ERROR),
    (logging.WARNING, fg.LogLevel.WARNING),
    (logging.INFO, fg.LogLevel.INFO),
    (logging.DEBUG, fg.LogLevel.DEBUG),
)


def log_from_record(record: logging.LogRecord, *, name: str | None = None) -> fg.Log:
    """A ``foxglove.Log`` from a ``logging`` record (time, level, message, file, line)."""
    level = next((lv for py, lv in _LEVELS if record.levelno >= py), fg.LogLevel.UNKNOWN)
    return fg.Log(
        timestamp=fg.Time.from_ns(int(record.created * 1e9)),
        level=level,
        message=record.getMessage(),
        name=name or record.name,
        file=record.pathname,
        line=max(int(record.lineno or 0), 0),
    )


PATH_COLOR = fg.Color(r=0.1, g=0.6, b=1.0, a=1.0)
ROBOT_COLOR = fg.Color(r=0.2, g=0.8, b=0.2, a=1.0)
OBSTACLE_COLOR = fg.Color(r=0.9, g=0.2, b=0.2, a=0.9)


def scene_from(
    stamp_ns: int,
    *,
    path: af.GlobalPath | None = None,
    robot: Pose2D | None = None,
    robot_radius_m: float = 0.3,
    obstacles: Iterable[tuple[str, float, float, float]] = (),
    frame_id: str = "map",
) -> fg.SceneUpdate:
    """The Foxglove scene: path line, robot disc with heading, moving obstacles
    ``(id, x, y, radius_m)``. Entities keep fixed ids so each update replaces the last."""
    entities: list[fg.SceneEntity] = []
    if path is not None:
        entities.append(
            fg.line_entity(
                "path", path.points, stamp_ns=stamp_ns, color=PATH_COLOR, frame_id=frame_id
            )
        )
    if robot is not None:
        entities.append(
            fg.disc_entity(
                "robot",
                robot.x,
                robot.y,
                robot_radius_m,
                stamp_ns=stamp_ns,
                color=ROBOT_COLOR,
                frame_id=frame_id,
                yaw=robot.yaw,
            )
        )
    for oid, x, y, radius in obstacles:
        entities.append(
            fg.disc_entity(
                f"obstacle/{oid}",
                x,
                y,
                radius,
                stamp_ns=stamp_ns,
                color=OBSTACLE_COLOR,
                frame_id=frame_id,
            )
        )
    return fg.SceneUpdate(entities=tuple(entities))


def _xyyaw(p: Pose2D) -> Sequence[float]:
    return (p.x, p.y, p.yaw)
