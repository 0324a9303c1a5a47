"""A full disk: the recording is cut back to its last whole record, closed with its summary
(readable), and one error names the file and the bytes written; nothing tracebacks.

The unit tests put a small simulated disk under the writer (``open_output`` and the summary
reserve share its capacity; a file's size counts, truncating frees); the last ones use a
real 2 MB tmpfs when it can be mounted (root), else they are skipped.
"""

from __future__ import annotations

import errno
import io
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

import stack.recording.writer as writer_module
from stack.messages import antfield as af
from stack.nodes.recorder import EXIT_RECORDING_FAILED, RecorderNode, RecorderParams
from stack.recording import inspect, iter_messages, read_stats, recover
from stack.recording.writer import McapRecorder, StorageFailed
from stack.transport.config import TransportConfig
from stack.transport.memory import InMemoryBus
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port
from tests.helpers.recorder import laser_scan
from tests.helpers.recording import schema_bytes, traffic

ROOT = Path(__file__).resolve().parents[2]
ENOSPC = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class Disk:
    """A file system of ``capacity`` bytes: the recording files' sizes and the reserve."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.files: list[Path] = []
        self.reserved = 0
        self.stuck = False
        """Once full, stay full (another writer takes what a truncation frees)."""
        self.refusals = 0

    def used(self) -> int:
        return self.reserved + sum(p.stat().st_size for p in self.files if p.exists())

    def room(self) -> int:
        return 0 if self.stuck and self.refusals else max(0, self.capacity - self.used())

    def refuse(self) -> OSError:
        self.refusals += 1
        return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


class DiskFile(io.FileIO):
    """A real file whose growth the :class:`Disk` limits: a short write at the edge, then
    ENOSPC, as write(2) does."""

    disk: Disk

    def write(self, data: object) -> int:
        view = memoryview(data)  # type: ignore[arg-type]
        grow = max(0, self.tell() + len(view) - os.fstat(self.fileno()).st_size)
        room = self.disk.room()
        if grow and room <= 0:
            raise self.disk.refuse()
        if grow > room:
            view = view[: len(view) - (grow - room)]
        return int(super().write(view))


class DiskReserve:
    """The writer's summary reserve, held on the :class:`Disk`."""

    disk: Disk

    def __init__(self, folder: Path) -> None:
        self.size = 0

    def ensure(self, n: int) -> None:
        if n <= self.size:
            return
        if self.disk.room() < n - self.size:
            raise self.disk.refuse()
        self.disk.reserved += n - self.size
        self.size = n

    def release(self) -> None:
        self.disk.reserved -= self.size
        self.size = 0


@pytest.fixture
def small_disk(monkeypatch: pytest.MonkeyPatch) -> Iterator[Disk]:
    disk = Disk(200_000)

    def open_output(path: Path) -> DiskFile:
        disk.files.append(path)
        return DiskFile(path, "wb")

    DiskFile.disk = disk
    DiskReserve.disk = disk
    monkeypatch.setattr(writer_module, "open_output", open_output)
    monkeypatch.setattr(writer_module, "_Reserve", DiskReserve)
    yield disk


def _fill(rec: McapRecorder, n: int = 20_000) -> StorageFailed:
    for i, m in enumerate(traffic(n, seed=3)):
        try:
            rec.write_message(m.topic, m.schema_name, schema_bytes(m.schema_name), "json",
                              m.data, m.log_time_ns, m.publish_time_ns)
        except StorageFailed as err:
            assert i > 100
            return err
    raise AssertionError("the disk never filled")


def test_a_full_disk_closes_the_file_with_its_summary_and_names_path_and_bytes(
    tmp_path: Path, small_disk: Disk
) -> None:
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, chunk_size_bytes=16_384, background_flush=False)
    err = _fill(rec)
    size = path.stat().st_size
    assert err.readable and err.bytes_written == size and 0 < size <= small_disk.capacity
    assert str(path) in str(err) and f"after {size:,} bytes" in str(err)
    assert "No space left on device" in str(err) and "readable" in str(err)
    info = inspect(path)
    assert info.complete and info.message_count == err.messages > 100
    assert len(list(iter_messages(path))) == err.messages
    stats = read_stats(path)
    assert sum(s["written"] for s in stats.values()) == err.messages
    assert sum(s["dropped"] for s in stats.values()) > 0  # the chunk cut off
    assert rec.failed is err
    with pytest.raises(StorageFailed) as again:  # every later call: the same error
        rec.write_message("antfield/robot/scan", "foxglove.LaserScan",
                          schema_bytes("foxglove.LaserScan"), "json", b"{}", 1, 1)
    assert again.value is err
    with pytest.raises(StorageFailed):
        rec.finish()
    rec.finish()  # and then it is finished


def test_a_disk_that_stays_full_leaves_the_last_whole_record_for_recover(
    tmp_path: Path, small_disk: Disk, monkeypatch: pytest.MonkeyPatch
) -> None:
    class NoReserve(DiskReserve):
        def ensure(self, n: int) -> None:
            pass

    monkeypatch.setattr(writer_module, "_Reserve", NoReserve)
    small_disk.stuck = True
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, chunk_size_bytes=16_384, background_flush=False)
    err = _fill(rec)
    assert not err.readable and f"antfield recover {path}" in str(err)
    assert err.bytes_written == path.stat().st_size
    info = inspect(path)
    assert not info.complete
    report = recover(path, tmp_path / "fixed.mcap")
    assert report.messages_kept == err.messages > 100
    assert inspect(tmp_path / "fixed.mcap").complete


@pytest.mark.parametrize("refused", ["create", "header"])
def test_a_split_file_that_cannot_start_is_removed_and_the_ones_before_stay_complete(
    tmp_path: Path, small_disk: Disk, monkeypatch: pytest.MonkeyPatch, refused: str
) -> None:
    small_disk.capacity = 10_000_000
    full = Disk(0)

    def open_output(path: Path) -> DiskFile:
        if not path.name.endswith("_002.mcap"):
            small_disk.files.append(path)
            return DiskFile(path, "wb")
        if refused == "create":
            raise ENOSPC
        f = DiskFile(path, "wb")
        f.disk = full  # the header does not fit
        return f

    monkeypatch.setattr(writer_module, "open_output", open_output)
    rec = McapRecorder(tmp_path / "run.mcap", chunk_size_bytes=8_192, max_size_bytes=30_000,
                       background_flush=False)
    with pytest.raises(StorageFailed) as failed:
        for m in traffic(5_000, seed=4):
            rec.write_message(m.topic, m.schema_name, schema_bytes(m.schema_name), "json",
                              m.data, m.log_time_ns, m.publish_time_ns)
    assert [p.name for p in rec.paths] == ["run_000.mcap", "run_001.mcap"]
    assert all(inspect(p).complete for p in rec.paths)
    assert not (tmp_path / "run_002.mcap").exists()
    assert str(failed.value).startswith(f"{tmp_path / 'run_002.mcap'}: cannot ")
    assert str(failed.value).endswith(f"the files before it are complete: {rec.paths[-1]}")
    with pytest.raises(StorageFailed):
        rec.finish()


def test_the_recorder_node_stops_at_once_with_one_error_and_exit_3(
    tmp_path: Path, small_disk: Disk
) -> None:
    bus = InMemoryBus("robot")
    path = tmp_path / "rec.mcap"
    node = RecorderNode(bus, RecorderParams(path=str(path), status_period_s=10.0,
                                            compression="none", chunk_size_kb=16), name="rec")
    node.start()
    deadline = time.monotonic() + 30.0
    i = 0
    while not node.stopping and time.monotonic() < deadline:
        bus.publish("scan", laser_scan(i))
        bus.publish("cmd_vel", af.VelocityCommand(stamp_ns=i, vx=0.1))
        i += 1
        if i % 200 == 0:
            time.sleep(0.01)  # let the writer thread drain
    assert node.stopping, "the recorder did not stop on the full disk"
    node.close()
    assert node.storage_failed and node.fatal is not None
    assert node.fatal.startswith(f"recording failed: {path}: cannot write: No space left")
    assert node.report is not None and node.report.written > 0
    assert inspect(path).complete
    assert EXIT_RECORDING_FAILED == 3


# --- a real full disk: a 2 MB tmpfs ------------------------------------------------------------


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Path]:
    where = tmp_path / "tmpfs"
    where.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(where)],
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as err:
        pytest.skip(f"cannot mount a tmpfs: {err}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=10)


def test_antfield_record_onto_a_full_disk_one_line_and_a_readable_file(tmpfs: Path) -> None:
    out = tmpfs / "run.mcap"
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "record", "-o", str(out), "--listen", endpoint,
         "--cfg", "connect/endpoints:[]", "--compression", "none", "--namespace", "robot"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready = threading.Event()
    stdout: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            stdout.append(line)
            if line.startswith("antfield-recorder ready"):
                ready.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    bus = ZenohBus(TransportConfig(connect=(endpoint,), listen=()), "robot")
    try:
        assert ready.wait(30.0), stdout
        deadline = time.monotonic() + 60.0
        i = 0
        while proc.poll() is None and time.monotonic() < deadline:
            for _ in range(100):
                bus.publish("scan", laser_scan(i))
                i += 1
            time.sleep(0.005)
        code = proc.wait(20.0)
    finally:
        bus.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    assert proc.stderr is not None
    stderr = proc.stderr.read()
    reader.join(5.0)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert code == EXIT_RECORDING_FAILED, (code, stderr[-2000:])
    assert len(lines) == 1 and "Traceback" not in stderr, stderr[-2000:]
    assert lines[0].startswith(f"recorder: error: recording failed: {out}: cannot write: "
                               "No space left on device after "), lines[0]
    assert "bytes" in lines[0] and "readable" in lines[0]
    info = subprocess.run([sys.executable, "-m", "tools.cli", "info", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count > 1000
    stats = read_stats(out)
    assert stats["antfield/robot/scan"]["written"] == sum(
        1 for m in iter_messages(out) if m.topic == "antfield/robot/scan")
    assert json.dumps(stats)  # counters are plain ints
