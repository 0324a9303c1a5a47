"""The recording engine: raw bus samples into MCAP, pure of the bus and of Zenoh.

A :class:`Recorder` is handed batches of :class:`Received` samples (key, payload bytes,
encoding, receive time; the bus's raw samples have exactly these fields) through
:meth:`Recorder.record_batch`, and writes them with a :class:`McapRecorder`. Where the
samples come from (the recorder node's raw subscriptions, a test's list) is not its
business; :mod:`stack.nodes.recorder` is the process around it.

- Selection: a :class:`~stack.recording.replay.TopicSelector` (``topics``, ``regex``,
  ``exclude``) and an ``ignore`` predicate (the node's readiness probes), decided once
  per key. At most ``queue_size`` selected samples of a batch are taken; the rest are
  dropped and counted against their topic (nothing ever blocks).
- ``log_time`` = receive time (wall-clock epoch ns); ``publish_time`` = the message's
  ``stamp_ns`` when the payload decodes, else the receive time. Simulated stamps (before
  2000) are shifted onto the recording's wall-clock start.
- Channels: one per key, declared on the key's first sample whatever that sample is. A
  key whose topic is in the registry gets its topic's channel in the recording profile
  (``profile``, :mod:`stack.recording.profiles`: by default the Foxglove-typed topics as
  protobuf with foxglove-sdk's schemas, antfield's own as JSON with their JSON schema:
  :func:`registry_channel`), never one derived from a sample's encoding, so junk
  arriving first cannot make it schemaless. A key outside the registry gets its channel
  from its first sample's encoding (:func:`channel_for`: a remapped key keeps its type;
  other JSON has no schema; other bytes keep their encoding), and later samples of
  another encoding are refused.
- Payloads: what the key's codec makes of them. A codec that transcodes (protobuf) needs
  the decoded message, so those samples are always decoded, whatever ``validate`` says,
  as is a JSON payload holding ``null`` (see :mod:`stack.recording.profiles`).
- Refused samples, never written to their key's channel: over the topic's
  ``max_payload_bytes`` (checked for every sample, whatever ``validate`` says: counted as
  ``too_large``), of an encoding not the topic's, or decoded and not a valid message of
  the topic (both counted as ``invalid``). Each is listed in one diagnostics channel,
  ``recorder/rejected`` (:class:`~stack.messages.antfield.RejectedSample`: key, encoding,
  size, reason and at most the first 64 bytes of the payload, to tell what was sent).
- Validation: ``validate: auto`` (default) decodes every message while the
  writer keeps up (a batch of at most ``AUTO_ALL_BELOW`` samples) and, in a larger batch
  (the bus outpaces decoding), the first 20 of every key and then one in 100, as
  ``sample`` always does; ``all`` decodes every one, ``none`` only reads the stamp. What
  is written without a decode is counted per topic as ``unchecked``.
- Metadata (:func:`open_recording`): ``antfield.version`` (version, git revision, host,
  argv), ``antfield.selection``, the parameters; the launch file, scenario and parameter
  files as attachments. Per-topic written/dropped/invalid/too_large/unchecked counts go
  into ``antfield.stats`` of every file (:class:`RecorderReport` at the end).
- Split by ``max_size_mb`` / ``max_duration_s``; latched topics are re-written at the start
  of every file. ``first_part`` and ``recording_id`` continue a series: a recorder the
  launcher restarted writes the next split index of the same recording.
- A full disk: :class:`~stack.recording.writer.StorageFailed` from :meth:`Recorder.record_batch`
  (the file closed readable, the error naming it and the bytes written), again from
  :meth:`Recorder.finish`, which still leaves :attr:`Recorder.report`.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import platform
import re
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field

from stack import __version__
from stack.errors import AntfieldError, ConfigError
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages.topics import (
    DEFAULT_NAMESPACE,
    JSON_ENCODING,
    MODELS,
    RECORDER_REJECTED,
    TOPICS,
    MessageError,
    PayloadTooLarge,
    Topic,
    decode,
    encode,
    key_for,
    schema_name_of_encoding,
    split_key,
)
from stack.recording.profiles import DEFAULT_PROFILE, Codec, Profile, get_profile
from stack.recording.replay import TopicSelector
from stack.recording.writer import (
    MIN_WALL_CLOCK_NS,
    Compression,
    McapRecorder,
    SchemaChanged,
    StorageFailed,
    TopicStats,
)

log = logging.getLogger("stack.recording.recorder")

VERSION_METADATA = "antfield.version"
SELECTION_METADATA = "antfield.selection"
PARAMS_METADATA = "antfield.params"
DROPS_METADATA = "antfield.recorder"
DEFAULT_QUEUE = 200_000
VALIDATE_FIRST = 20
"""``validate: sample`` decodes the first VALIDATE_FIRST messages of every key, then one in
VALIDATE_EVERY; the others only have their stamp read from the bytes."""
VALIDATE_EVERY = 100
AUTO_ALL_BELOW = 500
"""``validate: auto`` decodes every sample of a batch of at most this many (at the demo's
few hundred messages a second a batch holds a handful; at 20,000 a second it samples)."""
_U64 = 1 << 64

Validate = Literal["auto", "all", "sample", "none"]
"""How much the recorder decodes (:class:`RecordingOptions`)."""

_WALL_STAMP = re.compile(rb'"timestamp":\{"sec":(\d+),"nsec":(\d+)\}')
_STAMP_NS = re.compile(rb'"stamp_ns":(\d+)')


class Received(Protocol):
    """One sample as it came off the bus: what the engine records. The bus's raw samples
    (``stack.transport``'s ``RawSample``) have these fields; so has :class:`ReceivedSample`."""

    @property
    def key(self) -> str: ...
    @property
    def payload(self) -> bytes: ...
    @property
    def encoding(self) -> str: ...
    @property
    def received_ns(self) -> int:
        """Local wall-clock epoch ns on arrival: the message's log time."""
        ...


@dataclass(frozen=True, slots=True)
class ReceivedSample:
    """A :class:`Received` built by hand (tests, tools)."""

    key: str
    payload: bytes
    encoding: str
    received_ns: int


class RecordingOptions(BaseModel):
    """What and how to record: the engine's part of the recorder node's parameters."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    path: str = "runs/{name}-{time}.mcap"
    """Output file; ``{name}``, ``{namespace}`` and ``{time}`` (YYYYmmdd-HHMMSS) expand."""
    topics: list[str] = []
    regex: list[str] = []
    exclude: list[str] = []
    max_size_mb: float | None = Field(None, gt=0)
    max_duration_s: float | None = Field(None, gt=0)
    compression: Compression = Compression.ZSTD
    chunk_size_kb: int = Field(1024, gt=0)
    queue_size: int = Field(DEFAULT_QUEUE, gt=0)
    """Samples held between the bus and the writer before new ones are dropped."""
    validate_payloads: Validate = Field("auto", alias="validate")
    """``all``: decode every payload, write only valid ones; ``auto`` (default): all while
    the writer keeps up, ``sample`` when the bus outpaces it; ``sample``: the first
    messages of every key and then one in 100 (the 20,000 msg/s hot path); ``none``: only
    read the stamp."""
    overwrite: bool = False
    profile: str = DEFAULT_PROFILE
    """How topics are written (:data:`stack.recording.profiles.PROFILES`): ``foxglove``
    (Foxglove-typed topics as protobuf, the rest as JSON) or ``json`` (every payload as it
    came off the bus)."""
    launch_file: str | None = None
    scenario: str | None = None
    params_files: list[str] = []
    recording_id: str | None = Field(None, pattern=r"^[0-9A-Za-z_.-]{1,64}$")
    """The series' id in every file's ``antfield.recording`` (default: a new one); a
    restarted recorder keeps the one of the files before."""
    first_part: int = Field(0, ge=0)
    """Split index of the first file: above 0, the files are ``NAME_{first_part:03d}.mcap``
    and on even without splitting (a recorder restarted into the next split file)."""


# --- the topic table -------------------------------------------------------------------------


@dataclass(frozen=True)
class Channel:
    """How one key is written: its MCAP schema and encodings, its registry topic, and the
    codec turning its bus payloads into recorded bytes (None: written as they came)."""

    schema_name: str
    schema_data: bytes
    message_encoding: str
    topic: Topic[Any] | None
    latched: bool
    schema_encoding: str = ""
    codec: Codec | None = None


def _registered(key: str) -> Topic[Any] | None:
    try:
        return TOPICS.get(split_key(key)[1])
    except AntfieldError:
        return None


def _topic_channel(topic: Topic[Any], profile: Profile, latched: bool) -> Channel:
    codec = profile.codec(topic)
    ct = codec.channel
    return Channel(ct.schema_name, ct.schema_data, ct.message_encoding, topic, latched,
                   ct.schema_encoding, codec)


def registry_channel(topic: Topic[Any], profile: Profile | None = None) -> Channel:
    """The channel of a key whose topic is in the registry: the topic's in ``profile``
    (default: ``foxglove``), whatever its samples' encodings say (what the recorder
    declares)."""
    return _topic_channel(topic, profile or get_profile(DEFAULT_PROFILE), topic.latched)


def channel_for(key: str, encoding: str, profile: Profile | None = None) -> Channel:
    """Schema and model for a key and one sample's encoding: the encoding's schema name wins
    (a remapped key keeps its type), else the registry's entry for the key's topic name;
    unknown: no schema. (The recorder uses it only for keys outside the registry; see
    :func:`registry_channel`.)"""
    profile = profile or get_profile(DEFAULT_PROFILE)
    registered = _registered(key)
    schema = schema_name_of_encoding(encoding)
    topic: Topic[Any] | None = None
    if schema is not None and registered is not None and registered.schema_name == schema:
        topic = registered
    elif schema is not None and schema in MODELS:
        topic = next(t for t in TOPICS.values() if t.schema_name == schema)
    elif schema is None and registered is not None and encoding.startswith(JSON_ENCODING):
        topic = registered
    if topic is not None:
        return _topic_channel(topic, profile, registered is not None and registered.latched)
    is_json = encoding.split(";", 1)[0] == JSON_ENCODING
    return Channel(schema or "", b"", "json" if is_json else encoding or "", None, False)


def stamp_of_payload(payload: bytes) -> int | None:
    """The message stamp from the first 200 bytes without decoding (``stamp_ns`` of
    antfield's messages or Foxglove's ``timestamp``), or None."""
    m = _STAMP_NS.search(payload, 0, 200)
    if m is not None:
        return int(m.group(1))
    w = _WALL_STAMP.search(payload, 0, 200)
    if w is not None:
        return int(w.group(1)) * 1_000_000_000 + int(w.group(2))
    return None


def _stamp_of_message(msg: Message) -> int | None:
    stamp = getattr(msg, "stamp_ns", None)
    return stamp if isinstance(stamp, int) else None


def _clip(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def rejected_sample(raw: Received, counted_as: Literal["invalid", "too_large"],
                    reason: str) -> af.RejectedSample:
    """The diagnostics record of a refused sample (the recorder's ``recorder/rejected``
    and the live view's): its key, encoding, size, reason and at most its first
    ``REJECTED_HEAD_BYTES`` bytes, every text cut to its bounded length."""
    return af.RejectedSample(
        stamp_ns=max(0, raw.received_ns),
        key=_clip(raw.key, af.REJECTED_TEXT_CHARS),
        encoding=_clip(raw.encoding, af.REJECTED_TEXT_CHARS),
        size_bytes=len(raw.payload),
        counted_as=counted_as,
        reason=_clip(reason, 2 * af.REJECTED_TEXT_CHARS),
        head=bytes(raw.payload[: af.REJECTED_HEAD_BYTES]),
    )


@dataclass(frozen=True, slots=True)
class _KeyChannel:
    """The channel a key was declared with, on its first sample."""

    channel: Channel
    registered: bool
    """The key's topic is in the registry: only the topic's own encoding is written."""
    encoding: str
    """The first sample's encoding (what a key outside the registry got its channel from)."""


# --- the engine ------------------------------------------------------------------------------


@dataclass
class RecorderReport:
    paths: list[Path]
    stats: dict[str, TopicStats]
    bus_dropped: int
    elapsed_s: float

    @property
    def written(self) -> int:
        return sum(s.written for s in self.stats.values())

    @property
    def dropped(self) -> int:
        return sum(s.dropped for s in self.stats.values()) + self.bus_dropped

    @property
    def invalid(self) -> int:
        return sum(s.invalid for s in self.stats.values())

    @property
    def too_large(self) -> int:
        return sum(s.too_large for s in self.stats.values())

    def lines(self) -> list[str]:
        out = [
            f"recorded {self.written} messages in {self.elapsed_s:.1f} s to "
            f"{', '.join(str(p) for p in self.paths)}; dropped {self.dropped}, "
            f"invalid {self.invalid}" + (f", too large {self.too_large}" if self.too_large
                                         else "")
        ]
        width = max((len(t) for t in self.stats), default=0)
        for topic, s in sorted(self.stats.items()):
            out.append(f"  {topic:<{width}}  written {s.written}  dropped {s.dropped}  "
                       f"invalid {s.invalid}"
                       + (f"  too_large {s.too_large}" if s.too_large else "")
                       + (f"  unchecked {s.unchecked}" if s.unchecked else ""))
        if self.bus_dropped:
            out.append(f"  (bus queue, topic unknown)  dropped {self.bus_dropped}")
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "paths": [str(p) for p in self.paths],
            "written": self.written,
            "dropped": self.dropped,
            "invalid": self.invalid,
            "too_large": self.too_large,
            "bus_dropped": self.bus_dropped,
            "elapsed_s": self.elapsed_s,
            "topics": {t: s.as_dict() for t, s in sorted(self.stats.items())},
        }


class Recorder:
    """Batches of received samples -> :class:`McapRecorder`.

    :meth:`record_batch` selects, admits at most ``queue_size`` samples of the batch (the
    rest are dropped and counted per topic, as a full bounded queue would), stamps and
    validates them, and writes the batch under one writer lock. Call it from one thread
    (the node's writer thread); :meth:`counters` may be read from any. :meth:`finish`
    closes the file and returns the report.
    """

    def __init__(
        self,
        writer: McapRecorder,
        selector: TopicSelector | None = None,
        *,
        queue_size: int = DEFAULT_QUEUE,
        validate: bool | Validate = "auto",
        ignore: Callable[[str], bool] | None = None,
        rejected_key: str | None = None,
        profile: Profile | str = DEFAULT_PROFILE,
    ) -> None:
        if queue_size < 1:
            raise ConfigError(f"recorder queue size must be at least 1, got {queue_size}")
        self.profile = get_profile(profile) if isinstance(profile, str) else profile
        self.writer = writer
        self.selector = selector or TopicSelector()
        if validate is True:
            validate = "all"
        elif validate is False:
            validate = "none"
        self.validate: Validate = validate
        self.queue_size = queue_size
        self._ignore = ignore
        self._sampling = validate == "sample"
        self.rejected_key = rejected_key or key_for(DEFAULT_NAMESPACE, RECORDER_REJECTED)
        """The diagnostics channel's key: one :class:`~stack.messages.antfield.RejectedSample`
        for every sample not written to its key's channel."""
        self._rejected_declared = False
        self._channels: dict[str, _KeyChannel | None] = {}
        self._unwritten: dict[str, str] = {}
        self._refusals: dict[tuple[str, str], str | None] = {}
        self._selected: dict[str, bool] = {}
        self._seen: dict[str, int] = {}
        self._sim_offset: int | None = None
        self._t0 = time.monotonic()
        self._report: RecorderReport | None = None
        self._count_lock = threading.Lock()
        self._received = 0

    @property
    def key_exprs(self) -> list[str]:
        """The key expressions to subscribe to (then filtered per key)."""
        return self.selector.key_exprs()

    @property
    def paths(self) -> list[Path]:
        return self.writer.paths

    @property
    def failed(self) -> StorageFailed | None:
        """Why the recording stopped writing (a full disk), or None."""
        return self.writer.failed

    @property
    def report(self) -> RecorderReport | None:
        """The report, once :meth:`finish` ran (even when it raised)."""
        return self._report

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """One more metadata record, in the open file and every later split file."""
        self.writer.add_metadata(name, data)

    def counters(self) -> dict[str, int]:
        """received (samples selected), written, dropped, invalid, too_large, and per key
        ``written:<key>``, with ``invalid:<key>`` and ``too_large:<key>`` where not 0.
        ``written`` counts every message in the file, the diagnostics channel's listings of
        refused samples too (``written:`` its key)."""
        stats = self.writer.stats()
        with self._count_lock:
            received = self._received
        out = {
            "received": received,
            "written": sum(s.written for s in stats.values()),
            "dropped": sum(s.dropped for s in stats.values()),
            "invalid": sum(s.invalid for s in stats.values()),
            "too_large": sum(s.too_large for s in stats.values()),
        }
        for k, s in sorted(stats.items()):
            out[f"written:{k}"] = s.written
            if s.invalid:
                out[f"invalid:{k}"] = s.invalid
            if s.too_large:
                out[f"too_large:{k}"] = s.too_large
        return out

    def record_batch(self, batch: Sequence[Received]) -> int:
        """Write one batch, in order: samples the selection leaves out (or ``ignore``
        names) are skipped; past the first ``queue_size`` selected samples the rest are
        dropped and counted per topic. Returns how many were written."""
        selected = self._selected
        ignore = self._ignore
        if self.validate == "auto":
            self._sampling = len(batch) > AUTO_ALL_BELOW
        out: list[tuple[str, bytes, int, int]] = []
        dropped: dict[str, int] = {}
        admitted = 0
        for raw in batch:
            key = raw.key
            take = selected.get(key)
            if take is None:
                take = selected[key] = (
                    not (ignore is not None and ignore(key)) and self.selector.matches(key)
                )
                if len(selected) > 100_000:  # keys are few; bound the cache anyway
                    selected.clear()
            if not take:
                continue
            if admitted >= self.queue_size:
                dropped[key] = dropped.get(key, 0) + 1
                continue
            admitted += 1
            self._prepare(raw, out)
        with self._count_lock:
            self._received += admitted + sum(dropped.values())
        for key, n in dropped.items():
            self.writer.count_dropped(key, n)
        return self.writer.write_batch(out) if out else 0

    def _channel(self, raw: Received) -> _KeyChannel | None:
        """The key's channel, declared with the writer on the key's first sample whatever
        that sample is: a registered topic's from the registry, another key's from the
        first sample's encoding. None if the writer has the key with another type."""
        key = raw.key
        if key in self._channels:
            return self._channels[key]
        topic = _registered(key)
        ch = (registry_channel(topic, self.profile) if topic is not None
              else channel_for(key, raw.encoding, self.profile))
        if ch.topic is None and not self.profile.writes_unregistered:
            self._channels[key] = None  # no type to write it as: every sample refused
            self._unwritten[key] = (f"not a registered topic: the {self.profile.name} profile "
                                    "has no type to write it as")
            return None
        kc: _KeyChannel | None = _KeyChannel(ch, topic is not None, raw.encoding)
        if ch.latched:
            self.writer.add_latched(key)
        try:
            self._declare(key, ch)
        except SchemaChanged:
            log.warning("%s: already recorded with another schema; not recorded", key)
            kc = None
        self._channels[key] = kc
        return kc

    def _declare(self, key: str, ch: Channel) -> None:
        """Declare a key's channel with the writer, named and tagged as the profile says."""
        name, metadata = self.profile.channel_of(key, self.selector.namespace)
        self.writer.declare_topic(key, ch.schema_name, ch.schema_data, ch.message_encoding,
                                  schema_encoding=ch.schema_encoding, metadata=metadata,
                                  channel_topic=name)

    def _refusal(self, kc: _KeyChannel, key: str, encoding: str) -> str | None:
        """Why a sample of this encoding is not written to the key's channel, or None."""
        ident = (key, encoding)
        if ident in self._refusals:
            return self._refusals[ident]
        ch = kc.channel
        why: str | None = None
        if kc.registered:
            assert ch.topic is not None
            if encoding != ch.topic.encoding:
                why = (f"encoding {_clip(encoding, 80)!r} is not the topic's "
                       f"{ch.topic.encoding!r}")
        elif channel_for(key, encoding, self.profile) != ch:
            why = (f"encoding {_clip(encoding, 80)!r} is not the one the key's channel was "
                   f"made from, {_clip(kc.encoding, 80)!r}")
        if len(self._refusals) > 10_000:  # junk can carry any encoding; bound the cache
            self._refusals.clear()
        self._refusals[ident] = why
        return why

    def _prepare(self, raw: Received, out: list[tuple[str, bytes, int, int]]) -> None:
        """Append the sample to ``out`` if it is written to its key's channel; else count it
        (``too_large`` or ``invalid``) and append its RejectedSample for the diagnostics
        channel."""
        kc = self._channel(raw)
        if kc is None:
            why = self._unwritten.get(raw.key, "the file records the key with another schema")
            self._reject(raw, "invalid", why, out)
            return
        topic = kc.channel.topic
        if topic is not None and len(raw.payload) > topic.max_payload_bytes:
            why = str(PayloadTooLarge(topic.name, len(raw.payload), topic.max_payload_bytes))
            self._reject(raw, "too_large", why, out)
            return
        refusal = self._refusal(kc, raw.key, raw.encoding)
        if refusal is not None:
            self._reject(raw, "invalid", refusal, out)
            return
        stamp: int | None = None
        codec = kc.channel.codec
        payload = raw.payload
        validate = topic is not None and self._should_validate(raw.key)
        if topic is not None and (validate or (codec is not None and codec.must_decode(payload))):
            try:
                msg = decode(topic, payload)
                if codec is not None:
                    payload = codec.encode(payload, msg)
            except MessageError as err:
                self._reject(raw, "invalid", str(err), out)
                return
            stamp = _stamp_of_message(msg)
        else:
            stamp = stamp_of_payload(payload)
            if topic is not None:
                self.writer.count_unchecked(raw.key)
                if codec is not None:
                    payload = codec.encode(payload, None)
        publish = raw.received_ns if stamp is None else self._wall(stamp)
        out.append((raw.key, payload, raw.received_ns, publish))

    def _reject(self, raw: Received, counted_as: Literal["invalid", "too_large"], reason: str,
                out: list[tuple[str, bytes, int, int]]) -> None:
        """Count a refused sample against its key and list it in the diagnostics channel:
        its key, encoding, size, reason and at most its first REJECTED_HEAD_BYTES bytes."""
        if counted_as == "too_large":
            self.writer.count_too_large(raw.key)
        else:
            self.writer.count_invalid(raw.key)
        ch = registry_channel(RECORDER_REJECTED, self.profile)
        if not self._rejected_declared:
            self._declare(self.rejected_key, ch)
            self._rejected_declared = True
        msg = rejected_sample(raw, counted_as, reason)
        received = msg.stamp_ns
        payload = encode(msg, RECORDER_REJECTED)
        if ch.codec is not None:
            payload = ch.codec.encode(payload, msg)
        out.append((self.rejected_key, payload, received, received))

    def _should_validate(self, key: str) -> bool:
        if self.validate == "none":
            return False
        n = self._seen.get(key, 0)
        self._seen[key] = n + 1
        if self.validate == "all" or not self._sampling:
            return True
        return n < VALIDATE_FIRST or n % VALIDATE_EVERY == 0

    def _wall(self, stamp: int) -> int:
        if stamp >= MIN_WALL_CLOCK_NS:
            return stamp if stamp < _U64 else MIN_WALL_CLOCK_NS
        if self._sim_offset is None:
            self._sim_offset = self.writer.wall_start_ns - stamp
        return max(0, stamp + self._sim_offset)

    def finish(self, bus_dropped: int = 0) -> RecorderReport:
        """Finish the file; ``bus_dropped`` (samples the feeding queues lost, topic
        unknown) goes into its metadata and the report. Idempotent."""
        if self._report is not None:
            return self._report
        try:
            if bus_dropped and self.writer.failed is None:
                self.writer.add_metadata(DROPS_METADATA, {"bus_queue_dropped": str(bus_dropped)})
        finally:
            try:
                self.writer.finish()
            finally:
                self._report = RecorderReport(self.writer.paths, self.writer.stats(),
                                              bus_dropped, time.monotonic() - self._t0)
        return self._report


# --- metadata -------------------------------------------------------------------------------


def git_revision(cwd: Path | None = None) -> tuple[str, bool | None]:
    """The git commit of the source tree and whether it has local changes ("unknown")."""
    where = cwd or Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                             text=True, timeout=2.0, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=where, capture_output=True, text=True, timeout=2.0,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    return rev or "unknown", bool(dirty)


SECRET_CFG_WORDS = ("password", "private_key", "secret", "dictionary")
"""A ``--cfg KEY:VALUE`` whose key holds one of these keeps its key, not its value, in the
recording's metadata (Zenoh's ``transport/auth/usrpwd/password``, TLS private keys)."""


def redact_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` with the values of secret-looking ``--cfg`` settings replaced by
    ``<redacted>``, so a recording never holds a password given on a command line."""
    out = list(argv)
    for i, arg in enumerate(out):
        value = arg.removeprefix("--cfg=") if arg.startswith("--cfg=") else (
            arg if i > 0 and out[i - 1] == "--cfg" else None)
        if value is None:
            continue
        key, sep, _ = value.partition(":")
        if sep and any(w in key.lower() for w in SECRET_CFG_WORDS):
            out[i] = ("--cfg=" if arg.startswith("--cfg=") else "") + f"{key}:<redacted>"
    return out


def version_metadata(argv: Sequence[str] = (), node: str = "recorder") -> dict[str, str]:
    rev, dirty = git_revision()
    try:
        from importlib.metadata import version

        zenoh_version = version("eclipse-zenoh")
        mcap_version = version("mcap")
    except Exception:
        zenoh_version = mcap_version = "unknown"
    return {
        "antfield_version": __version__,
        "git_revision": rev,
        "git_dirty": "unknown" if dirty is None else str(dirty).lower(),
        "python": platform.python_version(),
        "zenoh": zenoh_version,
        "mcap": mcap_version,
        "host": socket.gethostname(),
        "node": node,
        "pid": str(os.getpid()),
        "argv": json.dumps(redact_argv(argv)),
    }


_MEDIA = {".yaml": "application/yaml", ".yml": "application/yaml", ".json": "application/json",
          ".map": "text/plain", ".scen": "text/plain", ".pgm": "image/x-portable-graymap"}


def attach_files(writer: McapRecorder, files: Sequence[tuple[str, str]]) -> None:
    """Attach ``(role, path)`` files; ConfigError names a missing one."""
    for role, name in files:
        path = Path(name)
        try:
            data = path.read_bytes()
        except OSError as err:
            raise ConfigError(f"{role} {path}: cannot read: {err.strerror or err}") from err
        writer.add_attachment(f"{role}/{path.name}",
                              _MEDIA.get(path.suffix.lower(), "application/octet-stream"), data)


def expand_path(template: str, name: str, namespace: str | None) -> Path:
    now = datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        return Path(template.format(name=name, namespace=namespace or DEFAULT_NAMESPACE, time=now))
    except (KeyError, IndexError, ValueError) as err:
        raise ConfigError(
            f"record path {template!r}: only {{name}}, {{namespace}} and {{time}} expand ({err})"
        ) from err


def open_recording(
    options: RecordingOptions,
    *,
    name: str = "recorder",
    namespace: str | None = None,
    argv: Sequence[str] = (),
    ignore: Callable[[str], bool] | None = None,
    on_file: Callable[[Path], None] | None = None,
) -> Recorder:
    """A :class:`Recorder` for ``options`` (file created, metadata written): relative
    ``topics`` resolve in ``namespace`` (None: any). The whole ``options`` (a subclass's
    fields too: the node's parameters) go into ``antfield.params``. ``on_file`` is called
    with every file opened, the first one included."""
    selector = TopicSelector.of(options.topics, options.regex, options.exclude, namespace)
    try:
        profile = get_profile(options.profile)
    except AntfieldError as err:
        raise ConfigError(f"record profile: {err}") from err
    path = expand_path(options.path, name, namespace)
    writer = McapRecorder(
        path,
        compression=options.compression,
        chunk_size_bytes=options.chunk_size_kb * 1024,
        max_size_bytes=round(options.max_size_mb * 1024 * 1024) if options.max_size_mb else None,
        max_duration_ns=round(options.max_duration_s * 1e9) if options.max_duration_s else None,
        profile=profile.mcap_profile,
        overwrite=options.overwrite,
        recording_id=options.recording_id,
        first_part=options.first_part,
        on_file=on_file,
    )
    try:
        writer.add_metadata(VERSION_METADATA, version_metadata(argv, name))
        writer.add_metadata(SELECTION_METADATA, {
            "key_exprs": json.dumps(selector.key_exprs()),
            "topics": json.dumps(options.topics),
            "regex": json.dumps(options.regex),
            "exclude": json.dumps(options.exclude),
            "namespace": namespace or "*",
            "validate": options.validate_payloads,
            "profile": profile.name,
        })
        writer.add_metadata(PARAMS_METADATA, {"recorder": options.model_dump_json(by_alias=True)})
        files = [("launch", options.launch_file)] if options.launch_file else []
        files += [("scenario", options.scenario)] if options.scenario else []
        files += [("params", p) for p in options.params_files]
        attach_files(writer, files)
    except BaseException:
        with contextlib.suppress(StorageFailed):  # raised already, or the disk filled now
            writer.finish()
        raise
    return Recorder(writer, selector, queue_size=options.queue_size,
                    validate=options.validate_payloads, ignore=ignore,
                    rejected_key=key_for(namespace or DEFAULT_NAMESPACE, RECORDER_REJECTED),
                    profile=profile)
