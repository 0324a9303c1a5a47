"""Latched topics and late joiners: the rules both transports follow, and the pieces the
in-memory bus builds them from.

A latched key's publisher keeps its newest publication (a cache of :data:`LATCH_DEPTH`).
A subscription that asks for history (``Topic.latched``, or ``subscribe(latched=True)``)
gets every publisher's cached sample once, when it is declared or when a publisher it did
not know yet appears, and then the live ones. Every publication carries its publisher's
identity and a sequence number, so a subscription takes each publisher's samples in
order, skips what it already had (the cached copy of a sample that also arrived live) and
counts a gap as missed (:meth:`SourceSequencer.observe`).

ZenohBus gets all of it from ``zenoh.ext``: an AdvancedPublisher with sample-miss
detection for every key, plus a cache and publisher detection for latched keys; an
AdvancedSubscriber for every typed subscription, with history and late-publisher
detection when it asks for history, and a sample-miss listener. The InMemoryBus uses the
:class:`PublisherCache` and :class:`SourceSequencer` here instead.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass

from stack.transport.samples import RawSample

LATCH_DEPTH = 1
"""Samples a latched key's publisher keeps for late joiners (the current value)."""


@dataclass(frozen=True, slots=True)
class Origin:
    """Who published a sample (one publisher of one key on one bus) and its number."""

    source: str
    sn: int


class SourceSequencer:
    """Per publisher, the last sequence number a subscription took.

    ``observe(source, sn)`` -> ``(fresh, missed)``: ``fresh`` is False for a number at or
    below the last one taken (a copy already delivered, to be skipped); ``missed`` is how
    many numbers were skipped since the last one (0 for a publisher's first sample).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, int] = {}

    def observe(self, source: str, sn: int) -> tuple[bool, int]:
        with self._lock:
            last = self._last.get(source)
            if last is not None and sn <= last:
                return False, 0
            self._last[source] = sn
        return True, 0 if last is None else sn - last - 1


class PublisherCache:
    """The newest ``depth`` publications of one publisher, for late joiners."""

    def __init__(self, depth: int = LATCH_DEPTH) -> None:
        self._lock = threading.Lock()
        self._items: deque[tuple[RawSample, Origin]] = deque(maxlen=depth)

    def store(self, raw: RawSample, origin: Origin) -> None:
        with self._lock:
            self._items.append((raw, origin))

    def history(self) -> list[tuple[RawSample, Origin]]:
        """Oldest first."""
        with self._lock:
            return list(self._items)
