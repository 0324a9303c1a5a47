"""The bus over an Eclipse Zenoh session (``eclipse-zenoh`` 1.x, with ``zenoh.ext``).

Each key gets one ``zenoh.ext`` AdvancedPublisher with the registry's QoS (congestion
control, priority, express, reliability), an encoding ``application/json;<schema>`` and
sample-miss detection: every publication carries the publisher's id and a sequence
number, besides the session timestamp (HLC, epoch nanoseconds; ``timestamping`` is on in
every configuration :mod:`stack.transport.config` builds). A latched key's publisher also
has a cache of :data:`~stack.transport.latching.LATCH_DEPTH` sample and publisher
detection (a liveliness token).

Every typed subscription is an AdvancedSubscriber with a sample-miss listener (the
missed counts of :meth:`~stack.transport.bus.BaseBus.missed`); one that asks for history
(a latched topic) also takes every publisher cache's sample when it is declared, and
again from each publisher that appears later (late-publisher detection), so a session
that just opened gets the map and path once it learns their publishers, with no polling.
The subscriber de-duplicates a cached sample that also came live. A sample published
before the subscription was declared is marked ``latched``.

Raw subscriptions (``antfield/**`` of the recorder and the bridges) are plain Zenoh
subscribers that count gaps in each publisher's sequence numbers themselves: an
AdvancedSubscriber also drops every sample without a sequence number that is not newer
than the last one from the same session (timestamp ordering per source), which on a
wildcard loses samples of plain publishers reordered across priorities (measured: 4417 of
5000 on a low-priority key beside a real-time one).

Zenoh callbacks only copy bytes into a subscription's queue (see :mod:`stack.transport`);
a typed subscription's callback first checks the payload's size against its topic's
``max_payload_bytes`` and counts a larger one as ``too_large`` without copying it.
Nothing here blocks or raises inside a callback. Node liveliness is a liveliness token.

With ``TransportConfig.wait_for_recorder_s`` the session declares, as it opens, a
publisher on its :func:`~stack.transport.presence.recorder_presence_key` with a matching
listener, and its first publication (whichever topic, whichever thread) waits until that
publisher matches a recorder's presence subscription, at most ``wait_for_recorder_s``
after the session opened; later publications never wait. A peer sends all its
subscriptions to a new link in one go (Zenoh's ``pubsub_new_face``), so once the
recorder's presence subscription is known its recording ones are too: measured, 1000
messages published right after the wait all arrive, against none without it.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import threading
import time
from collections.abc import Callable, Generator
from dataclasses import replace
from typing import Any

import zenoh
import zenoh.ext

from stack.errors import TransportError
from stack.messages.topics import DEFAULT_NAMESPACE, Congestion, Priority, Reliability, Topic
from stack.transport.bus import BaseBus
from stack.transport.config import TransportConfig
from stack.transport.inbox import Inbox
from stack.transport.latching import LATCH_DEPTH, SourceSequencer
from stack.transport.presence import RecorderGate, recorder_presence_key
from stack.transport.samples import RawSample

log = logging.getLogger("stack.transport")

_Z: Any = zenoh  # the stubs leave many calls unannotated; the wrapper below is typed instead
_ZX: Any = zenoh.ext

_CONGESTION: dict[Congestion, Any] = {
    Congestion.BLOCK: _Z.CongestionControl.BLOCK,
    Congestion.DROP: _Z.CongestionControl.DROP,
}
_RELIABILITY: dict[Reliability, Any] = {
    Reliability.RELIABLE: _Z.Reliability.RELIABLE,
    Reliability.BEST_EFFORT: _Z.Reliability.BEST_EFFORT,
}
_PRIORITY: dict[Priority, Any] = {p: getattr(_Z.Priority, p.name) for p in Priority}
_PUT = _Z.SampleKind.PUT


def _raw_of(sample: Any, older_than_ns: int | None = None) -> RawSample:
    """The RawSample of a Zenoh sample; ``latched`` when its timestamp is before
    ``older_than_ns`` (published before the subscription asked)."""
    ts = sample.timestamp
    ts_ns = ts.get_time_as_ntp64().as_nanos() if ts is not None else None
    return RawSample(
        key=str(sample.key_expr),
        payload=sample.payload.to_bytes(),
        encoding=str(sample.encoding),
        timestamp_ns=ts_ns,
        received_ns=time.time_ns(),
        latched=older_than_ns is not None and ts_ns is not None and ts_ns < older_than_ns,
    )


def _history() -> Any:
    return _ZX.HistoryConfig(detect_late_publishers=True, max_samples=LATCH_DEPTH)


class _Publisher:
    """An AdvancedPublisher and the lock that keeps its sequence numbers in wire order."""

    __slots__ = ("closed", "latched", "lock", "pub")

    def __init__(self, pub: Any, latched: bool) -> None:
        self.pub = pub
        self.latched = latched
        self.lock = threading.Lock()
        self.closed = False

    def undeclare(self) -> None:
        with self.lock:
            self.closed = True
            with contextlib.suppress(zenoh.ZError):
                self.pub.undeclare()


class ZenohBus(BaseBus):
    """A bus on its own Zenoh session. ``config`` is a TransportConfig (default: peer on
    loopback, see :mod:`stack.transport.config`) or a ready ``zenoh.Config`` (which must
    enable ``timestamping``).

    ``open_s`` is how long opening the session took; ``recorder_wait_s`` how long the
    first publication waited for a recorder (None until then, or when not asked to).
    """

    def __init__(
        self,
        config: TransportConfig | Any | None = None,
        namespace: str = DEFAULT_NAMESPACE,
        *,
        remaps: dict[str, str] | None = None,
        queue_size: int | None = None,
        raw_queue_size: int | None = None,
        warn_interval_s: float = 5.0,
    ) -> None:
        kw: dict[str, Any] = {}
        if queue_size is not None:
            kw["queue_size"] = queue_size
        if raw_queue_size is not None:
            kw["raw_queue_size"] = raw_queue_size
        super().__init__(namespace, remaps=remaps, warn_interval_s=warn_interval_s, **kw)
        tc = config if isinstance(config, TransportConfig) else None
        if config is None:
            tc = TransportConfig()
        zconf = tc.to_zenoh() if tc is not None else config
        t0 = time.perf_counter()
        try:
            self._session: Any = _Z.open(zconf)
        except zenoh.ZError as err:
            where = ""
            if tc is not None:
                connect, listen = tc.endpoints()
                where = f" ({tc.mode or 'peer'}; connect {list(connect)}, listen {list(listen)})"
            raise TransportError(f"could not open a Zenoh session{where}: {err}") from err
        self.open_s = time.perf_counter() - t0
        self._publishers: dict[str, _Publisher] = {}
        self._probes: dict[str, Any] = {}
        self._pub_lock = threading.Lock()
        self.recorder_wait_s: float | None = None
        self._gate: RecorderGate | None = None
        self._gate_lock = threading.Lock()
        if tc is not None and tc.wait_for_recorder_s > 0:
            key = recorder_presence_key(self.namespace, self.zid)
            try:
                self._gate = RecorderGate(self._session, key, tc.wait_for_recorder_s)
            except zenoh.ZError as err:
                self._session.close()
                raise TransportError(f"{key}: could not declare the presence probe: {err}") from err

    # --- introspection ----------------------------------------------------------------------
    @property
    def zid(self) -> str:
        return str(self._session.zid())

    def peers(self) -> list[str]:
        """Zenoh ids of the peers this session is connected to."""
        return [str(z) for z in self._session.info.peers_zid()]

    # --- publishing -------------------------------------------------------------------------
    def _t_stamp(self) -> tuple[int, Any]:
        ts = self._session.new_timestamp()
        return int(ts.get_time_as_ntp64().as_nanos()), ts

    def _publisher(self, key: str, topic: Topic[Any] | None, latch: bool) -> _Publisher:
        """The key's publisher; a latched one replaces one declared without a cache."""
        with self._pub_lock:
            old = self._publishers.get(key)
            if old is not None and (old.latched or not latch):
                return old
            kw: dict[str, Any]
            if topic is not None:
                kw = {
                    "encoding": _Z.Encoding(topic.encoding),
                    "congestion_control": _CONGESTION[topic.congestion],
                    "priority": _PRIORITY[topic.priority],
                    "express": topic.express,
                    "reliability": _RELIABILITY[topic.reliability],
                }
            else:  # unknown key (replay of a remapped recording): must arrive
                kw = {"congestion_control": _Z.CongestionControl.BLOCK}
            if latch:
                kw["cache"] = _ZX.CacheConfig(LATCH_DEPTH)
                kw["publisher_detection"] = True
            try:
                adv = _ZX.declare_advanced_publisher(
                    self._session, key, sample_miss_detection=_ZX.MissDetectionConfig(), **kw
                )
            except zenoh.ZError as err:
                raise TransportError(f"{key}: could not declare the publisher: {err}") from err
            pub = self._publishers[key] = _Publisher(adv, latch)
        if old is not None:
            old.undeclare()
        return pub

    def _t_advertise(self, key: str, topic: Topic[Any], latch: bool) -> None:
        self._publisher(key, topic, latch)

    def _t_put(
        self,
        key: str,
        payload: bytes,
        encoding: str,
        topic: Topic[Any] | None,
        stamp: Any,
        latch: bool,
    ) -> None:
        if self._gate is not None:
            self._pass_gate()
        while True:
            p = self._publisher(key, topic, latch)
            with p.lock:  # sequence numbers leave in the order they were drawn
                if p.closed:
                    continue  # replaced by a latched one meanwhile
                try:
                    if topic is not None and encoding == topic.encoding:
                        p.pub.put(payload, timestamp=stamp)
                    else:
                        p.pub.put(payload, encoding=_Z.Encoding(encoding), timestamp=stamp)
                except zenoh.ZError as err:
                    raise TransportError(f"{key}: publish failed: {err}") from err
                return

    def _pass_gate(self) -> None:
        """The first publication waits (bounded) for a recorder; concurrent first
        publications wait with it; afterwards the gate is gone."""
        with self._gate_lock:
            gate = self._gate
            if gate is None:
                return
            matched, waited = gate.wait()
            gate.close()
            self.recorder_wait_s = waited
            self._gate = None
        if matched:
            log.debug("first publication waited %.1f ms for the recorder", waited * 1e3)
        else:
            log.warning(
                "no recorder reached this session within %.1f s of opening (%s unmatched); "
                "publishing anyway: the first messages may be missing from the recording",
                gate.timeout_s, gate.key,
            )

    # --- subscribing ------------------------------------------------------------------------
    def _t_subscribe(self, key: str, inbox: Inbox[Any], history: bool) -> Callable[[], None]:
        declared_ns = self._t_stamp()[0] if history else None

        def on_sample(sample: Any) -> None:
            try:  # the size is checked before the payload is copied out of Zenoh
                if sample.kind == _PUT and inbox.admit(key, len(sample.payload)):
                    inbox.push(_raw_of(sample, declared_ns))
            except Exception:  # never raise into Zenoh
                log.exception("%s: dropping a sample that could not be queued", key)

        def on_miss(miss: Any) -> None:
            try:
                inbox.count_missed(key, int(miss.nb))
            except Exception:
                log.exception("%s: could not count a missed sample", key)

        try:
            sub = _ZX.declare_advanced_subscriber(
                self._session, key, on_sample, history=_history() if history else None
            )
            listener = sub.sample_miss_listener(on_miss)
        except zenoh.ZError as err:
            raise TransportError(f"{key}: subscribe failed: {err}") from err
        return self._undeclarer(listener, sub)

    def _t_subscribe_raw(self, key_expr: str, inbox: Inbox[Any]) -> Callable[[], None]:
        seq = SourceSequencer()

        def on_sample(sample: Any) -> None:
            try:
                if sample.kind != _PUT:
                    return
                raw = _raw_of(sample)
                info = sample.source_info
                if info is not None:  # an advanced publisher's: count the gaps
                    _, missed = seq.observe(str(info.source_id), info.source_sn)
                    if missed:
                        inbox.count_missed(raw.key, missed)
                inbox.push(raw)
            except Exception:  # never raise into Zenoh
                log.exception("%s: dropping a sample that could not be queued", key_expr)

        try:
            sub = self._session.declare_subscriber(key_expr, on_sample)
        except zenoh.ZError as err:
            raise TransportError(f"{key_expr}: subscribe failed: {err}") from err
        return self._undeclarer(sub)

    def _t_latched(self, key: str, timeout: float) -> Generator[RawSample, None, None]:
        """A short-lived AdvancedSubscriber with history: what publisher caches (and, if it
        comes first, a live publication) give within ``timeout``."""
        answers: queue.SimpleQueue[RawSample] = queue.SimpleQueue()

        def on_sample(sample: Any) -> None:
            try:
                if sample.kind == _PUT:
                    answers.put(replace(_raw_of(sample), latched=True))
            except Exception:
                log.exception("%s: dropping a latched answer", key)

        try:
            sub = _ZX.declare_advanced_subscriber(self._session, key, on_sample,
                                                  history=_history())
        except zenoh.ZError as err:
            raise TransportError(f"{key}: latched query failed: {err}") from err
        deadline = time.monotonic() + timeout
        try:
            while (left := deadline - time.monotonic()) > 0:
                try:
                    batch = [answers.get(timeout=left)]
                except queue.Empty:
                    return
                while not answers.empty():
                    batch.append(answers.get_nowait())
                batch.sort(key=lambda r: r.timestamp_ns or 0, reverse=True)
                yield from batch
        finally:
            if not self._session.is_closed():
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()

    # --- liveliness -------------------------------------------------------------------------
    def _t_token(self, key: str) -> Callable[[], None]:
        token = self._session.liveliness().declare_token(key)
        return self._undeclarer(token)

    def _t_watch_tokens(
        self, key_expr: str, on_event: Callable[[str, bool], None]
    ) -> Callable[[], None]:
        def on_sample(sample: Any) -> None:
            try:
                on_event(str(sample.key_expr), sample.kind == _PUT)
            except Exception:
                log.exception("%s: dropping a liveliness event", key_expr)

        sub = self._session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        return self._undeclarer(sub)

    def _t_list_tokens(self, key_expr: str, timeout: float) -> list[str]:
        # A liveliness subscriber with history, held for the whole timeout: a query made
        # the moment the session opened finds nothing while its links are still forming,
        # the subscriber also hears the tokens whose routes form during the window.
        alive: dict[str, bool] = {}
        lock = threading.Lock()

        def on_sample(sample: Any) -> None:
            with lock:
                alive[str(sample.key_expr)] = sample.kind == _PUT

        sub = self._session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        try:
            time.sleep(timeout)
        finally:
            sub.undeclare()
        with lock:
            return [k for k, up in alive.items() if up]

    # --- matching ---------------------------------------------------------------------------
    def _t_wait_matching(self, key: str, topic: Topic[Any], timeout: float) -> bool:
        # AdvancedPublisher has no matching status in zenoh-python 1.10: a plain publisher
        # on the same key (never used to publish) tells the same thing.
        with self._pub_lock:
            probe = self._probes.get(key)
            if probe is None:
                probe = self._probes[key] = self._session.declare_publisher(key)
        matched = threading.Event()

        def on_status(status: Any) -> None:
            if status.matching:
                matched.set()

        listener = probe.declare_matching_listener(on_status)
        try:
            # matching_status is a MatchingStatus object (always truthy), not a bool
            if probe.matching_status.matching:
                return True
            return matched.wait(timeout)
        finally:
            listener.undeclare()

    # --- lifecycle --------------------------------------------------------------------------
    def _t_close(self) -> None:
        gate, self._gate = self._gate, None
        if gate is not None:
            gate.close()
        with self._pub_lock:
            pubs = list(self._publishers.values())
            probes = list(self._probes.values())
            self._publishers.clear()
            self._probes.clear()
        for pub in pubs:
            pub.undeclare()
        for probe in probes:
            with contextlib.suppress(zenoh.ZError):
                probe.undeclare()
        try:
            self._session.close()
        except zenoh.ZError as err:  # pragma: no cover - closing twice or a dead runtime
            log.debug("closing the Zenoh session: %s", err)

    def _undeclarer(self, *entities: Any) -> Callable[[], None]:
        def undeclare() -> None:
            if not self._session.is_closed():
                for entity in entities:
                    entity.undeclare()

        return undeclare
