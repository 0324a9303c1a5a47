"""The behaviour both buses share (:class:`BaseBus`) over a handful of transport primitives.

:class:`stack.transport.zenoh_bus.ZenohBus` (Eclipse Zenoh sessions) and
:class:`stack.transport.memory.InMemoryBus` (in-process, for node unit tests) differ only
in the ``_t_*`` methods: how bytes move, how a latched key is kept for late joiners and
how missed samples are noticed (see :mod:`stack.transport.latching`). Keys, remaps,
encoding, subscriptions, waiting, liveliness and the lifecycle are here.
"""

from __future__ import annotations

import contextlib
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Generator
from types import TracebackType
from typing import Any, Self, TypeVar, overload

from stack.errors import TransportError, UnknownName
from stack.messages import Message
from stack.messages.topics import (
    DEFAULT_NAMESPACE,
    KEY_ROOT,
    Topic,
    check_namespace,
    encode,
    get_topic,
    key_for,
    node_key,
    split_key,
)
from stack.transport.dispatch import Dispatcher
from stack.transport.inbox import Inbox, InboxContext
from stack.transport.liveliness import NodeEvent, node_event, node_watch_expr
from stack.transport.protocol import Handle, NodeToken
from stack.transport.ratelimit import RateLimiter
from stack.transport.samples import OCTET_STREAM, Decoder, RawSample, Sample
from stack.transport.stats import BusStats
from stack.transport.subscriptions import RawHandler, RawSubscription, SampleHandler, Subscription

M = TypeVar("M", bound=Message)

DEFAULT_QUEUE_SIZE = 64
"""Samples a typed subscription holds before the oldest is dropped."""
DEFAULT_RAW_QUEUE_SIZE = 100_000
"""Samples a raw subscription (the recorder) holds before the oldest is dropped."""


class BaseBus(ABC):
    """All bus behaviour over a handful of transport primitives (the ``_t_*`` methods).

    ``namespace`` prefixes every key (``antfield/<namespace>/<topic>``); ``remaps`` maps a
    registered topic name to another relative name or to a full ``antfield/...`` key.
    """

    def __init__(
        self,
        namespace: str = DEFAULT_NAMESPACE,
        *,
        remaps: dict[str, str] | None = None,
        queue_size: int = DEFAULT_QUEUE_SIZE,
        raw_queue_size: int = DEFAULT_RAW_QUEUE_SIZE,
        warn_interval_s: float = 5.0,
        inline_callbacks: bool = False,
    ) -> None:
        self.namespace = check_namespace(namespace)
        self.stats = BusStats()
        self.queue_size = queue_size
        self.raw_queue_size = raw_queue_size
        self._remaps: dict[str, str] = {}
        for src, dst in (remaps or {}).items():
            get_topic(src)
            if not dst.startswith(KEY_ROOT + "/"):
                key_for(self.namespace, dst)  # validates
            self._remaps[src] = dst
        self._decoder = Decoder(self.stats, RateLimiter(warn_interval_s))
        self._cond = threading.Condition()
        self._lock = threading.RLock()
        self._dispatcher = Dispatcher(f"bus-{self.namespace}", inline_callbacks)
        self._inbox_ctx = InboxContext(self.stats, self._cond, self._dispatcher, self._forget)
        self._inboxes: set[Inbox[Any]] = set()
        self._handles: set[Handle] = set()
        self._latched_keys: set[str] = set()
        self._closed = False

    # --- transport primitives ---------------------------------------------------------------
    @abstractmethod
    def _t_stamp(self) -> tuple[int, Any]:
        """A fresh publication timestamp: (epoch ns, transport-specific object)."""

    @abstractmethod
    def _t_put(
        self,
        key: str,
        payload: bytes,
        encoding: str,
        topic: Topic[Any] | None,
        stamp: Any,
        latch: bool,
    ) -> None:
        """Publish on ``key``; with ``latch``, its publisher also keeps it for late joiners."""

    def _t_advertise(self, key: str, topic: Topic[Any], latch: bool) -> None:
        """Declare a publisher ahead of use (transports that have them)."""
        del key, topic, latch

    @abstractmethod
    def _t_subscribe(self, key: str, inbox: Inbox[Any], history: bool) -> Callable[[], None]:
        """Feed ``inbox`` every sample on ``key`` (with ``history``, first what the latched
        publishers of ``key`` keep) and its missed count; returns an undeclare function."""

    @abstractmethod
    def _t_subscribe_raw(self, key_expr: str, inbox: Inbox[Any]) -> Callable[[], None]:
        """Feed ``inbox`` every sample on ``key_expr`` and its missed counts, per key."""

    @abstractmethod
    def _t_latched(self, key: str, timeout: float) -> Generator[RawSample, None, None]:
        """What the latched publishers of ``key`` keep, newest first, as it comes in, for
        at most ``timeout`` s (closing the iterator stops asking)."""

    @abstractmethod
    def _t_token(self, key: str) -> Callable[[], None]: ...

    @abstractmethod
    def _t_watch_tokens(
        self, key_expr: str, on_event: Callable[[str, bool], None]
    ) -> Callable[[], None]:
        """Report existing tokens (history) and every later appearance/disappearance."""

    @abstractmethod
    def _t_list_tokens(self, key_expr: str, timeout: float) -> list[str]: ...

    @abstractmethod
    def _t_wait_matching(self, key: str, topic: Topic[Any], timeout: float) -> bool: ...

    @abstractmethod
    def _t_close(self) -> None: ...

    # --- keys -------------------------------------------------------------------------------
    def key(self, topic: str | Topic[Any]) -> str:
        """The key a topic is published on, after namespace and remaps."""
        t = get_topic(topic)
        target = self._remaps.get(t.name, t.name)
        if target.startswith(KEY_ROOT + "/"):
            return target
        return key_for(self.namespace, target)

    def _topic_of_key(self, key: str) -> Topic[Any] | None:
        for name, dst in self._remaps.items():
            if key in (dst, f"{KEY_ROOT}/{self.namespace}/{dst}"):
                return get_topic(name)
        try:
            return get_topic(split_key(key)[1])
        except (TransportError, UnknownName):
            return None

    def _latches(self, key: str, topic: Topic[Any] | None) -> bool:
        """Whether publications on ``key`` are kept for late joiners: the topic is latched,
        or :meth:`declare_latched` was called for it on this bus."""
        return (topic is not None and topic.latched) or key in self._latched_keys

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError(f"bus {self.namespace!r} is closed")

    @property
    def dispatcher(self) -> Dispatcher:
        """Where this bus runs subscriber callbacks."""
        return self._dispatcher

    # --- publishing -------------------------------------------------------------------------
    def publish(self, topic: str | Topic[Any], msg: Message) -> None:
        """Encode and publish ``msg`` on its topic (a latched topic's publisher also keeps
        it for late joiners). MessageError if ``msg`` is not of the topic's model."""
        self._check_open()
        t = get_topic(topic)
        self._put(self.key(t), encode(msg, t), t.encoding, t, t.name)

    def _put(
        self, key: str, payload: bytes, encoding: str, topic: Topic[Any] | None, stats_name: str
    ) -> None:
        _, stamp = self._t_stamp()
        self._t_put(key, payload, encoding, topic, stamp, self._latches(key, topic))
        self.stats.add(stats_name, "published")

    def publish_raw(
        self,
        key: str,
        payload: bytes,
        encoding: str = OCTET_STREAM,
        *,
        timestamp_ns: int | None = None,
    ) -> None:
        """Publish bytes as they are (replay, garbage tests) on any ``antfield/...`` key,
        with the QoS (and latching) of the topic the key names, if any. ``timestamp_ns``
        is accepted for symmetry with recordings but the transport stamps the sample."""
        self._check_open()
        del timestamp_ns
        topic = self._topic_of_key(key)
        name = topic.name if topic is not None else f"raw:{key}"
        self._put(key, bytes(payload), encoding, topic, name)

    def declare_latched(self, topic: str | Topic[Any], msg: Message) -> None:
        """Publish ``msg`` and, whatever the topic's registry setting, keep this bus's
        latest publication on the topic for late joiners from now on."""
        self._check_open()
        t = get_topic(topic)
        key = self.key(t)
        with self._lock:
            self._latched_keys.add(key)
        self._put(key, encode(msg, t), t.encoding, t, t.name)

    @overload
    def get_latched(self, topic: Topic[M], timeout: float = 1.0) -> Sample[M] | None: ...
    @overload
    def get_latched(self, topic: str, timeout: float = 1.0) -> Sample[Any] | None: ...
    def get_latched(self, topic: str | Topic[Any], timeout: float = 1.0) -> Sample[Any] | None:
        """A latched topic's current value: the newest valid sample its publishers keep,
        or None if none comes within ``timeout`` s. Blocks: call it from a node thread,
        never from a callback."""
        self._check_open()
        t = get_topic(topic)
        with contextlib.closing(self._t_latched(self.key(t), timeout)) as answers:
            for raw in answers:
                sample = self._decoder.decode(t, raw)
                if sample is not None:
                    return sample
        return None

    # --- subscribing ------------------------------------------------------------------------
    @overload
    def subscribe(
        self,
        topic: Topic[M],
        handler: SampleHandler[M] | None = None,
        *,
        queue_size: int | None = None,
        latched: bool | None = None,
        wake: threading.Event | None = None,
    ) -> Subscription[M]: ...
    @overload
    def subscribe(
        self,
        topic: str,
        handler: SampleHandler[Any] | None = None,
        *,
        queue_size: int | None = None,
        latched: bool | None = None,
        wake: threading.Event | None = None,
    ) -> Subscription[Any]: ...
    def subscribe(
        self,
        topic: str | Topic[Any],
        handler: SampleHandler[Any] | None = None,
        *,
        queue_size: int | None = None,
        latched: bool | None = None,
        wake: threading.Event | None = None,
    ) -> Subscription[Any]:
        """Subscribe to a registered topic. Without ``handler``, read the returned
        subscription; with a callable or a ``queue.Queue``, the bus delivers decoded
        samples to it from its dispatcher thread, or, given ``wake``, from the thread
        that calls :meth:`run_pending` after ``wake`` was set (direct mode). ``latched``
        (default: the topic's setting) also takes what the publishers keep for late
        joiners, before the live samples."""
        self._check_open()
        t = get_topic(topic)
        key = self.key(t)
        sub: Subscription[Any] = Subscription(
            self._inbox_ctx, t, key, queue_size or self.queue_size, self._decoder, handler, wake
        )
        history = t.latched if latched is None else latched
        self._register(sub, self._t_subscribe(key, sub, history))
        return sub

    def subscribe_raw(
        self,
        key_expr: str = f"{KEY_ROOT}/**",
        handler: RawHandler | None = None,
        *,
        queue_size: int | None = None,
    ) -> RawSubscription:
        """Undecoded samples of any key expression (payload bytes, key, encoding, times):
        what the recorder needs to write payloads exactly as they came."""
        self._check_open()
        sub = RawSubscription(
            self._inbox_ctx, key_expr, queue_size or self.raw_queue_size, handler
        )
        self._register(sub, self._t_subscribe_raw(key_expr, sub))
        return sub

    def _register(self, inbox: Inbox[Any], closer: Callable[[], None]) -> None:
        inbox.attach(closer)
        with self._lock:
            self._inboxes.add(inbox)

    def _forget(self, item: Inbox[Any] | Handle) -> None:
        with self._lock:
            if isinstance(item, Inbox):
                self._inboxes.discard(item)
            else:
                self._handles.discard(item)

    def missed(self) -> dict[str, int]:
        """Samples this bus's subscriptions missed, per key (``antfield/<ns>/<topic>``):
        gaps in a publisher's sequence numbers, i.e. lost on the way (a congested link),
        not dropped by a slow reader (that is ``stats[...].dropped``)."""
        return self.stats.missed()

    def run_pending(self) -> int:
        """Decode and hand to their handlers, on this thread, the samples waiting in
        direct-mode subscriptions (``subscribe(..., wake=event)``); returns how many
        subscriptions were served. Call it from the one thread that waits on ``wake``."""
        return self._dispatcher.run_pending()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until any queue-mode subscription of this bus has a sample waiting (True),
        or ``timeout`` s pass (False): the heart of a node's loop."""
        with self._lock:
            inboxes = [i for i in self._inboxes if not i.callback_mode]

        def ready() -> bool:
            return self._closed or any(i.pending for i in inboxes)

        with self._cond:
            return self._cond.wait_for(ready, timeout) and not self._closed

    def advertise(self, *topics: str | Topic[Any]) -> None:
        """Declare the publishers of ``topics`` now (at node start) rather than on first
        publish, so the first publication pays no declaration."""
        self._check_open()
        for topic in topics:
            t = get_topic(topic)
            key = self.key(t)
            self._t_advertise(key, t, self._latches(key, t))

    def wait_for_subscribers(self, topic: str | Topic[Any], timeout: float = 5.0) -> bool:
        """True once some subscriber matches the topic's key (within ``timeout`` s): a
        publication after that reaches it. Any subscriber counts (the controller's scan
        subscription as well as a recorder's ``antfield/<ns>/**``); to wait for the
        recorder of this bus's namespace in particular, open the bus with
        ``wait_for_recorder_s``."""
        self._check_open()
        t = get_topic(topic)
        return self._t_wait_matching(self.key(t), t, timeout)

    # --- liveliness -------------------------------------------------------------------------
    def declare_node(self, name: str) -> NodeToken:
        """Announce node ``name`` until the token is closed or the process dies."""
        self._check_open()
        key = node_key(self.namespace, name)
        token = NodeToken(key, self._t_token(key), self._forget)
        with self._lock:
            self._handles.add(token)
        return token

    def watch_nodes(
        self, callback: Callable[[NodeEvent], object], *, namespace: str | None = None
    ) -> Handle:
        """Call ``callback(NodeEvent)`` (on the dispatcher thread) for every node already up
        and whenever one comes or goes; all namespaces unless one is given."""
        self._check_open()
        key_expr = node_watch_expr(namespace)

        def on_event(key: str, alive: bool) -> None:
            event = node_event(key, alive)
            if event is not None:
                self._dispatcher.submit(lambda: _call_node_cb(callback, event))

        handle = Handle(key_expr, self._t_watch_tokens(key_expr, on_event), self._forget)
        with self._lock:
            self._handles.add(handle)
        return handle

    def list_nodes(self, timeout: float = 0.5, *, namespace: str | None = None) -> list[NodeEvent]:
        """Nodes up now (one liveliness query), sorted by namespace and name."""
        self._check_open()
        events = (node_event(k, True) for k in set(self._t_list_tokens(node_watch_expr(namespace),
                                                                        timeout)))
        return sorted((e for e in events if e is not None), key=lambda e: (e.namespace, e.name))

    # --- lifecycle --------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Undeclare everything and close the transport; idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            inboxes, handles = list(self._inboxes), list(self._handles)
        with self._cond:
            self._cond.notify_all()
        for inbox in inboxes:
            inbox.close()
        for handle in handles:
            handle.close()
        self._dispatcher.close()
        self._t_close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _call_node_cb(callback: Callable[[NodeEvent], object], event: NodeEvent) -> None:
    callback(event)
