"""McapRecorder and iter_messages: round trip, schema refusal, splitting, stats, flushing."""

from __future__ import annotations

import json
import time
from collections import defaultdict
from pathlib import Path

import pytest
from mcap.reader import make_reader

from stack.errors import RecordingError
from stack.recording.reader import (
    RecordScanner,
    ScannedChunk,
    first_messages,
    iter_messages,
    latched_messages,
    read_stats,
)
from stack.recording.writer import (
    McapRecorder,
    RecorderFinished,
    SchemaChanged,
    TimeOffset,
)
from tests.helpers.recording import T0_NS, TOPIC_SCHEMAS, Sent, record, schema_bytes, traffic

MAP = "antfield/robot/map"
SCAN = "antfield/robot/scan"


def _by_topic(messages: list[Sent]) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = defaultdict(list)
    for m in messages:
        out[m.topic].append(m.data)
    return out


def test_round_trip_is_byte_identical_in_order_per_topic(tmp_path: Path) -> None:
    sent = traffic(2000, seed=1)
    path = tmp_path / "run.mcap"
    record(path, sent, chunk_size_bytes=16_384)
    got = list(iter_messages(path))
    assert len(got) == len(sent)
    assert [g.log_time_ns for g in got] == sorted(g.log_time_ns for g in got)
    got_by_topic: dict[str, list[bytes]] = defaultdict(list)
    for g in got:
        assert g.schema_name == TOPIC_SCHEMAS[g.topic]
        assert g.message_encoding == "json"
        assert isinstance(g.log_time_ns, int) and isinstance(g.publish_time_ns, int)
        got_by_topic[g.topic].append(g.data)
    assert got_by_topic == _by_topic(sent)
    assert [(g.log_time_ns, g.publish_time_ns) for g in got] == [
        (s.log_time_ns, s.publish_time_ns) for s in sent
    ]


def test_file_has_one_jsonschema_channel_per_topic_and_a_summary(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, traffic(300, seed=2))
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 300
    assert sorted(c.topic for c in summary.channels.values()) == sorted(TOPIC_SCHEMAS)
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "json"
        assert schema.encoding == "jsonschema"
        assert schema.name == TOPIC_SCHEMAS[channel.topic]
        assert json.loads(schema.data)["title"] == schema.name
    assert summary.chunk_indexes and all(c.message_index_offsets for c in summary.chunk_indexes)
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_compressions(tmp_path: Path, compression: str) -> None:
    sent = traffic(200, seed=3)
    path = tmp_path / "run.mcap"
    record(path, sent, compression=compression, chunk_size_bytes=4096)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    expected = "" if compression == "none" else "lz4"
    assert {c.compression for c in summary.chunk_indexes} == {expected}
    assert [g.data for g in iter_messages(path)] == [s.data for s in sent]


def test_unknown_compression_is_refused(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="unknown compression 'brotli'"):
        McapRecorder(tmp_path / "x.mcap", compression="brotli")


def test_schema_change_is_refused(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "run.mcap") as rec:
        rec.write_message(SCAN, "foxglove.LaserScan", schema_bytes("a"), "json", b"{}",
                          T0_NS, T0_NS)
        with pytest.raises(SchemaChanged, match="topic 'antfield/robot/scan'"):
            rec.write_message(SCAN, "foxglove.PointCloud", schema_bytes("a"), "json", b"{}",
                              T0_NS + 1, T0_NS + 1)
        with pytest.raises(SchemaChanged, match=r"run\.mcap"):
            rec.write_message(SCAN, "foxglove.LaserScan", schema_bytes("b"), "json", b"{}",
                              T0_NS + 2, T0_NS + 2)
        with pytest.raises(SchemaChanged):
            rec.write_message(SCAN, "foxglove.LaserScan", schema_bytes("a"), "cbor", b"{}",
                              T0_NS + 3, T0_NS + 3)
        rec.write_message(SCAN, "foxglove.LaserScan", schema_bytes("a"), "json", b"{}",
                          T0_NS + 4, T0_NS + 4)
    assert [m.log_time_ns for m in iter_messages(tmp_path / "run.mcap")] == [T0_NS, T0_NS + 4]


def test_finish_is_idempotent_and_closes_the_recorder(tmp_path: Path) -> None:
    rec = McapRecorder(tmp_path / "run.mcap")
    rec.write_message(SCAN, "S", b"", "json", b"{}", T0_NS, T0_NS)
    rec.finish()
    rec.finish()
    with pytest.raises(RecorderFinished):
        rec.write_message(SCAN, "S", b"", "json", b"{}", T0_NS, T0_NS)
    assert len(list(iter_messages(tmp_path / "run.mcap"))) == 1


def test_existing_file_is_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="exists already, not overwriting"):
        McapRecorder(path)
    assert path.read_bytes() == b"precious"


def test_bad_times_are_refused(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "run.mcap") as rec:
        with pytest.raises(RecordingError, match="log_time_ns"):
            rec.write_message(SCAN, "S", b"", "json", b"{}", -1, 0)
        with pytest.raises(RecordingError, match="publish_time_ns"):
            rec.write_message(SCAN, "S", b"", "json", b"{}", 0, 1.5)  # type: ignore[arg-type]


def _split_traffic(seed: int) -> list[Sent]:
    """A map every 150 messages among scans and odometry."""
    base = traffic(900, seed=seed, topics=[SCAN, "antfield/robot/odom"])
    out: list[Sent] = []
    for i, m in enumerate(base):
        if i % 150 == 0:
            body = json.dumps({"map_version": i // 150, "cells": "A" * 200}).encode()
            out.append(Sent(MAP, TOPIC_SCHEMAS[MAP], body, m.log_time_ns - 1, m.log_time_ns - 1))
        out.append(m)
    return out


def test_split_by_size_starts_every_file_with_the_latched_messages(tmp_path: Path) -> None:
    sent = _split_traffic(seed=4)
    rec = record(tmp_path / "run.mcap", sent, max_size_bytes=12_000, chunk_size_bytes=2_000,
                 latched_topics=[MAP])
    paths = rec.paths
    assert len(paths) >= 4
    assert [p.name for p in paths[:3]] == ["run_000.mcap", "run_001.mcap", "run_002.mcap"]
    maps = [m for m in sent if m.topic == MAP]
    for path in paths[1:]:
        in_file = list(iter_messages(path, log_time_order=False))
        assert in_file[0].topic == MAP
        # The re-written copy is the last map sent before this file's first other message.
        first_other = next(m for m in in_file if m.topic != MAP)
        expected = [m for m in maps if m.log_time_ns < first_other.log_time_ns][-1]
        assert in_file[0].data == expected.data
        assert in_file[0].publish_time_ns == expected.publish_time_ns
        assert first_messages(path, [MAP])[MAP].data == expected.data
    # Merged, the copies are dropped: exactly what was sent, per topic and in order.
    merged = list(iter_messages(paths))
    merged_sent = [Sent(m.topic, m.schema_name, m.data, 0, 0) for m in merged]
    assert _by_topic(merged_sent) == _by_topic(sent)
    with_copies = list(iter_messages(paths, skip_repeated_latched=False))
    assert len(with_copies) == len(sent) + len(paths) - 1


def test_split_by_duration_names_files_and_bounds_their_span(tmp_path: Path) -> None:
    sent = traffic(1000, seed=5)
    max_ns = 200_000_000  # 0.2 s of log time; traffic is ~1.1 ms apart
    rec = record(tmp_path / "d.mcap", sent, max_duration_ns=max_ns)
    paths = rec.paths
    assert len(paths) >= 5
    assert all(p.name == f"d_{i:03d}.mcap" for i, p in enumerate(paths))
    total = 0
    for path in paths:
        times = [m.log_time_ns for m in iter_messages(path)]
        assert times[-1] - times[0] < max_ns
        total += len(times)
    assert total == len(sent)


def test_metadata_attachments_and_stats_in_every_split_file(tmp_path: Path) -> None:
    sent = traffic(400, seed=6)
    rec = McapRecorder(tmp_path / "m.mcap", max_duration_ns=150_000_000)
    with rec:
        rec.add_metadata("antfield.launch", {"file": "demo.yaml", "git": "abc123"})
        rec.add_attachment("demo.yaml", "application/yaml", b"nodes: []\n")
        for m in sent:
            rec.write_message(m.topic, m.schema_name, schema_bytes(m.schema_name), "json", m.data,
                              m.log_time_ns, m.publish_time_ns)
        rec.count_dropped(SCAN, 3)
        rec.count_invalid("antfield/robot/odom")
    assert len(rec.paths) >= 2
    for path in rec.paths:
        with path.open("rb") as f:
            reader = make_reader(f)
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
            attachments = [(a.name, a.media_type, a.data) for a in reader.iter_attachments()]
        assert meta["antfield.launch"] == {"file": "demo.yaml", "git": "abc123"}
        assert meta["antfield.recording"]["recording_id"] == rec.recording_id
        assert attachments == [("demo.yaml", "application/yaml", b"nodes: []\n")]
    final = read_stats(rec.paths[-1])
    stats = rec.stats()
    assert final == {t: s.as_dict() for t, s in stats.items()}
    assert final[SCAN]["dropped"] == 3 and final["antfield/robot/odom"]["invalid"] == 1
    assert sum(s.written for s in stats.values()) == len(sent)
    assert stats[SCAN].written == sum(1 for m in sent if m.topic == SCAN)


def test_time_filters_merge_and_latched_helpers(tmp_path: Path) -> None:
    a = traffic(300, seed=7)
    b = [Sent(m.topic, m.schema_name, m.data, m.log_time_ns + 500_000, m.publish_time_ns)
         for m in traffic(300, seed=8)]
    record(tmp_path / "a.mcap", a)
    record(tmp_path / "b.mcap", b)
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    merged = list(iter_messages(paths))
    assert len(merged) == 600
    assert [m.log_time_ns for m in merged] == sorted(m.log_time_ns for m in a + b)
    start, end = a[50].log_time_ns, a[120].log_time_ns
    window = list(iter_messages(paths, topics=[SCAN], start_time=start, end_time=end))
    expected = sorted(m.log_time_ns for m in a + b
                      if m.topic == SCAN and start <= m.log_time_ns < end)
    assert [m.log_time_ns for m in window] == expected
    assert [m.log_time_ns for m in iter_messages(paths, topics=SCAN)] == sorted(
        m.log_time_ns for m in a + b if m.topic == SCAN
    )
    at = a[200].log_time_ns
    last = latched_messages(paths, [SCAN, MAP], at_time=at)
    want = max((m for m in a + b if m.topic == SCAN and m.log_time_ns < at),
               key=lambda m: m.log_time_ns)
    assert last[SCAN].data == want.data
    with pytest.raises(RecordingError, match="before start_time"):
        list(iter_messages(paths, start_time=10, end_time=5))


def test_idle_recorder_flushes_within_a_second(tmp_path: Path) -> None:
    """Messages written then left idle reach the file in complete chunks without any further
    call: the background flush closes the chunk."""
    path = tmp_path / "idle.mcap"
    rec = McapRecorder(path, flush_interval_s=0.3)
    try:
        for i in range(10):
            rec.write_message(SCAN, "S", b"", "json", b'{"i": %d}' % i, T0_NS + i, T0_NS + i)
        deadline = time.monotonic() + 1.0
        count = 0
        while time.monotonic() < deadline and count < 10:
            time.sleep(0.05)
            count = sum(
                sum(1 for r in item.records or () if type(r).__name__ == "Message")
                for item in RecordScanner(path) if isinstance(item, ScannedChunk)
            )
        assert count == 10
    finally:
        rec.finish()


def test_time_offset_maps_sim_time_to_wall_clock() -> None:
    wall = 1_750_000_000_000_000_000
    offset = TimeOffset.sim_to_wall(sim_start_ns=2_000_000, wall_start_ns=wall)
    assert offset.apply(2_000_000) == wall
    assert offset.apply(3_000_000) == wall + 1_000_000
    assert not TimeOffset.is_wall_clock(3_000_000)
    assert TimeOffset.is_wall_clock(offset.apply(0))
