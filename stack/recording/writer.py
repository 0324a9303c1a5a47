"""Raw MCAP recorder: bus payloads in, Foxglove-readable chunked files out.

``McapRecorder`` sits on :class:`stack.recording.chunked.ChunkedMcapWriter` (mcap's record
classes, with a packed fast path for messages) and works at the level of MCAP's records: a
topic string, a schema name, schema encoding and schema bytes, a message encoding, the
message bytes (what the recording profile made of the bus payload, see
:mod:`stack.recording.profiles`), and two integer epoch-nanosecond times (``log_time`` =
receive time, ``publish_time`` = the message's ``stamp_ns``). It registers one schema and
one channel per topic the first time the topic is seen, refuses a topic whose schema
changes, and never re-encodes a message.

Crash safety: the chunk in progress is closed and the file flushed whenever its oldest
message is ``flush_interval_s`` old (checked on every write and by a small background
thread), so a recorder killed with SIGKILL loses at most about that much. Every schema and
channel record is also written once outside the chunks, so a corrupt chunk never takes the
channel definitions of the others with it.

Splitting by size or duration writes ``name_000.mcap``, ``name_001.mcap``, ...; each new file
starts with the last message of every latched topic (same sequence number, marked by the
channel metadata ``antfield.latched``) and repeats the metadata and attachments added so far.
``first_part`` continues a series (a recorder restarted by the launcher writes its next
split index, even without splitting).

A full disk (any failed write): the file is cut back to its last whole record, given its
summary and closed, so it stays readable, and :class:`StorageFailed` names the file, the
bytes written and the messages kept; every later call raises it again. Room for the
summary is held ahead in an anonymous file on the same file system (``O_TMPFILE``, gone
with the process), released for the summary when the disk is full. The messages of the
chunk cut off are counted as dropped.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from mcap.writer import LIBRARY_IDENTIFIER

from stack.errors import RecordingError
from stack.recording.chunked import ChunkedMcapWriter
from stack.recording.profiles import KEY_CHANNEL_KEY
from stack.recording.reader import (
    LATCHED_CHANNEL_KEY,
    RECORDING_METADATA,
    STATS_METADATA,
    RecordingFileError,
)

SCHEMA_ENCODING = "jsonschema"
"""The schema encoding of a topic declared with schema bytes and no schema encoding."""
MESSAGE_ENCODING = "json"
# Foxglove treats times before this (2000-01-01) as "not a wall clock"; see TimeOffset.
MIN_WALL_CLOCK_NS = 946_684_800 * 1_000_000_000
_U64 = 1 << 64
_U32 = 1 << 32


class SchemaChanged(RecordingFileError):
    """A topic was offered with a schema or encoding other than the one it was registered with."""


class RecorderFinished(RecordingError):
    """A message, metadata or attachment was offered after ``finish()``."""


class StorageFailed(RecordingFileError):
    """A write to the recording failed (a full disk, an I/O error). The file was cut back
    to its last whole record and closed, with its summary when there was room for one
    (``readable``); ``bytes_written`` is its length, ``messages`` the messages it holds."""

    def __init__(self, path: object, message: str, *, bytes_written: int, messages: int,
                 readable: bool) -> None:
        self.bytes_written = bytes_written
        self.messages = messages
        self.readable = readable
        super().__init__(path, message)


class _Reserve:
    """Bytes held on the recording's file system for the summary of a file the disk fills
    up: an anonymous file (``O_TMPFILE`` where there is one: it goes with the process,
    even a killed one), grown with :func:`os.posix_fallocate` and closed to free it."""

    STEP = 64 * 1024

    def __init__(self, folder: Path) -> None:
        self.size = 0
        try:
            self._file: IO[bytes] | None = tempfile.TemporaryFile(dir=folder)  # noqa: SIM115
        except OSError:
            self._file = None  # no room even for that, or no such file system: no reserve

    def ensure(self, n: int) -> None:
        """Hold at least ``n`` bytes; OSError(ENOSPC) when the file system has no room."""
        if self._file is None or n <= self.size:
            return
        size = -(-n // self.STEP) * self.STEP
        try:
            os.posix_fallocate(self._file.fileno(), 0, size)
        except OSError as err:
            if err.errno in (errno.ENOSPC, errno.EDQUOT):
                raise
            self.release()  # not supported here: the summary takes its chances
            return
        self.size = size

    def release(self) -> None:
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None
            self.size = 0


class Compression(StrEnum):
    ZSTD = "zstd"
    LZ4 = "lz4"
    NONE = "none"


_MCAP_COMPRESSION = {Compression.ZSTD: "zstd", Compression.LZ4: "lz4", Compression.NONE: ""}


def open_output(path: Path) -> IO[bytes]:
    """The file a part is written to: unbuffered, so a write the disk refused is not tried
    again by a later flush (tests put a smaller disk here)."""
    return path.open("wb", buffering=0)


def antfield_library() -> str:
    """The library string written in every file header."""
    try:
        ours = version("antfield")
    except PackageNotFoundError:
        ours = "0+unknown"
    return f"antfield/{ours}; {LIBRARY_IDENTIFIER}"


@dataclass(frozen=True)
class TimeOffset:
    """Shift simulated stamps (which start near 0) onto the recording's wall-clock start.

    ``TimeOffset.sim_to_wall(first_sim_ns, recorder.wall_start_ns).apply(stamp_ns)``.
    """

    offset_ns: int = 0

    @classmethod
    def sim_to_wall(cls, sim_start_ns: int, wall_start_ns: int) -> TimeOffset:
        return cls(wall_start_ns - sim_start_ns)

    @staticmethod
    def is_wall_clock(t_ns: int) -> bool:
        """Whether ``t_ns`` looks like an epoch time (after 2000) rather than a sim time."""
        return t_ns >= MIN_WALL_CLOCK_NS

    def apply(self, t_ns: int) -> int:
        return t_ns + self.offset_ns


@dataclass
class TopicStats:
    """Per-topic counters: messages written, dropped before writing, failed validation,
    written without a full decode (``unchecked``: only their stamp was read), and refused
    unread for their size (``too_large``: over the topic's ``max_payload_bytes``)."""

    written: int = 0
    dropped: int = 0
    invalid: int = 0
    unchecked: int = 0
    too_large: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"written": self.written, "dropped": self.dropped, "invalid": self.invalid,
                "unchecked": self.unchecked, "too_large": self.too_large}


@dataclass(frozen=True)
class _TopicType:
    schema_name: str
    schema_data: bytes
    message_encoding: str
    schema_encoding: str
    metadata: tuple[tuple[str, str], ...] = ()
    channel_topic: str = ""


@dataclass(frozen=True)
class _Latched:
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    sequence: int


@dataclass(frozen=True)
class _Attachment:
    name: str
    media_type: str
    data: bytes
    log_time_ns: int
    create_time_ns: int


class _Part:
    """One open output file."""

    def __init__(self, path: Path, stream: IO[bytes], writer: ChunkedMcapWriter) -> None:
        self.path = path
        self.stream = stream
        self.writer = writer
        self.channels: dict[str, int] = {}
        self.schemas: dict[tuple[str, str, bytes], int] = {}
        self.start_log_ns: int | None = None
        self.oldest_pending_mono: int | None = None
        self.started = False
        """The header and the series' metadata are written."""
        self.stats_written = False
        self.closed = False


class McapRecorder:
    """Write raw bus messages to one MCAP file, or a split series of files.

    Use as a context manager, or call :meth:`finish` (idempotent). All methods are safe to
    call from several threads.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: Compression | str = Compression.ZSTD,
        chunk_size_bytes: int = 1 << 20,
        flush_interval_s: float = 0.5,
        max_size_bytes: int | None = None,
        max_duration_ns: int | None = None,
        latched_topics: Iterable[str] = (),
        profile: str = "",
        library: str | None = None,
        recording_id: str | None = None,
        overwrite: bool = False,
        fsync: bool = False,
        background_flush: bool = True,
        first_part: int = 0,
        on_file: Callable[[Path], None] | None = None,
        reserve: bool = True,
    ) -> None:
        try:
            self._compression = Compression(compression)
        except ValueError as err:
            raise RecordingError(
                f"unknown compression {compression!r}; known: zstd, lz4, none"
            ) from err
        if chunk_size_bytes <= 0:
            raise RecordingError(f"chunk_size_bytes must be positive, got {chunk_size_bytes}")
        if not 0 < flush_interval_s <= 1.0:
            raise RecordingError(
                f"flush_interval_s must be in (0, 1] s for crash safety, got {flush_interval_s}"
            )
        if max_size_bytes is not None and max_size_bytes <= 0:
            raise RecordingError(f"max_size_bytes must be positive, got {max_size_bytes}")
        if max_duration_ns is not None and max_duration_ns <= 0:
            raise RecordingError(f"max_duration_ns must be positive, got {max_duration_ns}")
        if first_part < 0:
            raise RecordingError(f"first_part must be >= 0, got {first_part}")
        self._base = Path(path)
        self._split = max_size_bytes is not None or max_duration_ns is not None
        self._chunk_size = chunk_size_bytes
        self._flush_interval_ns = int(flush_interval_s * 1e9)
        self._max_size = max_size_bytes
        self._max_duration = max_duration_ns
        self._latched_topics = set(latched_topics)
        self._profile = profile
        self._library = library if library is not None else antfield_library()
        self.recording_id = recording_id or uuid.uuid4().hex
        self._overwrite = overwrite
        self._fsync = fsync
        self._first_part = first_part
        self._on_file = on_file
        self._reserve: _Reserve | None = None
        self._use_reserve = reserve
        self.wall_start_ns = time.time_ns()

        self._lock = threading.RLock()
        self._types: dict[str, _TopicType] = {}
        self._stats: dict[str, TopicStats] = {}
        self._sequence: dict[str, int] = {}
        self._latched: dict[str, _Latched] = {}
        self._metadata: list[tuple[str, dict[str, str]]] = []
        self._attachments: list[_Attachment] = []
        self._paths: list[Path] = []
        self._finished = False
        self._failed: StorageFailed | None = None
        self._part: _Part = self._open_part()

        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            self._flusher = threading.Thread(
                target=self._flush_loop, name=f"mcap-flush:{self._base.name}", daemon=True
            )
            self._flusher.start()

    # -- context manager --------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()

    # -- public API -------------------------------------------------------------------------

    @property
    def paths(self) -> list[Path]:
        """Every file written so far, in order (the last one is open until finish)."""
        with self._lock:
            return list(self._paths)

    @property
    def base(self) -> Path:
        """The path the split files are named after."""
        return self._base

    @property
    def failed(self) -> StorageFailed | None:
        """Why the recording stopped writing (a full disk), or None."""
        return self._failed

    def declare_topic(
        self, topic: str, schema_name: str, schema_data: bytes, message_encoding: str,
        *, schema_encoding: str | None = None, metadata: Mapping[str, str] | None = None,
        channel_topic: str | None = None,
    ) -> None:
        """Fix ``topic``'s type (schema name, schema bytes, message encoding; the schema
        encoding defaults to ``jsonschema`` when there are schema bytes) and its channel's
        metadata for :meth:`write_batch`. Raises :class:`SchemaChanged` if it was seen
        with another. ``channel_topic`` names the MCAP channel otherwise than ``topic``
        (the ``ros2`` profile's ``/scan``); the channel then carries ``topic`` in its
        metadata (``antfield.key``), and stats, latching and sequences stay ``topic``'s."""
        with self._lock:
            self._check_open()
            self._declare(topic, schema_name, schema_data, message_encoding, schema_encoding,
                          metadata, channel_topic)

    def _declare(
        self, topic: str, schema_name: str, schema_data: bytes, message_encoding: str,
        schema_encoding: str | None = None, metadata: Mapping[str, str] | None = None,
        channel_topic: str | None = None,
    ) -> None:
        if schema_encoding is None:
            schema_encoding = SCHEMA_ENCODING if schema_data else ""
        extra = dict(metadata or {})
        if channel_topic is not None and channel_topic != topic:
            extra[KEY_CHANNEL_KEY] = topic
        else:
            channel_topic = None
        meta = tuple(sorted((str(k), str(v)) for k, v in extra.items()))
        topic_type = self._types.get(topic)
        if topic_type is None:
            self._types[topic] = _TopicType(schema_name, bytes(schema_data), message_encoding,
                                            schema_encoding, meta, channel_topic or "")
            return
        if (
            topic_type.schema_name != schema_name
            or topic_type.message_encoding != message_encoding
            or topic_type.schema_encoding != schema_encoding
            or topic_type.schema_data != schema_data
            or (metadata is not None and topic_type.metadata != meta)
            or (channel_topic is not None and topic_type.channel_topic != channel_topic)
        ):
            raise SchemaChanged(
                self._part.path,
                f"topic {topic!r} is recorded as {topic_type.schema_name!r} "
                f"({topic_type.message_encoding}); refusing {schema_name!r} "
                f"({message_encoding}) with a different schema",
            )

    def write_message(
        self,
        topic: str,
        schema_name: str,
        schema_data: bytes,
        message_encoding: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        *,
        schema_encoding: str | None = None,
    ) -> None:
        """Record one message as given. Raises :class:`SchemaChanged` if ``topic`` was seen
        with another schema name, schema or encoding."""
        with self._lock:
            self._check_open()
            self._declare(topic, schema_name, schema_data, message_encoding, schema_encoding)
            self._write_batch(((topic, data, log_time_ns, publish_time_ns),))

    def write_batch(self, messages: Iterable[tuple[str, bytes, int, int]]) -> int:
        """Record ``(topic, payload, log_time_ns, publish_time_ns)`` tuples of topics fixed by
        :meth:`declare_topic`, in order, under one lock (the recorder's hot path). Returns
        how many were written; RecordingError for an undeclared topic or a bad time."""
        with self._lock:
            self._check_open()
            return self._write_batch(messages)

    def _write_batch(self, messages: Iterable[tuple[str, bytes, int, int]]) -> int:
        part = self._part
        add = part.writer.add_message
        channels = part.channels
        sequences = self._sequence
        latched_topics = self._latched_topics
        split = self._split
        stats_of = self._stats
        if part.oldest_pending_mono is None:
            part.oldest_pending_mono = time.monotonic_ns()
        n = 0
        last_topic = ""
        stats = TopicStats()
        try:
            for topic, data, log_ns, publish_ns in messages:
                if not (0 <= log_ns < _U64 and 0 <= publish_ns < _U64) or type(
                    log_ns
                ) is not int or type(publish_ns) is not int:
                    raise RecordingError(
                        f"{topic}: log_time_ns and publish_time_ns must be uint64 ints, got "
                        f"{log_ns!r}, {publish_ns!r}"
                    )
                if split and part.start_log_ns is not None and self._should_roll(part, log_ns):
                    part = self._roll(log_ns)
                    add, channels = part.writer.add_message, part.channels
                    part.oldest_pending_mono = time.monotonic_ns()
                channel_id = channels.get(topic)
                if channel_id is None:
                    if topic not in self._types:
                        raise RecordingError(f"{topic}: write_batch before declare_topic")
                    channel_id = self._register(part, topic)
                sequence = (sequences.get(topic, 0) % (_U32 - 1)) + 1
                sequences[topic] = sequence
                if topic != last_topic:
                    stats = stats_of.get(topic) or self._stats_for(topic)
                    last_topic = topic
                stats.written += 1  # before the add: a chunk cut by a full disk un-counts it
                add(channel_id, log_ns, data, publish_ns, sequence)
                if part.start_log_ns is None:
                    part.start_log_ns = log_ns
                if topic in latched_topics:
                    self._latched[topic] = _Latched(log_ns, publish_ns, bytes(data), sequence)
                n += 1
        except OSError as err:
            raise self._fail(part, err) from err
        self._maybe_flush(part)
        return n

    def add_latched(self, topic: str) -> None:
        """Mark ``topic`` latched (re-written at the start of each split file). Call it before
        the topic's first message: the channel record carries the mark."""
        with self._lock:
            self._latched_topics.add(topic)

    def count_dropped(self, topic: str, n: int = 1) -> None:
        """Count messages of ``topic`` lost before reaching the writer (queue overflow)."""
        with self._lock:
            self._stats_for(topic).dropped += n

    def count_invalid(self, topic: str, n: int = 1) -> None:
        """Count messages of ``topic`` that failed validation and were not written."""
        with self._lock:
            self._stats_for(topic).invalid += n

    def count_unchecked(self, topic: str, n: int = 1) -> None:
        """Count messages of ``topic`` written after reading only their stamp."""
        with self._lock:
            self._stats_for(topic).unchecked += n

    def count_too_large(self, topic: str, n: int = 1) -> None:
        """Count messages of ``topic`` not written for being over the topic's size limit."""
        with self._lock:
            self._stats_for(topic).too_large += n

    def stats(self) -> dict[str, TopicStats]:
        """A copy of the per-topic counters since the recorder started (all files)."""
        with self._lock:
            return {t: TopicStats(s.written, s.dropped, s.invalid, s.unchecked, s.too_large)
                    for t, s in self._stats.items()}

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Add a metadata record (repeated in every later split file)."""
        clean = {str(k): str(v) for k, v in data.items()}
        with self._lock:
            self._check_open()
            self._metadata.append((name, clean))
            self._guard(self._part, lambda: self._part.writer.add_metadata(name, clean))

    def add_attachment(
        self,
        name: str,
        media_type: str,
        data: bytes,
        *,
        log_time_ns: int | None = None,
        create_time_ns: int = 0,
    ) -> None:
        """Add an attachment, e.g. the launch file (repeated in every later split file)."""
        attachment = _Attachment(
            name, media_type, bytes(data),
            log_time_ns if log_time_ns is not None else time.time_ns(), create_time_ns,
        )
        with self._lock:
            self._check_open()
            self._attachments.append(attachment)
            self._write_attachment(self._part, attachment)

    def flush(self) -> None:
        """Close the chunk in progress and flush the file now."""
        with self._lock:
            self._check_open()
            self._flush(self._part)

    def finish(self) -> None:
        """Write stats, indexes and summary, and close the file. Safe to call twice."""
        with self._lock:
            if self._finished:
                return
            self._finished = True
        self._stop.set()
        if self._flusher is not None:
            self._flusher.join()
        with self._lock:
            try:
                if self._failed is None:
                    self._close_part(self._part)
            finally:
                if self._reserve is not None:
                    self._reserve.release()
            if self._failed is not None:
                raise self._failed

    # -- internals --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._failed is not None:
            raise self._failed
        if self._finished:
            raise RecorderFinished(f"{self._base}: recorder is finished")

    def _stats_for(self, topic: str) -> TopicStats:
        stats = self._stats.get(topic)
        if stats is None:
            stats = self._stats[topic] = TopicStats()
        return stats

    def _part_path(self, index: int) -> Path:
        if not self._split and not self._first_part:
            return self._base
        return self._base.with_name(
            f"{self._base.stem}_{self._first_part + index:03d}{self._base.suffix}"
        )

    def _open_part(self) -> _Part:
        path = self._part_path(len(self._paths))
        problem, cause = "", None
        if path.exists() and not self._overwrite:
            problem = "exists already, not overwriting"
        else:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                stream = open_output(path)
            except OSError as err:
                problem, cause = f"cannot create: {err.strerror or err}", err
        if problem:
            full = cause is not None and cause.errno in (errno.ENOSPC, errno.EDQUOT)
            if not self._paths and not full:
                raise RecordingFileError(path, problem) from cause  # a bad path, up front
            # the next split file: the recording stops here, the files before are complete
            before = f"; the files before it are complete: {self._paths[-1]}" if (
                self._paths) else ""
            self._failed = StorageFailed(path, problem + before, bytes_written=0, messages=0,
                                         readable=False)
            raise self._failed from cause
        if self._reserve is None and self._use_reserve:
            self._reserve = _Reserve(path.parent)
        writer = ChunkedMcapWriter(
            stream, chunk_size=self._chunk_size,
            compression=_MCAP_COMPRESSION[self._compression],
        )
        part = _Part(path, stream, writer)
        self._paths.append(path)

        def start() -> None:
            writer.start(profile=self._profile, library=self._library)
            writer.add_metadata(
                RECORDING_METADATA,
                {
                    "recording_id": self.recording_id,
                    "part": str(self._first_part + len(self._paths) - 1),
                    "wall_start_ns": str(self.wall_start_ns),
                    "library": self._library,
                },
            )
            for name, data in self._metadata:
                writer.add_metadata(name, data)
            for a in self._attachments:
                writer.add_attachment(create_time=a.create_time_ns, log_time=a.log_time_ns,
                                      name=a.name, media_type=a.media_type, data=a.data)
            self._hold_reserve(part)

        self._guard(part, start)
        part.started = True
        if self._on_file is not None:
            self._on_file(path)
        return part

    def _register(self, part: _Part, topic: str) -> int:
        """Schema (once per part) and channel records of ``topic``; the writer puts each
        both outside the chunks, so a corrupt chunk never takes the definitions with it,
        and into the chunk in progress (duplicate identical records are valid)."""
        topic_type = self._types[topic]
        writer = part.writer
        schema_id = 0
        encoding = topic_type.schema_encoding
        if topic_type.schema_data or topic_type.schema_name:
            key = (topic_type.schema_name, encoding, topic_type.schema_data)
            schema_id = part.schemas.get(key, 0)
            if not schema_id:
                schema_id = writer.register_schema(
                    topic_type.schema_name, encoding, topic_type.schema_data
                )
                part.schemas[key] = schema_id
        metadata = dict(topic_type.metadata)
        if topic in self._latched_topics:
            metadata[LATCHED_CHANNEL_KEY] = "true"
        channel_id = writer.register_channel(
            topic_type.channel_topic or topic, topic_type.message_encoding, schema_id, metadata
        )
        part.channels[topic] = channel_id
        return channel_id

    def _write(
        self, part: _Part, topic: str, data: bytes, log_ns: int, publish_ns: int, sequence: int
    ) -> None:
        channel_id = part.channels.get(topic)
        try:
            if channel_id is None:
                channel_id = self._register(part, topic)
            part.writer.add_message(channel_id, log_ns, data, publish_ns, sequence)
        except OSError as err:
            raise self._fail(part, err) from err
        if part.start_log_ns is None:
            part.start_log_ns = log_ns
        if part.oldest_pending_mono is None:
            part.oldest_pending_mono = time.monotonic_ns()

    def _write_attachment(self, part: _Part, a: _Attachment) -> None:
        self._guard(
            part,
            lambda: part.writer.add_attachment(
                create_time=a.create_time_ns, log_time=a.log_time_ns, name=a.name,
                media_type=a.media_type, data=a.data,
            ),
        )

    def _should_roll(self, part: _Part, log_ns: int) -> bool:
        if (
            self._max_duration is not None
            and part.start_log_ns is not None
            and log_ns - part.start_log_ns >= self._max_duration
        ):
            return True
        if self._max_size is not None:
            return part.writer.tell() + part.writer.chunk_bytes >= self._max_size
        return False

    def _roll(self, log_ns: int) -> _Part:
        self._close_part(self._part)
        part = self._open_part()
        self._part = part
        for topic in sorted(self._latched):
            last = self._latched[topic]
            # Re-written at the roll time so the new file's range stays tight; the original
            # stamp and sequence number let readers of the series drop the copy.
            self._write(part, topic, last.data, max(log_ns, last.log_time_ns),
                        last.publish_time_ns, last.sequence)
        return part

    def _maybe_flush(self, part: _Part) -> None:
        oldest = part.oldest_pending_mono
        if oldest is not None and time.monotonic_ns() - oldest >= self._flush_interval_ns:
            self._flush(part)

    def _flush(self, part: _Part) -> None:
        def do() -> None:
            part.writer.flush()
            if self._fsync:
                os.fsync(part.stream.fileno())
            self._hold_reserve(part)

        self._guard(part, do)
        part.oldest_pending_mono = None

    def _hold_reserve(self, part: _Part) -> None:
        """Grow the reserve to what the summary of ``part`` needs now (OSError(ENOSPC):
        the disk is full, and the summary still fits in what is held)."""
        if self._reserve is not None:
            stats = sum(len(t) + 120 for t in self._stats)
            self._reserve.ensure(part.writer.summary_bound() + stats + 4096)

    def _flush_loop(self) -> None:
        period_s = self._flush_interval_ns / 4e9
        while not self._stop.wait(period_s):
            with self._lock:
                if self._finished or self._failed is not None:
                    return
                try:
                    self._maybe_flush(self._part)
                except RecordingError:
                    return  # kept in self._failed: the next call raises it

    def _stats_record(self) -> dict[str, str]:
        return {t: json.dumps(s.as_dict()) for t, s in sorted(self._stats.items())}

    def _close_part(self, part: _Part) -> None:
        def do() -> None:
            part.writer.add_metadata(STATS_METADATA, self._stats_record())
            part.stats_written = True
            part.writer.finish()
            if self._fsync:
                os.fsync(part.stream.fileno())

        try:
            self._guard(part, do)
        finally:
            part.closed = True
            with contextlib.suppress(OSError):
                part.stream.close()

    def _guard(self, part: _Part, action: Callable[[], None]) -> None:
        try:
            action()
        except OSError as err:
            raise self._fail(part, err) from err

    def _fail(self, part: _Part, err: OSError) -> StorageFailed:
        """A write to ``part`` failed: cut it back to its last whole record, write its
        summary in the room the reserve held, close it; the error every later call raises."""
        if self._failed is not None:
            return self._failed
        reason = err.strerror or str(err)
        if self._reserve is not None:
            self._reserve.release()
        if not part.started:  # not even the header and metadata: nothing worth keeping
            with contextlib.suppress(OSError):
                part.stream.close()
            with contextlib.suppress(OSError):
                part.path.unlink()
            part.closed = True
            if part.path in self._paths:
                self._paths.remove(part.path)
            before = f"; the files before it are complete: {self._paths[-1]}" if (
                self._paths) else ""
            self._failed = StorageFailed(
                part.path, f"cannot start the file: {reason}; removed it{before}",
                bytes_written=0, messages=0, readable=False)
            return self._failed
        readable = False
        try:
            lost = part.writer.rollback()
            topics = {cid: topic for topic, cid in part.channels.items()}
            for cid, n in lost.items():
                stats = self._stats_for(topics.get(cid, "?"))
                n = min(n, stats.written)
                stats.written -= n
                stats.dropped += n
            if not part.stats_written:
                part.writer.add_metadata(STATS_METADATA, self._stats_record())
            part.writer.finish()
            if self._fsync:
                os.fsync(part.stream.fileno())
            readable = True
        except OSError:
            with contextlib.suppress(OSError):
                part.writer.rollback()
        finally:
            part.closed = True
            with contextlib.suppress(OSError):
                part.stream.close()
        size = part.writer.tell()
        kept = part.writer.message_count
        end = (f"closed it with its summary ({kept:,} messages): readable" if readable else
               f"it ends at its last whole record: run `antfield recover {part.path}`")
        self._failed = StorageFailed(
            part.path, f"cannot write: {reason} after {size:,} bytes; {end}",
            bytes_written=size, messages=kept, readable=readable)
        return self._failed
