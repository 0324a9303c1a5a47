"""A record whose length field says more than the file holds is refused before it is read:
mcap's reader allocated the declared length (up to its 4 GiB limit) first, so a 13 KB file
with one damaged summary record cost 2 GB (found by ``antfield bench fuzz``). So is a chunk
declaring more uncompressed bytes than its data can hold or than the limit allows (issue
14): crafted files, never an allocation of what they claim."""

from __future__ import annotations

import io
import random
import struct
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import lz4.frame
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, DataEnd, Footer, Header

from stack.errors import RecordingError
from stack.recording.info import inspect
from stack.recording.reader import (
    MAX_CHUNK_BYTES_ENV,
    MCAP_MAGIC,
    ChunkTooLarge,
    NeedsRecovery,
    RecordScanner,
    ScannedChunk,
    iter_messages,
    read_stats,
)
from stack.recording.recover import recover
from stack.recording.replay import recording_span
from tests.helpers.recording import record, traffic
from tools.cli import main as cli

FOOTER_TAIL = 20 + 8
"""The footer's body (summary_start, summary_offset_start, crc) and the closing magic."""


def _damaged(tmp_path: Path) -> Path:
    """A good recording whose first summary record claims 2**31 bytes."""
    path = tmp_path / "r.mcap"
    record(path, traffic(50, seed=3), background_flush=False, reserve=False)
    data = bytearray(path.read_bytes())
    summary_start = struct.unpack_from("<Q", data, len(data) - FOOTER_TAIL)[0]
    assert 0 < summary_start < len(data)
    struct.pack_into("<Q", data, summary_start + 1, 2**31)
    path.write_bytes(bytes(data))
    return path


@pytest.mark.parametrize("read", [
    lambda p: read_stats(p),
    lambda p: recording_span([p]),
    lambda p: list(iter_messages([p, p])),  # two files: the latched-topic identity reads too
])
def test_a_record_longer_than_its_file_is_refused_unread(
        tmp_path: Path, read: Callable[[Path], object]) -> None:
    path = _damaged(tmp_path)
    tracemalloc.start()
    try:
        with pytest.raises(NeedsRecovery, match=r"r\.mcap"):
            read(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 16 * 2**20, f"{peak / 2**20:.0f} MiB allocated for a {path.stat().st_size} B file"


# --- chunks: the declared uncompressed size is bounded before anything is decompressed ---

GIB2 = 2**31


def _chunk_offsets(path: Path) -> list[int]:
    return [c.offset for c in RecordScanner(path) if isinstance(c, ScannedChunk)]


def _declaring(tmp_path: Path, size: int, n: int = 400) -> tuple[Path, int]:
    """A good recording of several chunks whose second chunk declares ``size`` bytes."""
    path = tmp_path / "c.mcap"
    record(path, traffic(n, seed=5), background_flush=False, reserve=False,
           chunk_size_bytes=4096)
    offsets = _chunk_offsets(path)
    assert len(offsets) >= 3
    data = bytearray(path.read_bytes())
    struct.pack_into("<Q", data, offsets[1] + 9 + 16, size)  # start, end, then the size
    path.write_bytes(bytes(data))
    return path, offsets[1]


def _bounded(read: Callable[[], object]) -> int:
    """Peak bytes Python allocated while ``read`` ran."""
    tracemalloc.start()
    try:
        read()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_chunk_declaring_2_gib_is_refused_unread_by_every_reader(tmp_path: Path) -> None:
    path, offset = _declaring(tmp_path, GIB2)
    size = path.stat().st_size

    def read() -> None:
        with pytest.raises(NeedsRecovery, match=rf"c\.mcap at byte {offset}: chunk declares "
                                                r"2,147,483,648 bytes uncompressed from"):
            list(iter_messages(path))

    assert _bounded(read) < 16 * 2**20, f"for a {size} B file"
    info = inspect(path)  # the scanner: a damaged chunk, named
    assert not info.complete and f"at byte {offset}" in (info.problem or "")
    assert "more than zstd can expand them to" in (info.problem or "")
    out = tmp_path / "fixed.mcap"
    report = recover(path, out)  # the other chunks are kept
    assert [c.offset for c in report.skipped_chunks] == [offset]
    assert report.chunks_kept == len(_chunk_offsets(path)) - 1
    assert inspect(out).complete and list(iter_messages(out))


def test_a_size_its_frame_contradicts_is_damage(tmp_path: Path) -> None:
    """Within what zstd could expand the data to, but not what its frame says."""
    path, offset = _declaring(tmp_path, 5000)
    with pytest.raises(NeedsRecovery, match=rf"at byte {offset}: .*zstd frame says"):
        list(iter_messages(path))


def test_a_plausible_chunk_over_the_limit_is_one_line_naming_file_offset_and_limit(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """An intact file read with a limit below its chunks: ChunkTooLarge (not damage: recover
    refuses too, writing nothing, rather than dropping a whole chunk)."""
    path = tmp_path / "ok.mcap"
    record(path, traffic(200, seed=6), background_flush=False, reserve=False,
           chunk_size_bytes=4096)
    first = _chunk_offsets(path)[0]
    monkeypatch.setenv(MAX_CHUNK_BYTES_ENV, "1000")
    line = rf"ok\.mcap at byte {first}: chunk declares [\d,]+ bytes uncompressed, over the " \
           rf"limit of 1,000 bytes; set {MAX_CHUNK_BYTES_ENV} higher to read it"
    with pytest.raises(ChunkTooLarge, match=line):
        list(iter_messages(path))
    with pytest.raises(ChunkTooLarge, match=line):
        inspect(path)
    with pytest.raises(ChunkTooLarge, match=line):
        recover(path, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()
    assert cli(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"at byte {first}" in err[0] and "1,000 bytes" in err[0]
    monkeypatch.setenv(MAX_CHUNK_BYTES_ENV, "lots")
    with pytest.raises(RecordingError, match=rf"{MAX_CHUNK_BYTES_ENV}='lots': expected"):
        list(iter_messages(path))
    monkeypatch.delenv(MAX_CHUNK_BYTES_ENV)
    assert len(list(iter_messages(path))) == 200


def _hand_built(path: Path, chunk: Chunk) -> int:
    """A file of a header, one channel and ``chunk``, without summary (read linearly);
    returns the chunk's offset."""
    out = io.BytesIO()
    out.write(MCAP_MAGIC)
    for rec in (Header(profile="", library="test"),
                Channel(id=1, topic="t", message_encoding="json", schema_id=0, metadata={})):
        builder = RecordBuilder()
        rec.write(builder)
        out.write(builder.end())
    offset = out.tell()
    builder = RecordBuilder()
    chunk.write(builder)
    out.write(builder.end())
    for rec in (DataEnd(data_section_crc=0),
                Footer(summary_start=0, summary_offset_start=0, summary_crc=0)):
        builder = RecordBuilder()
        rec.write(builder)
        out.write(builder.end())
    out.write(MCAP_MAGIC)
    path.write_bytes(out.getvalue())
    return offset


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_a_file_read_linearly_is_bounded_too(tmp_path: Path, compression: str) -> None:
    """No chunk index (mcap then reads record by record): a chunk whose data could expand
    past the limit (zstd: it declares 2 GiB; lz4: it declares 1 byte, but an lz4 frame
    without its size grows to what its data holds) is refused unread."""
    kib = 64 if compression == "zstd" else 640  # 64 KiB of zstd could be 4 GiB; of lz4 32 MiB
    payload = random.Random(1).randbytes(kib * 1024)  # incompressible
    data = (zstandard.ZstdCompressor(write_content_size=False).compress(payload)
            if compression == "zstd" else lz4.frame.compress(payload, store_size=False))
    path = tmp_path / "h.mcap"
    offset = _hand_built(path, Chunk(compression=compression, data=data, message_start_time=0,
                                     message_end_time=0, uncompressed_crc=0,
                                     uncompressed_size=GIB2 if compression == "zstd" else 1))

    def read() -> None:
        with pytest.raises(ChunkTooLarge, match=rf"h\.mcap at byte {offset}: chunk .*over "
                                                r"the limit of 268,435,456 bytes"):
            list(iter_messages(path))

    assert _bounded(read) < 16 * 2**20
    with pytest.raises(ChunkTooLarge):
        inspect(path)


def test_an_uncompressed_chunk_must_hold_what_it_declares(tmp_path: Path) -> None:
    path = tmp_path / "n.mcap"
    offset = _hand_built(path, Chunk(compression="", data=b"\x00" * 40, message_start_time=0,
                                     message_end_time=0, uncompressed_crc=0,
                                     uncompressed_size=GIB2))
    with pytest.raises(NeedsRecovery, match=rf"at byte {offset}: chunk declares "
                                            r"2,147,483,648 bytes uncompressed but holds 40"):
        list(iter_messages(path))
