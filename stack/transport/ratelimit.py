"""Rate-limited warnings: at most one per name per interval, counting what it held back.

The bus warns once per topic about invalid payloads instead of once per payload (a
publisher sending garbage at 50 Hz must not flood the node's log). The message is
formatted lazily (``%``-style arguments, as :mod:`logging` does), so a warning held back
costs a lock and a clock read.

No warning is formatted or written on a real-time thread (``SCHED_FIFO`` or
``SCHED_RR``: the controller and the sensor simulator may run so, and the bus decodes on
their threads): it is handed to one background thread per process, which drops itself
to normal scheduling first and writes it there. Elsewhere it is written at once.
"""

from __future__ import annotations

import atexit
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable

log = logging.getLogger("stack.transport")

_RT_POLICIES = frozenset(
    getattr(os, name) for name in ("SCHED_FIFO", "SCHED_RR") if hasattr(os, name)
)


def on_realtime_thread() -> bool:
    """Whether the calling thread runs under a real-time policy (SCHED_FIFO, SCHED_RR)."""
    try:
        return os.sched_getscheduler(0) in _RT_POLICIES
    except (AttributeError, OSError):
        return False


def _normal_scheduling() -> None:
    """Drop the calling thread (threads inherit their creator's policy) to SCHED_OTHER."""
    if on_realtime_thread():
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # pragma: no cover - lowering one's own priority is always allowed
            pass


def _render(message: str, args: tuple[object, ...], skipped: int) -> str:
    try:
        text = message % args if args else message
    except (TypeError, ValueError):
        text = f"{message} {args!r}"
    return f"{text} ({skipped} more since the last warning)" if skipped else text


class _Writer:
    """The background thread that writes deferred warnings: started on first use (again in
    a forked child), at normal scheduling, with at most ``maxlen`` warnings waiting (the
    oldest are dropped and the next written one says how many)."""

    def __init__(self, maxlen: int = 256) -> None:
        self._cond = threading.Condition()
        self._q: deque[tuple[logging.Logger, str, tuple[object, ...], int]] = deque()
        self._maxlen = maxlen
        self._lost = 0
        self._busy = False
        self._thread: threading.Thread | None = None

    def put(self, logger: logging.Logger, message: str, args: tuple[object, ...],
            skipped: int) -> None:
        with self._cond:
            if len(self._q) >= self._maxlen:
                self._q.popleft()
                self._lost += 1
            self._q.append((logger, message, args, skipped))
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._loop, name="transport-warnings", daemon=True
                )
                self._thread.start()
            self._cond.notify_all()

    def _loop(self) -> None:
        _normal_scheduling()
        while True:
            with self._cond:
                self._cond.wait_for(lambda: bool(self._q))
                logger, message, args, skipped = self._q.popleft()
                lost, self._lost = self._lost, 0
                self._busy = True
            try:
                text = _render(message, args, skipped)
                if lost:
                    text = f"{text} ({lost} earlier warnings lost)"
                logger.warning("%s", text)
            except Exception:  # pragma: no cover - a broken handler must not end the thread
                pass
            finally:
                with self._cond:
                    self._busy = False
                    self._cond.notify_all()

    def flush(self, timeout: float = 2.0) -> bool:
        """Wait until every deferred warning is written (True) or ``timeout`` s pass."""
        with self._cond:
            if self._thread is None:
                return not self._q
            return self._cond.wait_for(lambda: not self._q and not self._busy, timeout)


_writer = _Writer()


def _after_fork() -> None:
    global _writer
    _writer = _Writer()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork)
atexit.register(lambda: _writer.flush(1.0))


def flush_warnings(timeout: float = 2.0) -> bool:
    """Wait until the warnings deferred from real-time threads are written."""
    return _writer.flush(timeout)


class RateLimiter:
    """At most one warning per name per ``interval_s``, reporting how many were suppressed.

    ``defer`` says whether to hand the warning to the background writer instead of
    writing it on the calling thread (default: when that thread is real-time)."""

    def __init__(
        self,
        interval_s: float,
        logger: logging.Logger = log,
        *,
        defer: Callable[[], bool] = on_realtime_thread,
    ) -> None:
        self.interval_s = interval_s
        self._log = logger
        self._defer = defer
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, name: str, message: str, *args: object) -> None:
        """Warn ``message % args`` unless ``name`` warned within the interval (then count it)."""
        now = time.monotonic()
        with self._lock:
            last = self._last.get(name)
            if last is not None and now - last < self.interval_s:
                self._suppressed[name] = self._suppressed.get(name, 0) + 1
                return
            self._last[name] = now
            skipped = self._suppressed.pop(name, 0)
        if self._defer():
            _writer.put(self._log, message, args, skipped)
        else:
            self._log.warning("%s", _render(message, args, skipped))
