"""The live view: a Foxglove WebSocket server on 127.0.0.1 relaying the bus
(``python -m stack.nodes.foxglove_bridge``, ``antfield view``, ``foxglove: true``).

Subscribes raw to ``antfield/**`` (or ``antfield/<ns>/**`` with ``--namespace``) and
advertises one Foxglove channel per key, named by the full key like the recorder's MCAP
channels (``antfield/demo/scan``), so the layout in ``scenarios/foxglove/`` works
live and on recordings alike (the layout names the demo's namespace, ``demo``; for
another, :func:`layout_for` rewrites it). Schemas are the recorder's
(:func:`stack.recording.recorder.channel_for`): schema encoding ``jsonschema``, the
registry's schema name and JSON schema, message encoding ``json``. Payload bytes are
forwarded exactly as they came off the bus; ``log_time`` is the receive time.

Threads: the Zenoh callback only queues (the bus's raw subscription); the bus's
dispatcher hands each sample to :meth:`FoxgloveBridge._on_raw`, which only appends to
a bounded queue (the oldest sample is dropped and counted when it is full) and keeps
the newest payload of latched topics (map, path, goal, ...). One relay thread creates
channels and logs to the server. The server's subscribe callback only queues a request;
the relay thread then re-sends the latched value, so a viewer that connects late still
gets the map. The SDK cannot address one client, so the re-send reaches every
subscriber of that channel (a repeated map is harmless).

Latched values published before the bridge started are asked for once at start (the
bus's late-joiner query) for the bridge's namespace.

The process is a node (:class:`FoxgloveBridgeNode`, run by
:func:`stack.nodes.base.run_node`): without ``--namespace`` it relays every namespace
(its own token and node/status are in ``default``); its node/status counts what it
forwarded, dropped, re-sent and refused. Readiness: once serving and subscribed (token
and first node/status), one line on stdout::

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
from typing import Any

import foxglove
from foxglove.websocket import ChannelView, Client, ServerListener, WebSocketServer
from pydantic import Field

from stack.errors import AntfieldError, TransportError
from stack.messages import antfield as af
from stack.messages.topics import KEY_ROOT, TOPICS, check_namespace
from stack.nodes.base import Node, NodeParams, parse_params, run_node, seconds
from stack.nodes.ready import FOXGLOVE_READY
from stack.recording.recorder import channel_for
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
SCHEMA_ENCODING = "jsonschema"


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


@dataclass
class BridgeStats:
    """Per-key counters: forwarded to the server, dropped from a full queue, re-sent
    latched values, and samples refused (not JSON, or their key changed encoding)."""

    forwarded: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    resent: dict[str, int] = field(default_factory=dict)
    refused: dict[str, int] = field(default_factory=dict)

    @staticmethod
    def _add(counter: dict[str, int], key: str, n: int = 1) -> None:
        counter[key] = counter.get(key, 0) + n

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {
            "forwarded": dict(sorted(self.forwarded.items())),
            "dropped": dict(sorted(self.dropped.items())),
            "resent": dict(sorted(self.resent.items())),
            "refused": dict(sorted(self.refused.items())),
        }


@dataclass
class _Relayed:
    """One advertised key: its Foxglove channel and the bus encoding it was first seen with."""

    channel: foxglove.Channel
    encoding: str
    latched: bool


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
        self.stats = BridgeStats()
        self._cond = threading.Condition()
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
            if _is_latched_key(raw.key):
                self._latched[raw.key] = raw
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

    def _relayed_for(self, raw: RawSample) -> _Relayed | None:
        """The key's channel, advertised on first use; None for payloads that are not JSON
        (Foxglove could not show them)."""
        with self._channels_lock:
            r = self._relayed.get(raw.key)
            if r is not None:
                return r
            ch = channel_for(raw.key, raw.encoding)
            if ch.message_encoding != "json":
                return None
            # an unregistered JSON key gets no schema (Foxglove shows it as plain JSON)
            schema = None
            if ch.schema_name and ch.schema_data:
                schema = foxglove.Schema(
                    name=ch.schema_name, encoding=SCHEMA_ENCODING, data=ch.schema_data
                )
            channel = foxglove.Channel(
                raw.key,
                schema=schema,
                message_encoding="json",
                context=self._context,
                metadata={"antfield.encoding": raw.encoding},
            )
            r = self._relayed[raw.key] = _Relayed(channel, raw.encoding, ch.latched)
            self._keys_by_channel[channel.id()] = raw.key
            return r

    def _forward(self, raw: RawSample) -> None:
        r = self._relayed_for(raw)
        if r is None:
            BridgeStats._add(self.stats.refused, raw.key)
            return
        if raw.encoding != r.encoding:
            # the key was first seen with another type: keep the first, count this one
            if raw.key not in self.stats.refused:
                log.warning("%s: encoding %s differs from the advertised %s; not relayed",
                            raw.key, raw.encoding, r.encoding)
            BridgeStats._add(self.stats.refused, raw.key)
            return
        r.channel.log(raw.payload, log_time=raw.received_ns)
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


def _is_latched_key(key: str) -> bool:
    """Whether the key names a latched registry topic (``antfield/<ns>/map``)."""
    parts = key.split("/", 2)
    if len(parts) < 3 or parts[0] != KEY_ROOT:
        return False
    topic = TOPICS.get(parts[2])
    return topic is not None and topic.latched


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
        stats = bridge.stats
        counters = {
            **status.counters,
            "forwarded": sum(stats.forwarded.values()),
            "dropped": sum(stats.dropped.values()),
            "resent": sum(stats.resent.values()),
            "refused": sum(stats.refused.values()),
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
    total = sum(stats.forwarded.values())
    dropped = sum(stats.dropped.values())
    print(f"relayed {total} messages on {len(stats.forwarded)} keys; dropped {dropped}",
          flush=True)
    return 0


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    return run(argv=argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
