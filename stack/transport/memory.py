"""An in-process bus with the same interface as ZenohBus, for node unit tests.

Like dora-rs's testing node: a node under test gets an :class:`InMemoryBus`, the test
publishes scripted inputs on another bus of the same :class:`MemoryNetwork` (or the
same bus) and reads what the node published, with no process and no socket.

Delivery is synchronous by default: ``publish`` returns after every matching
subscription has the sample queued and, in callback mode, after the callbacks ran
(``synchronous=False`` uses a dispatcher thread, as ZenohBus does). Payloads still go
through JSON encoding and validation, so invalid-payload handling is exercised too.
Latched topics and liveliness tokens are emulated; closing a bus makes its tokens
vanish, as a process exit does.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable
from typing import Any

from stack.messages.topics import DEFAULT_NAMESPACE, Topic
from stack.transport.bus import BaseBus, RawSample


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


class MemoryNetwork:
    """The shared in-process "wire": subscriptions, queryables and tokens of every bus on it."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._ids = itertools.count(1)
        self._subs: dict[int, tuple[str, Callable[[RawSample], None]]] = {}
        self._queryables: dict[int, tuple[str, Callable[[], RawSample | None]]] = {}
        self._tokens: dict[int, str] = {}
        self._watchers: dict[int, tuple[str, Callable[[str, bool], None]]] = {}
        self._last_ns = 0

    def stamp_ns(self) -> int:
        """A unique, increasing epoch-nanosecond timestamp (an HLC stand-in)."""
        with self._lock:
            self._last_ns = max(time.time_ns(), self._last_ns + 1)
            return self._last_ns

    def put(self, key: str, payload: bytes, encoding: str, stamp_ns: int) -> None:
        with self._lock:
            targets = [cb for expr, cb in self._subs.values() if key_matches(expr, key)]
        raw = RawSample(key, payload, encoding, stamp_ns, time.time_ns())
        for cb in targets:
            cb(raw)

    def subscribe(self, key_expr: str, cb: Callable[[RawSample], None]) -> Callable[[], None]:
        with self._cond:
            sid = next(self._ids)
            self._subs[sid] = (key_expr, cb)
            self._cond.notify_all()
        return lambda: self._drop(self._subs, sid)

    def has_subscriber(self, key: str) -> bool:
        with self._lock:
            return any(key_matches(expr, key) for expr, _ in self._subs.values())

    def wait_subscriber(self, key: str, timeout: float) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: self.has_subscriber(key), timeout)

    def serve(self, key: str, answer: Callable[[], RawSample | None]) -> Callable[[], None]:
        with self._lock:
            qid = next(self._ids)
            self._queryables[qid] = (key, answer)
        return lambda: self._drop(self._queryables, qid)

    def query(self, key_expr: str) -> list[RawSample]:
        with self._lock:
            answers = [a for k, a in self._queryables.values() if key_matches(key_expr, k)]
        out = []
        for answer in answers:
            raw = answer()
            if raw is not None:
                out.append(raw)
        return out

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

    def _t_stamp(self) -> tuple[int, Any]:
        ns = self.network.stamp_ns()
        return ns, ns

    def _t_put(
        self, key: str, payload: bytes, encoding: str, topic: Topic[Any] | None, stamp: Any
    ) -> None:
        self.network.put(key, payload, encoding, int(stamp))

    def _t_subscribe(
        self, key_expr: str, on_raw: Callable[[RawSample], None]
    ) -> Callable[[], None]:
        return self.network.subscribe(key_expr, on_raw)

    def _t_serve_latched(self, key: str) -> Callable[[], None]:
        def answer() -> RawSample | None:
            entry = self._latched.get(key)
            if entry is None:
                return None
            r = entry.raw
            return RawSample(r.key, r.payload, r.encoding, r.timestamp_ns, time.time_ns(), True)

        return self.network.serve(key, answer)

    def _t_query(
        self,
        key_expr: str,
        timeout: float,
        on_reply: Callable[[RawSample], None],
        on_done: Callable[[], None],
    ) -> None:
        for raw in self.network.query(key_expr):
            on_reply(raw)
        on_done()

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
        pass
