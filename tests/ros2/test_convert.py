"""Each conversion, decoded back with rosbags' CDR deserialiser, against its source."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stack.errors import ConfigError
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.convert import grid_from, path_from, scan_from
from stack.messages.topics import encode, get_topic
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData
from stack.ros2 import convert as rc

T = 12_345_678_901


def roundtrip(msg: object) -> object:
    ros = rc.ros2_of_message("", msg)  # type: ignore[arg-type]
    return rc.deserialize(rc.serialize(ros), ros.__msgtype__)


def test_scan_keeps_no_return_as_inf_and_its_angles() -> None:
    ranges = np.array([1.0, np.inf, 2.5, 9.0], dtype=np.float32)
    scan = scan_from(ScanData(ranges, -1.0, 0.5, 8.0), T, sensor_pose=Pose2D(3, 4, 1.0))
    out = rc.deserialize(rc.serialize(rc.scan_to_ros(scan, range_max_m=8.0)), rc.LASER_SCAN)
    assert out.header.frame_id == "base_link"
    assert (out.header.stamp.sec, out.header.stamp.nanosec) == (12, 345_678_901)
    assert (out.angle_min, out.angle_max, out.angle_increment) == pytest.approx((-1.0, 0.5, 0.5))
    assert out.range_max == 8.0
    assert out.ranges[0] == 1.0 and out.ranges[2] == 2.5
    assert math.isinf(out.ranges[1]) and out.ranges[1] > 0  # REP 117: +inf, no return
    assert math.isinf(out.ranges[3])  # beyond range_max: no return too


def test_map_rows_start_bottom_left_as_in_ros() -> None:
    occ = np.zeros((3, 4), dtype=bool)
    occ[0, 3] = True  # GridMap row 0 is the top: the top-right cell
    grid = GridMap(occ, cell_m=0.5, origin=(-1.0, 2.0))
    out = roundtrip(grid_from(grid, T))
    assert (out.info.width, out.info.height, out.info.resolution) == (4, 3, 0.5)
    assert (out.info.origin.position.x, out.info.origin.position.y) == (-1.0, 2.0)
    cells = np.asarray(out.data).reshape(3, 4)
    assert cells[2, 3] == 100 and cells.sum() == 100  # ROS row 2 is the top


def test_odometry_and_tf_follow_rep_105() -> None:
    odom = af.Odometry(stamp_ns=T, pose=af.Pose2DMsg(x=1, y=2, yaw=0.5),
                       twist=af.Twist2D(vx=0.3, wz=-0.2))
    out = roundtrip(odom)
    assert (out.header.frame_id, out.child_frame_id) == ("odom", "base_link")
    assert out.pose.pose.position.x == 1
    assert rc.yaw_of(out.pose.pose.orientation) == pytest.approx(0.5)
    assert (out.twist.twist.linear.x, out.twist.twist.angular.z) == (0.3, -0.2)
    tf = rc.deserialize(rc.serialize(rc.tf_of_odom(odom)), rc.TF_MESSAGE)
    chain = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
    assert chain == [("map", "odom"), ("odom", "base_link")]
    assert tf.transforms[0].transform.rotation.w == 1.0
    assert tf.transforms[1].transform.translation.y == 2


def test_path_poses_face_the_next_point() -> None:
    path = path_from([[0, 0], [1, 0], [1, 1]], T, planner="iaco")
    out = roundtrip(path)
    assert out.header.frame_id == "map" and len(out.poses) == 3
    yaws = [rc.yaw_of(p.pose.orientation) for p in out.poses]
    assert yaws == pytest.approx([0.0, math.pi / 2, math.pi / 2])


def test_commands_are_twist_stamped_or_twist() -> None:
    cmd = af.VelocityCommand(stamp_ns=T, vx=0.4, wz=0.1)
    out = roundtrip(cmd)
    assert out.__msgtype__ == rc.TWIST_STAMPED and out.header.frame_id == "base_link"
    assert (out.twist.linear.x, out.twist.angular.z) == (0.4, 0.1)
    bare = rc.cmd_to_ros(cmd, stamped=False)
    assert bare.__msgtype__ == rc.TWIST
    back = rc.command_of_ros(rc.deserialize(rc.serialize(bare), rc.TWIST), stamp_ns=5)
    assert (back.vx, back.wz, back.stamp_ns) == (0.4, 0.1, 5)


def test_clock_is_the_simulation_time() -> None:
    out = roundtrip(af.Clock(stamp_ns=T, sim_time_ns=3_500_000_000))
    assert (out.clock.sec, out.clock.nanosec) == (3, 500_000_000)


def test_goal_pose_in_map_becomes_the_goal_and_other_frames_are_refused() -> None:
    ros = rc.goal_to_ros(af.Goal(stamp_ns=T, x=5.0, y=-2.0, yaw=1.2))
    goal = rc.goal_of_ros(rc.deserialize(rc.serialize(ros), rc.POSE_STAMPED), goal_id=3,
                          tolerance_m=0.4)
    assert (goal.x, goal.y, goal.goal_id, goal.tolerance_m) == (5.0, -2.0, 3, 0.4)
    assert goal.yaw == pytest.approx(1.2) and goal.stamp_ns == T
    ros.header.stamp.sec = -5  # int32 in CDR: a sender may put anything there
    assert rc.goal_of_ros(ros, goal_id=1, tolerance_m=0.5, stamp_ns=77).stamp_ns == 77
    ros.pose.orientation.w = float("nan")
    with pytest.raises(ConfigError, match="finite quaternion"):
        rc.goal_of_ros(ros, goal_id=1, tolerance_m=0.5)
    ros.header.frame_id = "base_link"
    with pytest.raises(rc.FrameMismatch, match="Fixed Frame"):
        rc.goal_of_ros(ros, goal_id=1, tolerance_m=0.5)


def test_bus_to_ros2_gives_type_definition_and_cdr_and_json_for_the_rest() -> None:
    status = af.MissionStatus(stamp_ns=T, state="driving", distance_remaining_m=3.0)
    out = rc.bus_to_ros2("mission/status", encode(status, get_topic("mission/status")))
    assert out.msgtype == rc.STRING and out.msgdef.strip() == "string data"
    assert af.MissionStatus.model_validate_json(rc.deserialize(out.cdr, rc.STRING).data) == status
    odom = af.Odometry(stamp_ns=T, pose=af.Pose2DMsg(x=1, y=2))
    out = rc.bus_to_ros2("odom", encode(odom, get_topic("odom")))
    assert out.msgtype == rc.ODOMETRY and "MSG: geometry_msgs/PoseWithCovariance" in out.msgdef
    with pytest.raises(ConfigError, match="not the topic's"):
        rc.bus_to_ros2("odom", b"{}", "application/json;foxglove.Grid")


def test_junk_cdr_is_a_one_line_config_error() -> None:
    with pytest.raises(ConfigError, match="not a CDR message"):
        rc.deserialize(b"\x00\x01\x00\x00\x05", rc.POSE_STAMPED)
    assert fg.Time.from_ns(T).to_ns() == rc.time_ns(rc.ros_time(T))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(data=st.binary(max_size=256))
def test_any_inbound_bytes_decode_or_raise_one_typed_error(data: bytes) -> None:
    """What a ROS 2 node may send the bridge: any bytes are a message or a ConfigError."""
    for msgtype in (rc.POSE_STAMPED, rc.TWIST, rc.TWIST_STAMPED):
        try:
            msg = rc.deserialize(b"\x00\x01\x00\x00" + data, msgtype)
        except ConfigError:
            continue
        try:
            if msgtype == rc.POSE_STAMPED:
                goal = rc.goal_of_ros(msg, goal_id=1, tolerance_m=0.5)
                assert goal.stamp_ns >= 0 and math.isfinite(goal.x)
            else:
                rc.command_of_ros(msg, stamp_ns=0)
        except ConfigError:
            pass


_any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(xyz=st.tuples(_any_float, _any_float), q=st.tuples(_any_float, _any_float),
       sec=st.integers(-(2**31), 2**31 - 1), frame=st.sampled_from(["map", "", "odom", "x"]))
def test_any_goal_pose_is_a_valid_goal_or_one_typed_error(
    xyz: tuple[float, float], q: tuple[float, float], sec: int, frame: str
) -> None:
    T = rc.typestore().types
    msg = T[rc.POSE_STAMPED](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=sec, nanosec=0), frame_id=frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=q[0], w=q[1])))
    try:
        goal = rc.goal_of_ros(rc.deserialize(rc.serialize(msg), rc.POSE_STAMPED), goal_id=1,
                              tolerance_m=0.5, stamp_ns=5)
    except ConfigError:
        return
    assert goal.stamp_ns >= 0 and math.isfinite(goal.x) and math.isfinite(goal.y)
    assert goal.yaw is not None and math.isfinite(goal.yaw)
