"""Junk on the bus never makes a channel without its topic's schema (issue 14 §1).

A key whose topic is in the registry gets the registry's channel on its first sample,
whatever that sample is; a sample over the topic's size limit (whatever ``validate``
says), of another encoding, or not a valid message is counted (``too_large`` or
``invalid``) and listed in the one diagnostics channel ``recorder/rejected``, never
written to its key's channel. Every message of every channel of the file then validates
against the schema the file carries (the ``jsonschema`` package is not installed: the
file's schema must be the registry's and the message must validate as its pydantic
model).
"""

from __future__ import annotations

import base64
import json
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from stack.messages import Message
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.nodes.recorder import RecorderNode, RecorderParams
from stack.recording import iter_messages, read_stats
from stack.recording.recorder import (
    AUTO_ALL_BELOW,
    ReceivedSample,
    Recorder,
    RecordingOptions,
    open_recording,
    registry_channel,
)
from stack.recording.writer import McapRecorder
from stack.transport.memory import InMemoryBus
from tests.helpers.recorder import WALL, laser_scan

NS = "default"
REJECTED_KEY = tp.key_for(NS, tp.RECORDER_REJECTED)


def _valid(name: str, i: int) -> bytes:
    """A valid message ``i`` of the topics the issue names."""
    msg: Message
    if name == "clock/control":
        msg = af.ClockControl(stamp_ns=WALL + i, action="speed", speed=1.0 + i)
    elif name == "path/blocked":
        msg = af.PathBlocked(stamp_ns=WALL + i, plan_id=i, at=(1.0, 2.0), reason=f"r{i}")
    else:
        msg = fg.PoseInFrame(timestamp=fg.Time.from_ns(WALL + i), frame_id="map",
                             pose=fg.Pose())
    return tp.encode(msg, name)


JUNK: list[tuple[bytes, str | None, str]] = [
    # payload, encoding (None: the topic's own), what it is counted as
    (b"\x00\x01 binary junk \xff", "application/octet-stream", "invalid"),
    (b'{"not": "this topic"}', "application/json", "invalid"),
    (b"{not json", None, "invalid"),
    (b'{"stamp_ns": -1}', None, "invalid"),
    (b"[" * (tp.TEXT_PAYLOAD + 1), None, "too_large"),
    (b" " * (tp.TEXT_PAYLOAD + 1), "zenoh/bytes", "too_large"),
    (tp.encode(af.Odometry(stamp_ns=WALL, pose=af.Pose2DMsg(x=1.0, y=2.0))),
     "application/json;antfield.Odometry", "invalid"),
]
"""Junk of every kind; every one is refused whatever the topic (each is above the
SMALL_PAYLOAD limit or not a valid message of these three topics)."""


def _junk(key: str, topic: tp.Topic[Any], t0: int) -> list[ReceivedSample]:
    return [ReceivedSample(key, payload, enc or topic.encoding, t0 + i)
            for i, (payload, enc, _) in enumerate(JUNK)]


def file_channels(path: Path) -> dict[str, tuple[str, str, bytes, str]]:
    """key -> (schema name, schema encoding, schema data, message encoding) of each channel;
    every key has exactly one channel."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    out: dict[str, tuple[str, str, bytes, str]] = {}
    for ch in summary.channels.values():
        assert ch.topic not in out, f"{ch.topic}: more than one channel"
        schema = summary.schemas.get(ch.schema_id)
        out[ch.topic] = ((schema.name, schema.encoding, schema.data, ch.message_encoding)
                         if schema is not None else ("", "", b"", ch.message_encoding))
    return out


def messages(path: Path) -> dict[str, list[bytes]]:
    """key -> the bus payloads recorded (protobuf channels decoded back to JSON)."""
    out: dict[str, list[bytes]] = defaultdict(list)
    for m in iter_messages(path, log_time_order=False):
        out[m.topic].append(m.data)
    return out


def expected_channel(topic: tp.Topic[Any]) -> tuple[str, str, bytes, str]:
    """What the default profile declares for a registered topic."""
    ch = registry_channel(topic)
    return (ch.schema_name, ch.schema_encoding, ch.schema_data, ch.message_encoding)


def assert_every_message_validates(path: Path) -> None:
    """Every channel of a registered key carries its topic's schema in the default profile,
    and every message of every channel with a schema is a valid message of its model
    (tests/recording/test_schema_valid.py checks them against the file's schemas)."""
    channels = file_channels(path)
    for key, (name, encoding, data, message_encoding) in channels.items():
        registered = tp.TOPICS.get(tp.split_key(key)[1])
        if registered is not None:
            assert (name, encoding, data, message_encoding) == expected_channel(registered), key
        if data and encoding == "jsonschema":
            assert json.loads(data) == tp.json_schema(name), key
    for m in iter_messages(path, log_time_order=False):
        if not m.schema_name:
            assert tp.TOPICS.get(tp.split_key(m.topic)[1]) is None, m.topic
            continue
        tp.MODELS[m.schema_name].model_validate_json(m.data)  # raises if invalid


def rejected(path: Path) -> list[af.RejectedSample]:
    return [af.RejectedSample.model_validate_json(d) for d in messages(path)[REJECTED_KEY]]


# --- the engine -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["clock/control", "path/blocked", "sim/truth"])
def test_junk_first_then_valid_messages_make_one_channel_with_the_registry_schema(
    tmp_path: Path, name: str,
) -> None:
    topic = tp.TOPICS[name]
    key = tp.key_for(NS, topic)
    path = tmp_path / "j.mcap"
    rec = Recorder(McapRecorder(path))
    junk = _junk(key, topic, WALL)
    rec.record_batch(junk[:1])  # the key's very first sample is junk of another encoding
    rec.record_batch(junk[1:])
    valid = [_valid(name, i) for i in range(5)]
    rec.record_batch([ReceivedSample(key, v, topic.encoding, WALL + 100 + i)
                      for i, v in enumerate(valid)])
    rec.record_batch(junk)  # and junk again after the real ones
    report = rec.finish()

    channels = file_channels(path)
    assert set(channels) == {key, REJECTED_KEY}
    assert channels[key] == expected_channel(topic)
    assert messages(path)[key] == valid
    n_large = 2 * sum(1 for *_, kind in JUNK if kind == "too_large")
    n_invalid = 2 * len(JUNK) - n_large
    stats = read_stats(path)[key]
    assert (stats["written"], stats["invalid"], stats["too_large"]) == (5, n_invalid, n_large)
    assert (report.stats[key].invalid, report.stats[key].too_large) == (n_invalid, n_large)
    assert report.invalid == n_invalid and report.too_large == n_large

    listed = rejected(path)
    assert [(r.key, r.encoding, r.size_bytes, r.counted_as) for r in listed] == [
        (s.key, s.encoding, len(s.payload), kind)
        for s, kind in zip(junk + junk, [k for *_, k in JUNK] * 2, strict=True)]
    assert all(r.head == s.payload[:af.REJECTED_HEAD_BYTES] for r, s in zip(
        listed, junk + junk, strict=True))
    assert all(r.reason and r.stamp_ns >= WALL for r in listed)
    assert "not the topic's" in listed[0].reason
    assert "over the topic's limit" in listed[4].reason
    assert_every_message_validates(path)


@pytest.mark.parametrize("validate", ["all", "auto", "sample", "none"])
def test_an_over_limit_payload_is_never_written_whatever_validate(
    tmp_path: Path, validate: str,
) -> None:
    """A *valid* message over its topic's limit, in a small batch and in one large enough
    to make ``auto`` sample: counted too_large, listed, never written."""
    topic = tp.PATH_BLOCKED
    key = tp.key_for(NS, topic)
    big = tp.encode(af.PathBlocked(stamp_ns=WALL, reason="x" * topic.max_payload_bytes))
    assert len(big) > topic.max_payload_bytes
    path = tmp_path / f"{validate}.mcap"
    rec = Recorder(McapRecorder(path), validate=validate)  # type: ignore[arg-type]
    small = [ReceivedSample(key, big, topic.encoding, WALL),
             ReceivedSample(key, _valid("path/blocked", 1), topic.encoding, WALL + 1)]
    rec.record_batch(small)
    n = AUTO_ALL_BELOW + 50
    rec.record_batch([ReceivedSample(key, big if i % 10 == 0 else _valid("path/blocked", i),
                                     topic.encoding, WALL + 10 + i) for i in range(n)])
    rec.finish()
    n_big = 1 + (n + 9) // 10
    stats = read_stats(path)[key]
    assert (stats["too_large"], stats["invalid"], stats["written"]) == (n_big, 0, 2 + n - n_big)
    assert all(len(d) <= topic.max_payload_bytes for d in messages(path)[key])
    listed = rejected(path)
    assert len(listed) == n_big and {r.counted_as for r in listed} == {"too_large"}
    assert all(r.size_bytes == len(big) and r.head == big[:af.REJECTED_HEAD_BYTES]
               for r in listed)
    assert_every_message_validates(path)


def test_another_encoding_is_refused_even_unvalidated(tmp_path: Path) -> None:
    """``validate: none`` decodes nothing (on a JSON channel; a protobuf one is always
    decoded), but the encoding and the size are still the topic's or the sample is
    refused: the key's channel keeps its schema."""
    topic = tp.PATH_BLOCKED
    key = tp.key_for(NS, topic)
    path = tmp_path / "n.mcap"
    rec = Recorder(McapRecorder(path), validate="none")
    rec.record_batch([ReceivedSample(key, b"\x00\x01", "application/octet-stream", WALL),
                      ReceivedSample(key, b"{}", "application/json;antfield.Odometry", WALL),
                      ReceivedSample(key, _valid("path/blocked", 1), topic.encoding, WALL + 1)])
    rec.finish()
    assert file_channels(path)[key][0] == topic.schema_name
    assert messages(path)[key] == [_valid("path/blocked", 1)]
    stats = read_stats(path)[key]
    assert (stats["written"], stats["invalid"], stats["unchecked"]) == (1, 2, 1)
    assert [r.counted_as for r in rejected(path)] == ["invalid", "invalid"]


def test_a_diagnostics_record_is_bounded_whatever_was_sent(tmp_path: Path) -> None:
    """A 300 KB scan with a 10,000-character encoding and key: its listing holds at most
    64 bytes of it and fits the diagnostics topic's limit."""
    key = tp.key_for(NS, tp.SCAN)
    path = tmp_path / "b.mcap"
    rec = Recorder(McapRecorder(path))
    huge = b"\x07" * (300 * 1024)
    rec.record_batch([ReceivedSample(key, huge, "x" * 10_000, WALL),
                      ReceivedSample(f"{key}_{'k' * 10_000}", b"\x01", "\x01" * 10_000, WALL),
                      ReceivedSample(f"{key}_{'k' * 10_000}", b"{}", "application/json", WALL)])
    rec.finish()
    data = messages(path)[REJECTED_KEY]
    assert len(data) == 2  # the scan; the long key's second encoding
    for d in data:
        assert len(d) <= tp.RECORDER_REJECTED.max_payload_bytes
        r = tp.decode(tp.RECORDER_REJECTED, d)
        assert len(r.head) <= af.REJECTED_HEAD_BYTES
        assert len(r.key) <= af.REJECTED_TEXT_CHARS
        assert len(r.encoding) <= af.REJECTED_TEXT_CHARS
    first = json.loads(data[0])
    assert first["counted_as"] == "too_large" and first["size_bytes"] == len(huge)
    assert base64.b64decode(first["head"]) == huge[:af.REJECTED_HEAD_BYTES]


def test_keys_outside_the_registry_keep_their_first_samples_channel(tmp_path: Path) -> None:
    """A remapped key keeps its type from its encoding (validated and size-checked as that
    type), other JSON is schemaless, other bytes keep their encoding; a later sample of
    another encoding is refused and listed, as on a registered key."""
    path = tmp_path / "o.mcap"
    rec = Recorder(McapRecorder(path))
    remapped, plain, blob = (f"antfield/{NS}/scan_replayed", f"antfield/{NS}/custom",
                             f"antfield/{NS}/blob")
    scan_enc = tp.SCAN.encoding
    rec.record_batch([
        ReceivedSample(remapped, tp.encode(laser_scan(1)), scan_enc, WALL),
        ReceivedSample(remapped, b"{}", scan_enc, WALL + 1),  # not a scan
        ReceivedSample(remapped, b" " * (tp.SCAN.max_payload_bytes + 1), scan_enc, WALL + 2),
        ReceivedSample(remapped, b"{}", "application/json", WALL + 3),  # another encoding
        ReceivedSample(plain, b'{"stamp_ns": 7}', "application/json", WALL + 4),
        ReceivedSample(plain, b"\x00", "application/octet-stream", WALL + 5),
        ReceivedSample(blob, b"\x00\x01", "application/octet-stream", WALL + 6),
        ReceivedSample(blob, b"\x02", "application/octet-stream", WALL + 7),
    ])
    rec.finish()
    channels = file_channels(path)
    assert channels[remapped][0] == "foxglove.LaserScan"
    assert channels[plain] == ("", "", b"", "json")
    assert channels[blob] == ("", "", b"", "application/octet-stream")
    got = messages(path)
    assert got[remapped] == [tp.encode(laser_scan(1))]
    assert got[plain] == [b'{"stamp_ns": 7}'] and got[blob] == [b"\x00\x01", b"\x02"]
    stats = read_stats(path)
    assert (stats[remapped]["invalid"], stats[remapped]["too_large"]) == (2, 1)
    assert stats[plain]["invalid"] == 1
    assert [(r.key, r.counted_as) for r in rejected(path)] == [
        (remapped, "invalid"), (remapped, "too_large"), (remapped, "invalid"),
        (plain, "invalid")]
    assert_every_message_validates(path)


def test_the_diagnostics_channel_is_in_the_recorders_namespace(tmp_path: Path) -> None:
    """... and a key that only ever had junk has no channel at all, only its counts."""
    path = tmp_path / "ns.mcap"
    rec = open_recording(RecordingOptions(path=str(path)), namespace="r1")
    key = tp.key_for("r1", tp.CLOCK_CONTROL)
    rec.record_batch([ReceivedSample(key, b"junk", "application/octet-stream", WALL)])
    rec.finish()
    assert rec.rejected_key == "antfield/r1/recorder/rejected"
    assert set(file_channels(path)) == {rec.rejected_key}
    assert read_stats(path)[key]["invalid"] == 1


def test_junk_of_every_namespace_is_listed_in_one_diagnostics_channel(tmp_path: Path) -> None:
    """Recording every namespace, junk on two namespaces' keys and on a key outside the
    registry: one diagnostics channel (the default namespace's) lists every sample with its
    reason, cut to the bounded lengths; no junk key gets a channel."""
    path = tmp_path / "all.mcap"
    rec = open_recording(RecordingOptions(path=str(path)), namespace=None)
    batch = []
    for ns in ("a", "b"):
        for name in ("clock/control", "path/blocked"):
            topic = tp.TOPICS[name]
            batch += _junk(tp.key_for(ns, topic), topic, WALL)
    rec.record_batch(batch)
    report = rec.finish()
    assert set(file_channels(path)) == {REJECTED_KEY}
    listed = rejected(path)
    assert len(listed) == len(batch) == report.invalid + report.too_large
    assert [(r.key, r.size_bytes) for r in listed] == [(s.key, len(s.payload)) for s in batch]
    for r in listed:
        assert r.reason and len(r.reason) <= 2 * af.REJECTED_TEXT_CHARS
        assert len(r.head) <= af.REJECTED_HEAD_BYTES
    assert {r.counted_as for r in listed} == {"invalid", "too_large"}


# --- the node ---------------------------------------------------------------------------------


def test_the_node_counts_and_lists_what_it_refuses(tmp_path: Path) -> None:
    """Junk before the first valid message on the three topics of the issue, through the
    recorder node: one channel each with the registry schema, holding only the valid
    messages; node/status counts invalid and too_large per key; the report says so."""
    bus = InMemoryBus(NS)
    node = RecorderNode(bus, RecorderParams(path=str(tmp_path / "n.mcap"),
                                            status_period_s=10.0), name="rec")
    node.start()
    assert node.probe_ok
    names = ("clock/control", "path/blocked", "sim/truth")
    for name in names:
        topic = tp.TOPICS[name]
        for payload, enc, _ in JUNK:
            bus.publish_raw(bus.key(topic), payload, enc or topic.encoding)
        for i in range(3):
            bus.publish_raw(bus.key(topic), _valid(name, i), topic.encoding)
    n_large = sum(1 for *_, kind in JUNK if kind == "too_large")
    n_invalid = len(JUNK) - n_large
    deadline = time.monotonic() + 10.0
    while (node.recording_counters().get(f"written:{REJECTED_KEY}", 0) < 3 * len(JUNK)
           and time.monotonic() < deadline):
        time.sleep(0.02)
    status = node.status().counters
    assert status["too_large"] == 3 * n_large and status["invalid"] == 3 * n_invalid
    for name in names:
        key = bus.key(tp.TOPICS[name])
        assert status[f"invalid:{key}"] == n_invalid
        assert status[f"too_large:{key}"] == n_large
        assert status[f"written:{key}"] == 3
    node.close()
    report = node.report
    assert node.fatal is None and report is not None
    assert report.too_large == 3 * n_large
    assert any("too_large" in line for line in report.lines())
    assert report.as_dict()["too_large"] == 3 * n_large
    path = tmp_path / "n.mcap"
    got = messages(path)
    for name in names:
        topic = tp.TOPICS[name]
        assert got[bus.key(topic)] == [_valid(name, i) for i in range(3)]
        assert file_channels(path)[bus.key(topic)][0] == topic.schema_name
    assert len(rejected(path)) == 3 * len(JUNK)
    assert_every_message_validates(path)
    bus.close()
