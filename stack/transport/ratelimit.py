"""Rate-limited warnings: at most one per name per interval, counting what it held back.

The bus warns once per topic about invalid payloads instead of once per payload (a
publisher sending garbage at 50 Hz must not flood the node's log)."""

from __future__ import annotations

import logging
import threading
import time

log = logging.getLogger("stack.transport")


class RateLimiter:
    """At most one warning per name per ``interval_s``, reporting how many were suppressed."""

    def __init__(self, interval_s: float, logger: logging.Logger = log) -> None:
        self.interval_s = interval_s
        self._log = logger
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
        self._log.warning("%s%s", message, more)
