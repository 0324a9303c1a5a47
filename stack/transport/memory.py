"""An in-process bus with the same interface as ZenohBus, for node unit tests.

Like dora-rs's testing node: a node under test gets an :class:`InMemoryBus`, the test
publishes scripted inputs on another bus of the same :class:`MemoryNetwork` (or the
same bus) and reads what the node published, with no process and no socket.

Delivery is synchronous by default: ``publish`` returns after every matching
subscription has the sample queued and, in callback mode, after the callbacks ran
(``synchronous=False`` uses a dispatcher thread, as ZenohBus does). Payloads still go
through JSON encoding and validation, so invalid-payload handling is exercised too.

Latched topics, late joiners and missed samples follow ZenohBus's advanced publishers
and subscribers (:mod:`stack.transport.latching`): every publication carries its
publisher's identity and a sequence number, a latched key's publisher keeps its newest
one, a subscription with history takes each publisher's kept sample when it is declared
(marked ``latched``) and never the same sample twice, and a gap in a publisher's numbers
is counted as missed. :meth:`MemoryNetwork.lose` drops publications on the way, as a
congested link does. Liveliness tokens are emulated; closing a bus makes its tokens
vanish, as a process exit does.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from stack.messages.topics import DEFAULT_NAMESPACE, Topic
from stack.transport.bus import BaseBus
from stack.transport.inbox import Inbox
from stack.transport.latching import Origin, PublisherCache, SourceSequencer
from stack.transport.samples import RawSample

_bus_ids = itertools.count(1)


def key_matches(expr: str, key: str) -> bool:
    """Does the Zenoh key expression ``expr`` (``*`` one chunk, ``**`` any number of
    chunks) match the concrete ``key``? Wildcards never match verbatim ``@`` chunks."""
    return _match(expr.split("/"), key.split("/"))


def _match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    head, rest = pat[0], pat[1:]
    if head == "**":
        for i in range(len(key) + 1):
            if any(k.startswith("@") for k in key[:i]):
                break
            if _match(rest, key[i:]):
                return True
        return False
    if not key:
        return False
    if head == "*":
        return not key[0].startswith("@") and _match(rest, key[1:])
    return head == key[0] and _match(rest, key[1:])


class Tap:
    """A subscription on the network: :meth:`admit` says, in each publisher's number order,
    whether it takes a publication; :meth:`push` then hands it the sample. This one takes
    everything and calls a function (``network.subscribe(expr, fn)``)."""

    def __init__(self, fn: Callable[[RawSample], object] | None = None) -> None:
        self._fn = fn

    def admit(self, key: str, origin: Origin | None) -> bool:
        del key, origin
        return True

    def push(self, raw: RawSample) -> None:
        if self._fn is not None:
            self._fn(raw)


class InboxTap(Tap):
    """A bus subscription's tap: each publisher's samples in order and never the same one
    twice, gaps counted as missed (what ZenohBus's advanced subscribers do), queued in the
    subscription's inbox."""

    def __init__(self, inbox: Inbox[Any]) -> None:
        super().__init__()
        self._inbox = inbox
        self._seq = SourceSequencer()

    def admit(self, key: str, origin: Origin | None) -> bool:
        if origin is None:
            return True
        fresh, missed = self._seq.observe(origin.source, origin.sn)
        if missed:
            self._inbox.count_missed(key, missed)
        return fresh

    def push(self, raw: RawSample) -> None:
        self._inbox.push(raw)


class MemoryNetwork:
    """The shared in-process "wire": subscriptions, publisher caches and tokens of every
    bus on it."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._ids = itertools.count(1)
        self._subs: dict[int, tuple[str, Tap]] = {}
        self._caches: dict[int, tuple[str, PublisherCache]] = {}
        self._losses: list[list[Any]] = []
        self._tokens: dict[int, str] = {}
        self._watchers: dict[int, tuple[str, Callable[[str, bool], None]]] = {}
        self._last_ns = 0

    def stamp_ns(self) -> int:
        """A unique, increasing epoch-nanosecond timestamp (an HLC stand-in)."""
        with self._lock:
            self._last_ns = max(time.time_ns(), self._last_ns + 1)
            return self._last_ns

    def route(self, key: str, origin: Origin | None) -> list[Tap]:
        """The subscribers that take publication ``origin`` on ``key``: call it in the
        publisher's number order (each subscriber's :meth:`Tap.admit` sees the numbers in
        order), then :meth:`Tap.push` the sample to them outside the publisher's lock."""
        with self._lock:
            if self._lost(key):
                return []
            taps = [tap for expr, tap in self._subs.values() if key_matches(expr, key)]
        return [tap for tap in taps if tap.admit(key, origin)]

    def put(
        self, key: str, payload: bytes, encoding: str, stamp_ns: int, origin: Origin | None = None
    ) -> None:
        """:meth:`route`, then push (``origin`` None: a publication of nobody's numbers)."""
        taps = self.route(key, origin)
        raw = RawSample(key, payload, encoding, stamp_ns, time.time_ns())
        for tap in taps:
            tap.push(raw)

    def lose(self, key_expr: str, n: int = 1) -> None:
        """The next ``n`` publications on keys matching ``key_expr`` reach no subscriber,
        as if a congested link dropped them; their sequence numbers are used up, so a
        subscription that already had a sample of their publisher counts them as missed
        when the next one arrives."""
        with self._lock:
            self._losses.append([key_expr, n])

    def _lost(self, key: str) -> bool:
        for loss in self._losses:
            if key_matches(loss[0], key):
                loss[1] -= 1
                if loss[1] <= 0:
                    self._losses.remove(loss)
                return True
        return False

    def subscribe(
        self, key_expr: str, tap: Tap | Callable[[RawSample], object]
    ) -> Callable[[], None]:
        """Every sample on ``key_expr`` to ``tap`` (or to a function); returns an undeclare
        function."""
        if not isinstance(tap, Tap):
            tap = Tap(tap)
        with self._cond:
            sid = next(self._ids)
            self._subs[sid] = (key_expr, tap)
            self._cond.notify_all()
        return lambda: self._drop(self._subs, sid)

    def has_subscriber(self, key: str) -> bool:
        with self._lock:
            return any(key_matches(expr, key) for expr, _ in self._subs.values())

    def wait_subscriber(self, key: str, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.has_subscriber(key), timeout)

    def serve_cache(self, key: str, cache: PublisherCache) -> Callable[[], None]:
        """Let late joiners on ``key`` have what ``cache`` keeps."""
        with self._lock:
            cid = next(self._ids)
            self._caches[cid] = (key, cache)
        return lambda: self._drop(self._caches, cid)

    def history(self, key_expr: str) -> list[tuple[RawSample, Origin]]:
        """What every publisher cache on a key matching ``key_expr`` keeps."""
        with self._lock:
            caches = [c for k, c in self._caches.values() if key_matches(key_expr, k)]
        return [item for cache in caches for item in cache.history()]

    def token(self, key: str) -> Callable[[], None]:
        with self._lock:
            tid = next(self._ids)
            self._tokens[tid] = key
            watchers = [cb for expr, cb in self._watchers.values() if key_matches(expr, key)]
        for cb in watchers:
            cb(key, True)

        def undeclare() -> None:
            with self._lock:
                gone = self._tokens.pop(tid, None)
                still = gone is not None and gone in self._tokens.values()
                watchers = [cb for expr, cb in self._watchers.values() if key_matches(expr, key)]
            if gone is not None and not still:
                for cb in watchers:
                    cb(key, False)

        return undeclare

    def watch(self, key_expr: str, cb: Callable[[str, bool], None]) -> Callable[[], None]:
        with self._lock:
            wid = next(self._ids)
            self._watchers[wid] = (key_expr, cb)
            present = sorted({k for k in self._tokens.values() if key_matches(key_expr, k)})
        for key in present:
            cb(key, True)
        return lambda: self._drop(self._watchers, wid)

    def tokens(self, key_expr: str) -> list[str]:
        with self._lock:
            return sorted({k for k in self._tokens.values() if key_matches(key_expr, k)})

    def _drop(self, table: dict[int, Any], entry_id: int) -> None:
        with self._lock:
            table.pop(entry_id, None)


@dataclass
class _Publisher:
    """One publisher of one key: its identity, numbers and, when latched, its cache."""

    source: str
    lock: threading.Lock = field(default_factory=threading.Lock)
    seq: Iterator[int] = field(default_factory=itertools.count)
    cache: PublisherCache | None = None
    closer: Callable[[], None] | None = None


class InMemoryBus(BaseBus):
    """A bus on a :class:`MemoryNetwork` (its own private one unless ``network`` is given)."""

    def __init__(
        self,
        namespace: str = DEFAULT_NAMESPACE,
        *,
        network: MemoryNetwork | None = None,
        synchronous: bool = True,
        remaps: dict[str, str] | None = None,
        queue_size: int | None = None,
        warn_interval_s: float = 5.0,
    ) -> None:
        kw: dict[str, Any] = {}
        if queue_size is not None:
            kw["queue_size"] = queue_size
        super().__init__(
            namespace,
            remaps=remaps,
            warn_interval_s=warn_interval_s,
            inline_callbacks=synchronous,
            **kw,
        )
        self.network = network if network is not None else MemoryNetwork()
        self.synchronous = synchronous
        self._id = f"mem{next(_bus_ids)}"
        self._pub_lock = threading.Lock()
        self._publishers: dict[str, _Publisher] = {}

    def _t_stamp(self) -> tuple[int, Any]:
        ns = self.network.stamp_ns()
        return ns, ns

    def _publisher(self, key: str, latch: bool) -> _Publisher:
        with self._pub_lock:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = _Publisher(f"{self._id}/{key}")
            if latch and pub.cache is None:
                pub.cache = PublisherCache()
                pub.closer = self.network.serve_cache(key, pub.cache)
            return pub

    def _t_advertise(self, key: str, topic: Topic[Any], latch: bool) -> None:
        self._publisher(key, latch)

    def _t_put(
        self,
        key: str,
        payload: bytes,
        encoding: str,
        topic: Topic[Any] | None,
        stamp: Any,
        latch: bool,
    ) -> None:
        pub = self._publisher(key, latch)
        with pub.lock:  # numbers reach every subscriber in order
            origin = Origin(pub.source, next(pub.seq))
            if pub.cache is not None:
                pub.cache.store(RawSample(key, payload, encoding, int(stamp), 0), origin)
            taps = self.network.route(key, origin)
        raw = RawSample(key, payload, encoding, int(stamp), time.time_ns())
        for tap in taps:  # outside the lock: an inline handler may publish in turn
            tap.push(raw)

    def _t_subscribe(self, key: str, inbox: Inbox[Any], history: bool) -> Callable[[], None]:
        tap = InboxTap(inbox)
        closer = self.network.subscribe(key, tap)
        if history:
            for raw, origin in self.network.history(key):
                if tap.admit(raw.key, origin):
                    tap.push(replace(raw, received_ns=time.time_ns(), latched=True))
        return closer

    def _t_subscribe_raw(self, key_expr: str, inbox: Inbox[Any]) -> Callable[[], None]:
        return self.network.subscribe(key_expr, InboxTap(inbox))

    def _t_latched(self, key: str, timeout: float) -> Generator[RawSample, None, None]:
        # the network answers at once and completely: nothing more would come by waiting
        kept = sorted(self.network.history(key), key=lambda item: item[0].timestamp_ns or 0,
                      reverse=True)
        now = time.time_ns()
        for raw, _ in kept:
            yield replace(raw, received_ns=now, latched=True)

    def _t_token(self, key: str) -> Callable[[], None]:
        return self.network.token(key)

    def _t_watch_tokens(
        self, key_expr: str, on_event: Callable[[str, bool], None]
    ) -> Callable[[], None]:
        return self.network.watch(key_expr, on_event)

    def _t_list_tokens(self, key_expr: str, timeout: float) -> list[str]:
        return self.network.tokens(key_expr)

    def _t_wait_matching(self, key: str, topic: Topic[Any], timeout: float) -> bool:
        return self.network.wait_subscriber(key, timeout)

    def _t_close(self) -> None:
        with self._pub_lock:
            pubs = list(self._publishers.values())
            self._publishers.clear()
        for pub in pubs:
            if pub.closer is not None:
                pub.closer()

