"""MCAP recording core, pure of Zenoh: write bus payloads, read them back, inspect, recover.

- :class:`~stack.recording.writer.McapRecorder` — raw writer (topic, schema name, schema
  encoding and bytes, message encoding, message bytes, log/publish time in ns).
- :mod:`~stack.recording.profiles` — how each topic is written (``foxglove``: the
  Foxglove-typed topics as foxglove-sdk protobuf, the rest as JSON; ``json``) and how a
  recorded channel is read back as the bus's payloads.
- :func:`~stack.recording.reader.iter_messages` — the bus's payloads from one or several
  files, merged by log time.
- :func:`~stack.recording.info.inspect` / :func:`~stack.recording.info.format_info`.
- :func:`~stack.recording.recover.recover`.
"""

from stack.recording.info import RecordingInfo, TopicInfo, format_info, inspect
from stack.recording.profiles import PROFILES, ChannelType, Codec, Profile, get_profile
from stack.recording.reader import (
    ChunkTooLarge,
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
    "PROFILES",
    "ChannelType",
    "ChunkTooLarge",
    "Codec",
    "Compression",
    "McapRecorder",
    "NeedsRecovery",
    "Profile",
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
    "get_profile",
    "inspect",
    "iter_messages",
    "latched_messages",
    "read_stats",
    "recover",
]
