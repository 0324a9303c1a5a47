"""What is in a recording, and whether it is whole (``antfield info``, like ``mcap info``).

``inspect`` walks the file record by record with :class:`RecordScanner`, checking every chunk's
CRC and the summary's, so that a file cut short by a crash or with a damaged chunk is
reported as needing recovery with the reason and byte offset, instead of failing later in a
viewer. Counts, times and rates come from the messages actually readable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mcap.records import Attachment, Channel, DataEnd, Message, Metadata, Schema

from stack.recording.reader import NeedsRecovery, RecordScanner, ScannedChunk, ScannedRecord


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    message_count: int
    frequency_hz: float | None
    schema_name: str
    schema_encoding: str
    message_encoding: str
    channel_id: int
    first_log_ns: int | None
    last_log_ns: int | None


@dataclass(frozen=True)
class AttachmentInfo:
    name: str
    media_type: str
    size_bytes: int
    log_time_ns: int


@dataclass(frozen=True)
class ChunkProblem:
    index: int
    offset: int
    reason: str


@dataclass(frozen=True)
class RecordingInfo:
    path: Path
    size_bytes: int
    library: str
    profile: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: tuple[TopicInfo, ...]
    compression: dict[str, int]
    chunk_count: int
    compressed_bytes: int
    uncompressed_bytes: int
    metadata: tuple[tuple[str, dict[str, str]], ...]
    attachments: tuple[AttachmentInfo, ...]
    complete: bool
    problem: str | None
    corrupt_chunks: tuple[ChunkProblem, ...] = field(default=())

    @property
    def duration_ns(self) -> int:
        if self.start_ns is None or self.end_ns is None:
            return 0
        return self.end_ns - self.start_ns

    @property
    def status(self) -> str:
        return "complete" if self.complete else "needs recovery"

    def require_complete(self) -> None:
        """Raise :class:`NeedsRecovery` with the reason unless the file is complete."""
        if not self.complete:
            raise NeedsRecovery(
                self.path, f"{self.problem}; run `antfield recover {self.path}`"
            )


@dataclass
class _Acc:
    count: int = 0
    first: int | None = None
    last: int | None = None


def inspect(path: str | Path) -> RecordingInfo:
    """Describe ``path`` and check it end to end. Never raises for damage; raises
    :class:`~stack.recording.reader.RecordingFileError` only if the file cannot be read
    (:class:`~stack.recording.reader.ChunkTooLarge`: not within the chunk limit)."""
    scanner = RecordScanner(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    per_channel: dict[int, _Acc] = {}
    compression: dict[str, int] = {}
    compressed = uncompressed = 0
    chunk_count = 0
    metadata: list[tuple[str, dict[str, str]]] = []
    attachments: list[AttachmentInfo] = []
    in_summary = False

    def take(record: object) -> None:
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message):
            acc = per_channel.setdefault(record.channel_id, _Acc())
            acc.count += 1
            t = record.log_time
            acc.first = t if acc.first is None else min(acc.first, t)
            acc.last = t if acc.last is None else max(acc.last, t)

    for item in scanner:
        if isinstance(item, ScannedChunk):
            chunk_count += 1
            name = item.chunk.compression or "none"
            compression[name] = compression.get(name, 0) + 1
            compressed += len(item.chunk.data)
            uncompressed += item.chunk.uncompressed_size
            for record in item.records or ():
                take(record)
            continue
        assert isinstance(item, ScannedRecord)
        record = item.record
        if isinstance(record, DataEnd):
            in_summary = True
        if isinstance(record, Metadata) and not in_summary:
            metadata.append((record.name, dict(record.metadata)))
        elif isinstance(record, Attachment) and not in_summary:
            attachments.append(
                AttachmentInfo(record.name, record.media_type, len(record.data), record.log_time)
            )
        else:
            take(record)

    topics: list[TopicInfo] = []
    for channel_id in sorted(set(channels) | set(per_channel)):
        acc = per_channel.get(channel_id, _Acc())
        channel = channels.get(channel_id)
        schema = schemas.get(channel.schema_id) if channel is not None else None
        hz = None
        if acc.first is not None and acc.last is not None and acc.last > acc.first:
            hz = (acc.count - 1) / ((acc.last - acc.first) / 1e9)
        topics.append(
            TopicInfo(
                topic=channel.topic if channel is not None else f"<unknown channel {channel_id}>",
                message_count=acc.count,
                frequency_hz=hz,
                schema_name=schema.name if schema is not None else "",
                schema_encoding=schema.encoding if schema is not None else "",
                message_encoding=channel.message_encoding if channel is not None else "",
                channel_id=channel_id,
                first_log_ns=acc.first,
                last_log_ns=acc.last,
            )
        )
    firsts = [t.first_log_ns for t in topics if t.first_log_ns is not None]
    lasts = [t.last_log_ns for t in topics if t.last_log_ns is not None]
    header = scanner.header
    return RecordingInfo(
        path=Path(path),
        size_bytes=scanner.size,
        library=header.library if header is not None else "",
        profile=header.profile if header is not None else "",
        message_count=sum(t.message_count for t in topics),
        start_ns=min(firsts) if firsts else None,
        end_ns=max(lasts) if lasts else None,
        topics=tuple(topics),
        compression=compression,
        chunk_count=chunk_count,
        compressed_bytes=compressed,
        uncompressed_bytes=uncompressed,
        metadata=tuple(metadata),
        attachments=tuple(attachments),
        complete=scanner.complete,
        problem=scanner.problem,
        corrupt_chunks=tuple(
            ChunkProblem(c.index, c.offset, c.fault or "") for c in scanner.faults
        ),
    )


def _stamp(t_ns: int | None) -> str:
    if t_ns is None:
        return "-"
    seconds, nanos = divmod(t_ns, 1_000_000_000)
    iso = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{iso}.{nanos:09d}Z ({seconds}.{nanos:09d})"


def _size(n: int) -> str:
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.2f} {unit}"
        value /= 1024
    return f"{n} B"


def format_info(info: RecordingInfo) -> str:
    """A human-readable summary in the style of ``mcap info`` and ``ros2 bag info``."""
    if info.complete:
        status = "complete"
    else:
        status = f"NEEDS RECOVERY: {info.problem}; run `antfield recover {info.path}`"
    lines = [
        f"path:        {info.path}",
        f"status:      {status}",
        f"library:     {info.library}",
        f"profile:     {info.profile or '-'}",
        f"size:        {_size(info.size_bytes)}",
        f"messages:    {info.message_count}",
        f"duration:    {info.duration_ns / 1e9:.3f} s",
        f"start:       {_stamp(info.start_ns)}",
        f"end:         {_stamp(info.end_ns)}",
    ]
    if info.chunk_count:
        kinds = ", ".join(f"{k}: {v}" for k, v in sorted(info.compression.items()))
        ratio = (
            f", {100 * info.compressed_bytes / info.uncompressed_bytes:.1f}% of original"
            if info.uncompressed_bytes else ""
        )
        lines.append(f"compression: {info.chunk_count} chunks ({kinds}{ratio})")
    else:
        lines.append("compression: no chunks")
    for problem in info.corrupt_chunks:
        lines.append(f"  corrupt chunk {problem.index} at byte {problem.offset}: {problem.reason}")
    lines.append(f"channels:    {len(info.topics)}")
    width = max((len(t.topic) for t in info.topics), default=0)
    count_width = max((len(str(t.message_count)) for t in info.topics), default=1)
    for t in info.topics:
        hz = f"{t.frequency_hz:9.2f} Hz" if t.frequency_hz is not None else "        - Hz"
        schema = t.schema_name or "(no schema)"
        lines.append(
            f"  ({t.channel_id}) {t.topic:<{width}}  {t.message_count:>{count_width}} msgs  {hz}"
            f"  : {schema} [{t.schema_encoding or '-'}] {t.message_encoding}"
        )
    lines.append(f"metadata:    {len(info.metadata)}")
    for name, values in info.metadata:
        shown = ", ".join(f"{k}={v}" for k, v in values.items())
        if len(shown) > 200:
            shown = shown[:197] + "..."
        lines.append(f"  {name}: {shown}")
    lines.append(f"attachments: {len(info.attachments)}")
    for a in info.attachments:
        lines.append(f"  {a.name}  {a.media_type}  {_size(a.size_bytes)}")
    return "\n".join(lines)
