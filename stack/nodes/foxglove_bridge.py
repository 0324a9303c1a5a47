"""The live view: a Foxglove WebSocket server on 127.0.0.1 relaying the bus
(``python -m stack.nodes.foxglove_bridge``, ``antfield view``, ``foxglove: true``).

Subscribes raw to ``antfield/**`` (or ``antfield/<ns>/**`` with ``--namespace``) and
advertises one Foxglove channel per key, named by the full key like the recorder's MCAP
channels (``antfield/demo/scan``), so the layout in ``scenarios/foxglove/`` works
live and on recordings alike (the layout names the demo's namespace, ``demo``; for
another, :func:`layout_for` rewrites it). Channels and messages are the recorder's, in
its default profile (:mod:`stack.recording.profiles`, ``foxglove``): the Foxglove-typed
topics as protobuf with foxglove-sdk's schemas (schema and message encoding
``protobuf``; a beam with no return stays +inf), antfield's own topics as the JSON
bytes that came off the bus with their JSON schema. ``log_time`` is the receive time.

Validation, as the recorder's (issue 14 §1): a key whose topic is in the registry gets
the registry's schema (:func:`stack.recording.recorder.registry_channel`), and only a
sample of the topic's encoding, within its ``max_payload_bytes`` and decoding as a valid
message of the topic is relayed; its channel is advertised on the first such sample, so
junk published before any valid message never makes a channel, let alone a schemaless
one. Every refused sample is counted against its key (``invalid`` or ``too_large``),
with the last reason per key, in the bridge's counters and node/status, and listed on
one diagnostics channel, ``antfield/<namespace or default>/recorder/rejected``, the
recorder's (one :class:`~stack.messages.antfield.RejectedSample` each: key, encoding,
size, reason and at most the first 64 bytes, as
:func:`stack.recording.recorder.rejected_sample` bounds them), advertised with its
schema on the first refusal: the layout that shows it in a recording shows it live. A key outside
the registry gets its channel from its first sample's encoding
(:func:`stack.recording.recorder.channel_for`): one naming a registry schema (a remapped
key) is validated as that topic; other JSON must parse and has no schema; anything else
Foxglove could not show and is ``refused``, as are later samples of another encoding.

Threads: the Zenoh callback only queues (the bus's raw subscription); the bus's
dispatcher hands each sample to :meth:`FoxgloveBridge._on_raw`, which only appends to
a bounded queue (the oldest sample is dropped and counted when it is full). One relay
thread validates, creates channels, logs to the server and keeps the newest valid
payload of latched topics (map, path, goal, ...). The server's subscribe callback only
queues a request; the relay thread then re-sends the latched value, so a viewer that
connects late still gets the map. The SDK cannot address one client, so the re-send
reaches every subscriber of that channel (a repeated map is harmless).

Latched values published before the bridge started are asked for once at start (the
bus's late-joiner query) for the bridge's namespace.

The process is a node (:class:`FoxgloveBridgeNode`, run by
:func:`stack.nodes.base.run_node`): without ``--namespace`` it relays every namespace
(its own token and node/status are in ``default``); its node/status counts what it
forwarded, dropped, re-sent and refused, and the samples not valid (``invalid``) or too
large (``too_large``); the exit line repeats them with the last reason per key.
Readiness: once serving and subscribed (token and first node/status), one line on
stdout::

    antfield-foxglove ready pid=1234 url=ws://127.0.0.1:8765 keys=antfield/**

SIGINT or SIGTERM (or ``--for S``) stops the server and prints what was relayed; exit 0.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener, WebSocketServer
from pydantic import Field

from stack.errors import AntfieldError, TransportError
from stack.messages import Message
from stack.messages import antfield as af
from stack.messages.topics import (
    DEFAULT_NAMESPACE,
    KEY_ROOT,
    RECORDER_REJECTED,
    TOPICS,
    MessageError,
    PayloadTooLarge,
    Topic,
    check_namespace,
    decode,
    encode,
    key_for,
    split_key,
)
from stack.nodes.base import Node, NodeParams, parse_params, run_node, seconds
from stack.nodes.ready import FOXGLOVE_READY
from stack.recording.profiles import Codec
from stack.recording.recorder import Channel, channel_for, registry_channel, rejected_sample
from stack.transport.bus import BaseBus
from stack.transport.protocol import Bus
from stack.transport.samples import RawSample
from stack.transport.subscriptions import RawSubscription

log = logging.getLogger("stack.nodes.foxglove_bridge")

HOST = "127.0.0.1"
"""The only address the server binds: the live view never leaves the machine."""
DEFAULT_PORT = 8765
READY_PREFIX = FOXGLOVE_READY
LAYOUT_FILE = "scenarios/foxglove/antfield.json"


class FoxgloveBridgeParams(NodeParams):
    """Parameters of the bridge node (``params:`` of a launch file's ``foxglove_bridge``)."""

    port: int = Field(DEFAULT_PORT, ge=0, le=65535)
    """TCP port on 127.0.0.1; 0 picks a free one (printed in the ready line)."""
    queue_size: int = Field(10_000, gt=0)
    """Samples held between the bus and the server; when full the oldest is dropped."""
    server_name: str = "antfield"
    """Name shown by the Foxglove app."""
    message_backlog: int = Field(1024, gt=0)
    """Messages buffered per client by the server before it drops the oldest."""
    latched_timeout_s: float = Field(1.0, gt=0)
    """How long the start-up query for each latched topic waits for an answer."""


REASON_CHARS = 512
"""Characters of a refusal reason kept per key, at most."""
MAX_REASON_KEYS = 1000
"""Keys whose last refusal reason is kept (junk can come on any key; bounded anyway)."""


@dataclass
class BridgeStats:
    """Per-key counters: forwarded to the server, dropped from a full queue, re-sent
    latched values, refused (not JSON, or their key changed encoding), and the samples of
    a registered topic that were not valid messages of it (``invalid``) or over its
    payload limit (``too_large``), with the last reason per key."""

    forwarded: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    resent: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)
    invalid: dict[str, int] = field(default_factory=dict)
    too_large: dict[str, int] = field(default_factory=dict)
    listed: dict[str, int] = field(default_factory=dict)
    """Refused samples listed on the diagnostics channel, per key they came on."""
    reasons: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def _add(counter: dict[str, int], key: str, n: int = 1) -> None:
        counter[key] = counter.get(key, 0) + n

    def _reject(self, key: str, counted_as: str, reason: str) -> None:
        BridgeStats._add(self.too_large if counted_as == "too_large" else self.invalid, key)
        if key in self.reasons or len(self.reasons) < MAX_REASON_KEYS:
            self.reasons[key] = reason[:REASON_CHARS]

    def totals(self) -> dict[str, int]:
        """Each counter summed over the keys (what node/status reports)."""
        return {name: sum(getattr(self, name).values())
                for name in ("forwarded", "dropped", "resent", "refused", "invalid",
                             "too_large", "listed")}

    def as_dict(self) -> dict[str, dict[str, int] | dict[str, str]]:
        return {
            "forwarded": dict(sorted(self.forwarded.items())),
            "dropped": dict(sorted(self.dropped.items())),
            "resent": dict(sorted(self.resent.items())),
            "refused": dict(sorted(self.refused.items())),
            "invalid": dict(sorted(self.invalid.items())),
            "too_large": dict(sorted(self.too_large.items())),
            "listed": dict(sorted(self.listed.items())),
            "reasons": dict(sorted(self.reasons.items())),
        }


@dataclass
class _Relayed:
    """One advertised key: its Foxglove channel, the bus encoding it was first seen with and
    the topic its samples are validated as (None: JSON without a schema)."""

    channel: foxglove.Channel
    encoding: str
    latched: bool
    topic: Topic[Any] | None
    codec: Codec | None = None
    """The bus payload -> the bytes sent (None: sent as they came)."""


def _registered(key: str) -> Topic[Any] | None:
    """The registry topic a key ``antfield/<ns>/<topic>`` names, or None."""
    try:
        return TOPICS.get(split_key(key)[1])
    except AntfieldError:
        return None


def _key_expr(namespace: str | None) -> str:
    if namespace is None:
        return f"{KEY_ROOT}/**"
    return f"{KEY_ROOT}/{check_namespace(namespace)}/**"


class _Listener(ServerListener):
    """The server's callbacks (SDK threads): record what was asked, never block."""

    def __init__(self, on_subscribe: Callable[[int], None]) -> None:
        self._on_subscribe = on_subscribe

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        try:
            self._on_subscribe(int(channel.id))
        except Exception:  # never raise into the server
            log.exception("subscribe callback failed")


class FoxgloveBridge:
    """Bus -> bounded queue -> relay thread -> Foxglove WebSocket server on 127.0.0.1.

    ``start()`` starts the server, subscribes and fetches the latched values;
    ``stop()`` unsubscribes, stops the server and is idempotent. Context-managed.
    """

    def __init__(
        self,
        bus: Bus,
        params: FoxgloveBridgeParams | None = None,
        *,
        namespace: str | None = None,
    ) -> None:
        self.bus = bus
        self.params = params or FoxgloveBridgeParams()
        self.namespace = namespace
        self.key_expr = _key_expr(namespace)
        self.diagnostics_key = key_for(namespace or DEFAULT_NAMESPACE, RECORDER_REJECTED)
        """The one channel listing the refused samples (the recorder's key for them)."""
        self.stats = BridgeStats()
        self._cond = threading.Condition()
        self._progress = threading.Condition()
        self._queue: deque[RawSample] = deque()
        self._resend: deque[int] = deque()
        self._latched: dict[str, RawSample] = {}
        self._stopping = False
        self._relayed: dict[str, _Relayed] = {}
        self._keys_by_channel: dict[int, str] = {}
        self._channels_lock = threading.Lock()
        self._context: foxglove.Context | None = None
        self._server: WebSocketServer | None = None
        self._sub: RawSubscription | None = None
        self._thread: threading.Thread | None = None
        self._fetcher: threading.Thread | None = None
        self._stopped = False

    # --- lifecycle -------------------------------------------------------------------------
    def __enter__(self) -> FoxgloveBridge:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        if self._server is None:
            raise TransportError("the Foxglove server is not running")
        return self._server.port

    @property
    def url(self) -> str:
        return f"ws://{HOST}:{self.port}"

    def app_url(self) -> str | None:
        """The Foxglove web app's link that opens this server as a data source."""
        if self._server is None:
            return None
        return self._server.app_url()

    def start(self) -> None:
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=self.params.server_name,
                host=HOST,
                port=self.params.port,
                context=self._context,
                server_listener=_Listener(self._request_resend),
                message_backlog_size=self.params.message_backlog,
            )
        except Exception as err:  # the SDK raises its own error types (port in use, ...)
            raise TransportError(
                f"could not start the Foxglove server on {HOST}:{self.params.port}: {err}"
            ) from err
        self._thread = threading.Thread(target=self._run, name="foxglove-relay", daemon=True)
        self._thread.start()
        self._sub = self.bus.subscribe_raw(
            self.key_expr, self._on_raw, queue_size=max(self.params.queue_size, 1000)
        )
        self._fetcher = threading.Thread(
            target=self._fetch_latched, name="foxglove-latched", daemon=True
        )
        self._fetcher.start()

    def stop(self) -> BridgeStats:
        """Unsubscribe, stop the relay thread and the server; idempotent."""
        if self._stopped:
            return self.stats
        self._stopped = True
        if self._sub is not None:
            self._sub.close()
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        for thread in (self._thread, self._fetcher):
            if thread is not None:
                thread.join(timeout=5.0)
        with self._channels_lock:
            relayed = list(self._relayed.values())
        for r in relayed:
            with contextlib.suppress(Exception):
                r.channel.close()
        if self._server is not None:
            with contextlib.suppress(Exception):
                self._server.stop()
        return self.stats

    # --- bus side (dispatcher thread): never blocks, never raises ---------------------------
    def _on_raw(self, raw: RawSample) -> None:
        with self._cond:
            if self._stopping:
                return
            if raw.latched and raw.key in self._latched:
                return  # a late-joiner answer after a live value: the live one is newer
            if len(self._queue) >= self.params.queue_size:
                old = self._queue.popleft()
                BridgeStats._add(self.stats.dropped, old.key)
            self._queue.append(raw)
            self._cond.notify()

    def _fetch_latched(self) -> None:
        """Ask once for the latched topics of the bridge's namespace (published before we
        subscribed); answers go through :meth:`_on_raw` like live samples."""
        for topic in TOPICS.values():
            if not topic.latched or self._stopping:
                continue
            try:
                sample = self.bus.get_latched(topic, timeout=self.params.latched_timeout_s)
            except AntfieldError as err:
                log.debug("%s: latched query failed: %s", topic.name, err)
                continue
            if sample is not None:
                self._on_raw(replace(sample.raw, latched=True))

    # --- server side (SDK threads) ---------------------------------------------------------
    def _request_resend(self, channel_id: int) -> None:
        with self._cond:
            self._resend.append(channel_id)
            self._cond.notify()

    # --- relay thread ----------------------------------------------------------------------
    def _take(self) -> tuple[list[RawSample], list[int], bool]:
        with self._cond:
            if not self._queue and not self._resend and not self._stopping:
                self._cond.wait(0.5)
            items = list(self._queue)
            self._queue.clear()
            resend = list(self._resend)
            self._resend.clear()
            return items, resend, self._stopping

    def _run(self) -> None:
        while True:
            items, resend, stopping = self._take()
            if stopping:
                return
            for raw in items:
                try:
                    self._forward(raw)
                except Exception:  # one bad sample must not end the live view
                    log.exception("%s: could not forward a sample", raw.key)
            for channel_id in resend:
                try:
                    self._resend_latched(channel_id)
                except Exception:
                    log.exception("channel %d: could not re-send the latched value", channel_id)
            if items or resend:
                with self._progress:
                    self._progress.notify_all()

    def wait_for(self, predicate: Callable[[BridgeStats], bool], timeout: float) -> bool:
        """Block until ``predicate(stats)`` holds (checked now and after every batch the
        relay thread handles) or ``timeout`` seconds pass; whether it held."""
        with self._progress:
            return self._progress.wait_for(lambda: predicate(self.stats), timeout)

    def _check(self, raw: RawSample, topic: Topic[Any] | None, encoding: str,
               codec: Codec | None) -> str | bytes:
        """The bytes to send when the sample may be relayed on a channel validated as
        ``topic`` (made from ``encoding``), what ``codec`` makes of it; else why not,
        counted as ``invalid`` or ``too_large``."""
        if topic is None:
            try:
                json.loads(raw.payload)
            except (ValueError, UnicodeDecodeError) as err:
                return f"invalid: not JSON ({str(err)[:200]})"
            return raw.payload
        if raw.encoding != encoding:
            return (f"invalid: encoding {raw.encoding[:80]!r} is not the topic's "
                    f"{encoding[:80]!r}")
        try:
            msg: Message = decode(topic, raw.payload)
            return raw.payload if codec is None else codec.encode(raw.payload, msg)
        except PayloadTooLarge as err:
            return f"too_large: {err}"
        except MessageError as err:
            return f"invalid: {err}"

    def _relayed_for(self, raw: RawSample) -> tuple[_Relayed, bytes] | None:
        """The key's channel, advertised on its first valid sample, with the bytes to send
        for it; None (counted) for a sample that is not: not JSON, not its topic's
        encoding, not a valid message."""
        with self._channels_lock:
            r = self._relayed.get(raw.key)
        if r is not None:
            return r, b""
        topic = _registered(raw.key)
        ch = registry_channel(topic) if topic is not None else channel_for(raw.key, raw.encoding)
        if ch.codec is None and ch.message_encoding != "json":
            BridgeStats._add(self.stats.refused, raw.key)
            return None
        encoding = topic.encoding if topic is not None else raw.encoding
        out = self._check(raw, ch.topic, encoding, ch.codec)
        if isinstance(out, str):
            self._refuse(raw, out)
            return None
        return self._advertise(raw.key, ch, encoding), out

    def _advertise(self, key: str, ch: Channel, encoding: str) -> _Relayed:
        """Make and list the key's channel (the first valid sample's, or the diagnostics')."""
        schema = None  # an unregistered JSON key gets no schema (shown as plain JSON)
        if ch.schema_name and ch.schema_data:
            schema = foxglove.Schema(
                name=ch.schema_name, encoding=ch.schema_encoding, data=ch.schema_data
            )
        with self._channels_lock:  # advertised and listed at once: channels() never lags
            got = self._relayed.get(key)
            if got is not None:
                return got
            channel = foxglove.Channel(
                key,
                schema=schema,
                message_encoding=ch.message_encoding,
                context=self._context,
                metadata={"antfield.encoding": encoding},
            )
            r = self._relayed[key] = _Relayed(channel, encoding, ch.latched, ch.topic,
                                              ch.codec)
            self._keys_by_channel[channel.id()] = key
        return r

    def _list(self, raw: RawSample, counted_as: str, reason: str) -> None:
        """One RejectedSample for a refused sample on the diagnostics channel (advertised,
        with its schema, on the first)."""
        with self._channels_lock:
            r = self._relayed.get(self.diagnostics_key)
        if r is None:
            r = self._advertise(self.diagnostics_key, registry_channel(RECORDER_REJECTED),
                                RECORDER_REJECTED.encoding)
        kind: Literal["invalid", "too_large"] = (
            "too_large" if counted_as == "too_large" else "invalid")
        msg = rejected_sample(raw, kind, reason)
        r.channel.log(encode(msg, RECORDER_REJECTED), log_time=msg.stamp_ns)
        BridgeStats._add(self.stats.listed, raw.key)

    def _refuse(self, raw: RawSample, why: str) -> None:
        counted_as, _, reason = why.partition(": ")
        if raw.key not in self.stats.reasons:
            log.warning("%s: not relayed: %s", raw.key, reason[:REASON_CHARS])
        self.stats._reject(raw.key, counted_as, reason)
        self._list(raw, counted_as, reason)

    def _forward(self, raw: RawSample) -> None:
        known = raw.key in self._relayed
        got = self._relayed_for(raw)
        if got is None:
            return
        r, out = got
        if known:  # the first sample was checked when the channel was made
            if r.topic is None and raw.encoding != r.encoding:
                # a key outside the registry first seen with another type: keep the first
                if raw.key not in self.stats.refused:
                    log.warning("%s: encoding %s differs from the advertised %s; not relayed",
                                raw.key, raw.encoding, r.encoding)
                BridgeStats._add(self.stats.refused, raw.key)
                return
            checked = self._check(raw, r.topic, r.encoding, r.codec)
            if isinstance(checked, str):
                self._refuse(raw, checked)
                return
            out = checked
        if r.latched:
            with self._cond:
                if raw.latched and raw.key in self._latched:
                    return  # a late-joiner answer after a live value: the live one is newer
                self._latched[raw.key] = replace(raw, payload=out)  # as sent
        r.channel.log(out, log_time=raw.received_ns)
        BridgeStats._add(self.stats.forwarded, raw.key)

    def _resend_latched(self, channel_id: int) -> None:
        with self._channels_lock:
            key = self._keys_by_channel.get(channel_id)
            r = self._relayed.get(key) if key is not None else None
        if key is None or r is None or not r.latched:
            return
        with self._cond:
            raw = self._latched.get(key)
        if raw is None or raw.encoding != r.encoding:
            return
        r.channel.log(raw.payload, log_time=time.time_ns())
        BridgeStats._add(self.stats.resent, key)

    def channels(self) -> dict[str, str]:
        """Advertised keys -> schema names (for status lines and tests)."""
        with self._channels_lock:
            return {k: str(r.channel.schema_name() or "") for k, r in self._relayed.items()}


# --- the process ----------------------------------------------------------------------------


LAYOUT_NAMESPACE = "demo"
"""The namespace the shipped layout's topics are under."""


def layout_for(namespace: str, layout: str | None = None) -> str:
    """The shipped layout (JSON text) with every ``antfield/demo/`` topic moved to
    ``antfield/<namespace>/``: the 3D panel's topics and the plots' message paths."""
    text = layout if layout is not None else Path(LAYOUT_FILE).read_text(encoding="utf-8")
    check_namespace(namespace)
    return text.replace(f"{KEY_ROOT}/{LAYOUT_NAMESPACE}/", f"{KEY_ROOT}/{namespace}/")


def layout_file_for(namespace: str | None, out_dir: Path = Path("out/foxglove")) -> Path:
    """The layout file to import for ``namespace``: the shipped one for the demo's (or
    every) namespace, else a rewritten copy written to ``out_dir``."""
    if namespace is None or namespace == LAYOUT_NAMESPACE:
        return Path(LAYOUT_FILE)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"antfield-{namespace}.json"
    path.write_text(layout_for(namespace), encoding="utf-8")
    return path


def how_to_open(url: str, app_url: str | None = None,
                layout: Path | str = LAYOUT_FILE) -> list[str]:
    """What a user does with the URL, for ``antfield view`` and the node's start-up."""
    lines = [
        f"Foxglove WebSocket server: {url}",
        f"  Foxglove app: Open connection -> Foxglove WebSocket -> {url}",
        f"  layout: Layouts -> Import from file -> {layout}",
    ]
    if app_url:
        lines.append(f"  web app: {app_url}")
    return lines


def add_bridge_arguments(parser: argparse.ArgumentParser) -> None:
    """The bridge's own flags: ``--port`` and ``--queue-size`` override ``--params-json``."""
    parser.add_argument("--port", type=int, default=None,
                        help=f"TCP port on {HOST} (default {DEFAULT_PORT}; 0 = any free port)")
    parser.add_argument("--queue-size", type=int, default=None,
                        help="samples held before the oldest is dropped (default 10000)")
    parser.add_argument("--for", dest="for_s", type=seconds, metavar="S",
                        help="stop after this many seconds")


def params_from_args(args: argparse.Namespace, name: str = "foxglove_bridge"
                     ) -> FoxgloveBridgeParams:
    """FoxgloveBridgeParams from ``--params-json`` with ``--port``/``--queue-size`` on top."""
    params = parse_params(FoxgloveBridgeParams, args.params_json, name)
    flags = {"port": args.port, "queue_size": args.queue_size}
    given = {k: v for k, v in flags.items() if v is not None}
    if not given:
        return params
    data = {**params.model_dump(exclude_unset=True), **given}
    return parse_params(FoxgloveBridgeParams, json.dumps(data), name)


class FoxgloveBridgeNode(Node[FoxgloveBridgeParams]):
    """The bridge as a node: it owns a :class:`FoxgloveBridge` (started in :meth:`setup`,
    stopped in :meth:`on_stop`) and reports its counters in node/status. It relays every
    key of its namespace (or of all) raw, so it declares no topics."""

    TYPE = "foxglove_bridge"
    PARAMS = FoxgloveBridgeParams
    PUBLISHES = ()
    SUBSCRIBES = ()
    every_namespace = True

    def __init__(
        self,
        bus: BaseBus,
        params: FoxgloveBridgeParams,
        *,
        name: str | None = None,
        use_sim_time: bool = False,
        namespace: str | None = None,
    ) -> None:
        super().__init__(bus, params, name=name, use_sim_time=use_sim_time)
        self.namespace = namespace
        """The namespace relayed; None: every namespace."""
        self.for_s: float | None = None
        self.bridge: FoxgloveBridge | None = None
        self.stats: BridgeStats | None = None
        """What was relayed, once stopped."""
        self.url = ""

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_bridge_arguments(parser)

    @classmethod
    def params_from_args(cls, args: argparse.Namespace) -> FoxgloveBridgeParams:
        return params_from_args(args, args.name)

    def configure(self, args: argparse.Namespace) -> None:
        self.namespace = args.namespace
        self.for_s = args.for_s

    @property
    def rate_hz(self) -> float:
        return 1.0  # the loop only publishes node/status; the relay thread forwards

    def setup(self) -> None:
        self.bridge = FoxgloveBridge(self.bus, self.params, namespace=self.namespace)
        self.bridge.start()
        self.url = self.bridge.url

    def announce(self) -> None:
        super().announce()
        self.stop_after(self.for_s)

    def tick(self, now_ns: int) -> None:
        del now_ns  # nothing to do on the node's loop

    def ready_line(self) -> str:
        """What the launcher and ``antfield view`` print once serving (:data:`READY_PREFIX`)."""
        assert self.bridge is not None
        return (f"{READY_PREFIX} pid={os.getpid()} url={self.url} "
                f"keys={self.bridge.key_expr}")

    def status(self) -> af.NodeStatus:
        status = super().status()
        bridge = self.bridge
        if bridge is None:
            return status
        counters = {
            **status.counters,
            **bridge.stats.totals(),
            "channels": len(bridge.channels()),
        }
        return status.model_copy(update={"counters": counters,
                                         "message": self.message or self.url,
                                         "subscribes": (bridge.key_expr,)})

    def on_stop(self) -> None:
        if self.bridge is not None:
            self.stats = self.bridge.stop()


def run(
    args: argparse.Namespace | None = None,
    *,
    argv: Sequence[str] | None = None,
    bus: BaseBus | None = None,
    guide: bool = False,
) -> int:
    """Run the bridge node from ``argv`` (or from ``args`` parsed by ``antfield view``):
    the ready line (after how to open the URL, with ``guide``), then what was relayed."""
    nodes: list[FoxgloveBridgeNode] = []

    def ready(node: Node[Any]) -> None:
        assert isinstance(node, FoxgloveBridgeNode) and node.bridge is not None
        nodes.append(node)
        if guide:
            layout: Path | str = LAYOUT_FILE
            with contextlib.suppress(OSError):
                layout = layout_file_for(node.namespace)
            for line in how_to_open(node.bridge.url, node.bridge.app_url(), layout):
                print(line, flush=True)
        print(node.ready_line(), flush=True)

    code = run_node(FoxgloveBridgeNode, argv, bus=bus, on_ready=ready, args=args)
    if code != 0 or not nodes or nodes[0].stats is None:
        return code
    stats = nodes[0].stats
    totals = stats.totals()
    print(f"relayed {totals['forwarded']} messages on {len(stats.forwarded)} keys; dropped "
          f"{totals['dropped']}; not valid {totals['invalid']}, too large "
          f"{totals['too_large']}, refused {totals['refused']}", flush=True)
    for key, reason in sorted(stats.reasons.items())[:20]:
        print(f"  {key}: {stats.invalid.get(key, 0) + stats.too_large.get(key, 0)} not "
              f"relayed, last: {reason}", flush=True)
    return 0


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    return run(argv=argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
