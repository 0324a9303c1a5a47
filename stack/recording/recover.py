"""Rebuild a complete, indexed MCAP file from a truncated or partly corrupt one.

``recover(src, dst)`` reads ``src`` record by record (never trusting its summary), keeps
every chunk whose data decompresses and matches its CRC, and every complete record outside
the chunks (schemas, channels, messages, metadata, attachments), and writes them through
mcap's ``Writer`` into a fresh file with message indexes and a summary. A damaged chunk is
skipped and reported with its index, byte offset and reason; the messages it held are
counted from the message-index records that follow it when those survived. A chunk
declaring more than its data can hold is damaged and skipped like one; a chunk over the
reading limit (``ANTFIELD_MAX_CHUNK_BYTES``) stops the recovery before ``dst`` is created
(:class:`~stack.recording.reader.ChunkTooLarge`), rather than drop a chunk that may be whole.

Two passes: the first gathers every schema and channel definition (from the data section,
intact chunks and, when present, the summary), so a message is never lost only because its
channel was defined in a chunk that did not survive.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import (
    Attachment,
    Channel,
    DataEnd,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    Schema,
)
from mcap.writer import CompressionType, IndexType, Writer

from stack.recording.reader import (
    RecordingFileError,
    RecordScanner,
    ScannedChunk,
    ScannedRecord,
)

RECOVERY_METADATA = "antfield.recovery"

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}


@dataclass(frozen=True)
class SkippedChunk:
    """A chunk that was not kept: where it was, why, and how many messages it held (if the
    message indexes after it say so)."""

    index: int
    offset: int
    reason: str
    messages: int | None


@dataclass(frozen=True)
class RecoverReport:
    src: Path
    dst: Path
    source_problem: str | None
    chunks_kept: int
    skipped_chunks: tuple[SkippedChunk, ...]
    messages_kept: int
    messages_lost: int
    messages_without_channel: int
    truncated_at: int | None
    tail_bytes_lost: int
    metadata_kept: int
    attachments_kept: int

    @property
    def was_complete(self) -> bool:
        return self.source_problem is None

    def summary(self) -> str:
        """One paragraph for the CLI."""
        lines = [
            f"recovered {self.src} -> {self.dst}: {self.messages_kept} messages kept, "
            f"{self.messages_lost} known lost, {self.chunks_kept} chunks kept, "
            f"{len(self.skipped_chunks)} skipped"
        ]
        if self.source_problem:
            lines.append(f"  source: {self.source_problem}")
        for c in self.skipped_chunks:
            held = f"{c.messages} messages" if c.messages is not None else "unknown messages"
            lines.append(f"  skipped chunk {c.index} at byte {c.offset} ({held}): {c.reason}")
        if self.truncated_at is not None:
            lines.append(
                f"  truncated at byte {self.truncated_at}: {self.tail_bytes_lost} trailing "
                f"bytes (an unfinished record) dropped"
            )
        if self.messages_without_channel:
            lines.append(
                f"  {self.messages_without_channel} messages dropped: channel never defined"
            )
        return "\n".join(lines)


class _Definitions:
    def __init__(self) -> None:
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}

    def take(self, record: McapRecord) -> None:
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            self.channels.setdefault(record.id, record)


class _Output:
    """The new file: registers schemas and channels lazily, mapping old ids to new ones."""

    def __init__(self, writer: Writer, definitions: _Definitions) -> None:
        self.writer = writer
        self.definitions = definitions
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.kept = 0
        self.orphans = 0

    def message(self, message: Message) -> None:
        new_channel = self.channel_ids.get(message.channel_id)
        if new_channel is None:
            channel = self.definitions.channels.get(message.channel_id)
            if channel is None:
                self.orphans += 1
                return
            new_schema = 0
            if channel.schema_id != 0:
                schema = self.definitions.schemas.get(channel.schema_id)
                if schema is None:
                    self.orphans += 1
                    return
                new_schema = self.schema_ids.get(schema.id, 0)
                if not new_schema:
                    new_schema = self.writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                    self.schema_ids[schema.id] = new_schema
            new_channel = self.writer.register_channel(
                channel.topic, channel.message_encoding, new_schema, dict(channel.metadata)
            )
            self.channel_ids[message.channel_id] = new_channel
        self.writer.add_message(
            channel_id=new_channel, log_time=message.log_time, data=message.data,
            publish_time=message.publish_time, sequence=message.sequence,
        )
        self.kept += 1


def recover(src: str | Path, dst: str | Path, *, overwrite: bool = False) -> RecoverReport:
    """Write to ``dst`` everything intact in ``src``; see the module docstring."""
    src_path, dst_path = Path(src), Path(dst)
    if src_path.resolve() == dst_path.resolve():
        raise RecordingFileError(dst_path, "recover needs a destination other than the source")
    if dst_path.exists() and not overwrite:
        raise RecordingFileError(dst_path, "exists already, not overwriting")

    definitions = _Definitions()
    compression = CompressionType.ZSTD
    first_pass = RecordScanner(src_path)
    found_compression = False
    for item in first_pass:
        if isinstance(item, ScannedChunk):
            if item.records is None:
                continue
            if not found_compression:
                compression = _COMPRESSION.get(item.chunk.compression, CompressionType.ZSTD)
                found_compression = True
            for record in item.records:
                definitions.take(record)
        else:
            definitions.take(item.record)
    if first_pass.header is None:
        raise RecordingFileError(src_path, first_pass.problem or "no MCAP header", 0)

    scanner = RecordScanner(src_path)
    skipped: list[SkippedChunk] = []
    chunks_kept = metadata_kept = attachments_kept = 0
    try:
        stream = dst_path.open("wb")
    except OSError as err:
        raise RecordingFileError(dst_path, f"cannot create: {err.strerror or err}") from err
    with stream:
        header = first_pass.header
        writer = Writer(stream, compression=compression, index_types=IndexType.ALL)
        library = f"{header.library}; recovered by antfield" if header.library else "antfield"
        writer.start(profile=header.profile, library=library)
        out = _Output(writer, definitions)
        pending_fault: SkippedChunk | None = None
        lost_in_pending = 0
        in_summary = False

        def close_pending() -> None:
            nonlocal pending_fault, lost_in_pending
            if pending_fault is not None:
                skipped.append(
                    SkippedChunk(
                        pending_fault.index, pending_fault.offset, pending_fault.reason,
                        lost_in_pending if lost_in_pending else None,
                    )
                )
            pending_fault = None
            lost_in_pending = 0

        for item in scanner:
            if isinstance(item, ScannedChunk):
                close_pending()
                if item.records is None:
                    pending_fault = SkippedChunk(item.index, item.offset, item.fault or "", None)
                    continue
                chunks_kept += 1
                for record in item.records:
                    if isinstance(record, Message):
                        out.message(record)
                continue
            assert isinstance(item, ScannedRecord)
            record = item.record
            if isinstance(record, MessageIndex):
                if pending_fault is not None:
                    lost_in_pending += len(record.records)
                continue
            close_pending()
            if isinstance(record, DataEnd):
                in_summary = True
            elif in_summary:
                continue
            elif isinstance(record, Message):
                out.message(record)
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                metadata_kept += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    create_time=record.create_time, log_time=record.log_time,
                    name=record.name, media_type=record.media_type, data=record.data,
                )
                attachments_kept += 1
        close_pending()

        truncated_at = None
        tail = 0
        if scanner.footer is None and scanner.problem is not None:
            truncated_at = scanner.end_offset
            tail = scanner.size - scanner.end_offset
        lost = sum(c.messages or 0 for c in skipped)
        writer.add_metadata(
            RECOVERY_METADATA,
            {
                "source": str(src_path),
                "source_problem": scanner.problem or "",
                "chunks_kept": str(chunks_kept),
                "chunks_skipped": str(len(skipped)),
                "messages_kept": str(out.kept),
                "messages_lost_known": str(lost),
                "truncated_at": "" if truncated_at is None else str(truncated_at),
            },
        )
        writer.finish()  # type: ignore[no-untyped-call]

    return RecoverReport(
        src=src_path,
        dst=dst_path,
        source_problem=scanner.problem,
        chunks_kept=chunks_kept,
        skipped_chunks=tuple(skipped),
        messages_kept=out.kept,
        messages_lost=lost,
        messages_without_channel=out.orphans,
        truncated_at=truncated_at,
        tail_bytes_lost=tail,
        metadata_kept=metadata_kept,
        attachments_kept=attachments_kept,
    )
