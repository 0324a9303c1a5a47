"""The recorder process: everything on the bus into MCAP (``python -m stack.nodes.recorder``).

Subscribes to ``antfield/**`` (or the keys of ``--topics``; ``--regex`` and ``--exclude``
filter further) with raw subscriptions, so payloads are written exactly as they came off
the bus. The Zenoh callback only copies the sample into the subscription's queue; one
writer thread drains it in batches, admits at most ``queue_size`` samples per batch (the
rest are dropped and counted against their topic; nothing ever blocks), validates a sample
of them, stamps and writes the batch.

- ``log_time`` = receive time (wall-clock epoch ns); ``publish_time`` = the message's
  ``stamp_ns`` when the payload decodes, else the receive time. Simulated stamps (before
  2000) are shifted onto the recording's wall-clock start.
- Channels: one per key, schema encoding ``jsonschema``, message encoding ``json``, the
  registry's schema names (Foxglove's well-known ones) and JSON schemas.
- Validation: a decoded payload that is not a valid message of its topic is counted as
  invalid and not written. ``validate: auto`` (default) decodes every message while the
  writer keeps up (a batch of at most ``AUTO_ALL_BELOW`` samples) and, in a larger batch
  (the bus outpaces decoding), the first 20 of every key and then one in 100, as
  ``sample`` always does; ``all`` decodes every one, ``none`` only reads the stamp. What
  is written without a decode is counted per topic as ``unchecked``.
- Metadata: ``antfield.version`` (version, git revision, host, argv), ``antfield.selection``,
  the node parameters; the launch file, scenario and parameter files as attachments.
  Per-topic written/dropped/invalid counts go into ``antfield.stats`` of every file and
  are printed at the end.
- Split by ``max_size_mb`` / ``max_duration_s``; latched topics are re-written at the start
  of every file.

Presence: after its recording subscriptions, the recorder subscribes to
``antfield/*/@recorder/*`` (nothing is published there, and no other subscription matches
it); a node started with ``--wait-for-recorder S`` (the launcher passes it when it runs a
recorder) holds its first publication until that subscription has reached its session,
so its first messages (the map, its first node/status) are recorded too.

Readiness: once subscribed, the recorder declares its liveliness token
(``antfield/<ns>/@node/<name>``), publishes probes on ``antfield/<ns>/_recorder_probe/<name>``
from a separate client session (to its fixed listen endpoint, else to the hub or router it
connects to) until one comes back through its own subscription (probes are never
recorded), and only then prints one line to stdout::

    antfield-recorder ready pid=1234 path=runs/demo.mcap keys=antfield/** probe=ok

SIGINT or SIGTERM closes the file (complete, indexed) and prints the counts; exit 0.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import platform
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from types import FrameType
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from stack import __version__
from stack.errors import AntfieldError, ConfigError
from stack.messages import Message
from stack.messages.antfield import NodeState, NodeStatus
from stack.messages.topics import (
    DEFAULT_NAMESPACE,
    JSON_ENCODING,
    KEY_ROOT,
    MODELS,
    NODE_STATUS,
    TOPICS,
    MessageError,
    Topic,
    decode,
    json_schema_bytes,
    schema_name_of_encoding,
    split_key,
)
from stack.nodes.ready import RECORDER_READY
from stack.recording.replay import TopicSelector
from stack.recording.writer import (
    MIN_WALL_CLOCK_NS,
    Compression,
    McapRecorder,
    SchemaChanged,
    TopicStats,
)
from stack.transport.bus import RECORDER_PRESENCE_EXPR, Bus, RawSample, RawSubscription
from stack.transport.config import TransportConfig, parse_cfg
from stack.transport.memory import key_matches

log = logging.getLogger("stack.nodes.recorder")

VERSION_METADATA = "antfield.version"
Validate = Literal["auto", "all", "sample", "none"]
"""How much the recorder decodes (:class:`RecorderParams`)."""

SELECTION_METADATA = "antfield.selection"
PARAMS_METADATA = "antfield.params"
DROPS_METADATA = "antfield.recorder"
READY_PREFIX = RECORDER_READY
DEFAULT_QUEUE = 200_000
VALIDATE_FIRST = 20
VALIDATE_EVERY = 100
AUTO_ALL_BELOW = 500
"""``validate: auto`` decodes every sample of a batch of at most this many (at the demo's
few hundred messages a second a batch holds a handful; at 20,000 a second it samples)."""
"""``validate: sample`` decodes the first VALIDATE_FIRST messages of every key, then one in
VALIDATE_EVERY; the others only have their stamp read from the bytes."""
PROBE_CHUNK = "_recorder_probe"
"""Keys ``antfield/<ns>/_recorder_probe/<name>`` carry readiness probes; never recorded."""
_U64 = 1 << 64

_WALL_STAMP = re.compile(rb'"timestamp":\{"sec":(\d+),"nsec":(\d+)\}')
_STAMP_NS = re.compile(rb'"stamp_ns":(\d+)')


class RecorderParams(BaseModel):
    """The recorder's parameters: a superset of the launch file's ``record:`` section."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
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
    ready_timeout_s: float = Field(10.0, gt=0)
    """How long to wait for the readiness probe before announcing anyway (with a warning)."""
    status_period_s: float = Field(1.0, gt=0)
    """How often the recorder publishes its ``node/status`` (counters received/written/...)."""
    overwrite: bool = False
    launch_file: str | None = None
    scenario: str | None = None
    params_files: list[str] = []


# --- the topic table -------------------------------------------------------------------------


@dataclass(frozen=True)
class _Channel:
    """How one (key, encoding) is written."""

    schema_name: str
    schema_data: bytes
    message_encoding: str
    topic: Topic[Any] | None
    latched: bool


def _registered(key: str) -> Topic[Any] | None:
    try:
        return TOPICS.get(split_key(key)[1])
    except AntfieldError:
        return None


def channel_for(key: str, encoding: str) -> _Channel:
    """Schema and model for a key: the encoding's schema name wins (a remapped key keeps its
    type), else the registry's entry for the key's topic name; unknown: no schema."""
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
        return _Channel(topic.schema_name, json_schema_bytes(topic), "json", topic,
                        registered is not None and registered.latched)
    is_json = encoding.split(";", 1)[0] == JSON_ENCODING
    return _Channel(schema or "", b"", "json" if is_json else encoding or "", None, False)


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


def probe_key(namespace: str, name: str) -> str:
    """The key of a recorder's readiness probes."""
    return f"{KEY_ROOT}/{namespace}/{PROBE_CHUNK}/{name}"


def is_probe_key(key: str) -> bool:
    parts = key.split("/", 3)
    return len(parts) >= 3 and parts[0] == KEY_ROOT and parts[2] == PROBE_CHUNK


def _stamp_of_message(msg: Message) -> int | None:
    stamp = getattr(msg, "stamp_ns", None)
    return stamp if isinstance(stamp, int) else None


# --- the recorder ----------------------------------------------------------------------------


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

    def lines(self) -> list[str]:
        out = [
            f"recorded {self.written} messages in {self.elapsed_s:.1f} s to "
            f"{', '.join(str(p) for p in self.paths)}; dropped {self.dropped}, "
            f"invalid {self.invalid}"
        ]
        width = max((len(t) for t in self.stats), default=0)
        for topic, s in sorted(self.stats.items()):
            out.append(f"  {topic:<{width}}  written {s.written}  dropped {s.dropped}  "
                       f"invalid {s.invalid}"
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
            "bus_dropped": self.bus_dropped,
            "elapsed_s": self.elapsed_s,
            "topics": {t: s.as_dict() for t, s in sorted(self.stats.items())},
        }


class Recorder:
    """Bus -> writer thread -> :class:`McapRecorder`, with no thread in between.

    The raw subscriptions are read in queue mode: the Zenoh callback appends the sample to
    the subscription's queue, and the writer thread drains every waiting sample at once
    (after a short linger, so a burst becomes one batch), admits at most ``queue_size`` of
    them (the rest are dropped and counted per topic, as a full bounded queue would), stamps
    and validates them, and writes the batch under one writer lock. The subscription's own
    queue holds up to twice ``queue_size``; what it drops is counted as ``bus_dropped``.

    ``start()`` subscribes and starts the writer; ``stop()`` writes what is waiting,
    unsubscribes, finishes the file and returns the report. Usable as a context manager.
    """

    def __init__(
        self,
        bus: Bus,
        writer: McapRecorder,
        selector: TopicSelector | None = None,
        *,
        queue_size: int = DEFAULT_QUEUE,
        validate: bool | Validate = "auto",
        name: str = "recorder",
        status_period_s: float | None = None,
        linger_s: float = 0.002,
    ) -> None:
        if queue_size < 1:
            raise ConfigError(f"recorder queue size must be at least 1, got {queue_size}")
        self.bus = bus
        self.writer = writer
        self.selector = selector or TopicSelector()
        if validate is True:
            validate = "all"
        elif validate is False:
            validate = "none"
        self.validate: Validate = validate
        self._sampling = validate == "sample"
        self._max = queue_size
        self._linger_s = linger_s
        self._stopping = threading.Event()
        self._subs: list[RawSubscription] = []
        self._presence: RawSubscription | None = None
        self._thread: threading.Thread | None = None
        self._channels: dict[tuple[str, str], _Channel | None] = {}
        self._selected: dict[str, bool] = {}
        self._seen: dict[str, int] = {}
        self._sim_offset: int | None = None
        self._t0 = time.monotonic()
        self._error: BaseException | None = None
        self._report: RecorderReport | None = None
        self._count_lock = threading.Lock()
        self._received = 0
        self.probe_key = probe_key(bus.namespace, name)
        self._probes = threading.Event()
        self.name = name
        self._status_period = status_period_s
        self._status_stop = threading.Event()
        self._status_thread: threading.Thread | None = None

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def key_exprs(self) -> list[str]:
        return self.selector.key_exprs()

    def start(self) -> None:
        exprs = self.key_exprs
        if not any(key_matches(e, self.probe_key) for e in exprs):
            exprs = [*exprs, self.probe_key]
        for expr in exprs:
            self._subs.append(self.bus.subscribe_raw(expr, queue_size=2 * self._max))
        # Declared last: a link that exists already carries it after the recording ones,
        # and a new link is sent all of the session's subscriptions in one burst.
        self._presence = self.bus.subscribe_raw(RECORDER_PRESENCE_EXPR, queue_size=1)
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()
        if self._status_period is not None:
            self._status_thread = threading.Thread(
                target=self._status_loop, name="recorder-status", daemon=True
            )
            self._status_thread.start()

    def wait_probe(self, timeout: float) -> bool:
        """Whether a probe on :attr:`probe_key` has come through the subscriptions."""
        return self._probes.wait(timeout)

    def counters(self) -> dict[str, int]:
        """received (samples selected), written, dropped, invalid, queued, and ``written:<key>``
        per key: the counters of the recorder's node/status."""
        stats = self.writer.stats()
        queued = sum(sub.pending for sub in self._subs)
        with self._count_lock:
            received = self._received
        out = {
            "received": received,
            "written": sum(s.written for s in stats.values()),
            "dropped": sum(s.dropped for s in stats.values()) + self._bus_dropped(),
            "invalid": sum(s.invalid for s in stats.values()),
            "queued": queued,
        }
        out.update({f"written:{k}": s.written for k, s in sorted(stats.items())})
        return out

    def _bus_dropped(self) -> int:
        return sum(self.bus.stats[sub.stats_name].dropped for sub in self._subs)

    def _status(self, state: NodeState) -> None:
        with contextlib.suppress(AntfieldError):
            self.bus.publish(NODE_STATUS, NodeStatus(
                stamp_ns=time.time_ns(), node=self.name, state=state, pid=os.getpid(),
                subscribes=tuple(self.key_exprs), counters=self.counters(),
                message=", ".join(str(p) for p in self.writer.paths),
            ))

    def _status_loop(self) -> None:
        assert self._status_period is not None
        while not self._status_stop.wait(self._status_period):
            try:
                self._status("running")
            except Exception:  # a status is best effort; the recording goes on
                log.exception("recorder status failed")

    def pending(self) -> int:
        return sum(sub.pending for sub in self._subs)

    def _drain(self) -> list[RawSample]:
        if len(self._subs) == 1:
            return self._subs[0].drain()
        out: list[RawSample] = []
        for sub in self._subs:
            out.extend(sub.drain())
        return out

    def _wait(self, timeout: float) -> bool:
        if len(self._subs) == 1:
            return self._subs[0].wait(timeout)
        if any(sub.pending for sub in self._subs):
            return True
        return self._subs[0].wait(min(timeout, 0.02)) or any(s.pending for s in self._subs)

    def _run(self) -> None:
        try:
            while not self._stopping.is_set():
                if not self._wait(0.1):
                    continue
                if self._linger_s > 0:
                    self._stopping.wait(self._linger_s)
                self.record_batch(self._drain())
            self.record_batch(self._drain())
        except BaseException as err:  # surfaced by stop(); the process reports it
            self._error = err
            log.exception("recorder writer failed")

    def record_batch(self, batch: Sequence[RawSample]) -> int:
        """Write one batch drained from the bus, in order: samples the selection leaves
        out and probes are skipped; past the first ``queue_size`` selected samples the rest
        are dropped and counted per topic. Returns how many were written."""
        selected = self._selected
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
                    not is_probe_key(key) and self.selector.matches(key)
                )
                if len(selected) > 100_000:  # keys are few; bound the cache anyway
                    selected.clear()
            if not take:
                if key == self.probe_key:
                    self._probes.set()
                continue
            if admitted >= self._max:
                dropped[key] = dropped.get(key, 0) + 1
                continue
            admitted += 1
            item = self._prepare(raw)
            if item is not None:
                out.append(item)
        with self._count_lock:
            self._received += admitted + sum(dropped.values())
        for key, n in dropped.items():
            self.writer.count_dropped(key, n)
        return self.writer.write_batch(out) if out else 0

    def _channel(self, raw: RawSample) -> _Channel | None:
        """The key's channel, declared with the writer; None if the key was first seen with
        another type (its samples are counted invalid)."""
        ident = (raw.key, raw.encoding)
        if ident in self._channels:
            return self._channels[ident]
        ch: _Channel | None = channel_for(raw.key, raw.encoding)
        assert ch is not None
        if ch.latched:
            self.writer.add_latched(raw.key)
        try:
            self.writer.declare_topic(raw.key, ch.schema_name, ch.schema_data,
                                      ch.message_encoding)
        except SchemaChanged:
            # the key was first seen with another encoding; keep the first, count this one
            log.warning("%s: type changed to %s; not recorded", raw.key, raw.encoding)
            ch = None
        self._channels[ident] = ch
        return ch

    def _prepare(self, raw: RawSample) -> tuple[str, bytes, int, int] | None:
        ch = self._channel(raw)
        if ch is None:
            self.writer.count_invalid(raw.key)
            return None
        stamp: int | None = None
        if ch.topic is not None and self._should_validate(raw.key):
            try:
                stamp = _stamp_of_message(decode(ch.topic, raw.payload))
            except MessageError:
                self.writer.count_invalid(raw.key)
                return None
        else:
            stamp = stamp_of_payload(raw.payload)
            if ch.topic is not None:
                self.writer.count_unchecked(raw.key)
        publish = raw.received_ns if stamp is None else self._wall(stamp)
        return raw.key, raw.payload, raw.received_ns, publish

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

    def stop(self, timeout: float = 30.0) -> RecorderReport:
        """Write what is waiting, unsubscribe, finish the file. Idempotent."""
        if self._report is not None:
            return self._report
        self._status_stop.set()
        if self._status_thread is not None:
            self._status_thread.join(timeout)
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout)
        bus_dropped = self._bus_dropped()
        if self._presence is not None:
            self._presence.close()
        for sub in self._subs:
            sub.close()
        try:
            if bus_dropped:
                self.writer.add_metadata(DROPS_METADATA, {"bus_queue_dropped": str(bus_dropped)})
        finally:
            self.writer.finish()
        self._report = RecorderReport(
            self.writer.paths, self.writer.stats(), bus_dropped, time.monotonic() - self._t0
        )
        if self._error is not None:
            raise AntfieldError(f"recorder writer failed: {self._error}") from self._error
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
        "argv": json.dumps(list(argv)),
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


def open_recorder(
    bus: Bus,
    params: RecorderParams,
    *,
    name: str = "recorder",
    namespace: str | None = None,
    argv: Sequence[str] = (),
) -> Recorder:
    """A started-ready :class:`Recorder` for ``params`` (file created, metadata written)."""
    selector = TopicSelector.of(params.topics, params.regex, params.exclude, namespace)
    path = expand_path(params.path, name, namespace)
    writer = McapRecorder(
        path,
        compression=params.compression,
        chunk_size_bytes=params.chunk_size_kb * 1024,
        max_size_bytes=round(params.max_size_mb * 1024 * 1024) if params.max_size_mb else None,
        max_duration_ns=round(params.max_duration_s * 1e9) if params.max_duration_s else None,
        profile="",
        overwrite=params.overwrite,
    )
    try:
        writer.add_metadata(VERSION_METADATA, version_metadata(argv, name))
        writer.add_metadata(SELECTION_METADATA, {
            "key_exprs": json.dumps(selector.key_exprs()),
            "topics": json.dumps(params.topics),
            "regex": json.dumps(params.regex),
            "exclude": json.dumps(params.exclude),
            "namespace": namespace or "*",
            "validate": params.validate_payloads,
        })
        writer.add_metadata(PARAMS_METADATA, {"recorder": params.model_dump_json(by_alias=True)})
        files = [("launch", params.launch_file)] if params.launch_file else []
        files += [("scenario", params.scenario)] if params.scenario else []
        files += [("params", p) for p in params.params_files]
        attach_files(writer, files)
    except BaseException:
        writer.finish()
        raise
    return Recorder(bus, writer, selector, queue_size=params.queue_size,
                    validate=params.validate_payloads, name=name,
                    status_period_s=params.status_period_s)


# --- the process ----------------------------------------------------------------------------


def add_recorder_arguments(parser: argparse.ArgumentParser) -> None:
    """The recording flags shared by this node and ``antfield record``."""
    parser.add_argument("-o", "--output", help="output file (default runs/{name}-{time}.mcap)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topic names (scan) or keys (antfield/ns/scan) to record")
    parser.add_argument("--regex", nargs="+", metavar="RE", help="record keys matching these")
    parser.add_argument("--exclude", nargs="+", metavar="RE", help="leave out keys matching these")
    parser.add_argument("--max-size", type=float, metavar="MB", help="split files at this size")
    parser.add_argument("--max-duration", type=float, metavar="S",
                        help="split files after this many seconds")
    parser.add_argument("--compression", choices=[c.value for c in Compression])
    parser.add_argument("--queue-size", type=int, help=f"queue length (default {DEFAULT_QUEUE})")
    parser.add_argument("--validate", choices=["auto", "all", "sample", "none"],
                        help="decode every payload (all); all while the writer keeps up and "
                        "sample when the bus outpaces it (auto, the default); the first of "
                        "every key and then one in 100 (sample); or none (stamps still read)")
    parser.add_argument("--no-validate", action="store_true", help="same as --validate none")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing file")
    parser.add_argument("--status-period", type=float, metavar="S",
                        help="publish node/status with the counters this often (default 1 s)")
    parser.add_argument("--launch-file", help="attach this launch file")
    parser.add_argument("--scenario", help="attach this scenario file")
    parser.add_argument("--params-file", action="append", default=[],
                        help="attach this parameter file (repeatable)")


def params_from_args(
    args: argparse.Namespace, base: dict[str, Any] | None = None
) -> RecorderParams:
    """RecorderParams from ``--params-json`` (``base``) with the flags on top."""
    data: dict[str, Any] = dict(base or {})
    flags: dict[str, Any] = {
        "path": args.output, "topics": args.topics, "regex": args.regex,
        "exclude": args.exclude, "max_size_mb": args.max_size,
        "max_duration_s": args.max_duration, "compression": args.compression,
        "queue_size": args.queue_size, "launch_file": args.launch_file,
        "scenario": args.scenario, "status_period_s": args.status_period,
    }
    data.update({k: v for k, v in flags.items() if v is not None})
    if args.validate:
        data["validate"] = args.validate
    if args.no_validate:
        data["validate"] = "none"
    if args.overwrite:
        data["overwrite"] = True
    if args.params_file:
        data["params_files"] = [*data.get("params_files", []), *args.params_file]
    try:
        return RecorderParams.model_validate(data)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or '(root)'}: {e['msg']}" for e in err.errors()
        )
        raise ConfigError(f"recorder parameters: {problems}") from None


def confirm_ready(
    recorder: Recorder, publish: Callable[[str, bytes, str], None], timeout: float
) -> bool:
    """Publish probes on the recorder's probe key through ``publish`` until one has come
    back through the recorder's own subscriptions (True), or ``timeout`` s pass (False).

    ``publish`` should be a separate session joined like any other node (see
    :func:`probe_transport`): then a probe that arrives has crossed the recorder's real
    link, not only its session's local routing, and the subscription is known to the peers
    and routers a node starting now will ask."""
    deadline = time.monotonic() + timeout
    n = 0
    while time.monotonic() < deadline:
        n += 1
        with contextlib.suppress(AntfieldError):
            publish(recorder.probe_key, b'{"probe":%d}' % n, JSON_ENCODING)
        if recorder.wait_probe(min(0.05 * n, 0.25)):
            return True
    return False


def run_until_stopped(
    recorder: Recorder,
    stop: threading.Event,
    *,
    announce: Callable[[str], None],
    name: str = "recorder",
    for_s: float | None = None,
    probe: Callable[[str, bytes, str], None] | None = None,
    ready_timeout_s: float = 10.0,
) -> RecorderReport:
    """Start, confirm readiness with probes (through ``probe``, default the recorder's own
    bus), announce it, record until ``stop`` is set (or ``for_s`` pass), stop."""
    recorder.start()
    token = None
    with contextlib.suppress(AntfieldError):
        token = recorder.bus.declare_node(name)
    confirmed = confirm_ready(recorder, probe or recorder.bus.publish_raw, ready_timeout_s)
    if not confirmed:
        log.warning("no readiness probe came back in %.1f s; announcing anyway",
                    ready_timeout_s)
    paths = ",".join(str(p) for p in recorder.writer.paths)
    announce(f"{READY_PREFIX} pid={os.getpid()} path={paths} "
             f"keys={','.join(recorder.key_exprs)} probe={'ok' if confirmed else 'timeout'}")
    try:
        wait_for_stop(stop, for_s)
    finally:
        report = recorder.stop()
        if token is not None:
            token.close()
    return report


def install_stop_signals(stop: threading.Event) -> None:
    """SIGINT and SIGTERM set ``stop``; wait on it with :func:`wait_for_stop`."""

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


STOP_POLL_S = 0.2
"""How often a main thread waiting for a stop signal wakes to let its handler run."""


def wait_for_stop(stop: threading.Event, for_s: float | None = None) -> None:
    """Wait until ``stop`` is set or ``for_s`` pass, in slices of :data:`STOP_POLL_S`.

    CPython runs signal handlers on the main thread only, and a lock wait without a
    timeout there is interrupted only if the signal lands on that thread. The kernel
    may give a process's SIGTERM (the recorder's parent-death signal among them) to any
    of its threads, such as Zenoh's, and an ``Event.wait()`` then never returns."""
    deadline = None if for_s is None else time.monotonic() + for_s
    while not stop.is_set():
        left = STOP_POLL_S if deadline is None else min(STOP_POLL_S, deadline - time.monotonic())
        if left <= 0 or stop.wait(left):
            return


def build_parser() -> argparse.ArgumentParser:
    from stack.transport.config import add_transport_arguments

    p = argparse.ArgumentParser(prog="python -m stack.nodes.recorder",
                                description="Record the bus to MCAP until SIGINT/SIGTERM.")
    p.add_argument("--name", default="recorder", help="node name (default recorder)")
    p.add_argument("--namespace", default=None,
                   help="namespace of relative --topics names (default: every namespace)")
    p.add_argument("--params-json", default="{}", help="RecorderParams as JSON")
    p.add_argument("--use-sim-time", action="store_true",
                   help="accepted for uniformity; the recorder always logs receive wall time")
    p.add_argument("--remap", action="append", default=[], help="accepted and ignored")
    p.add_argument("--for", dest="for_s", type=float, help="stop after this many seconds")
    p.add_argument("--json", action="store_true", help="print the final report as one JSON line")
    add_recorder_arguments(p)
    add_transport_arguments(p)
    return p


def _load_params_json(text: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise ConfigError(f"--params-json: not JSON: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError("--params-json: expected a JSON object")
    return data


def probe_transport(tc: TransportConfig) -> TransportConfig | None:
    """A client session that reaches the recorder the way a node started next would: to the
    recorder's fixed listen endpoints, else through the endpoints it connects to (the
    launcher's hub, a router). None when there is no such endpoint (only an ephemeral
    listener, or a Zenoh config file): probe through the recorder's own session."""
    if tc.zenoh_config is not None:
        return None
    connect, listen = tc.endpoints()
    for item in tc.cfg:  # --cfg connect/endpoints:[...] overrides the flags
        key, value = parse_cfg(item)
        with contextlib.suppress(json.JSONDecodeError):
            endpoints = json.loads(value)
            if key == "connect/endpoints" and isinstance(endpoints, list):
                connect = tuple(str(e) for e in endpoints)
            elif key == "listen/endpoints" and isinstance(endpoints, list):
                listen = tuple(str(e) for e in endpoints)
    fixed = tuple(e for e in listen if not e.endswith(":0"))
    targets = fixed or connect
    if not targets:
        return None
    return TransportConfig(mode="client", connect=targets[:1], listen=())


def record_main(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Shared body of the node and of ``antfield record``; AntfieldError on bad input."""
    from stack.transport.config import transport_config_from_args
    from stack.transport.zenoh_bus import ZenohBus

    params = params_from_args(args, _load_params_json(args.params_json))
    if not params.enabled:
        print("recorder disabled (enabled: false)", flush=True)
        return 0
    stop = threading.Event()
    install_stop_signals(stop)
    namespace = args.namespace
    tc = transport_config_from_args(args)
    with ZenohBus(tc, namespace or DEFAULT_NAMESPACE,
                  raw_queue_size=max(params.queue_size, 1000)) as bus:
        recorder = open_recorder(bus, params, name=args.name, namespace=namespace, argv=argv)
        with contextlib.ExitStack() as probes:
            publish = bus.publish_raw
            probe_tc = probe_transport(tc)
            if probe_tc is not None:
                try:
                    publish = probes.enter_context(
                        ZenohBus(probe_tc, namespace or DEFAULT_NAMESPACE)
                    ).publish_raw
                except AntfieldError as err:
                    log.warning("probe session: %s; probing through the recorder's own", err)

            def announce(line: str) -> None:
                probes.close()  # the probe session is only needed until now
                print(line, flush=True)

            report = run_until_stopped(
                recorder, stop, name=args.name, for_s=args.for_s, probe=publish,
                ready_timeout_s=params.ready_timeout_s, announce=announce,
            )
    if args.json:
        print(json.dumps(report.as_dict(), separators=(",", ":")), flush=True)
    else:
        for line in report.lines():
            print(line, flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(levelname)s: %(message)s")
    args_list = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(args_list)
    try:
        return record_main(args, args_list)
    except AntfieldError as err:
        print(f"recorder: error: {err}", file=sys.stderr, flush=True)
        return 2


if __name__ == "__main__":
    sys.exit(main())
