"""Read antfield MCAP recordings: typed messages merged across files, and a tolerant scanner.

``iter_messages`` is the filter vocabulary of mcap's own reader (``topics``, ``start_time``,
``end_time``, ``log_time_order``) over one or several files, merged by log time with
``heapq.merge`` (rosbags' AnyReader). It yields the bus's payloads: a channel recorded as
protobuf (the ``foxglove`` profile's Foxglove-typed topics) is decoded against the
FileDescriptorSet the file carries, a ``cdr`` one (the ``ros2`` profile) with rosbags, and
given back as the bus's JSON under the bus key
(:func:`stack.recording.profiles.bus_decoder`, :func:`channel_key`); ``raw=True`` yields
the recorded bytes.

Times are integer nanoseconds; ``start_time`` is inclusive and ``end_time`` exclusive, as
in mcap. A complete file is read through its summary (chunk indexes); a file without a
summary is read linearly; a truncated or corrupt file raises :class:`NeedsRecovery` naming
the file and the byte offset.

Chunks are bounded before they are decompressed (:func:`check_chunk`): a chunk's declared
uncompressed size must be one its compressed bytes can hold (at most what zstd or lz4 can
expand them to, and what the compression frame itself declares) and no more than
:data:`MAX_CHUNK_BYTES` (``ANTFIELD_MAX_CHUNK_BYTES`` to change it), so a damaged or
crafted size field costs nothing: mcap's reader would allocate whatever it says.

:class:`RecordScanner` walks a file record by record without trusting its summary, so that
``info`` can say whether a file is complete and ``recover`` can keep every intact chunk.
"""

from __future__ import annotations

import heapq
import io
import itertools
import mmap
import os
import struct
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import McapReader, SeekingReader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.stream_reader import breakup_chunk

from stack.errors import RecordingError
from stack.messages.topics import MessageError
from stack.recording.profiles import (
    JSON_MESSAGE_ENCODING,
    KEY_CHANNEL_KEY,
    BusDecoder,
    bus_decoder,
    bus_topic,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
STATS_METADATA = "antfield.stats"
RECORDING_METADATA = "antfield.recording"
LATCHED_CHANNEL_KEY = "antfield.latched"

__all__ = ["KEY_CHANNEL_KEY"]  # re-exported: readers of channels use it with the others

MAX_CHUNK_BYTES = 256 * 2**20
"""Largest uncompressed chunk read unless ``ANTFIELD_MAX_CHUNK_BYTES`` says otherwise:
far above what antfield writes (1 MiB chunks by default, plus at most one message past
it, the largest a topic takes being a map of 24 MiB), far below what a damaged size
field can claim (up to 2**64 - 1 bytes)."""
MAX_CHUNK_BYTES_ENV = "ANTFIELD_MAX_CHUNK_BYTES"
MAX_EXPANSION = {"zstd": 1 << 16, "lz4": 1 << 9, "": 1}
"""Most bytes one compressed byte can become: zstd's RLE blocks reach about 32,000:1 and
lz4's matches about 255:1 (doubled here as a margin); uncompressed, exactly one. A chunk
declaring more holds a damaged size field."""
_CHUNK_FIXED = 8 + 8 + 8 + 4 + 4
"""A chunk body's fields before its compression name: start, end, uncompressed size,
CRC, the name's length."""
_FRAME_HEAD = 18
"""Bytes of chunk data read to learn its frame's own content size (zstd: at most 18)."""

_RECORD_PREFIX = 9  # opcode (1) + record length (8)
_FOOTER_BODY = 20  # summary_start (8) + summary_offset_start (8) + summary_crc (4)


class RecordingFileError(RecordingError):
    """A recording file failed; names the file and, when known, the byte offset."""

    def __init__(self, path: object, message: str, offset: int | None = None) -> None:
        self.path = str(path)
        self.offset = offset
        where = f"{self.path} at byte {offset}" if offset is not None else self.path
        super().__init__(f"{where}: {message}")


class NeedsRecovery(RecordingFileError):
    """The file is truncated or has a corrupt chunk; ``antfield recover`` can repair it."""


class ChunkTooLarge(RecordingFileError):
    """A chunk that would decompress to more than the limit in force (its size is one its
    data could hold, so it may be whole: raise ``ANTFIELD_MAX_CHUNK_BYTES`` to read it)."""


def max_chunk_bytes() -> int:
    """The limit in force: ``ANTFIELD_MAX_CHUNK_BYTES`` when set, else :data:`MAX_CHUNK_BYTES`."""
    text = os.environ.get(MAX_CHUNK_BYTES_ENV)
    if text is None or not text.strip():
        return MAX_CHUNK_BYTES
    try:
        value = int(text)
    except ValueError:
        raise RecordingError(
            f"{MAX_CHUNK_BYTES_ENV}={text!r}: expected a whole number of bytes") from None
    if value < 1:
        raise RecordingError(f"{MAX_CHUNK_BYTES_ENV}={text!r}: must be >= 1")
    return value


def _frame_content_size(compression: str, head: bytes) -> int | None:
    """The content size the compression frame at the start of a chunk's data declares
    (None: it declares none, or cannot be read, which decompression then reports)."""
    try:
        if compression == "zstd":
            size = zstandard.get_frame_parameters(head).content_size
            return None if size == zstandard.CONTENTSIZE_UNKNOWN else int(size)
        if compression == "lz4":
            size = lz4.frame.get_frame_info(head).get("content_size", 0)
            return int(size) or None
    except Exception:  # zstandard.ZstdError, RuntimeError from lz4: not a frame
        return None
    return None


def check_chunk(path: object, offset: int, compression: str, uncompressed_size: int,
                compressed_size: int, head: bytes, limit: int | None = None) -> str | None:
    """Whether a chunk may be decompressed, before it is: None if so; the reason its
    declared ``uncompressed_size`` cannot be true (its ``compressed_size`` bytes cannot
    expand to it, or its frame declares another size: a damaged chunk); ChunkTooLarge
    (naming the file, the chunk's byte offset and the limit) if it is over ``limit``
    (default :func:`max_chunk_bytes`). ``head`` is the first bytes of its data."""
    expansion = MAX_EXPANSION.get(compression)
    if expansion is None:
        return None  # an unknown compression: decompression refuses it
    if compression == "" and uncompressed_size != compressed_size:
        return (f"declares {uncompressed_size:,} bytes uncompressed but holds "
                f"{compressed_size:,} uncompressed bytes")
    bound = compressed_size * expansion + 64
    if uncompressed_size > bound:
        return (f"declares {uncompressed_size:,} bytes uncompressed from "
                f"{compressed_size:,} {compression} bytes, more than {compression} can "
                f"expand them to ({bound:,})")
    framed = _frame_content_size(compression, head)
    if framed is not None and framed != uncompressed_size:
        return (f"declares {uncompressed_size:,} bytes uncompressed but its {compression} "
                f"frame says {framed:,}")
    limit = max_chunk_bytes() if limit is None else limit
    # lz4 without a content size in its frame grows to whatever its data holds
    most = bound if compression == "lz4" and framed is None else uncompressed_size
    if most > limit:
        what = (f"declares {uncompressed_size:,} bytes uncompressed" if most ==
                uncompressed_size else f"may decompress to {most:,} bytes (no size in its "
                "lz4 frame)")
        raise ChunkTooLarge(
            path, f"chunk {what}, over the limit of {limit:,} bytes; set "
                  f"{MAX_CHUNK_BYTES_ENV} higher to read it", offset)
    return None


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One recorded message, integer epoch nanoseconds. ``topic`` is the bus key (the
    channel's topic, or the ``antfield.key`` its metadata names). ``data`` is the payload
    in ``message_encoding`` (the bus's JSON for a channel recorded as protobuf or cdr,
    unless read raw; ``schema_name`` is then the bus topic's); ``recorded_encoding`` is
    the channel's message encoding in the file."""

    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    message_encoding: str = "json"
    sequence: int = 0
    recorded_encoding: str = ""


# ---------------------------------------------------------------------------------------------
# Tolerant record scanner (used by info and recover)
# ---------------------------------------------------------------------------------------------

_READERS: dict[int, type[McapRecord]] = {
    Opcode.HEADER: Header,
    Opcode.FOOTER: Footer,
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.CHUNK: Chunk,
    Opcode.MESSAGE_INDEX: MessageIndex,
    Opcode.CHUNK_INDEX: ChunkIndex,
    Opcode.ATTACHMENT: Attachment,
    Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.STATISTICS: Statistics,
    Opcode.METADATA: Metadata,
    Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.SUMMARY_OFFSET: SummaryOffset,
    Opcode.DATA_END: DataEnd,
}


@dataclass(frozen=True)
class ScannedRecord:
    """A record outside any chunk, at byte ``offset`` of the file."""

    offset: int
    record: McapRecord


@dataclass(frozen=True)
class ScannedChunk:
    """A chunk record: its inner records when intact, or why it could not be used."""

    offset: int
    index: int
    chunk: Chunk
    records: tuple[McapRecord, ...] | None
    fault: str | None

    @property
    def ok(self) -> bool:
        return self.fault is None


def _parse_body(opcode: int, body: bytes) -> McapRecord | None:
    """Parse one record body with mcap's record classes; None for an unknown opcode."""
    cls = _READERS.get(opcode)
    if cls is None:
        return None
    stream = ReadDataStream(io.BytesIO(body))
    if cls is Message:
        message: McapRecord = Message.read(stream, len(body))
        return message
    record: McapRecord = cls.read(stream)  # type: ignore[attr-defined]
    return record


def _open_chunk(chunk: Chunk, path: object = "", offset: int = 0,
                limit: int | None = None) -> tuple[tuple[McapRecord, ...] | None, str | None]:
    damage = check_chunk(path, offset, chunk.compression, chunk.uncompressed_size,
                         len(chunk.data), chunk.data[:_FRAME_HEAD], limit)
    if damage is not None:
        return None, damage
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    except Exception as err:  # zstd/lz4 errors, CRC mismatch, records cut inside the chunk
        name = type(err).__name__
        detail = str(err) or name
        if "crc" in detail.lower():
            return None, f"CRC mismatch ({detail})"
        return None, f"cannot decompress or parse chunk data ({name}: {detail})"
    return tuple(records), None


class RecordScanner:
    """Walk an MCAP file record by record, never raising on damage.

    Iterating yields :class:`ScannedRecord` and :class:`ScannedChunk` in file order. After the
    iteration, ``complete`` tells whether a valid footer and closing magic were found,
    ``problem`` says what was wrong otherwise, ``end_offset`` is where reading stopped and
    ``size`` is the file size.
    """

    def __init__(self, path: str | Path, *, max_chunk_bytes: int | None = None) -> None:
        self.path = Path(path)
        self.max_chunk_bytes = max_chunk_bytes
        """The chunk limit (None: :func:`max_chunk_bytes`'); a chunk over it raises
        ChunkTooLarge from the iteration rather than being reported as damaged."""
        try:
            self.size = self.path.stat().st_size
        except OSError as err:
            raise RecordingFileError(path, f"cannot read: {err.strerror or err}") from err
        self._data: bytes | mmap.mmap = b""
        self.header: Header | None = None
        self.footer: Footer | None = None
        self.footer_offset: int | None = None
        self.complete = False
        self.problem: str | None = None
        self.end_offset = 0
        self.faults: list[ScannedChunk] = []

    def __iter__(self) -> Iterator[ScannedRecord | ScannedChunk]:
        self.header = self.footer = None
        self.footer_offset = None
        self.complete = False
        self.problem = None
        self.faults = []
        try:
            stream = self.path.open("rb")
        except OSError as err:
            raise RecordingFileError(self.path, f"cannot read: {err.strerror or err}") from err
        with stream:
            if self.size == 0:
                self.problem = "empty file"
                return
            with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
                self._data = mapped
                try:
                    yield from self._walk(mapped)
                finally:
                    self._data = b""

    def _walk(self, data: mmap.mmap) -> Iterator[ScannedRecord | ScannedChunk]:
        if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
            self.problem = "not an MCAP file (bad magic at byte 0)"
            return
        pos = len(MCAP_MAGIC)
        chunk_index = 0
        while True:
            self.end_offset = pos
            if pos + _RECORD_PREFIX > self.size:
                self.problem = (
                    f"truncated at byte {pos} of {self.size}: no footer or summary"
                )
                return
            opcode, length = struct.unpack_from("<BQ", data, pos)
            body_start = pos + _RECORD_PREFIX
            if body_start + length > self.size:
                self.problem = (
                    f"truncated at byte {pos} of {self.size}: record "
                    f"{_opcode_name(opcode)} needs {length} bytes, "
                    f"{self.size - body_start} left; no footer or summary"
                )
                return
            body = data[body_start : body_start + length]
            try:
                record = _parse_body(opcode, body)
            except Exception as err:
                self.problem = (
                    f"unreadable {_opcode_name(opcode)} record at byte {pos} "
                    f"({type(err).__name__})"
                )
                return
            if record is None:  # unknown opcode: skip, as the spec asks
                pos = body_start + length
                continue
            if isinstance(record, Header):
                self.header = record
            if isinstance(record, Chunk):
                records, fault = _open_chunk(record, self.path, pos, self.max_chunk_bytes)
                scanned = ScannedChunk(pos, chunk_index, record, records, fault)
                if fault is not None:
                    self.faults.append(scanned)
                chunk_index += 1
                yield scanned
            else:
                yield ScannedRecord(pos, record)
            if isinstance(record, Footer):
                self.footer = record
                self.footer_offset = pos
                self._check_end(pos, body_start + length)
                return
            pos = body_start + length

    def _check_end(self, footer_offset: int, after_footer: int) -> None:
        self.end_offset = after_footer
        footer = self.footer
        assert footer is not None
        if self._data[after_footer : after_footer + len(MCAP_MAGIC)] != MCAP_MAGIC:
            self.problem = f"footer at byte {footer_offset} is not followed by the closing magic"
            return
        if footer.summary_start == 0:
            self.problem = "no summary section (file was written without indexes)"
            return
        if footer.summary_crc != 0:
            crc_end = footer_offset + _RECORD_PREFIX + _FOOTER_BODY - 4
            actual = zlib.crc32(self._data[footer.summary_start : crc_end])
            if actual != footer.summary_crc:
                self.problem = (
                    f"summary CRC mismatch (expected {footer.summary_crc:#010x}, "
                    f"computed {actual:#010x})"
                )
                return
        if self.faults:
            first = self.faults[0]
            self.problem = (
                f"{len(self.faults)} corrupt chunk(s); first: chunk {first.index} at byte "
                f"{first.offset}: {first.fault}"
            )
            return
        self.complete = True


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode {opcode:#04x}"


# ---------------------------------------------------------------------------------------------
# Message iteration
# ---------------------------------------------------------------------------------------------


def open_reader(stream: IO[bytes], *, validate_crcs: bool = False) -> McapReader:
    """mcap's reader of a seekable file, refusing any record longer than the file (mcap's
    ``McapError``). mcap reads a record's declared length, up to its own limit of 4 GiB,
    before it finds the file too short: a 13 KB file with one damaged length field made
    it allocate 2 GB (``antfield bench fuzz``)."""
    size = os.fstat(stream.fileno()).st_size
    return SeekingReader(stream, validate_crcs=validate_crcs, record_size_limit=max(1, size))


def _chunk_header(path: Path, stream: IO[bytes], offset: int, size: int,
                  limit: int) -> None:
    """Bound the chunk record at ``offset`` before mcap reads it: its lengths must fit
    the record and the file (mcap allocates what they say), and :func:`check_chunk` its
    uncompressed size. NeedsRecovery for a damaged one, ChunkTooLarge over ``limit``."""
    stream.seek(offset)
    head = stream.read(_RECORD_PREFIX + _CHUNK_FIXED)
    if len(head) < _RECORD_PREFIX + _CHUNK_FIXED or head[0] != Opcode.CHUNK:
        raise NeedsRecovery(path, "no chunk record where the chunk index points; run "
                                  "`antfield recover`", offset)
    length = struct.unpack_from("<Q", head, 1)[0]
    usize, _crc, name_len = struct.unpack_from("<QII", head, _RECORD_PREFIX + 16)
    body = offset + _RECORD_PREFIX
    if body + length > size or name_len > length - _CHUNK_FIXED - 8:
        raise NeedsRecovery(path, f"chunk record of {length:,} bytes does not fit the file "
                                  f"({size:,} bytes); run `antfield recover`", offset)
    name = stream.read(name_len).decode("utf-8", "replace")
    data_len = struct.unpack("<Q", stream.read(8))[0]
    if data_len != length - _CHUNK_FIXED - name_len - 8:
        raise NeedsRecovery(path, f"chunk data of {data_len:,} bytes in a record of "
                                  f"{length:,}; run `antfield recover`", offset)
    damage = check_chunk(path, offset, name, usize, data_len,
                         stream.read(min(data_len, _FRAME_HEAD)), limit)
    if damage is not None:
        raise NeedsRecovery(path, f"chunk {damage}; run `antfield recover`", offset)


def _chunk_offsets(path: Path, stream: IO[bytes], size: int) -> Iterator[int]:
    """The offsets of the data section's chunk records, walking its records' lengths
    (NeedsRecovery for a record longer than the file: mcap would allocate it)."""
    pos = len(MCAP_MAGIC)
    while pos + _RECORD_PREFIX <= size:
        stream.seek(pos)
        opcode, length = struct.unpack("<BQ", stream.read(_RECORD_PREFIX))
        if pos + _RECORD_PREFIX + length > size:
            raise NeedsRecovery(path, f"{_opcode_name(opcode)} record of {length:,} bytes "
                                      f"does not fit the file ({size:,} bytes); run "
                                      "`antfield recover`", pos)
        if opcode == Opcode.FOOTER:
            return
        if opcode == Opcode.CHUNK:
            yield pos
        pos += _RECORD_PREFIX + length


def check_chunks(path: Path, stream: IO[bytes], reader: McapReader,
                 limit: int | None = None) -> None:
    """Bound every chunk mcap's ``reader`` may decompress, before it does: those the
    summary's chunk indexes point at, or, without them (mcap then reads linearly), every
    chunk of the data section. NeedsRecovery or ChunkTooLarge (file, offset, limit)."""
    size = os.fstat(stream.fileno()).st_size
    limit = max_chunk_bytes() if limit is None else limit
    summary = reader.get_summary()
    offsets: Iterable[int]
    if summary is not None and summary.chunk_indexes:
        offsets = sorted({ci.chunk_start_offset for ci in summary.chunk_indexes})
    else:
        offsets = _chunk_offsets(path, stream, size)
    for offset in offsets:
        _chunk_header(path, stream, offset, size, limit)
    stream.seek(0)


def _check_readable(path: Path, stream: IO[bytes]) -> None:
    """Refuse a file without a valid footer and closing magic (needs recovery)."""
    stream.seek(0, io.SEEK_END)
    size = stream.tell()
    tail = _RECORD_PREFIX + _FOOTER_BODY + len(MCAP_MAGIC)
    if size < len(MCAP_MAGIC) + tail:
        raise NeedsRecovery(path, f"only {size} bytes, no footer; run `antfield recover`", 0)
    stream.seek(size - tail)
    end = stream.read(tail)
    if end[-len(MCAP_MAGIC) :] != MCAP_MAGIC or end[0] != Opcode.FOOTER:
        raise NeedsRecovery(
            path, "truncated: no footer at the end; run `antfield recover`", size
        )
    stream.seek(0)


def channel_key(channel: Channel) -> str:
    """The bus key a channel holds: its topic, or the ``antfield.key`` its metadata names
    (a ``ros2`` profile channel ``/scan`` holds ``antfield/<ns>/scan``)."""
    return channel.metadata.get(KEY_CHANNEL_KEY) or channel.topic


_Decoders = dict[int, "BusDecoder | None"]


def _decoder(decoders: _Decoders, path: Path, schema: Schema | None,
             channel: Channel) -> BusDecoder | None:
    key = channel.id
    if key not in decoders:
        decoders[key] = None
        if schema is not None:
            try:
                decoders[key] = bus_decoder(schema.name, schema.encoding, schema.data,
                                            channel.message_encoding, channel_key(channel))
            except MessageError as err:
                raise RecordingFileError(path, f"channel {channel.topic!r}: {err}") from None
    return decoders[key]


def _bus_schema_name(schema: Schema | None, channel: Channel) -> str:
    """The schema name a decoded message is yielded with: the bus topic's for a ``cdr``
    channel (its schema names the ROS 2 type), else the file's."""
    if channel.message_encoding != JSON_MESSAGE_ENCODING and KEY_CHANNEL_KEY in channel.metadata:
        topic = bus_topic(channel_key(channel))
        if topic is not None:
            return topic.schema_name
    return schema.name if schema is not None else ""


def _mcap_topics(reader: McapReader, wanted: set[str] | None) -> list[str] | None:
    """The channel topics holding the ``wanted`` keys, for mcap's own filter (None: all)."""
    if wanted is None:
        return None
    summary = reader.get_summary()
    if summary is None:
        return None  # read linearly, filtered by key
    return sorted({c.topic for c in summary.channels.values() if channel_key(c) in wanted})


def _iter_one(
    path: Path,
    topics: Sequence[str] | None,
    start_time: int | None,
    end_time: int | None,
    log_time_order: bool,
    raw: bool = False,
) -> Iterator[RecordedMessage]:
    decoders: _Decoders = {}
    try:
        stream = path.open("rb")
    except OSError as err:
        raise RecordingFileError(path, f"cannot open: {err.strerror or err}") from err
    with stream:
        _check_readable(path, stream)
        wanted = set(topics) if topics is not None else None
        names: dict[int, tuple[str, str]] = {}
        try:
            reader = open_reader(stream, validate_crcs=True)
            check_chunks(path, stream, reader)
            for schema, channel, message in reader.iter_messages(
                topics=_mcap_topics(reader, wanted),
                log_time_order=log_time_order,
                starting_at=start_time,
                ending_before=end_time,
            ):
                name = names.get(channel.id)
                if name is None:
                    name = names[channel.id] = (channel_key(channel),
                                                _bus_schema_name(schema, channel))
                if wanted is not None and name[0] not in wanted:
                    continue
                data, encoding = message.data, channel.message_encoding
                to_bus = None if raw else _decoder(decoders, path, schema, channel)
                if to_bus is not None:
                    try:
                        data, encoding = to_bus(data), JSON_MESSAGE_ENCODING
                    except MessageError as err:
                        raise RecordingFileError(
                            path, f"channel {channel.topic!r}, message {message.sequence} "
                                  f"at log time {message.log_time}: {err}") from None
                yield RecordedMessage(
                    topic=name[0],
                    schema_name=(name[1] if to_bus is not None
                                 else schema.name if schema is not None else ""),
                    log_time_ns=message.log_time,
                    publish_time_ns=message.publish_time,
                    data=data,
                    message_encoding=encoding,
                    sequence=message.sequence,
                    recorded_encoding=channel.message_encoding,
                )
        except RecordingError:
            raise
        except Exception as err:  # mcap, zstd and lz4 raise many kinds on damaged data
            raise NeedsRecovery(
                path, f"corrupt data ({type(err).__name__}: {err}); run `antfield recover`"
            ) from err


def _recording_id(metadata: Iterable[Metadata]) -> str:
    for record in metadata:
        if record.name == RECORDING_METADATA:
            return record.metadata.get("recording_id", "")
    return ""


def _file_identity(path: Path) -> tuple[str, set[str]]:
    """The recording id of a split file and the topics its recorder marked latched."""
    try:
        with path.open("rb") as stream:
            _check_readable(path, stream)
            reader = open_reader(stream)
            summary = reader.get_summary()
            recording_id = _recording_id(reader.iter_metadata())
    except OSError as err:
        raise RecordingFileError(path, f"cannot open: {err.strerror or err}") from err
    except (McapError, ValueError, struct.error) as err:
        raise NeedsRecovery(path, f"unreadable summary ({err}); run `antfield recover`") from err
    latched: set[str] = set()
    if summary is not None:
        latched = {
            channel_key(c) for c in summary.channels.values()
            if c.metadata.get(LATCHED_CHANNEL_KEY) == "true"
        }
    return recording_id, latched


def iter_messages(
    paths: str | Path | Iterable[str | Path],
    topics: Iterable[str] | None = None,
    start_time: int | None = None,
    end_time: int | None = None,
    log_time_order: bool = True,
    *,
    skip_repeated_latched: bool = True,
    raw: bool = False,
) -> Iterator[RecordedMessage]:
    """Yield the messages of one or several files, as the bus's payloads (``raw``: as
    recorded; a message that does not decode raises :class:`RecordingFileError`).

    With ``log_time_order`` the files are merged by log time (ties keep file order); without,
    files are read one after the other, each in file order. ``skip_repeated_latched`` drops
    the copies of latched messages that the recorder re-writes at the start of each split
    file, recognised by recording id, topic and sequence number.
    """
    path_list = [Path(paths)] if isinstance(paths, str | Path) else [Path(p) for p in paths]
    topic_list = [topics] if isinstance(topics, str) else (
        list(topics) if topics is not None else None
    )
    if start_time is not None and end_time is not None and end_time < start_time:
        raise RecordingError(f"end_time {end_time} is before start_time {start_time}")
    tagged = [
        _tag(_file_identity(p) if skip_repeated_latched and len(path_list) > 1 else ("", set()),
             _iter_one(p, topic_list, start_time, end_time, log_time_order, raw))
        for p in path_list
    ]
    merged: Iterator[tuple[RecordedMessage, str, bool]]
    if log_time_order and len(tagged) > 1:
        merged = heapq.merge(*tagged, key=lambda t: t[0].log_time_ns)
    else:
        merged = itertools.chain.from_iterable(tagged)
    seen: set[tuple[str, str, int]] = set()
    for message, recording_id, latched in merged:
        if latched and recording_id and message.sequence != 0:
            key = (recording_id, message.topic, message.sequence)
            if key in seen:
                continue
            seen.add(key)
        yield message


def _tag(
    identity: tuple[str, set[str]], messages: Iterator[RecordedMessage]
) -> Iterator[tuple[RecordedMessage, str, bool]]:
    recording_id, latched = identity
    for message in messages:
        yield message, recording_id, message.topic in latched


def first_messages(
    paths: str | Path | Iterable[str | Path], topics: Iterable[str] | None = None
) -> dict[str, RecordedMessage]:
    """The first message (by log time) of each topic."""
    wanted = {topics} if isinstance(topics, str) else (set(topics) if topics is not None else None)
    first: dict[str, RecordedMessage] = {}
    for message in iter_messages(paths, topics=wanted):
        first.setdefault(message.topic, message)
        if wanted is not None and len(first) == len(wanted):
            break
    return first


def latched_messages(
    paths: str | Path | Iterable[str | Path],
    topics: Iterable[str],
    at_time: int | None = None,
) -> dict[str, RecordedMessage]:
    """The last message of each given topic logged before ``at_time`` (or in the whole file):
    what a late joiner of a latched topic should receive first when replay starts there."""
    last: dict[str, RecordedMessage] = {}
    for message in iter_messages(paths, topics=list(topics), end_time=at_time):
        last[message.topic] = message
    return last


def read_stats(path: str | Path) -> dict[str, dict[str, int]]:
    """The per-topic counters the recorder wrote in the ``antfield.stats`` metadata."""
    import json

    p = Path(path)
    try:
        with p.open("rb") as stream:
            _check_readable(p, stream)
            for record in open_reader(stream).iter_metadata():
                if record.name == STATS_METADATA:
                    return {
                        topic: {k: int(v) for k, v in json.loads(value).items()}
                        for topic, value in record.metadata.items()
                    }
    except OSError as err:
        raise RecordingFileError(p, f"cannot open: {err.strerror or err}") from err
    except (McapError, ValueError, struct.error) as err:
        raise NeedsRecovery(p, f"unreadable metadata ({err}); run `antfield recover`") from err
    return {}
