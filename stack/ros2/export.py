"""An antfield recording as an MCAP that rosbag2 reads (``antfield export --profile ros2``).

The output is what rosbag2's MCAP storage plugin writes (``rosbag2_storage_mcap``): the
MCAP header's profile is ``ros2``, each schema is a ``ros2msg`` definition with its
dependencies (``=====``-separated, as ``rosidl`` concatenates them), each channel's
messages are ``cdr``, and each channel's metadata holds ``offered_qos_profiles`` (YAML,
rosbag2's version-9 form). Topics and types are the bridge's
(:data:`stack.ros2.convert.OUTBOUND`: ``/map``, ``/scan``, ``/odom``, ``/plan``,
``/cmd_vel``, ``/clock``, ``/tf``, ``/goal_pose``); every other registered topic keeps
its name under ``/`` as ``std_msgs/msg/String`` carrying the message's JSON. A message
that is not a valid message of its topic, or a key that is not a registered topic, is
left out and counted.

The recording is read with :func:`stack.recording.reader.iter_messages` (the bus's
payloads, merged in log-time order); each message is converted with
:func:`stack.ros2.convert.bus_to_ros2`, the function a recorder's ``ros2`` profile calls.
Log and publish times and each channel's order are the source's. The file is written
next to its destination and renamed into place once finished, so a failed export leaves
nothing behind.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from stack.errors import ConfigError, TransportError
from stack.messages.topics import split_key
from stack.recording.reader import iter_messages
from stack.ros2 import convert as rc

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
QOS_METADATA = rc.QOS_METADATA
offered_qos_yaml = rc.offered_qos_yaml
"""rosbag2's ``offered_qos_profiles`` YAML (in :mod:`stack.ros2.convert`, which the recorder's
``ros2`` profile shares)."""


@dataclass
class ExportSummary:
    """What an export wrote: messages per ROS 2 topic and type, and what it left out."""

    path: Path
    messages: int = 0
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)
    """ROS 2 topic -> (type, messages)."""
    skipped: dict[str, int] = field(default_factory=dict)
    """Recorded topic -> messages left out (not a registered topic, or invalid)."""
    namespace: str | None = None

    def lines(self) -> list[str]:
        out = [f"{self.path}: {self.messages} messages on {len(self.topics)} topics "
               f"(profile {PROFILE}, {SCHEMA_ENCODING} schemas, {MESSAGE_ENCODING})"]
        for topic, (msgtype, n) in sorted(self.topics.items()):
            out.append(f"  {topic:<24} {msgtype:<32} {n}")
        for topic, n in sorted(self.skipped.items()):
            out.append(f"  left out: {topic} ({n} messages)")
        return out


class _Out:
    """Schemas and channels of the output, registered on first use."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[str, int] = {}
        self.channels: dict[tuple[str, str], int] = {}
        self.sequence: dict[int, int] = {}

    def channel(self, topic: str, msg: rc.Ros2Message) -> int:
        key = (topic, msg.msgtype)
        cid = self.channels.get(key)
        if cid is None:
            sid = self.schemas.get(msg.msgtype)
            if sid is None:
                sid = self.schemas[msg.msgtype] = self.writer.register_schema(
                    msg.msgtype, SCHEMA_ENCODING, msg.msgdef.encode())
            cid = self.channels[key] = self.writer.register_channel(
                topic, MESSAGE_ENCODING, sid, {QOS_METADATA: rc.offered_qos(topic)})
        return cid


def export_ros2(
    inputs: str | Path | Sequence[str | Path],
    output: str | Path,
    *,
    namespace: str | None = None,
    overwrite: bool = False,
) -> ExportSummary:
    """Convert the recording ``inputs`` (one file, or the split files of one recording)
    to a rosbag2 MCAP at ``output``. ``namespace`` chooses the graph namespace to export;
    without it the recording must hold one. ConfigError (one line, nothing written) for
    an output that exists (unless ``overwrite``), is an input, or a recording of several
    namespaces; a RecordingError for an unreadable input."""
    paths = [Path(inputs)] if isinstance(inputs, str | Path) else [Path(p) for p in inputs]
    out = Path(output)
    if not paths:
        raise ConfigError("export: no input recording")
    for p in paths:
        if not p.is_file():
            raise ConfigError(f"export: {p}: no such recording")
        if out.exists() and out.resolve() == p.resolve():
            raise ConfigError(f"export: {out} is also an input; write to another file")
    if out.exists() and not overwrite:
        raise ConfigError(f"export: {out} exists already, not overwriting (--force to replace)")
    if out.suffix != ".mcap":
        raise ConfigError(f"export: {out}: the output must be a .mcap file")
    partial = out.with_name(out.name + ".part")
    summary = ExportSummary(out, namespace=namespace)
    try:
        with partial.open("wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            writer.start(profile=PROFILE, library="antfield export (rosbags, mcap)")
            _write(writer, iter_messages(paths), summary)
            writer.finish()  # type: ignore[no-untyped-call]
        os.replace(partial, out)
    except BaseException:
        with contextlib.suppress(OSError):
            partial.unlink()
        raise
    return summary


def _write(writer: Writer, messages: Iterable[Any], summary: ExportSummary) -> None:
    chans = _Out(writer)
    chosen = summary.namespace is not None
    for m in messages:
        try:
            ns, name = split_key(m.topic)
        except TransportError:
            summary.skipped[m.topic] = summary.skipped.get(m.topic, 0) + 1
            continue
        if summary.namespace is None:
            summary.namespace = ns
        if ns != summary.namespace:
            if chosen:
                continue
            raise ConfigError(
                f"export: the recording holds namespaces {summary.namespace!r} and {ns!r}; "
                "choose one with --namespace"
            )
        try:
            if m.message_encoding != "json":
                raise ConfigError(f"message encoding {m.message_encoding!r}")
            ros = rc.bus_to_ros2(name, m.data)
        except (ConfigError, TransportError):  # UnknownName is a ConfigError
            summary.skipped[m.topic] = summary.skipped.get(m.topic, 0) + 1
            continue
        topic = rc.ros2_name(name)
        cid = chans.channel(topic, ros)
        seq = chans.sequence[cid] = chans.sequence.get(cid, 0) + 1
        writer.add_message(cid, m.log_time_ns, ros.cdr, m.publish_time_ns, seq)
        msgtype, n = summary.topics.get(topic, (ros.msgtype, 0))
        summary.topics[topic] = (msgtype, n + 1)
        summary.messages += 1
