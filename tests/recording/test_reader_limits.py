"""A record whose length field says more than the file holds is refused before it is read:
mcap's reader allocated the declared length (up to its 4 GiB limit) first, so a 13 KB file
with one damaged summary record cost 2 GB (found by ``antfield bench fuzz``)."""

from __future__ import annotations

import struct
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import pytest

from stack.recording.reader import NeedsRecovery, iter_messages, read_stats
from stack.recording.replay import recording_span
from tests.helpers.recording import record, traffic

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
