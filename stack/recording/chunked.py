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

Not thread-safe: :class:`stack.recording.writer.McapRecorder` serialises access.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections import defaultdict
from collections.abc import Callable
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
        # the chunk in progress
        self._buf = bytearray()
        self._index: dict[int, array[int]] = {}
        self._count = 0
        self._start = 0
        self._end = 0

    # -- the file ---------------------------------------------------------------------------

    @property
    def chunk_bytes(self) -> int:
        """Uncompressed bytes in the chunk in progress."""
        return len(self._buf)

    def tell(self) -> int:
        """Bytes written to the stream so far (the chunk in progress not included)."""
        return self._offset

    def _out(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _records(self, *records: Header | Schema | Channel | DataEnd | Footer) -> None:
        builder = RecordBuilder()
        for r in records:
            r.write(builder)
        self._out(builder.end())  # type: ignore[no-untyped-call]

    def start(self, profile: str, library: str) -> None:
        self._out(MAGIC)
        self._records(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema id; the record goes outside the chunks and into the chunk in progress."""
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas[schema_id] = schema
        self._stats.schema_count += 1
        self._records(schema)
        self._in_chunk(schema)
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
        self._records(channel)
        self._in_chunk(channel)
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
        counts = self._stats.channel_message_counts
        for channel_id, entries in self._index.items():
            if not _LITTLE:
                entries.byteswap()
            body = entries.tobytes()
            offsets[channel_id] = self._offset
            self._out(_INDEX_HEAD.pack(int(Opcode.MESSAGE_INDEX), 2 + 4 + len(body),
                                       channel_id, len(body)) + body)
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
