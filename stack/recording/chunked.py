"""A chunked MCAP file writer whose message path is one ``struct.pack`` per message.

mcap's own ``Writer`` builds every message record through a dataclass and six small writes
into a ``BytesIO`` (about 70% of the recorder's writing time at 20,000 msg/s), and exposes
no lower-level path. This writer keeps the chunk in progress as one ``bytearray``: a
message is its 31-byte record prefix packed at once plus the payload bytes, and its
message-index entry two integers appended to the channel's ``array('Q')``. The chunk is
compressed once when it closes (a reusable zstd or lz4 compressor), followed by one
Message Index record per channel.

Everything written once or once per chunk (header, schemas, channels, metadata,
attachments, chunk indexes, statistics, summary, summary offsets, footer) goes through
mcap's own record classes, so the file layout is the one mcap's reader and ``mcap`` CLI
expect (validated by the tests with mcap's reader and by ``antfield info``/``recover``).

A failed write leaves the file ending at most in the middle of one record. The writer
keeps a mark after every whole record group it wrote (header, schema, channel, metadata,
attachment, a chunk with its message indexes): :meth:`ChunkedMcapWriter.rollback` cuts the
file back to that mark and forgets what came after, so :meth:`~ChunkedMcapWriter.finish`
can still give it a summary (a full disk: :class:`stack.recording.writer.McapRecorder`).
The stream should be unbuffered (``open(path, "wb", buffering=0)``): a buffered one
would try the failed bytes again on every later call.

Not thread-safe: :class:`stack.recording.writer.McapRecorder` serialises access.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import IO

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
# opcode, record length, channel id, sequence, log time, publish time
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_OP_MESSAGE = int(Opcode.MESSAGE)
# opcode, record length, start, end, uncompressed size, uncompressed crc, compression string
_CHUNK_HEAD = struct.Struct("<BQQQQI")
# opcode, record length, channel id, entries length in bytes
_INDEX_HEAD = struct.Struct("<BQHI")
_FOOTER_CRC_PREFIX = struct.Struct("<BQQQ")
_LITTLE = sys.byteorder == "little"

COMPRESSIONS = ("zstd", "lz4", "")


def _swapped(entries: array[int]) -> bytes:
    copy = array("Q", entries)
    copy.byteswap()
    return copy.tobytes()


@dataclass(frozen=True)
class _Mark:
    """What the file holds after its last whole record group (see :meth:`rollback`)."""

    offset: int
    schemas: int
    channels: int
    chunk_indexes: int
    attachment_indexes: int
    metadata_indexes: int
    definitions: int
    stats: Statistics


def _copy_stats(s: Statistics) -> Statistics:
    return Statistics(
        message_count=s.message_count, schema_count=s.schema_count,
        channel_count=s.channel_count, attachment_count=s.attachment_count,
        metadata_count=s.metadata_count, chunk_count=s.chunk_count,
        message_start_time=s.message_start_time, message_end_time=s.message_end_time,
        channel_message_counts=defaultdict(int, s.channel_message_counts),
    )


def _compressor(compression: str) -> Callable[[bytes], bytes]:
    if compression == "zstd":
        return zstandard.ZstdCompressor(level=3).compress
    if compression == "lz4":
        return lambda data: bytes(lz4.frame.compress(data))
    if compression == "":
        return bytes
    raise ValueError(f"unknown chunk compression {compression!r}")


class ChunkedMcapWriter:
    """Write one MCAP file: ``start``, register schemas and channels, ``add_message`` ...,
    ``flush`` (closes the chunk in progress), ``finish`` (summary and footer)."""

    def __init__(
        self, stream: IO[bytes], *, chunk_size: int = 1 << 20, compression: str = "zstd"
    ) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._compress = _compressor(compression)
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = Statistics(
            message_count=0, schema_count=0, channel_count=0, attachment_count=0,
            metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
            channel_message_counts=defaultdict(int),
        )
        self._offset = 0
        self._definitions = 0
        """Bytes of the schema and channel records (the summary repeats them)."""
        # the chunk in progress
        self._buf = bytearray()
        self._index: dict[int, array[int]] = {}
        self._count = 0
        self._start = 0
        self._end = 0
        self._mark = self._take_mark()

    # -- the file ---------------------------------------------------------------------------

    @property
    def chunk_bytes(self) -> int:
        """Uncompressed bytes in the chunk in progress."""
        return len(self._buf)

    def tell(self) -> int:
        """Bytes written to the stream so far (the chunk in progress not included)."""
        return self._offset

    @property
    def message_count(self) -> int:
        """Messages in the file's closed chunks."""
        return int(self._stats.message_count)

    @property
    def committed(self) -> int:
        """The file's length at its last whole record group (where :meth:`rollback` cuts)."""
        return self._mark.offset

    def _out(self, data: bytes | bytearray) -> None:
        view = memoryview(data)
        while view:  # an unbuffered stream may take part of it (a full disk, a signal)
            n = self._stream.write(view)
            if n is None:
                raise BlockingIOError("the stream took nothing")
            self._offset += n
            view = view[n:]

    def _take_mark(self) -> _Mark:
        return _Mark(self._offset, len(self._schemas), len(self._channels),
                     len(self._chunk_indexes), len(self._attachment_indexes),
                     len(self._metadata_indexes), self._definitions, _copy_stats(self._stats))

    def _commit(self) -> None:
        self._mark = self._take_mark()

    def rollback(self) -> dict[int, int]:
        """Cut the file back to its last whole record group and forget everything after it,
        the chunk in progress included: :meth:`finish` can then write a summary that
        matches the file. Returns the messages dropped, per channel id. OSError if the
        stream cannot be cut."""
        m = self._mark
        lost: dict[int, int] = {ch: len(entries) // 2 for ch, entries in self._index.items()}
        self._buf, self._index, self._count = bytearray(), {}, 0
        self._schemas = {k: v for k, v in self._schemas.items() if k <= m.schemas}
        self._channels = {k: v for k, v in self._channels.items() if k <= m.channels}
        del self._chunk_indexes[m.chunk_indexes:]
        del self._attachment_indexes[m.attachment_indexes:]
        del self._metadata_indexes[m.metadata_indexes:]
        self._definitions = m.definitions
        self._stats = _copy_stats(m.stats)
        self._offset = m.offset
        self._stream.seek(m.offset)
        self._stream.truncate(m.offset)
        return {ch: n for ch, n in lost.items() if n}

    def summary_bound(self) -> int:
        """At most how many bytes :meth:`finish` writes now (a bound, for space reserved
        ahead of a full disk)."""
        n_ch = len(self._channels)
        return (self._definitions
                + len(self._chunk_indexes) * (96 + 10 * n_ch)
                + sum(80 + len(a.name) + len(a.media_type) for a in self._attachment_indexes)
                + sum(40 + len(m.name) for m in self._metadata_indexes)
                + 96 + 10 * n_ch  # statistics
                + 6 * 26 + 64)  # summary offsets, data end, footer, magic

    def _records(self, *records: Header | Schema | Channel | DataEnd | Footer) -> None:
        builder = RecordBuilder()
        for r in records:
            r.write(builder)
        self._out(builder.end())  # type: ignore[no-untyped-call]

    def start(self, profile: str, library: str) -> None:
        self._out(MAGIC)
        self._records(Header(profile=profile, library=library))
        self._commit()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema id; the record goes outside the chunks and into the chunk in progress."""
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas[schema_id] = schema
        self._stats.schema_count += 1
        start = self._offset
        self._records(schema)
        self._definitions += self._offset - start
        self._in_chunk(schema)
        self._commit()
        return schema_id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str]
    ) -> int:
        """A new channel id; the record goes outside the chunks and into the chunk in progress."""
        channel_id = len(self._channels) + 1
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata))
        self._channels[channel_id] = channel
        self._stats.channel_count += 1
        start = self._offset
        self._records(channel)
        self._definitions += self._offset - start
        self._in_chunk(channel)
        self._commit()
        return channel_id

    def _in_chunk(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._buf += builder.end()  # type: ignore[no-untyped-call]

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        builder = RecordBuilder()
        Metadata(name=name, metadata=data).write(builder)
        record = builder.end()  # type: ignore[no-untyped-call]
        self._metadata_indexes.append(
            MetadataIndex(offset=self._offset, length=len(record), name=name)
        )
        self._stats.metadata_count += 1
        self._out(record)
        self._commit()

    def add_attachment(
        self, *, create_time: int, log_time: int, name: str, media_type: str, data: bytes
    ) -> None:
        builder = RecordBuilder()
        Attachment(create_time=create_time, log_time=log_time, name=name,
                   media_type=media_type, data=data).write(builder)
        record = builder.end()  # type: ignore[no-untyped-call]
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._offset, length=len(record), create_time=create_time,
            log_time=log_time, data_size=len(data), name=name, media_type=media_type,
        ))
        self._stats.attachment_count += 1
        self._out(record)
        self._commit()

    # -- messages ---------------------------------------------------------------------------

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        """Append one message to the chunk in progress (closed once it passes chunk_size)."""
        buf = self._buf
        offset = len(buf)
        buf += _MESSAGE.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence,
                             log_time, publish_time)
        buf += data
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = array("Q")
        index.append(log_time)
        index.append(offset)
        if self._count:
            if log_time < self._start:
                self._start = log_time
            if log_time > self._end:
                self._end = log_time
        else:
            self._start = self._end = log_time
        self._count += 1
        if len(buf) > self._chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Compress and write the chunk in progress and its message indexes (if it holds a
        message)."""
        if not self._count:
            return
        raw = bytes(self._buf)
        data = self._compress(raw)
        compression = self._compression.encode()
        record_len = 8 + 8 + 8 + 4 + 4 + len(compression) + 8 + len(data)
        chunk_start = self._offset
        self._out(
            _CHUNK_HEAD.pack(int(Opcode.CHUNK), record_len, self._start, self._end, len(raw),
                             zlib.crc32(raw))
            + struct.pack("<I", len(compression)) + compression
            + struct.pack("<Q", len(data))
        )
        self._out(data)
        index_start = self._offset
        offsets: dict[int, int] = {}
        indexes = bytearray()
        for channel_id, entries in self._index.items():
            body = entries.tobytes() if _LITTLE else _swapped(entries)
            offsets[channel_id] = index_start + len(indexes)
            indexes += _INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), 2 + 4 + len(body),
                                        channel_id, len(body))
            indexes += body
        self._out(indexes)
        counts = self._stats.channel_message_counts
        for channel_id, entries in self._index.items():
            counts[channel_id] += len(entries) // 2
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._start, message_end_time=self._end,
            chunk_start_offset=chunk_start, chunk_length=index_start - chunk_start,
            message_index_offsets=offsets, message_index_length=self._offset - index_start,
            compression=self._compression, compressed_size=len(data),
            uncompressed_size=len(raw),
        ))
        stats = self._stats
        if stats.message_count:
            stats.message_start_time = min(stats.message_start_time, self._start)
            stats.message_end_time = max(stats.message_end_time, self._end)
        else:
            stats.message_start_time, stats.message_end_time = self._start, self._end
        stats.message_count += self._count
        stats.chunk_count += 1
        self._buf = bytearray()
        self._index = {}
        self._count = 0
        self._commit()

    def flush(self) -> None:
        """Close the chunk in progress and flush the stream."""
        self.close_chunk()
        self._stream.flush()

    # -- the summary ------------------------------------------------------------------------

    def finish(self) -> None:
        """Close the chunk in progress, write the summary and footer (the stream stays open)."""
        self.close_chunk()
        self._records(DataEnd(data_section_crc=0))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list[Schema] | list[Channel] | list[Statistics]
                  | list[ChunkIndex] | list[AttachmentIndex] | list[MetadataIndex]) -> None:
            if not records:
                return
            start = builder.count
            for r in records:
                r.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=builder.count - start))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, list(self._channels.values()))
        group(Opcode.STATISTICS, [self._stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()  # type: ignore[no-untyped-call]
        crc = zlib.crc32(summary)
        crc = zlib.crc32(_FOOTER_CRC_PREFIX.pack(int(Opcode.FOOTER), 8 + 8 + 4, summary_start,
                                                 summary_offset_start), crc)
        self._out(summary)
        self._records(Footer(summary_start=summary_start,
                             summary_offset_start=summary_offset_start, summary_crc=crc))
        self._out(MAGIC)
        self._stream.flush()
