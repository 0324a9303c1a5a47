"""Recorder presence: how a publisher tells that a recorder's subscriptions reached it.

A recorder also subscribes to :data:`RECORDER_PRESENCE_EXPR` (``antfield/*/@recorder/*``),
where nothing is ever published. The ``@recorder`` chunk is verbatim: no wildcard
subscription (``antfield/**`` of a bridge or ``antfield topic echo``), and no node's
subscription, matches it, so a publisher on :func:`recorder_presence_key` matches exactly
when its session knows a recorder's subscriptions. A ZenohBus opened with
``wait_for_recorder_s`` uses that (:class:`RecorderGate`) to hold its first publication
until then (Zenoh 1.x tells a session that just opened about its peers' subscriptions a
few milliseconds later; what it publishes before goes nowhere).
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Any

import zenoh

from stack.messages.topics import KEY_ROOT, check_namespace

RECORDER_CHUNK = "@recorder"
RECORDER_PRESENCE_EXPR = f"{KEY_ROOT}/*/{RECORDER_CHUNK}/*"
"""What a recorder subscribes to, besides what it records, so publishers can tell it is
known to their session (see :func:`recorder_presence_key`)."""


def recorder_presence_key(namespace: str, ident: str) -> str:
    """``antfield/<ns>/@recorder/<ident>``: matched by a recorder's presence subscription
    and by nothing else (``ident`` names the publishing session, e.g. its Zenoh id)."""
    return f"{KEY_ROOT}/{check_namespace(namespace)}/{RECORDER_CHUNK}/{ident}"


class RecorderGate:
    """Tells whether a recorder is known to a Zenoh session: a publisher on the session's
    presence key (never used to publish) whose matching listener sets an event."""

    def __init__(self, session: Any, key: str, timeout_s: float) -> None:
        self.key = key
        self.timeout_s = timeout_s
        self.deadline = time.monotonic() + timeout_s
        self._matched = threading.Event()
        self._pub: Any = session.declare_publisher(key)
        self._listener: Any = self._pub.declare_matching_listener(self._on_status)
        if self._pub.matching_status.matching:  # matched before the listener existed
            self._matched.set()

    def _on_status(self, status: Any) -> None:  # a Zenoh thread: only set the event
        if status.matching:
            self._matched.set()

    def wait(self) -> tuple[bool, float]:
        """(matched, seconds waited here), waiting no later than the deadline."""
        t0 = time.monotonic()
        matched = self._matched.wait(max(self.deadline - t0, 0.0))
        return matched, time.monotonic() - t0

    def close(self) -> None:
        listener, pub, self._listener, self._pub = self._listener, self._pub, None, None
        for entity in (listener, pub):
            if entity is not None:
                with contextlib.suppress(zenoh.ZError):
                    entity.undeclare()
