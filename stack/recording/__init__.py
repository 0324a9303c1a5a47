"""MCAP recording core, pure of Zenoh: write raw bus payloads, read them back, inspect, recover.

- :class:`~stack.recording.writer.McapRecorder` — raw writer (topic, schema name, JSON schema
  bytes, message encoding, payload bytes, log/publish time in ns).
- :func:`~stack.recording.reader.iter_messages` — typed messages from one or several files,
  merged by log time.
- :func:`~stack.recording.info.inspect` / :func:`~stack.recording.info.format_info`.
- :func:`~stack.recording.recover.recover`.
"""

from stack.recording.info import RecordingInfo, TopicInfo, format_info, inspect
from stack.recording.reader import (
    NeedsRecovery,
    RecordedMessage,
    RecordingFileError,
    first_messages,
    iter_messages,
    latched_messages,
    read_stats,
)
from stack.recording.recover import RecoverReport, SkippedChunk, recover
from stack.recording.writer import (
    Compression,
    McapRecorder,
    RecorderFinished,
    SchemaChanged,
    TimeOffset,
    TopicStats,
)

__all__ = [
    "Compression",
    "McapRecorder",
    "NeedsRecovery",
    "RecordedMessage",
    "RecorderFinished",
    "RecordingFileError",
    "RecordingInfo",
    "RecoverReport",
    "SchemaChanged",
    "SkippedChunk",
    "TimeOffset",
    "TopicInfo",
    "TopicStats",
    "first_messages",
    "format_info",
    "inspect",
    "iter_messages",
    "latched_messages",
    "read_stats",
    "recover",
]
