"""The ``ros2`` recording profile (issue 16 §3): what rosbag2 reads, written as the recorder
records. Checked with rosbags' rosbag2 reader and mcap-ros2-support's decoder message for
message against what was sent, against ``antfield export --profile ros2`` of the same
messages, and read back by antfield's own reader, replay, info, cat and recover."""

from __future__ import annotations

import math
import random
import signal
import typing
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from stack.errors import ConfigError
from stack.launch.spec import RecordSpec
from stack.messages import Message, convert
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData
from stack.recording import PROFILES, inspect, iter_messages
from stack.recording.recorder import ReceivedSample, Recorder, RecordingOptions, open_recording
from stack.recording.recover import recover
from stack.recording.replay import ReplayOptions, plan_replay
from stack.recording.writer import McapRecorder
from stack.ros2 import convert as rc
from stack.ros2.export import export_ros2
from tests.helpers.recorder import WALL, RecorderProcess, StatusWatch, publish_traffic, warm_up
from tests.helpers.ros2 import check_ros2_message, read_ros2_bag
from tools.cli import main as cli

NS = "robot"
EXACT = {"map", "tf", "sim/truth", "mission/status", "log", "scene", "node/status",
         "sim/clearance"}
"""Topics that come back byte for byte: the String-carried ones, tf, sim/truth, and
antfield's own grids."""


def _sent(seed: int, n: int = 12) -> list[tuple[tp.Topic[object], Message]]:
    """Seeded messages of every standard-typed topic and a few JSON-only ones."""
    rng = random.Random(seed)
    occ = np.random.default_rng(seed).random((5, 7)) < 0.3
    out: list[tuple[tp.Topic[object], Message]] = [
        (tp.MAP, convert.grid_from(GridMap(occ, cell_m=0.5, origin=(1.0, -1.0)), WALL)),
        (tp.PATH, convert.path_from([[0, 0], [1, 2], [3, 2]], WALL, planner="iaco")),
        (tp.GOAL, af.Goal(stamp_ns=WALL, x=2.0, y=3.0, yaw=0.5, goal_id=2)),
    ]
    for i in range(n):
        t = WALL + (i + 1) * 50_000_000
        x, y, yaw = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-3, 3)
        ranges = np.array([rng.choice([math.inf, rng.uniform(0.1, 7.9)]) for _ in range(9)])
        pose = Pose2D(x, y, yaw)
        out += [
            (tp.ODOM, af.Odometry(stamp_ns=t, pose=af.Pose2DMsg(x=x, y=y, yaw=yaw),
                                  twist=af.Twist2D(vx=rng.random(), wz=rng.random()))),
            (tp.SCAN, convert.scan_from(ScanData(ranges.astype(np.float32), -1.5, 0.375, 8.0),
                                        t, sensor_pose=pose)),
            (tp.CMD_VEL, af.VelocityCommand(stamp_ns=t, vx=rng.random(), wz=rng.random())),
            (tp.CLOCK, af.Clock(stamp_ns=i * 50_000_000, sim_time_ns=i * 50_000_000)),
            (tp.TF, convert.frame_transform(pose, t)),
            (tp.SIM_TRUTH, convert.pose_in_frame(pose, t)),
            (tp.SIM_CLEARANCE, af.Clearance(stamp_ns=t, min_clearance_m=rng.random())),
        ]
        if i % 4 == 0:
            out += [
                (tp.MISSION_STATUS, af.MissionStatus(stamp_ns=t, state="driving")),
                (tp.LOG, fg.Log(timestamp=fg.Time.from_ns(t), level=fg.LogLevel.INFO,
                                message=f"é ☃ {i}", name="n")),
                (tp.SCENE, convert.scene_from(t, robot=pose, obstacles=[("a", 3.0, 4.0, 0.5)])),
            ]
    return out


def _record(path: Path, profile: str, sent: list[tuple[tp.Topic[object], Message]],
            namespace: str | None = NS) -> list[tuple[str, bytes, int]]:
    """Record ``sent`` through the recording engine, one sample per batch; returns each
    (key, payload, log time)."""
    rec = open_recording(RecordingOptions(path=str(path), profile=profile),
                         namespace=namespace)
    samples = []
    for i, (topic, msg) in enumerate(sent):
        key, payload = tp.key_for(NS, topic), tp.encode(msg, topic)
        samples.append((key, payload, WALL + i))
        rec.record_batch([ReceivedSample(key, payload, topic.encoding, WALL + i)])
    report = rec.finish()
    assert report.invalid == 0 and report.written == len(sent)
    return samples


def test_rosbag2_and_mcap_ros2_read_every_recorded_message(tmp_path: Path) -> None:
    path = tmp_path / "ros2.mcap"
    sent = _sent(1)
    _record(path, "ros2", sent)
    bag = read_ros2_bag(path)
    types = {c.topic: c.msgtype for c in bag.connections}
    assert types == {
        "/map": "nav_msgs/msg/OccupancyGrid", "/plan": "nav_msgs/msg/Path",
        "/goal_pose": "geometry_msgs/msg/PoseStamped", "/odom": "nav_msgs/msg/Odometry",
        "/scan": "sensor_msgs/msg/LaserScan", "/cmd_vel": "geometry_msgs/msg/TwistStamped",
        "/clock": "rosgraph_msgs/msg/Clock", "/tf": "tf2_msgs/msg/TFMessage",
        "/sim/truth": "geometry_msgs/msg/PoseStamped",
        "/sim/clearance": "std_msgs/msg/String", "/mission/status": "std_msgs/msg/String",
        "/log": "std_msgs/msg/String", "/scene": "std_msgs/msg/String",
    }
    qos = {c.topic: c.ext.offered_qos_profiles[0] for c in bag.connections}
    assert qos["/map"].durability.name == "TRANSIENT_LOCAL"
    assert qos["/scan"].reliability.name == "BEST_EFFORT"
    by_rosbags, by_mcap = bag.by_rosbags, bag.by_mcap
    assert len(by_rosbags) == len(by_mcap) == len(sent)
    for i, ((topic, msg), (name, t, ros), (schema, channel, message, decoded)) in enumerate(
        zip(sent, by_rosbags, by_mcap, strict=True)
    ):
        assert t == message.log_time == WALL + i
        assert name == channel.topic == rc.ros2_name(topic.name)
        assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
        assert channel.metadata["antfield.key"] == tp.key_for(NS, topic)
        check_ros2_message(msg, ros)
        check_ros2_message(msg, decoded)


def test_the_recording_is_what_export_writes(tmp_path: Path) -> None:
    """The same messages recorded in the ros2 profile, and recorded in the default one
    then exported: the same channels (names, types, definitions, QoS) and the same CDR."""
    sent = _sent(2, n=6)
    direct, default, exported = (tmp_path / n for n in ("d.mcap", "f.mcap", "e.mcap"))
    _record(direct, "ros2", sent)
    _record(default, "foxglove", sent)
    export_ros2(default, exported)

    def read(path: Path) -> tuple[dict[str, tuple[str, bytes, str]], list[tuple[str, int, bytes]]]:
        with path.open("rb") as f:
            r = make_reader(f)
            summary = r.get_summary()
            assert summary is not None
            chans = {c.topic: (summary.schemas[c.schema_id].name,
                               summary.schemas[c.schema_id].data,
                               c.metadata["offered_qos_profiles"])
                     for c in summary.channels.values()}
            msgs = [(c.topic, m.log_time, m.data) for _, c, m in r.iter_messages()]
        return chans, msgs

    assert read(direct) == read(exported)


def test_reading_back_gives_the_bus_json_where_ros_2_holds_it(tmp_path: Path) -> None:
    """iter_messages, replay, cat and info of a ros2 file: the bus's keys and JSON,
    byte for byte on the exact topics, and what the standard types hold on the others."""
    path = tmp_path / "ros2.mcap"
    sent = _sent(3, n=8)
    samples = _record(path, "ros2", sent)
    got = list(iter_messages(path))
    assert [m.topic for m in got] == [k for k, _, _ in samples]
    for (topic, msg), (_, payload, _), m in zip(sent, samples, got, strict=True):
        assert (m.message_encoding, m.recorded_encoding) == ("json", "cdr")
        assert m.schema_name == topic.schema_name
        back = tp.decode(topic, m.data)  # a valid bus message, whatever was lost
        if topic.name in EXACT:
            assert m.data == payload, topic.name
            continue
        assert topic.name in rc.LOST_ON_THE_WAY
        if isinstance(msg, af.Odometry):
            assert isinstance(back, af.Odometry)
            assert (back.pose.x, back.pose.y) == (msg.pose.x, msg.pose.y)
            assert back.pose.yaw == pytest.approx(msg.pose.yaw, abs=1e-12)
        elif isinstance(msg, fg.LaserScan):
            assert isinstance(back, fg.LaserScan)
            assert np.array_equal(np.float32(back.ranges), np.float32(msg.ranges))
        elif isinstance(msg, af.GlobalPath):
            assert isinstance(back, af.GlobalPath)
            assert back.points == msg.points
            assert back.length_m == pytest.approx(msg.length_m)
        elif isinstance(msg, af.Goal):
            assert isinstance(back, af.Goal)
            assert (back.x, back.y, back.yaw) == (msg.x, msg.y, pytest.approx(msg.yaw))

    _, planned = plan_replay([path], ReplayOptions(rate=0.0))
    items = list(planned)
    assert [(s.key, s.payload) for s in items] == [(m.topic, m.data) for m in got]
    assert {s.encoding for s in items if s.key.endswith("/scan")} == {tp.SCAN.encoding}
    scans = list(iter_messages(path, topics=[tp.key_for(NS, tp.SCAN)]))
    assert len(scans) == sum(1 for t, _ in sent if t is tp.SCAN)
    info = inspect(path)
    assert info.complete and info.profile == "ros2"
    assert {t.message_encoding for t in info.topics} == {"cdr"}
    assert cli(["cat", str(path), "--topics", "scan", "--limit", "2"]) == 0
    assert cli(["info", str(path)]) == 0


def test_a_truncated_ros2_recording_recovers_and_still_decodes(tmp_path: Path) -> None:
    path = tmp_path / "cut.mcap"
    rec = Recorder(McapRecorder(path, chunk_size_bytes=2048, profile="ros2"), profile="ros2")
    sent = []
    for i, (topic, msg) in enumerate(_sent(4, n=40)):
        if topic.name not in EXACT:
            continue
        key, payload = tp.key_for(NS, topic), tp.encode(msg, topic)
        sent.append((key, payload))
        rec.record_batch([ReceivedSample(key, payload, topic.encoding, WALL + i)])
    rec.finish()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    got = [(m.topic, m.data) for m in iter_messages(fixed, log_time_order=False)]
    assert 0 < len(got) < len(sent)
    assert got == sent[: len(got)]


def test_what_ros_2_cannot_type_is_refused_and_listed_once(tmp_path: Path) -> None:
    """A key outside the registry and an invalid payload: counted, listed in the one
    diagnostics channel (a String, so rosbag2 reads it), never given a channel."""
    path = tmp_path / "r.mcap"
    rec = open_recording(RecordingOptions(path=str(path), profile="ros2"), namespace=NS)
    odom = af.Odometry(stamp_ns=WALL, pose=af.Pose2DMsg(x=1.0, y=2.0))
    rec.record_batch([
        ReceivedSample(f"antfield/{NS}/not/a/topic", b'{"x":1}', "application/json", WALL),
        ReceivedSample(f"antfield/{NS}/odom", b'{"stamp_ns":-1}', tp.ODOM.encoding, WALL + 1),
        ReceivedSample(f"antfield/{NS}/odom", tp.encode(odom), tp.ODOM.encoding, WALL + 2),
    ])
    report = rec.finish()
    assert report.stats[f"antfield/{NS}/not/a/topic"].invalid == 1
    assert report.stats[f"antfield/{NS}/odom"].invalid == 1
    with Reader(path) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {
            "/odom": "nav_msgs/msg/Odometry", "/recorder/rejected": "std_msgs/msg/String"}
    listed = [af.RejectedSample.model_validate_json(m.data)
              for m in iter_messages(path, topics=[rec.rejected_key])]
    assert [r.key for r in listed] == [f"antfield/{NS}/not/a/topic", f"antfield/{NS}/odom"]
    assert "no type" in listed[0].reason and "stamp_ns" in listed[1].reason


def test_every_namespace_gets_a_ros_2_namespace(tmp_path: Path) -> None:
    """Recording every namespace, a key's ROS 2 name is under its namespace."""
    path = tmp_path / "all.mcap"
    _record(path, "ros2", _sent(5, n=1)[:4], namespace=None)
    with Reader(path) as reader:
        assert sorted(c.topic for c in reader.connections) == [
            f"/{NS}/goal_pose", f"/{NS}/map", f"/{NS}/odom", f"/{NS}/plan"]
    assert {m.topic for m in iter_messages(path)} == {
        tp.key_for(NS, t) for t in (tp.MAP, tp.PATH, tp.GOAL, tp.ODOM)}


def test_a_launch_file_names_the_profile_and_an_unknown_one_is_refused() -> None:
    assert RecordSpec.model_validate({"profile": "ros2"}).profile == "ros2"
    assert RecordSpec().profile == "foxglove"
    assert set(typing.get_args(RecordSpec.model_fields["profile"].annotation)) == set(PROFILES)
    with pytest.raises(ValueError, match="'foxglove', 'json' or 'ros2'"):
        RecordSpec.model_validate({"profile": "rosbag"})
    with pytest.raises(ConfigError, match="record profile"):
        open_recording(RecordingOptions(path="/nonexistent/x.mcap", profile="rosbag"))


def test_antfield_record_profile_ros2_on_a_test_bus(tmp_path: Path) -> None:
    """The recorder process with ``--profile ros2``: what it recorded off a loopback bus
    is, message for message, the CDR of what was published."""
    rec = RecorderProcess(tmp_path / "live.mcap", "--profile", "ros2")
    bus = rec.bus(NS)
    try:
        status = StatusWatch(bus)
        warm_up(bus, status)
        sent = publish_traffic(bus, status, 60)
        assert rec.stop(signal.SIGINT) == 0
    finally:
        bus.close()
        if rec.proc.poll() is None:
            rec.proc.kill()
            rec.proc.wait(10)
    got: dict[str, list[bytes]] = {}
    with Reader(rec.out) as reader:
        for c, _, raw in reader.messages():
            got.setdefault(c.topic, []).append(bytes(raw))
    for key, payloads in sent.items():
        name = tp.split_key(key)[1]
        want = [rc.bus_to_ros2(name, p).cdr for p in payloads]
        assert got[f"/{NS}{rc.ros2_name(name)}"] == want  # --all-namespaces: /robot/scan


def test_a_launch_file_record_profile_ros2_reaches_the_recorder(tmp_path: Path) -> None:
    """``record: {profile: ros2}``: the launcher's recorder writes the rosbag2 form."""
    import json

    from stack.launch.recorder_process import GraphRecorder
    from stack.launch.spec import load_launch
    from stack.transport.config import TransportConfig
    from stack.transport.zenoh_bus import ZenohBus
    from tests.helpers.procs import free_port, wait_until
    from tests.helpers.recorder import laser_scan

    launch_file = tmp_path / "graph.yaml"
    launch_file.write_text(json.dumps({
        "name": "rec", "namespace": "rt", "nodes": [{"name": "planner", "type": "planner"}],
        "record": {"path": str(tmp_path / "run.mcap"), "profile": "ros2"},
    }))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    launch = load_launch(launch_file)
    assert launch.spec.record is not None
    rec = GraphRecorder(launch, launch.spec.record,
                        ["--listen", endpoint, "--cfg", "connect/endpoints:[]"], None)
    bus = ZenohBus(TransportConfig(connect=(endpoint,), listen=()), "rt")
    try:
        rec.wait_ready(30.0)
        status = bus.subscribe_raw("antfield/rt/node/status")
        sent: list[bytes] = []

        def written() -> bool:
            scan = laser_scan(len(sent))
            bus.publish("scan", scan)
            sent.append(tp.encode(scan))
            raw = status.get(timeout=0.05)
            counters = json.loads(raw.payload).get("counters", {}) if raw else {}
            return int(counters.get("written:antfield/rt/scan", 0)) >= 5

        wait_until(written, 30.0, step_s=0.02)
        assert rec.stop() == 0
    finally:
        bus.close()
        rec.stop(2.0)
        for p in rec.processes:
            if p.proc.poll() is None:
                p.proc.kill()
                p.proc.wait(5)
    assert rec.path is not None
    with Reader(Path(rec.path)) as reader:
        scans = [bytes(raw) for c, _, raw in reader.messages() if c.topic == "/scan"]
        assert {c.msgtype for c in reader.connections if c.topic == "/scan"} == {
            "sensor_msgs/msg/LaserScan"}
    assert len(scans) >= 5
    want = [rc.bus_to_ros2("scan", p).cdr for p in sent]
    assert scans == want[want.index(scans[0]):][: len(scans)]  # in order, none altered
