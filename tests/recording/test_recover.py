"""recover(): truncated files, corrupt chunks, and a writer killed with SIGKILL."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Message

from stack.errors import RecordingError
from stack.recording.info import inspect
from stack.recording.reader import (
    NeedsRecovery,
    RecordedMessage,
    RecordScanner,
    ScannedChunk,
    iter_messages,
)
from stack.recording.recover import recover
from tests.helpers.recording import record, traffic

REPO = Path(__file__).resolve().parents[2]


def _file_order(path: Path) -> list[tuple[str, int, int, bytes]]:
    return [(m.topic, m.log_time_ns, m.publish_time_ns, m.data)
            for m in iter_messages(path, log_time_order=False)]


def _chunks(path: Path) -> list[tuple[int, int, int]]:
    """(start offset, end offset, message count) of every chunk of a complete file."""
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ends = {c.chunk_start_offset: c.chunk_start_offset + c.chunk_length
            for c in summary.chunk_indexes}
    out = []
    for item in RecordScanner(path):
        if isinstance(item, ScannedChunk):
            n = sum(1 for r in item.records or () if isinstance(r, Message))
            out.append((item.offset, ends[item.offset], n))
    return out


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("orig") / "run.mcap"
    record(path, traffic(3000, seed=11), chunk_size_bytes=8_192)
    return path


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_cut_file_needs_recovery_and_keeps_every_complete_chunk(
    original: Path, tmp_path: Path, seed: int
) -> None:
    data = original.read_bytes()
    cut_at = random.Random(seed).randrange(64, len(data) - 1)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:cut_at])

    info = inspect(cut)
    assert not info.complete and info.status == "needs recovery"
    assert info.problem is not None and "truncated" in info.problem
    with pytest.raises(NeedsRecovery, match="recover"):
        info.require_complete()
    with pytest.raises(NeedsRecovery, match=r"cut\.mcap"):
        list(iter_messages(cut))

    report = recover(cut, tmp_path / "fixed.mcap")
    fixed_info = inspect(tmp_path / "fixed.mcap")
    assert fixed_info.complete, fixed_info.problem
    in_complete_chunks = sum(n for _, end, n in _chunks(original) if end <= cut_at)
    assert report.messages_kept >= in_complete_chunks
    assert report.messages_without_channel == 0
    # Nothing corrupted or invented: the recovered messages are a prefix of the original.
    want = _file_order(original)
    got = _file_order(tmp_path / "fixed.mcap")
    assert len(got) == report.messages_kept == fixed_info.message_count
    assert got == want[: len(got)]


def _corrupt_chunk(src: Path, dst: Path, which: int, at_start: bool) -> tuple[int, int]:
    """Flip bytes inside chunk ``which``'s compressed data; return (offset, messages in it)."""
    chunks = _chunks(src)
    start, end, n = chunks[which]
    data = bytearray(src.read_bytes())
    where = start + 60 if at_start else (start + end) // 2  # past the chunk header fields
    for i in range(where, where + 8):
        data[i] ^= 0xA5
    dst.write_bytes(bytes(data))
    return start, n


@pytest.mark.parametrize(("which", "at_start"), [(5, False), (0, False), (7, True)])
def test_corrupt_chunk_is_reported_and_the_rest_is_recovered(
    original: Path, tmp_path: Path, which: int, at_start: bool
) -> None:
    bad = tmp_path / "bad.mcap"
    offset, lost = _corrupt_chunk(original, bad, which, at_start)

    info = inspect(bad)
    assert not info.complete
    assert [(c.index, c.offset) for c in info.corrupt_chunks] == [(which, offset)]
    assert info.problem is not None and f"chunk {which} at byte {offset}" in info.problem
    with pytest.raises(NeedsRecovery):
        list(iter_messages(bad))

    report = recover(bad, tmp_path / "fixed.mcap")
    assert [(c.index, c.offset, c.messages) for c in report.skipped_chunks] == [
        (which, offset, lost)
    ]
    assert report.messages_lost == lost
    assert f"skipped chunk {which} at byte {offset}" in report.summary()
    want = _file_order(original)
    start = sum(n for _, _, n in _chunks(original)[:which])
    assert _file_order(tmp_path / "fixed.mcap") == want[:start] + want[start + lost:]
    assert inspect(tmp_path / "fixed.mcap").complete


def test_recovering_a_complete_file_keeps_everything(original: Path, tmp_path: Path) -> None:
    report = recover(original, tmp_path / "copy.mcap")
    assert report.was_complete and not report.skipped_chunks and report.messages_lost == 0
    assert _file_order(tmp_path / "copy.mcap") == _file_order(original)
    with (tmp_path / "copy.mcap").open("rb") as f:
        names = [m.name for m in make_reader(f).iter_metadata()]
    assert {"antfield.recording", "antfield.stats", "antfield.recovery"} <= set(names)


def test_recover_refuses_to_overwrite(original: Path, tmp_path: Path) -> None:
    (tmp_path / "out.mcap").write_bytes(b"x")
    with pytest.raises(RecordingError, match="exists already"):
        recover(original, tmp_path / "out.mcap")
    with pytest.raises(RecordingError, match="other than the source"):
        recover(original, original, overwrite=True)


def test_recover_refuses_a_file_that_is_not_mcap(tmp_path: Path) -> None:
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(RecordingError, match="not an MCAP file"):
        recover(tmp_path / "junk.mcap", tmp_path / "out.mcap")


_CHILD = """
import json, sys, time
from stack.recording.writer import McapRecorder
schema = json.dumps({"title": "Count", "type": "object"}).encode()
rec = McapRecorder(sys.argv[1])  # default chunk size and flush interval
print("ready", flush=True)
i = 0
while True:
    now = time.time_ns()
    rec.write_message("antfield/test/count", "Count", schema, "json",
                      json.dumps({"i": i, "stamp_ns": now}).encode(), now, now)
    i += 1
    if i % 20 == 0:
        time.sleep(0.001)
"""


def test_sigkilled_writer_loses_at_most_the_last_second(tmp_path: Path) -> None:
    path = tmp_path / "crash.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(2.5)
        killed_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
    assert proc.returncode == -signal.SIGKILL

    assert not inspect(path).complete
    report = recover(path, tmp_path / "fixed.mcap")
    got: list[RecordedMessage] = list(iter_messages(tmp_path / "fixed.mcap"))
    counters = [json.loads(m.data)["i"] for m in got]
    assert counters == list(range(len(counters)))  # no gaps, nothing corrupted
    assert len(counters) > 1000
    assert report.skipped_chunks == ()
    lost_window_s = (killed_ns - got[-1].log_time_ns) / 1e9
    assert lost_window_s < 1.0, f"lost the last {lost_window_s:.2f} s"
