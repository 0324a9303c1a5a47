"""Recording profiles and the protobuf form of the Foxglove-typed messages: exact round
trips back to the bus's JSON, replay of protobuf recordings, old JSON recordings, errors."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from stack.errors import ConfigError, UnknownName
from stack.messages import antfield as af
from stack.messages import convert
from stack.messages import foxglove as fg
from stack.messages import foxglove_proto as fp
from stack.messages import topics as tp
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D
from stack.recording import inspect, iter_messages
from stack.recording.profiles import PROFILES, bus_decoder, get_profile
from stack.recording.recorder import (
    ReceivedSample,
    Recorder,
    RecordingOptions,
    open_recording,
)
from stack.recording.replay import ReplayOptions, plan_replay
from stack.recording.writer import McapRecorder
from tests.helpers.recorder import WALL


def _foxglove_messages(seed: int) -> list[tuple[tp.Topic[object], fg.Message]]:
    """One of every Foxglove-typed topic, seeded, with no-return beams and every field
    kind: enums, bytes, nested and repeated messages, negative and zero values."""
    rng = random.Random(seed)
    ranges = tuple(math.inf if rng.random() < 0.3 else rng.uniform(0.1, 9.0)
                   for _ in range(64))
    scan = fg.LaserScan(timestamp=fg.Time.from_ns(WALL + 1), frame_id="map",
                        pose=fg.Pose.planar(-1.5, 2.0, -0.3), start_angle=-math.pi,
                        end_angle=math.pi, ranges=ranges,
                        intensities=tuple(rng.random() for _ in range(64)))
    grid = convert.grid_from(GridMap(np.random.default_rng(seed).random((7, 9)) < 0.3), 5)
    path = af.GlobalPath(stamp_ns=9, points=((0.0, 0.0), (1.0, 2.5), (3.0, -1.0)),
                         planner="iaco", length_m=6.0)
    scene = convert.scene_from(WALL, path=path, robot=Pose2D(1.0, 2.0, 0.5),
                               obstacles=[("a", 3.0, 4.0, 0.5), ("b", -1.0, 0.0, 0.25)])
    scene = scene.model_copy(update={"deletions": (
        fg.SceneEntityDeletion(timestamp=fg.Time.from_ns(3),
                               type=fg.SceneEntityDeletionType.ALL),)})
    log = fg.Log(timestamp=fg.Time.from_ns(0), level=fg.LogLevel.FATAL, message="é ☃ \n",
                 name="n", file="f.py", line=7)
    truth = convert.pose_in_frame(Pose2D(0.0, -0.0, math.pi), WALL)
    tf = convert.frame_transform(Pose2D(1e-300, 1e300, -math.pi), 1)
    return [(tp.SCAN, scan), (tp.MAP, grid), (tp.SCENE, scene), (tp.LOG, log),
            (tp.SIM_TRUTH, truth), (tp.TF, tf)]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_protobuf_gives_back_the_bus_json_byte_for_byte(seed: int) -> None:
    for topic, msg in _foxglove_messages(seed):
        js = tp.encode(msg, topic)
        schema = fp.proto_schema(topic.schema_name)
        assert (schema.name, schema.encoding) == (topic.schema_name, "protobuf")
        to_bus = bus_decoder(schema.name, schema.encoding, schema.data, "protobuf")
        assert to_bus is not None
        assert to_bus(fp.encode_proto(msg)) == js, topic.name
        assert to_bus(fp.encode_proto(msg, js)) == js, topic.name
    truth = dict(_foxglove_messages(seed))[tp.SIM_TRUTH]
    assert b'"y":-0.0' in tp.encode(truth)  # kept: encoded by google.protobuf, not the SDK


def test_every_foxglove_topic_is_protobuf_in_the_default_profile_and_json_otherwise() -> None:
    foxglove, plain = get_profile("foxglove"), get_profile("json")
    for topic in tp.TOPICS.values():
        ch = foxglove.codec(topic).channel
        protobuf = topic.schema_name.startswith("foxglove.")
        assert (ch.schema_encoding, ch.message_encoding) == (
            ("protobuf", "protobuf") if protobuf else ("jsonschema", "json")), topic.name
        assert plain.codec(topic).channel.message_encoding == "json"
    assert set(PROFILES) == {"foxglove", "json", "ros2"}


def test_unknown_profile_and_unencodable_values_are_typed_errors(tmp_path: Path) -> None:
    with pytest.raises(UnknownName, match="foxglove"):
        get_profile("ros3")
    with pytest.raises(ConfigError, match="record profile"):
        open_recording(RecordingOptions(path=str(tmp_path / "x.mcap"), profile="ros3"))
    too_far = fg.Log(timestamp=fg.Time.from_ns(0), level=fg.LogLevel.INFO, message="",
                     name="n", line=1 << 40)  # protobuf's field is fixed32
    with pytest.raises(tp.MessageError, match=r"foxglove\.Log: cannot be written as protobuf"):
        fp.encode_proto(too_far)
    decoder = fp.ProtoDecoder("foxglove.Log", fp.proto_schema("foxglove.Log").data)
    with pytest.raises(tp.MessageError, match="undecodable protobuf"):
        decoder.message(b"\xff\xff\xff")
    with pytest.raises(tp.MessageError, match="not a FileDescriptorSet"):
        fp.ProtoDecoder("foxglove.Log", b"junk")


def test_a_sample_protobuf_cannot_hold_is_refused_and_listed(tmp_path: Path) -> None:
    rec = Recorder(McapRecorder(tmp_path / "r.mcap"))
    bad = fg.Log(timestamp=fg.Time.from_ns(WALL), level=fg.LogLevel.INFO, message="",
                 name="n", line=1 << 40)
    rec.record_batch([ReceivedSample("antfield/r/log", tp.encode(bad), tp.LOG.encoding, WALL)])
    report = rec.finish()
    assert report.stats["antfield/r/log"].invalid == 1
    listed = [af.RejectedSample.model_validate_json(m.data)
              for m in iter_messages(tmp_path / "r.mcap", topics=[rec.rejected_key])]
    assert [r.reason for r in listed] == ["foxglove.Log: cannot be written as protobuf: "
                                          + listed[0].reason.split(": ", 2)[2]]


@pytest.mark.parametrize("profile", ["foxglove", "json"])
def test_replay_publishes_the_bus_payloads_whatever_the_profile(
    tmp_path: Path, profile: str
) -> None:
    """Both profiles' files replay the payloads that came off the bus, in order and byte for
    byte (the json profile writes them as they came; the foxglove one decodes protobuf)."""
    path = tmp_path / f"{profile}.mcap"
    rec = Recorder(McapRecorder(path), profile=profile)
    sent = []
    for i, (topic, msg) in enumerate(_foxglove_messages(4) * 3):
        key = tp.key_for("r", topic)
        payload = tp.encode(msg, topic)
        sent.append((key, payload))
        rec.record_batch([ReceivedSample(key, payload, topic.encoding, WALL + i)])
    rec.record_batch([ReceivedSample("antfield/r/odom", tp.encode(
        af.Odometry(stamp_ns=1, pose=af.Pose2DMsg(x=1.0, y=2.0))), tp.ODOM.encoding,
        WALL + 100)])
    sent.append(("antfield/r/odom", tp.encode(af.Odometry(stamp_ns=1,
                                                          pose=af.Pose2DMsg(x=1.0, y=2.0)))))
    rec.finish()
    _, items = plan_replay([path], ReplayOptions(rate=0.0))
    got = [(s.key, s.payload) for s in items]
    assert got == sent
    encodings = {t.topic: t.message_encoding for t in inspect(path).topics}
    assert encodings["antfield/r/scan"] == ("protobuf" if profile == "foxglove" else "json")


def test_the_json_profile_scan_schema_names_null_as_no_return(tmp_path: Path) -> None:
    """The json profile writes scans as they came (``null`` for no return) under a schema
    that says so, so its files validate against their own schemas too."""
    path = tmp_path / "j.mcap"
    rec = Recorder(McapRecorder(path), profile="json")
    scan = _foxglove_messages(0)[0][1]
    rec.record_batch([ReceivedSample("antfield/r/scan", tp.encode(scan), tp.SCAN.encoding,
                                     WALL)])
    rec.finish()
    from mcap.reader import make_reader

    with path.open("rb") as f:
        ((schema, _, message),) = list(make_reader(f).iter_messages())
    assert schema is not None and schema.encoding == "jsonschema"
    doc = json.loads(message.data)
    assert None in doc["ranges"]
    jsonschema.validate(doc, json.loads(schema.data))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, tp.json_schema(tp.SCAN))  # Foxglove's own forbids it


def test_an_old_json_recording_reads_as_before(tmp_path: Path) -> None:
    """A file written before profiles (JSON channels, jsonschema, written by hand here as
    the old recorder did) still reads and replays its payloads unchanged."""
    path = tmp_path / "old.mcap"
    scan = tp.encode(_foxglove_messages(0)[0][1])
    with McapRecorder(path) as w:
        w.write_message("antfield/r/scan", "foxglove.LaserScan", tp.json_schema_bytes(tp.SCAN),
                        "json", scan, WALL, WALL)
    (m,) = list(iter_messages(path))
    assert (m.data, m.message_encoding, m.recorded_encoding) == (scan, "json", "json")
    assert [s.payload for s in plan_replay([path], ReplayOptions(rate=0.0))[1]] == [scan]


def test_a_truncated_protobuf_recording_recovers_and_still_decodes(tmp_path: Path) -> None:
    """recover copies the schema records as they are: the protobuf channels of the
    repaired file still decode against their FileDescriptorSets, to the bus's JSON."""
    from stack.recording.recover import recover

    path = tmp_path / "cut.mcap"
    rec = Recorder(McapRecorder(path, chunk_size_bytes=4096))
    sent = []
    for i in range(60):
        topic, msg = _foxglove_messages(i)[i % 6]
        key = tp.key_for("r", topic)
        payload = tp.encode(msg, topic)
        sent.append((key, payload))
        rec.record_batch([ReceivedSample(key, payload, topic.encoding, WALL + i)])
    rec.finish()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # cut inside the data section
    fixed = tmp_path / "fixed.mcap"
    recover(path, fixed)
    got = [(m.topic, m.data) for m in iter_messages(fixed, log_time_order=False)]
    assert 0 < len(got) < len(sent)
    assert got == sent[:len(got)]
    assert {t.message_encoding for t in inspect(fixed).topics} == {"protobuf"}


def test_a_schema_of_the_right_name_but_other_fields_is_a_message_error() -> None:
    """A FileDescriptorSet naming foxglove.Log with none of its fields (a file written by
    another tool, or damaged): a typed error, not an AttributeError."""
    from google.protobuf import descriptor_pb2

    files = descriptor_pb2.FileDescriptorSet()
    f = files.file.add(name="other.proto", package="foxglove", syntax="proto3")
    f.message_type.add(name="Log").field.add(
        name="text", number=1, type=descriptor_pb2.FieldDescriptorProto.TYPE_STRING,
        label=descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
    decoder = fp.ProtoDecoder("foxglove.Log", files.SerializeToString())
    with pytest.raises(tp.MessageError, match="does not have antfield's fields"):
        decoder.message(b"")
