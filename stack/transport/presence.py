"""Recorder presence: how a publisher tells that its namespace's recorder's subscriptions
reached it.

A recorder of one namespace also subscribes to :func:`recorder_presence_expr`
(``antfield/<ns>/@recorder/*``), where nothing is ever published. The ``@recorder``
chunk is verbatim: no wildcard subscription (``antfield/**`` of a bridge or ``antfield
topic echo``), and no node's subscription, matches it, so a publisher on
:func:`recorder_presence_key` matches exactly when its session knows the subscriptions of
a recorder that records the publisher's namespace. A ZenohBus opened with
``wait_for_recorder_s`` uses that (:class:`RecorderGate`) to hold its first publication
until then (Zenoh 1.x tells a session that just opened about its peers' subscriptions a
few milliseconds later; what it publishes before goes nowhere).

Presence is per namespace so that graphs sharing one bus do not answer for each other:
with one expression for every namespace (``antfield/*/@recorder/*``), a node of graph B
took graph A's recorder for its own and published its map and goal before B's recorder
could hear them. For the same reason a recorder of every namespace (``antfield record
--all-namespaces``) declares no presence: it would end the wait of every graph's nodes
before their own recorder is known.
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
"""Every namespace's presence keys (what a test's stand-in recorder may subscribe to; a
recorder node subscribes to its own namespace's alone)."""


def recorder_presence_expr(namespace: str) -> str:
    """What a recorder of ``namespace`` subscribes to, besides what it records, so the
    publishers of that namespace can tell it is known to their session (see
    :func:`recorder_presence_key`)."""
    return f"{KEY_ROOT}/{check_namespace(namespace)}/{RECORDER_CHUNK}/*"


def recorder_presence_key(namespace: str, ident: str) -> str:
    """``antfield/<ns>/@recorder/<ident>``: matched by the presence subscription of a
    recorder of ``ns`` and by nothing else (``ident`` names the publishing session, e.g.
    its Zenoh id)."""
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
