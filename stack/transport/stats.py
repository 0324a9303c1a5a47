"""Per-topic counters of one bus, safe to read from any thread: ``bus.stats["scan"]``."""

from __future__ import annotations

import threading
from dataclasses import dataclass, fields, replace


@dataclass
class TopicStats:
    """Counters of one topic (or raw key expression) on one bus, summed over its
    subscriptions there."""

    published: int = 0
    received: int = 0
    decoded: int = 0
    decode_errors: int = 0
    """Payloads that are not a valid message of the topic (counted, dropped)."""
    too_large: int = 0
    """Payloads over the topic's ``max_payload_bytes``, dropped before any parsing."""
    dropped: int = 0
    """Samples lost because a subscription queue was full (the reader is too slow)."""
    superseded: int = 0
    """Samples skipped unread by ``latest()``."""
    missed: int = 0
    """Samples lost before they reached the bus: gaps in a publisher's sequence numbers
    (a congested link dropping them), as the subscriptions saw them."""
    callback_errors: int = 0
    last_error: str = ""


_COUNTERS = tuple(f.name for f in fields(TopicStats) if f.name != "last_error")


class BusStats:
    """Per-topic counters, plus the missed samples per key (:meth:`missed`)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by: dict[str, TopicStats] = {}
        self._missed_by_key: dict[str, int] = {}

    def __getitem__(self, name: str) -> TopicStats:
        with self._lock:
            return replace(self._by.get(name) or TopicStats())

    def __contains__(self, name: str) -> bool:
        return name in self._by

    def add(self, name: str, counter: str, n: int = 1, error: str | None = None) -> None:
        with self._lock:
            self._add(name, counter, n, error)

    def add_missed(self, name: str, key: str, n: int) -> None:
        """``n`` samples published on ``key`` never reached subscription ``name``."""
        with self._lock:
            self._add(name, "missed", n, None)
            self._missed_by_key[key] = self._missed_by_key.get(key, 0) + n

    def _add(self, name: str, counter: str, n: int, error: str | None) -> None:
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

    def missed(self) -> dict[str, int]:
        """Samples missed per concrete key (``antfield/<ns>/<topic>``), keys with none left out."""
        with self._lock:
            return dict(sorted(self._missed_by_key.items()))
