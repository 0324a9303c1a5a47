"""The bus every node talks through: the :class:`Bus` protocol, samples, subscriptions.

Two implementations share all the behaviour here (:class:`BaseBus`) and differ only in
how bytes move: :class:`stack.transport.zenoh_bus.ZenohBus` (Eclipse Zenoh sessions)
and :class:`stack.transport.memory.InMemoryBus` (in-process, for node unit tests).

Threading rule (zenoh-python's advice): a transport callback never runs user code and
never decodes. It copies the payload into the subscription's bounded queue (the oldest
sample is dropped and counted when full) and returns. Decoding happens on the thread
that reads the subscription:

- queue mode, ``sub = bus.subscribe("scan")``: the node thread calls
  ``sub.get(timeout)``, ``sub.latest()``, ``sub.drain()``, or ``bus.wait(timeout)``
  to sleep until any of its subscriptions has data;
- callback mode, ``bus.subscribe("scan", on_scan)``: the bus's dispatcher thread (one
  per bus) decodes and calls ``on_scan(sample)``; a ``queue.Queue`` works as callback
  too (``put_nowait``, counted as dropped when full);
- direct mode, ``bus.subscribe("scan", on_scan, wake=event)``: the transport callback
  only queues and sets ``event``; the thread that waits on it (a node's loop) calls
  ``bus.run_pending()``, which decodes and calls the handlers there. One thread
  hand-off fewer than callback mode (the scan -> command path), for cheap handlers on
  a thread that is never busy for long.

A payload that fails validation is counted in ``bus.stats[topic].decode_errors`` and
dropped with a rate-limited warning on the ``stack.transport`` logger; it never raises
into the node. Latched topics (``Topic.latched``, or :meth:`BaseBus.declare_latched`)
are answered to late joiners by a queryable; a new subscription to a latched topic
asks for it once, so it gets the current map or path without waiting for the next one.
Nodes announce themselves with a liveliness token (``antfield/<ns>/@node/<name>``)
that vanishes when the process dies.

A recorder also subscribes to :data:`RECORDER_PRESENCE_EXPR` (``antfield/*/@recorder/*``),
where nothing is ever published. The ``@recorder`` chunk is verbatim: no wildcard
subscription (``antfield/**`` of a bridge or ``antfield topic echo``), and no node's
subscription, matches it, so a publisher on :func:`recorder_presence_key` matches exactly
when its session knows a recorder's subscriptions. A ZenohBus opened with
``wait_for_recorder_s`` uses that to hold its first publication until then (Zenoh 1.x
tells a session that just opened about its peers' subscriptions a few milliseconds
later; what it publishes before goes nowhere).
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields, replace
from types import TracebackType
from typing import Any, Generic, Protocol, Self, TypeVar, overload

from stack.errors import TransportError, UnknownName
from stack.messages import Message
from stack.messages.topics import (
    DEFAULT_NAMESPACE,
    KEY_ROOT,
    NODE_CHUNK,
    NODE_WATCH_KEY,
    MessageError,
    Topic,
    check_namespace,
    decode,
    encode,
    get_topic,
    key_for,
    node_key,
    split_key,
)

M = TypeVar("M", bound=Message)
log = logging.getLogger("stack.transport")

DEFAULT_QUEUE_SIZE = 64
"""Samples a typed subscription holds before the oldest is dropped."""
DEFAULT_RAW_QUEUE_SIZE = 100_000
"""Samples a raw subscription (the recorder) holds before the oldest is dropped."""
OCTET_STREAM = "application/octet-stream"
RECORDER_CHUNK = "@recorder"
RECORDER_PRESENCE_EXPR = f"{KEY_ROOT}/*/{RECORDER_CHUNK}/*"
"""What a recorder subscribes to, besides what it records, so publishers can tell it is
known to their session (see :func:`recorder_presence_key`)."""


def recorder_presence_key(namespace: str, ident: str) -> str:
    """``antfield/<ns>/@recorder/<ident>``: matched by a recorder's presence subscription
    and by nothing else (``ident`` names the publishing session, e.g. its Zenoh id)."""
    return f"{KEY_ROOT}/{check_namespace(namespace)}/{RECORDER_CHUNK}/{ident}"


# --- samples ----------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RawSample:
    """Bytes as they came off the bus, with the key, encoding and times.

    ``timestamp_ns`` is the publisher's timestamp (Zenoh HLC, epoch nanoseconds) or
    None; ``received_ns`` is the local ``time.time_ns()`` on arrival; ``latched`` marks
    an answer to a late-joiner query rather than a live publication.
    """

    key: str
    payload: bytes
    encoding: str
    timestamp_ns: int | None
    received_ns: int
    latched: bool = False


@dataclass(frozen=True, slots=True)
class Sample(Generic[M]):
    """A decoded message with the raw sample it came from."""

    topic: Topic[M]
    msg: M
    raw: RawSample

    @property
    def key(self) -> str:
        return self.raw.key

    @property
    def timestamp_ns(self) -> int | None:
        return self.raw.timestamp_ns

    @property
    def received_ns(self) -> int:
        return self.raw.received_ns


@dataclass(frozen=True, slots=True)
class NodeEvent:
    """A node's liveliness token appeared (``alive``) or vanished."""

    namespace: str
    name: str
    alive: bool
    key: str


def parse_node_key(key: str) -> tuple[str, str] | None:
    """``antfield/<ns>/@node/<name>`` -> ``(ns, name)``, else None."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == KEY_ROOT and parts[2] == NODE_CHUNK:
        return parts[1], parts[3]
    return None


# --- statistics -------------------------------------------------------------------------------


@dataclass
class TopicStats:
    """Counters of one topic (or raw key expression) on one bus."""

    published: int = 0
    received: int = 0
    decoded: int = 0
    decode_errors: int = 0
    dropped: int = 0
    """Samples lost because a subscription queue was full (the reader is too slow)."""
    superseded: int = 0
    """Samples skipped unread by ``latest()``."""
    callback_errors: int = 0
    last_error: str = ""


_COUNTERS = tuple(f.name for f in fields(TopicStats) if f.name != "last_error")


class BusStats:
    """Per-topic counters, safe to read from any thread: ``bus.stats["scan"].decode_errors``."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by: dict[str, TopicStats] = {}

    def __getitem__(self, name: str) -> TopicStats:
        with self._lock:
            return replace(self._by.get(name) or TopicStats())

    def __contains__(self, name: str) -> bool:
        return name in self._by

    def add(self, name: str, counter: str, n: int = 1, error: str | None = None) -> None:
        with self._lock:
            st = self._by.get(name)
            if st is None:
                st = self._by[name] = TopicStats()
            setattr(st, counter, getattr(st, counter) + n)
            if error is not None:
                st.last_error = error

    def snapshot(self) -> dict[str, dict[str, int]]:
        """Every topic's non-zero counters."""
        with self._lock:
            return {
                name: {c: getattr(st, c) for c in _COUNTERS if getattr(st, c)}
                for name, st in sorted(self._by.items())
            }

    def total(self, counter: str) -> int:
        with self._lock:
            return sum(getattr(st, counter) for st in self._by.values())


class _RateLimiter:
    """At most one warning per name per interval, reporting how many were suppressed."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, name: str, message: str) -> None:
        now = time.monotonic()
        with self._lock:
            last = self._last.get(name)
            if last is not None and now - last < self.interval_s:
                self._suppressed[name] = self._suppressed.get(name, 0) + 1
                return
            self._last[name] = now
            skipped = self._suppressed.pop(name, 0)
        more = f" ({skipped} more since the last warning)" if skipped else ""
        log.warning("%s%s", message, more)


# --- dispatching ----------------------------------------------------------------------------


class _Dispatcher:
    """Runs callbacks off the transport threads: one daemon thread per bus, started on
    first use; or inline in the caller (deterministic in-memory tests)."""

    def __init__(self, name: str, inline: bool) -> None:
        self.name = name
        self.inline = inline
        self._cond = threading.Condition()
        self._jobs: deque[Callable[[], None]] = deque()
        self._thread: threading.Thread | None = None
        self._stopping = False

    def submit(self, job: Callable[[], None]) -> None:
        if self.inline:
            self._run(job)
            return
        with self._cond:
            if self._stopping:
                return
            self._jobs.append(job)
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
                self._thread.start()
            self._cond.notify()

    def _loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._jobs or self._stopping)
                if not self._jobs:
                    return
                job = self._jobs.popleft()
            self._run(job)

    @staticmethod
    def _run(job: Callable[[], None]) -> None:
        try:
            job()
        except Exception:  # a dispatcher must survive anything a job does
            log.exception("bus dispatcher job failed")

    def close(self, timeout: float = 2.0) -> None:
        with self._cond:
            self._stopping = True
            self._jobs.clear()
            self._cond.notify_all()
            thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)


# --- subscriptions -------------------------------------------------------------------------


class _Inbox:
    """A bounded queue of raw samples fed by the transport, read by a node or the dispatcher."""

    def __init__(self, bus: BaseBus, stats_name: str, key_expr: str, maxlen: int) -> None:
        if maxlen < 1:
            raise TransportError(f"{stats_name}: queue size must be at least 1, got {maxlen}")
        self.key_expr = key_expr
        self.stats_name = stats_name
        self._bus = bus
        self._cond = bus._cond
        self._q: deque[RawSample] = deque()
        self._maxlen = maxlen
        self._closed = False
        self._closer: Callable[[], None] | None = None
        self._scheduled = False
        self._callback_mode = False
        self._wake: threading.Event | None = None
        self._latched_seen: set[int] = set()
        self._max_live_ts = -1

    # transport side: cheap, never blocks for long, never raises.
    def _push(self, raw: RawSample) -> None:
        schedule = False
        with self._cond:
            if self._closed:
                return
            ts = raw.timestamp_ns
            if ts is not None:
                if raw.latched:
                    if ts <= self._max_live_ts or ts in self._latched_seen:
                        return  # stale or duplicate answer to the late-joiner query
                    self._latched_seen.add(ts)
                else:
                    if ts in self._latched_seen:
                        return  # already delivered by the late-joiner query
                    self._max_live_ts = max(self._max_live_ts, ts)
            if len(self._q) >= self._maxlen:
                self._q.popleft()
                self._bus.stats.add(self.stats_name, "dropped")
            self._q.append(raw)
            self._bus.stats.add(self.stats_name, "received")
            if self._callback_mode:
                if not self._scheduled:
                    self._scheduled = schedule = True
            else:
                self._cond.notify_all()
        if schedule:
            if self._wake is not None and not self._bus._dispatcher.inline:
                self._bus._mark_ready(self)
                self._wake.set()
            else:
                self._bus._dispatcher.submit(self._dispatch_pending)

    def _pop(self) -> RawSample | None:
        with self._cond:
            return self._q.popleft() if self._q else None

    def _pop_wait(self, deadline: float | None) -> RawSample | None:
        with self._cond:
            while not self._q and not self._closed:
                if deadline is None:
                    self._cond.wait()
                else:
                    left = deadline - time.monotonic()
                    if left <= 0 or not self._cond.wait(left):
                        break
            return self._q.popleft() if self._q else None

    def _dispatch_pending(self) -> None:
        with self._cond:
            self._scheduled = False
        while (raw := self._pop()) is not None:
            self._deliver(raw)

    def _deliver(self, raw: RawSample) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    # reader side
    @property
    def pending(self) -> int:
        """Samples waiting to be read."""
        with self._cond:
            return len(self._q)

    @property
    def closed(self) -> bool:
        return self._closed

    def wait(self, timeout: float | None = None) -> bool:
        """Block until a sample is waiting (True) or ``timeout`` seconds pass (False)."""
        with self._cond:
            self._cond.wait_for(lambda: bool(self._q) or self._closed, timeout)
            return bool(self._q)

    def close(self) -> None:
        """Stop receiving; idempotent. Wakes readers blocked in ``get`` or ``wait``."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._q.clear()
            self._cond.notify_all()
            closer, self._closer = self._closer, None
        if closer is not None:
            with contextlib.suppress(Exception):
                closer()
        self._bus._forget(self)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


SampleHandler = Callable[[Sample[M]], object] | queue.Queue[Sample[M]]
RawHandler = Callable[[RawSample], object] | queue.Queue[RawSample]


class Subscription(_Inbox, Generic[M]):
    """A typed subscription. Read it with ``get``/``latest``/``drain`` (queue mode), or let
    the bus call its handler (callback mode)."""

    def __init__(
        self,
        bus: BaseBus,
        topic: Topic[M],
        key: str,
        maxlen: int,
        handler: SampleHandler[M] | None,
        wake: threading.Event | None = None,
    ) -> None:
        super().__init__(bus, topic.name, key, maxlen)
        self.topic = topic
        self._handler = handler
        self._callback_mode = handler is not None
        self._wake = wake if handler is not None else None

    def _decode(self, raw: RawSample) -> Sample[M] | None:
        return self._bus._decode(self.topic, raw)

    def _deliver(self, raw: RawSample) -> None:
        sample = self._decode(raw)
        if sample is None or self._handler is None:
            return
        try:
            if isinstance(self._handler, queue.Queue):
                self._handler.put_nowait(sample)
            else:
                self._handler(sample)
        except queue.Full:
            self._bus.stats.add(self.stats_name, "dropped")
        except Exception as err:
            self._bus.stats.add(self.stats_name, "callback_errors", error=repr(err))
            log.exception("%s: subscriber callback failed", self.key_expr)

    def get(self, timeout: float | None = None) -> Sample[M] | None:
        """The next valid sample, waiting up to ``timeout`` s (None: until one comes or the
        subscription closes). Invalid payloads on the way are counted and skipped."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while (raw := self._pop_wait(deadline)) is not None:
            sample = self._decode(raw)
            if sample is not None:
                return sample
        return None

    def poll(self) -> Sample[M] | None:
        """The next valid sample, or None at once."""
        return self.get(timeout=0.0)

    def latest(self, timeout: float = 0.0) -> Sample[M] | None:
        """The newest valid sample, skipping older unread ones (for a control loop that only
        needs the current scan or pose); waits up to ``timeout`` s if none is waiting."""
        if timeout > 0.0:
            self.wait(timeout)
        with self._cond:
            raws = list(self._q)
            self._q.clear()
        for i in range(len(raws) - 1, -1, -1):
            sample = self._decode(raws[i])
            if sample is not None:
                if i:
                    self._bus.stats.add(self.stats_name, "superseded", i)
                return sample
        return None

    def drain(self) -> list[Sample[M]]:
        """Every waiting valid sample, oldest first."""
        out: list[Sample[M]] = []
        while (raw := self._pop()) is not None:
            sample = self._decode(raw)
            if sample is not None:
                out.append(sample)
        return out


class RawSubscription(_Inbox):
    """Undecoded samples of a key expression (the recorder's ``antfield/**``)."""

    def __init__(
        self, bus: BaseBus, key_expr: str, maxlen: int, handler: RawHandler | None
    ) -> None:
        super().__init__(bus, f"raw:{key_expr}", key_expr, maxlen)
        self._handler = handler
        self._callback_mode = handler is not None

    def _deliver(self, raw: RawSample) -> None:
        if self._handler is None:
            return
        try:
            if isinstance(self._handler, queue.Queue):
                self._handler.put_nowait(raw)
            else:
                self._handler(raw)
        except queue.Full:
            self._bus.stats.add(self.stats_name, "dropped")
        except Exception as err:
            self._bus.stats.add(self.stats_name, "callback_errors", error=repr(err))
            log.exception("%s: raw subscriber callback failed", self.key_expr)

    def get(self, timeout: float | None = None) -> RawSample | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        return self._pop_wait(deadline)

    def poll(self) -> RawSample | None:
        return self._pop()

    def drain(self) -> list[RawSample]:
        with self._cond:
            out = list(self._q)
            self._q.clear()
        return out


class Handle:
    """Something declared on the bus (a node token, a watch); ``close()`` undeclares it."""

    def __init__(self, bus: BaseBus, what: str, closer: Callable[[], None]) -> None:
        self.what = what
        self._bus = bus
        self._closer: Callable[[], None] | None = closer

    @property
    def closed(self) -> bool:
        return self._closer is None

    def close(self) -> None:
        closer, self._closer = self._closer, None
        if closer is not None:
            with contextlib.suppress(Exception):
                closer()
            self._bus._forget(self)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class NodeToken(Handle):
    """A node's liveliness token at ``antfield/<ns>/@node/<name>``."""

    def __init__(self, bus: BaseBus, key: str, closer: Callable[[], None]) -> None:
        super().__init__(bus, key, closer)
        self.key = key


# --- the protocol ---------------------------------------------------------------------------


class Bus(Protocol):
    """What a node needs from the bus; both ZenohBus and InMemoryBus provide it."""

    namespace: str
    stats: BusStats

    def key(self, topic: str | Topic[Any]) -> str: ...
    def publish(self, topic: str | Topic[Any], msg: Message) -> None: ...
    def publish_raw(
        self, key: str, payload: bytes, encoding: str = ..., *, timestamp_ns: int | None = ...
    ) -> None: ...
    @overload
    def subscribe(
        self,
        topic: Topic[M],
        handler: SampleHandler[M] | None = ...,
        *,
        queue_size: int | None = ...,
        latched: bool | None = ...,
        wake: threading.Event | None = ...,
    ) -> Subscription[M]: ...
    @overload
    def subscribe(
        self,
        topic: str,
        handler: SampleHandler[Any] | None = ...,
        *,
        queue_size: int | None = ...,
        latched: bool | None = ...,
        wake: threading.Event | None = ...,
    ) -> Subscription[Any]: ...
    def subscribe_raw(
        self,
        key_expr: str = ...,
        handler: RawHandler | None = ...,
        *,
        queue_size: int | None = ...,
    ) -> RawSubscription: ...
    def declare_latched(self, topic: str | Topic[Any], msg: Message) -> None: ...
    @overload
    def get_latched(self, topic: Topic[M], timeout: float = ...) -> Sample[M] | None: ...
    @overload
    def get_latched(self, topic: str, timeout: float = ...) -> Sample[Any] | None: ...
    def wait(self, timeout: float | None = ...) -> bool: ...
    def run_pending(self) -> int: ...
    def advertise(self, *topics: str | Topic[Any]) -> None: ...
    def wait_for_subscribers(self, topic: str | Topic[Any], timeout: float = ...) -> bool: ...
    def declare_node(self, name: str) -> NodeToken: ...
    def watch_nodes(
        self, callback: Callable[[NodeEvent], object], *, namespace: str | None = ...
    ) -> Handle: ...
    def list_nodes(
        self, timeout: float = ..., *, namespace: str | None = ...
    ) -> list[NodeEvent]: ...
    def close(self) -> None: ...
    def __enter__(self) -> Self: ...
    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


# --- shared implementation ------------------------------------------------------------------


@dataclass
class _Latched:
    raw: RawSample
    stamp: Any
    closer: Callable[[], None] | None = field(default=None)


class BaseBus(ABC):
    """All bus behaviour over a handful of transport primitives (the ``_t_*`` methods).

    ``namespace`` prefixes every key (``antfield/<namespace>/<topic>``); ``remaps`` maps a
    registered topic name to another relative name or to a full ``antfield/...`` key.
    """

    _latched_retry_s: tuple[float, ...] = ()
    """Pauses between repeated late-joiner queries while nothing answers."""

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
        self._warn = _RateLimiter(warn_interval_s)
        self._cond = threading.Condition()
        self._lock = threading.RLock()
        self._dispatcher = _Dispatcher(f"bus-{self.namespace}", inline_callbacks)
        self._inboxes: set[_Inbox] = set()
        self._handles: set[Handle] = set()
        self._latched: dict[str, _Latched] = {}
        self._ready: deque[_Inbox] = deque()
        self._closed = False

    # --- transport primitives ---------------------------------------------------------------
    @abstractmethod
    def _t_stamp(self) -> tuple[int, Any]:
        """A fresh publication timestamp: (epoch ns, transport-specific object)."""

    @abstractmethod
    def _t_put(
        self, key: str, payload: bytes, encoding: str, topic: Topic[Any] | None, stamp: Any
    ) -> None: ...

    @abstractmethod
    def _t_subscribe(
        self, key_expr: str, on_raw: Callable[[RawSample], None]
    ) -> Callable[[], None]:
        """Deliver every sample on ``key_expr`` to ``on_raw``; returns an undeclare function."""

    @abstractmethod
    def _t_serve_latched(self, key: str) -> Callable[[], None]:
        """Answer queries on ``key`` with ``self._latched[key]``; returns an undeclare function."""

    @abstractmethod
    def _t_query(
        self,
        key_expr: str,
        timeout: float,
        on_reply: Callable[[RawSample], None],
        on_done: Callable[[], None],
    ) -> None:
        """Ask queryables on ``key_expr``; replies to ``on_reply``, then ``on_done`` once."""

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

    def _check_open(self) -> None:
        if self._closed:
            raise TransportError(f"bus {self.namespace!r} is closed")

    # --- publishing -------------------------------------------------------------------------
    def publish(self, topic: str | Topic[Any], msg: Message) -> None:
        """Encode and publish ``msg`` on its topic (latched topics also update the answer
        given to late joiners). MessageError if ``msg`` is not of the topic's model."""
        self._check_open()
        t = get_topic(topic)
        payload = encode(msg, t)
        self._publish_encoded(t, self.key(t), payload, latch=t.latched)

    def _publish_encoded(self, t: Topic[Any], key: str, payload: bytes, latch: bool) -> None:
        ns, stamp = self._t_stamp()
        if latch:
            self._latch(key, RawSample(key, payload, t.encoding, ns, ns, latched=True), stamp)
        self._t_put(key, payload, t.encoding, t, stamp)
        self.stats.add(t.name, "published")

    def publish_raw(
        self,
        key: str,
        payload: bytes,
        encoding: str = OCTET_STREAM,
        *,
        timestamp_ns: int | None = None,
    ) -> None:
        """Publish bytes as they are (replay, garbage tests) on any ``antfield/...`` key,
        with the QoS of the topic the key names, if any. ``timestamp_ns`` is accepted for
        symmetry with recordings but the transport stamps the sample itself."""
        self._check_open()
        del timestamp_ns
        topic = self._topic_of_key(key)
        _, stamp = self._t_stamp()
        self._t_put(key, bytes(payload), encoding, topic, stamp)
        self.stats.add(topic.name if topic is not None else f"raw:{key}", "published")

    def declare_latched(self, topic: str | Topic[Any], msg: Message) -> None:
        """Publish ``msg`` and keep answering it to late joiners, whatever the topic's
        registry setting."""
        self._check_open()
        t = get_topic(topic)
        self._publish_encoded(t, self.key(t), encode(msg, t), latch=True)

    def _latch(self, key: str, raw: RawSample, stamp: Any) -> None:
        with self._lock:
            entry = self._latched.get(key)
            if entry is not None:
                entry.raw, entry.stamp = raw, stamp
                return
            entry = self._latched[key] = _Latched(raw, stamp)
        entry.closer = self._t_serve_latched(key)

    @overload
    def get_latched(self, topic: Topic[M], timeout: float = 1.0) -> Sample[M] | None: ...
    @overload
    def get_latched(self, topic: str, timeout: float = 1.0) -> Sample[Any] | None: ...
    def get_latched(self, topic: str | Topic[Any], timeout: float = 1.0) -> Sample[Any] | None:
        """Ask for a latched topic's current value: the newest valid answer, or None if no
        one answers within ``timeout`` s. Blocks: call it from a node thread, never from
        a callback."""
        self._check_open()
        t = get_topic(topic)
        key = self.key(t)
        replies: list[RawSample] = []
        done = threading.Event()
        lock = threading.Lock()

        def on_reply(raw: RawSample) -> None:
            with lock:
                replies.append(raw)

        deadline = time.monotonic() + timeout
        retries = iter(self._latched_retry_s)
        while True:
            done.clear()
            left = max(deadline - time.monotonic(), 0.0)
            self._t_query(key, left, on_reply, done.set)
            done.wait(left + 0.5)
            with lock:
                if replies:
                    break
            pause = next(retries, None)
            if pause is None or time.monotonic() + pause >= deadline:
                break
            threading.Event().wait(pause)  # routes to a just-joined peer are still forming
        with lock:
            ordered = sorted(replies, key=lambda r: r.timestamp_ns or 0, reverse=True)
        for raw in ordered:
            sample = self._decode(t, raw)
            if sample is not None:
                return sample
        return None

    def _decode(self, topic: Topic[M], raw: RawSample) -> Sample[M] | None:
        """Decode for a reader; an invalid payload is counted, warned about (rate-limited)
        and dropped, never raised."""
        try:
            msg = decode(topic, raw.payload)
        except MessageError as err:
            text = str(err)
            self.stats.add(topic.name, "decode_errors", error=text)
            self._warn.warn(
                topic.name, f"{raw.key}: dropped an invalid payload ({len(raw.payload)} B): {text}"
            )
            return None
        self.stats.add(topic.name, "decoded")
        return Sample(topic, msg, raw)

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
        (default: the topic's setting) also asks publishers for the current value."""
        self._check_open()
        t = get_topic(topic)
        key = self.key(t)
        sub: Subscription[Any] = Subscription(
            self, t, key, queue_size or self.queue_size, handler, wake
        )
        self._register(sub, self._t_subscribe(key, sub._push))
        if t.latched if latched is None else latched:
            self._fetch_latched(sub, key, iter(self._latched_retry_s))
        return sub

    def _fetch_latched(self, sub: Subscription[Any], key: str, retries: Iterator[float]) -> None:
        """Ask for the current value; while nothing came (live or answer), ask again after
        the next pause: a peer that just joined may not see the queryables yet."""
        if sub.closed or self._closed:
            return

        def on_reply(raw: RawSample) -> None:
            sub._push(replace(raw, latched=True))

        def on_done() -> None:
            if sub._max_live_ts >= 0 or sub._latched_seen or sub.closed:
                return
            pause = next(retries, None)
            if pause is not None:
                timer = threading.Timer(pause, self._fetch_latched, (sub, key, retries))
                timer.daemon = True
                timer.start()

        try:
            self._t_query(key, 2.0, on_reply, on_done)
        except TransportError as err:
            log.debug("%s: latched query failed: %s", key, err)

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
        sub = RawSubscription(self, key_expr, queue_size or self.raw_queue_size, handler)
        self._register(sub, self._t_subscribe(key_expr, sub._push))
        return sub

    def _register(self, inbox: _Inbox, closer: Callable[[], None]) -> None:
        with self._lock:
            inbox._closer = closer
            self._inboxes.add(inbox)

    def _forget(self, item: _Inbox | Handle) -> None:
        with self._lock:
            if isinstance(item, _Inbox):
                self._inboxes.discard(item)
            else:
                self._handles.discard(item)

    def _mark_ready(self, inbox: _Inbox) -> None:
        """A direct-mode subscription has samples for :meth:`run_pending` (transport side:
        a deque append, never blocks)."""
        self._ready.append(inbox)

    def run_pending(self) -> int:
        """Decode and hand to their handlers, on this thread, the samples waiting in
        direct-mode subscriptions (``subscribe(..., wake=event)``); returns how many
        subscriptions were served. Call it from the one thread that waits on ``wake``."""
        served = 0
        while True:
            try:
                inbox = self._ready.popleft()
            except IndexError:
                return served
            inbox._dispatch_pending()
            served += 1

    def wait(self, timeout: float | None = None) -> bool:
        """Block until any queue-mode subscription of this bus has a sample waiting (True),
        or ``timeout`` s pass (False): the heart of a node's loop."""
        with self._lock:
            inboxes = [i for i in self._inboxes if not i._callback_mode]

        def ready() -> bool:
            return self._closed or any(i._q for i in inboxes)

        with self._cond:
            return self._cond.wait_for(ready, timeout) and not self._closed

    def advertise(self, *topics: str | Topic[Any]) -> None:
        """Declare the publishers of ``topics`` now (at node start) rather than on first
        publish, so the first publication pays no declaration."""
        self._check_open()
        for topic in topics:
            t = get_topic(topic)
            self._t_advertise(self.key(t), t)

    def _t_advertise(self, key: str, topic: Topic[Any]) -> None:
        """Declare a publisher ahead of use (transports that have them)."""
        del key, topic

    def wait_for_subscribers(self, topic: str | Topic[Any], timeout: float = 5.0) -> bool:
        """True once some subscriber matches the topic's key (within ``timeout`` s): a
        publication after that reaches it. Any subscriber counts (the controller's scan
        subscription as well as a recorder's ``antfield/**``); to wait for a recorder in
        particular, open the bus with ``wait_for_recorder_s``."""
        self._check_open()
        t = get_topic(topic)
        return self._t_wait_matching(self.key(t), t, timeout)

    # --- liveliness -------------------------------------------------------------------------
    def declare_node(self, name: str) -> NodeToken:
        """Announce node ``name`` until the token is closed or the process dies."""
        self._check_open()
        key = node_key(self.namespace, name)
        token = NodeToken(self, key, self._t_token(key))
        with self._lock:
            self._handles.add(token)
        return token

    def watch_nodes(
        self, callback: Callable[[NodeEvent], object], *, namespace: str | None = None
    ) -> Handle:
        """Call ``callback(NodeEvent)`` (on the dispatcher thread) for every node already up
        and whenever one comes or goes; all namespaces unless one is given."""
        self._check_open()
        key_expr = NODE_WATCH_KEY if namespace is None else f"{KEY_ROOT}/{namespace}/{NODE_CHUNK}/*"

        def on_event(key: str, alive: bool) -> None:
            parsed = parse_node_key(key)
            if parsed is None:
                return
            event = NodeEvent(parsed[0], parsed[1], alive, key)
            self._dispatcher.submit(lambda: _call_node_cb(callback, event))

        handle = Handle(self, key_expr, self._t_watch_tokens(key_expr, on_event))
        with self._lock:
            self._handles.add(handle)
        return handle

    def list_nodes(self, timeout: float = 0.5, *, namespace: str | None = None) -> list[NodeEvent]:
        """Nodes up now (one liveliness query), sorted by namespace and name."""
        self._check_open()
        key_expr = NODE_WATCH_KEY if namespace is None else f"{KEY_ROOT}/{namespace}/{NODE_CHUNK}/*"
        out = []
        for key in set(self._t_list_tokens(key_expr, timeout)):
            parsed = parse_node_key(key)
            if parsed is not None:
                out.append(NodeEvent(parsed[0], parsed[1], True, key))
        return sorted(out, key=lambda e: (e.namespace, e.name))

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
            latched = list(self._latched.values())
            self._latched.clear()
        with self._cond:
            self._cond.notify_all()
        for inbox in inboxes:
            inbox.close()
        for handle in handles:
            handle.close()
        for entry in latched:
            if entry.closer is not None:
                with contextlib.suppress(Exception):
                    entry.closer()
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
