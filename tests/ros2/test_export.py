"""``antfield export --profile ros2``: the output read back with rosbags' rosbag2 reader
and with mcap-ros2-support's decoder, message for message against the source."""

from __future__ import annotations

import math
import random
from pathlib import Path

import numpy as np
import pytest

from stack.errors import ConfigError
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages.convert import grid_from, path_from, scan_from
from stack.messages.topics import encode, get_topic, json_schema_bytes
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData
from stack.recording.writer import McapRecorder
from stack.ros2.export import export_ros2
from tests.helpers.ros2 import check_ros2_message, read_ros2_bag
from tools.cli import main as cli

T0 = 1_700_000_000_000_000_000
NS = "robot"


def _recording(path: Path, seed: int = 3) -> list[tuple[str, Message, int]]:
    """A seeded recording of every converted type, a JSON-only topic, one invalid payload
    and one key that is no registered topic; returns what was recorded validly."""
    rng = random.Random(seed)
    occ = np.array([[rng.random() < 0.3 for _ in range(6)] for _ in range(4)])
    sent: list[tuple[str, Message, int]] = [
        ("map", grid_from(GridMap(occ, cell_m=0.5, origin=(1.0, -1.0)), T0), T0),
        ("path", path_from([[0, 0], [1, 2], [3, 2]], T0, planner="iaco"), T0 + 1),
    ]
    t = T0 + 10
    for i in range(40):
        t += 1_000_000 + rng.randrange(1000)
        x, y, yaw = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)
        ranges = np.array([rng.choice([math.inf, rng.uniform(0.1, 7.9)]) for _ in range(9)])
        sent += [
            ("odom", af.Odometry(stamp_ns=t, pose=af.Pose2DMsg(x=x, y=y, yaw=yaw),
                                 twist=af.Twist2D(vx=rng.random(), wz=rng.random())), t),
            ("scan", scan_from(ScanData(ranges.astype(np.float32), -1.5, 0.375, 8.0), t,
                               sensor_pose=Pose2D(x, y, yaw)), t + 1),
            ("cmd_vel", af.VelocityCommand(stamp_ns=t, vx=rng.random(), wz=rng.random()), t + 2),
            ("clock", af.Clock(stamp_ns=t, sim_time_ns=i * 50_000_000), t + 3),
        ]
        if i % 10 == 0:
            sent.append(("mission/status", af.MissionStatus(stamp_ns=t, state="driving"), t + 4))
    sent.append(("goal", af.Goal(stamp_ns=t, x=2.0, y=3.0, yaw=0.5, goal_id=2), t + 5))
    with McapRecorder(path) as rec:
        for name, msg, log_t in sent:
            topic = get_topic(name)
            rec.write_message(f"antfield/{NS}/{name}", topic.schema_name,
                              json_schema_bytes(topic), "json", encode(msg, topic), log_t, log_t)
        odom = get_topic("odom")
        rec.write_message(f"antfield/{NS}/odom", odom.schema_name, json_schema_bytes(odom),
                          "json", b'{"stamp_ns": -1}', t + 6, t + 6)  # invalid: left out
        rec.write_message("elsewhere/x", "antfield.Odometry", json_schema_bytes(odom), "json",
                          b"{}", t + 7, t + 7)  # not an antfield key: left out
    return sent


def test_rosbags_and_mcap_ros2_read_every_message_as_recorded(tmp_path: Path) -> None:
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    sent = _recording(src)
    summary = export_ros2(src, out)
    assert summary.messages == len(sent)
    assert summary.skipped == {f"antfield/{NS}/odom": 1, "elsewhere/x": 1}
    bag = read_ros2_bag(out)
    types = {c.topic: c.msgtype for c in bag.connections}
    assert types == {
        "/map": "nav_msgs/msg/OccupancyGrid", "/plan": "nav_msgs/msg/Path",
        "/odom": "nav_msgs/msg/Odometry", "/scan": "sensor_msgs/msg/LaserScan",
        "/cmd_vel": "geometry_msgs/msg/TwistStamped", "/clock": "rosgraph_msgs/msg/Clock",
        "/mission/status": "std_msgs/msg/String",
        "/goal_pose": "geometry_msgs/msg/PoseStamped",
    }
    maps = [c for c in bag.connections if c.topic == "/map"]
    assert maps[0].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    by_rosbags, by_mcap = bag.by_rosbags, bag.by_mcap
    assert len(by_rosbags) == len(by_mcap) == len(sent)
    for (_name, msg, log_t), (topic, t, ros), (schema, channel, message, decoded) in zip(
        sent, by_rosbags, by_mcap, strict=True
    ):
        assert t == log_t == message.log_time
        assert channel.topic == topic and channel.message_encoding == "cdr"
        assert schema.encoding == "ros2msg"
        check_ros2_message(msg, ros)
        check_ros2_message(msg, decoded)


def test_the_command_refuses_bad_input_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src, out = tmp_path / "in.mcap", tmp_path / "out.mcap"
    _recording(src)
    assert cli(["export", "--profile", "ros2", str(src), str(out)]) == 0
    assert "/scan" in capsys.readouterr().out
    assert cli(["export", "--profile", "ros2", str(src), str(out)]) == 2  # exists
    assert "exists already" in capsys.readouterr().err
    missing, other = str(tmp_path / "no.mcap"), str(tmp_path / "o.mcap")
    assert cli(["export", "--profile", "ros2", missing, other]) == 2
    assert cli(["export", "--profile", "rosbag", str(src), str(out)]) == 2
    assert cli(["export", "--profile", "ros2", str(src), str(src)]) == 2
    assert not (tmp_path / "o.mcap").exists() and not list(tmp_path.glob("*.part"))
    with pytest.raises(ConfigError, match=r"\.mcap"):
        export_ros2(src, tmp_path / "out.bag")
