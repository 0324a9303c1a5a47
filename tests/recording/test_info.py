"""inspect() and format_info(): contents, rates, and complete / needs-recovery verdicts."""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from stack.recording.info import format_info, inspect
from stack.recording.reader import NeedsRecovery
from stack.recording.writer import McapRecorder
from tests.helpers.recording import T0_NS, TOPIC_SCHEMAS, record, schema_bytes, traffic

SCAN = "antfield/robot/scan"
ODOM = "antfield/robot/odom"


def _rated(path: Path) -> None:
    """scan at 10 Hz and odom at 50 Hz for 10 s, plus metadata and an attachment."""
    with McapRecorder(path) as rec:
        rec.add_metadata("antfield.launch", {"file": "demo.yaml"})
        rec.add_attachment("demo.yaml", "application/yaml", b"nodes: []\n" * 10)
        events = [(T0_NS + k * 100_000_000, SCAN) for k in range(101)]
        events += [(T0_NS + k * 20_000_000, ODOM) for k in range(501)]
        for t, topic in sorted(events):
            name = TOPIC_SCHEMAS[topic]
            rec.write_message(topic, name, schema_bytes(name), "json", b'{"t": %d}' % t, t, t)
        rec.count_dropped(SCAN, 2)


def test_complete_file_is_described(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    _rated(path)
    info = inspect(path)
    assert info.complete and info.status == "complete" and info.problem is None
    info.require_complete()
    assert info.message_count == 602
    assert info.start_ns == T0_NS and info.end_ns == T0_NS + 10_000_000_000
    assert info.duration_ns == 10_000_000_000
    topics = {t.topic: t for t in info.topics}
    assert topics[SCAN].message_count == 101
    assert topics[SCAN].frequency_hz == pytest.approx(10.0)
    assert topics[ODOM].frequency_hz == pytest.approx(50.0)
    assert topics[SCAN].schema_name == "foxglove.LaserScan"
    assert topics[SCAN].schema_encoding == "jsonschema"
    assert topics[ODOM].message_encoding == "json"
    assert set(info.compression) == {"zstd"} and info.chunk_count >= 1
    assert info.library.startswith("antfield/")
    names = [name for name, _ in info.metadata]
    assert names[-1] == "antfield.stats" and "antfield.launch" in names
    stats = dict(info.metadata)["antfield.stats"]
    assert '"dropped": 2' in stats[SCAN]
    assert [(a.name, a.media_type, a.size_bytes) for a in info.attachments] == [
        ("demo.yaml", "application/yaml", 100)
    ]

    text = format_info(info)
    assert "status:      complete" in text
    assert "duration:    10.000 s" in text
    assert SCAN in text and "10.00 Hz" in text and "foxglove.LaserScan [jsonschema] json" in text
    assert "demo.yaml" in text and "zstd" in text


def test_truncated_file_needs_recovery_with_a_clear_reason(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, traffic(1500, seed=21), chunk_size_bytes=8_192)
    data = path.read_bytes()
    cut_at = random.Random(21).randrange(len(data) // 4, len(data) - 1)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])
    info = inspect(cut)
    assert not info.complete and info.status == "needs recovery"
    assert info.problem is not None
    assert f"of {cut_at}" in info.problem and "no footer or summary" in info.problem
    assert 0 < info.message_count < 1500
    text = format_info(info)
    assert "NEEDS RECOVERY" in text and f"antfield recover {cut}" in text
    with pytest.raises(NeedsRecovery, match=r"truncated at byte \d+"):
        info.require_complete()


def test_missing_closing_magic_is_not_complete(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, traffic(100, seed=22))
    cut = tmp_path / "nomagic.mcap"
    cut.write_bytes(path.read_bytes()[:-3])
    info = inspect(cut)
    assert not info.complete and info.problem is not None and "magic" in info.problem
    assert info.message_count == 100


def test_summary_crc_mismatch_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    record(path, traffic(100, seed=23))
    data = bytearray(path.read_bytes())
    data[-40] ^= 0xFF  # inside the summary section, just before the footer
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    info = inspect(bad)
    assert not info.complete and info.problem is not None
    assert "summary CRC" in info.problem or "unreadable" in info.problem


def test_not_an_mcap_file(tmp_path: Path) -> None:
    path = tmp_path / "junk.mcap"
    path.write_bytes(b"hello world, definitely not mcap")
    info = inspect(path)
    assert not info.complete and info.problem == "not an MCAP file (bad magic at byte 0)"
    assert info.message_count == 0 and info.start_ns is None


def test_empty_recording(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    McapRecorder(path).finish()
    info = inspect(path)
    assert info.complete and info.message_count == 0 and info.duration_ns == 0
    assert "messages:    0" in format_info(info)
