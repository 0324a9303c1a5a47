"""Where subscriber code runs: the dispatcher, direct mode, and the one delivery path.

A transport callback never runs user code (see :mod:`stack.transport`). What it queued is
handed to handlers by a :class:`Dispatcher`: on its daemon thread (one per bus, started
on first use), inline in the caller (the deterministic in-memory bus), or, for a
direct-mode subscription (``subscribe(..., wake=event)``), on the thread that waits on
``event`` and calls :meth:`Dispatcher.run_pending`. Every subscription hands its items to
its handler through :func:`deliver`.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections import deque
from collections.abc import Callable
from typing import TypeVar

from stack.transport.stats import BusStats

T = TypeVar("T")
log = logging.getLogger("stack.transport")

Handler = Callable[[T], object] | queue.Queue[T]
"""A callable, or a ``queue.Queue`` fed with ``put_nowait`` (full: counted as dropped)."""


def deliver(handler: Handler[T], item: T, stats: BusStats, stats_name: str, what: str) -> None:
    """Hand ``item`` to ``handler``: a full queue counts as ``dropped``, an exception as a
    ``callback_error`` (logged with ``what``, the subscription's key expression); nothing
    raises into the dispatcher."""
    try:
        if isinstance(handler, queue.Queue):
            handler.put_nowait(item)
        else:
            handler(item)
    except queue.Full:
        stats.add(stats_name, "dropped")
    except Exception as err:
        stats.add(stats_name, "callback_errors", error=repr(err))
        log.exception("%s: subscriber callback failed", what)


class Dispatcher:
    """Runs jobs off the transport threads: on one daemon thread started on first use, or
    inline in the caller (``inline``), or in :meth:`run_pending` (direct mode)."""

    def __init__(self, name: str, inline: bool) -> None:
        self.name = name
        self.inline = inline
        self._cond = threading.Condition()
        self._jobs: deque[Callable[[], None]] = deque()
        self._ready: deque[Callable[[], None]] = deque()
        self._thread: threading.Thread | None = None
        self._stopping = False

    @property
    def started(self) -> bool:
        """Whether the dispatcher thread was ever needed."""
        return self._thread is not None

    def schedule(self, job: Callable[[], None], wake: threading.Event | None) -> None:
        """Run ``job`` soon. With ``wake`` (direct mode, unless inline) it waits for
        :meth:`run_pending` and ``wake`` is set (transport side: a deque append and an
        event, never blocks); otherwise it goes to :meth:`submit`."""
        if wake is not None and not self.inline:
            self._ready.append(job)
            wake.set()
        else:
            self.submit(job)

    def run_pending(self) -> int:
        """Run, on this thread, the direct-mode jobs waiting; returns how many ran."""
        ran = 0
        while True:
            try:
                job = self._ready.popleft()
            except IndexError:
                return ran
            self._run(job)
            ran += 1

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
        self._ready.clear()
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
