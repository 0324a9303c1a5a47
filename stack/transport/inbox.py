"""The bounded queue behind every subscription, between the transport and its reader.

The transport side (:meth:`Inbox.push`, :meth:`Inbox.count_missed`) is cheap, never
blocks for long and never raises: it copies the sample in (the oldest is dropped and
counted when full) and wakes the reader, or schedules the handler on the dispatcher.
The reader side is the node thread (queue mode) or the dispatcher (callback and direct
mode), which takes the samples out again; a subscription class only says how a raw
sample becomes the item its reader gets (:meth:`Inbox.prepare`).
"""

from __future__ import annotations

import contextlib
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, Self, TypeVar

from stack.errors import TransportError
from stack.transport.dispatch import Dispatcher, Handler, deliver
from stack.transport.samples import RawSample
from stack.transport.stats import BusStats

T = TypeVar("T")


@dataclass(frozen=True)
class InboxContext:
    """What every inbox of one bus shares: its counters, the condition ``bus.wait`` sleeps
    on, its dispatcher, and what to call when an inbox closes."""

    stats: BusStats
    cond: threading.Condition
    dispatcher: Dispatcher
    on_close: Callable[[Inbox[Any]], None]


class Inbox(ABC, Generic[T]):
    """A bounded queue of raw samples fed by the transport, read by a node or the dispatcher."""

    def __init__(
        self,
        ctx: InboxContext,
        stats_name: str,
        key_expr: str,
        maxlen: int,
        handler: Handler[T] | None,
        wake: threading.Event | None = None,
    ) -> None:
        if maxlen < 1:
            raise TransportError(f"{stats_name}: queue size must be at least 1, got {maxlen}")
        self.key_expr = key_expr
        self.stats_name = stats_name
        self._ctx = ctx
        self._stats = ctx.stats
        self._cond = ctx.cond
        self._q: deque[RawSample] = deque()
        self._maxlen = maxlen
        self._handler = handler
        self._wake = wake if handler is not None else None
        self._closed = False
        self._closer: Callable[[], None] | None = None
        self._scheduled = False

    @abstractmethod
    def prepare(self, raw: RawSample) -> T | None:
        """The item a reader gets for ``raw`` (None: skip it, already counted)."""

    # --- transport side ---------------------------------------------------------------------
    def admit(self, key: str, size: int) -> bool:
        """Whether a payload of ``size`` B on ``key`` is worth copying in: a transport asks
        before it copies (a typed subscription refuses, and counts, one over its topic's
        limit)."""
        del key, size
        return True

    def push(self, raw: RawSample) -> None:
        schedule = False
        with self._cond:
            if self._closed:
                return
            if len(self._q) >= self._maxlen:
                self._q.popleft()
                self._stats.add(self.stats_name, "dropped")
            self._q.append(raw)
            self._stats.add(self.stats_name, "received")
            if self._handler is not None:
                if not self._scheduled:
                    self._scheduled = schedule = True
            else:
                self._cond.notify_all()
        if schedule:
            self._ctx.dispatcher.schedule(self.dispatch_pending, self._wake)

    def count_missed(self, key: str, n: int) -> None:
        """The transport saw ``n`` samples on ``key`` that never reached this inbox."""
        if n > 0 and not self._closed:
            self._stats.add_missed(self.stats_name, key, n)

    def attach(self, closer: Callable[[], None]) -> None:
        """The transport's undeclare function, called once on :meth:`close`."""
        with self._cond:
            if not self._closed:
                self._closer = closer
                return
        with contextlib.suppress(Exception):
            closer()

    # --- dispatcher side --------------------------------------------------------------------
    def dispatch_pending(self) -> None:
        """Hand every waiting sample to the handler (callback and direct mode)."""
        with self._cond:
            self._scheduled = False
        handler = self._handler
        while (raw := self._pop()) is not None:
            item = self.prepare(raw)
            if item is not None and handler is not None:
                deliver(handler, item, self._stats, self.stats_name, self.key_expr)

    # --- reader side ------------------------------------------------------------------------
    @property
    def callback_mode(self) -> bool:
        """Whether a handler is fed (callback or direct mode) rather than a reader."""
        return self._handler is not None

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
        self._ctx.on_close(self)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- for the subscription classes ---------------------------------------------------------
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

    def _take_all(self) -> list[RawSample]:
        with self._cond:
            out = list(self._q)
            self._q.clear()
        return out
