"""Every message of every channel of a recorded demo is valid against the schema the file
itself carries (issue 16 §1), checked with validators independent of antfield's code:

- ``jsonschema`` channels: the ``jsonschema`` package, with the draft the schema names
  (2020-12 by default), on the message parsed by a JSON parser that refuses
  ``NaN``/``Infinity`` (not JSON).
- ``protobuf`` channels: google.protobuf's descriptor pool and message factory built from
  the FileDescriptorSet in the file's schema record (not foxglove-sdk's classes); the
  bytes must parse, leave no unknown fields at any depth, and every singular message
  field antfield's model always sets (timestamp, pose, ...) must be present.

The demo is `scenarios/launch/demo.yaml` (map1 with moving obstacles), ten seconds of it,
so scans have beams with no return; those must be +inf in the protobuf scans.
"""

from __future__ import annotations

import json
import math
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message as ProtoMessage
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.reader import make_reader

from stack.messages.foxglove_proto import encode_proto
from stack.messages.topics import MODELS, TOPICS, split_key
from stack.recording import iter_messages
from stack.recording.info import format_info, inspect
from tests.helpers.procs import free_port, run_launch

ROOT = Path(__file__).resolve().parents[2]


def _no_constants(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def _proto_problems(msg: ProtoMessage, where: str) -> list[str]:
    """Unknown fields anywhere in ``msg``, and singular message fields left unset."""
    out: list[str] = []
    if len(UnknownFieldSet(msg)):
        out.append(f"{where}: unknown fields")
    desc: Descriptor = msg.DESCRIPTOR
    for f in desc.fields:
        if f.type != FieldDescriptor.TYPE_MESSAGE:
            continue
        value = getattr(msg, f.name)
        if f.is_repeated:
            for i, item in enumerate(value):
                out += _proto_problems(item, f"{where}.{f.name}[{i}]")
        elif not msg.HasField(f.name):
            out.append(f"{where}.{f.name}: missing")
        else:
            out += _proto_problems(value, f"{where}.{f.name}")
    return out


def invalid_messages(path: Path) -> tuple[Counter[str], dict[str, str]]:
    """Messages checked per channel, and the first problem of each channel that has one."""
    checked: Counter[str] = Counter()
    problems: dict[str, str] = {}
    validators: dict[int, Any] = {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            checked[topic] += 1
            if topic in problems:
                continue
            if schema is None:
                problems[topic] = "no schema"
                continue
            if schema.id not in validators:
                if schema.encoding == "jsonschema":
                    doc = json.loads(schema.data)
                    cls = jsonschema.validators.validator_for(doc)
                    cls.check_schema(doc)
                    validators[schema.id] = cls(doc)
                elif schema.encoding == "protobuf":
                    pool = descriptor_pool.DescriptorPool()
                    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                        pool.Add(file)
                    validators[schema.id] = message_factory.GetMessageClass(
                        pool.FindMessageTypeByName(schema.name))
                else:
                    problems[topic] = f"unexpected schema encoding {schema.encoding!r}"
                    continue
            check = validators[schema.id]
            n = message.sequence
            if schema.encoding == "jsonschema":
                if channel.message_encoding != "json":
                    problems[topic] = f"jsonschema with {channel.message_encoding!r} messages"
                    continue
                try:
                    doc = json.loads(message.data, parse_constant=_no_constants)
                except ValueError as err:
                    problems[topic] = f"message {n}: {err}"
                    continue
                error = jsonschema.exceptions.best_match(check.iter_errors(doc))
                if error is not None:
                    problems[topic] = f"message {n}: {error.json_path}: {error.message[:120]}"
            else:
                if channel.message_encoding != "protobuf":
                    problems[topic] = f"protobuf with {channel.message_encoding!r} messages"
                    continue
                try:
                    decoded = check.FromString(message.data)
                except Exception as err:  # google.protobuf's DecodeError and friends
                    problems[topic] = f"message {n}: does not parse: {err}"
                    continue
                found = _proto_problems(decoded, schema.name)
                if found:
                    problems[topic] = f"message {n}: {found[0]}"
    return checked, problems


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ten wall seconds of the demo at 8x, recorded by the launcher's recorder (A*: the
    rover drives within a second; the scans are what matter here, not the plan). Run
    again once if the graph published fewer than 10 scans in that time (a loaded host)."""
    tmp = tmp_path_factory.mktemp("demo")
    for attempt in range(2):
        path = tmp / f"demo{attempt}.mcap"
        argv = [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml",
                "speed:=8", "planner:=astar", "--port", str(free_port()), "--record",
                str(path), "--out", str(tmp / "out"), "--timeout", "10", "--json", "--quiet"]
        code, stdout, stderr = run_launch(argv, 90, ROOT)
        assert code in (0, 1), stderr[-2000:]  # 1: stopped by --timeout before the goal
        summary = json.loads(stdout.strip().splitlines()[-1])
        assert summary["recording"]["failed"] is None
        assert inspect(path).complete
        if summary["messages"].get("scan", 0) >= 10:
            break
    return path


def test_every_message_is_valid_against_the_schema_the_file_carries(demo: Path) -> None:
    checked, problems = invalid_messages(demo)
    assert problems == {}
    assert checked["antfield/demo/scan"] >= 10, checked
    assert checked["antfield/demo/map"] == 1 and checked["antfield/demo/odom"] > 0, checked
    assert len(checked) >= 10, checked  # the demo's channels, Foxglove-typed and antfield's


def test_foxglove_topics_are_protobuf_and_the_others_json(demo: Path) -> None:
    info = inspect(demo)
    for t in info.topics:
        topic = TOPICS[split_key(t.topic)[1]]
        want = ("protobuf", "protobuf") if topic.schema_name.startswith("foxglove.") else (
            "jsonschema", "json")
        assert (t.schema_encoding, t.message_encoding) == want, t.topic
    text = format_info(info)
    assert ": foxglove.LaserScan [protobuf] protobuf" in text
    assert ": antfield.Odometry [jsonschema] json" in text


def test_no_return_beams_are_infinite_in_the_recorded_scans(demo: Path) -> None:
    """Decoded with google.protobuf against the file's own schema: no-return beams are +inf
    (never NaN, never 0), and the reader gives them back as the bus's JSON ``null``."""
    with demo.open("rb") as f:
        reader = make_reader(f)
        scans = [(schema, m) for schema, ch, m in reader.iter_messages(
            topics=["antfield/demo/scan"])]
    schema = scans[0][0]
    assert schema is not None
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.LaserScan"))
    with_inf = 0
    for _, m in scans:
        ranges = list(cls.FromString(m.data).ranges)
        assert ranges and not any(math.isnan(r) for r in ranges)
        assert all(r > 0 for r in ranges)
        with_inf += any(math.isinf(r) for r in ranges)
    assert with_inf > 0.5 * len(scans)
    bus = [m.data for m in iter_messages(demo, topics=["antfield/demo/scan"])]
    assert len(bus) == len(scans)
    assert sum(b"null" in d for d in bus) == with_inf


def test_the_reader_gives_back_the_bus_json_of_every_protobuf_message(demo: Path) -> None:
    """Protobuf -> the bus's JSON -> protobuf gives the recorded bytes back, message for
    message: nothing is lost either way."""
    raw = {(m.topic, m.sequence, m.log_time_ns): m for m in iter_messages(demo, raw=True)}
    n = 0
    for m in iter_messages(demo):
        r = raw[(m.topic, m.sequence, m.log_time_ns)]
        if r.message_encoding != "protobuf":
            assert m.data == r.data
            continue
        assert m.message_encoding == "json" and m.recorded_encoding == "protobuf"
        assert encode_proto(MODELS[m.schema_name].model_validate_json(m.data)) == r.data
        n += 1
    assert n > 20
