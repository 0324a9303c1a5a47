"""The bus over an Eclipse Zenoh session (``eclipse-zenoh`` 1.x).

Each topic gets one declared publisher with the registry's QoS (congestion control,
priority, express, reliability) and an encoding ``application/json;<schema>``. Every
publication carries a session timestamp (HLC, epoch nanoseconds). Latched topics are
answered by a queryable on their key; late joiners query with target ALL and no
consolidation and keep the newest answer. Node liveliness is a Zenoh liveliness token.

Zenoh callbacks only copy bytes into a subscription's queue (see
:mod:`stack.transport.bus`); nothing here blocks or raises inside a callback.

With ``TransportConfig.wait_for_recorder_s`` the session declares, as it opens, a
publisher on its :func:`~stack.transport.bus.recorder_presence_key` with a matching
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
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from stack.errors import TransportError
from stack.messages.topics import DEFAULT_NAMESPACE, Congestion, Priority, Reliability, Topic
from stack.transport.bus import BaseBus, RawSample, recorder_presence_key
from stack.transport.config import TransportConfig

log = logging.getLogger("stack.transport")

_Z: Any = zenoh  # the stubs leave many calls unannotated; the wrapper below is typed instead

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


def _raw_of(sample: Any, latched: bool = False) -> RawSample:
    ts = sample.timestamp
    return RawSample(
        key=str(sample.key_expr),
        payload=sample.payload.to_bytes(),
        encoding=str(sample.encoding),
        timestamp_ns=ts.get_time_as_ntp64().as_nanos() if ts is not None else None,
        received_ns=time.time_ns(),
        latched=latched,
    )


class _RecorderGate:
    """Tells whether a recorder is known to a session: a publisher on the session's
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


class ZenohBus(BaseBus):
    """A bus on its own Zenoh session. ``config`` is a TransportConfig (default: peer on
    loopback, see :mod:`stack.transport.config`) or a ready ``zenoh.Config``.

    ``open_s`` is how long opening the session took; ``recorder_wait_s`` how long the
    first publication waited for a recorder (None until then, or when not asked to).
    """

    # A session that just opened may query before it has learnt the queryables of its
    # peers (the query then completes with no answer): ask again, for up to ~2 s.
    _latched_retry_s = (0.02, 0.05, 0.1, 0.2, 0.4, 0.8)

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
        self._publishers: dict[str, Any] = {}
        self._pub_lock = threading.Lock()
        self.recorder_wait_s: float | None = None
        self._gate: _RecorderGate | None = None
        self._gate_lock = threading.Lock()
        if tc is not None and tc.wait_for_recorder_s > 0:
            key = recorder_presence_key(self.namespace, self.zid)
            try:
                self._gate = _RecorderGate(self._session, key, tc.wait_for_recorder_s)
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

    def routers(self) -> list[str]:
        return [str(z) for z in self._session.info.routers_zid()]

    # --- transport primitives ---------------------------------------------------------------
    def _t_stamp(self) -> tuple[int, Any]:
        ts = self._session.new_timestamp()
        return int(ts.get_time_as_ntp64().as_nanos()), ts

    def _publisher(self, key: str, topic: Topic[Any] | None) -> Any:
        with self._pub_lock:
            pub = self._publishers.get(key)
            if pub is None:
                kw: dict[str, Any] = {}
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
                pub = self._publishers[key] = self._session.declare_publisher(key, **kw)
            return pub

    def _t_advertise(self, key: str, topic: Topic[Any]) -> None:
        self._publisher(key, topic)

    def _t_put(
        self, key: str, payload: bytes, encoding: str, topic: Topic[Any] | None, stamp: Any
    ) -> None:
        if self._gate is not None:
            self._pass_gate()
        pub = self._publisher(key, topic)
        try:
            if topic is not None and encoding == topic.encoding:
                pub.put(payload, timestamp=stamp)
            else:
                pub.put(payload, encoding=_Z.Encoding(encoding), timestamp=stamp)
        except zenoh.ZError as err:
            raise TransportError(f"{key}: publish failed: {err}") from err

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

    def _t_subscribe(
        self, key_expr: str, on_raw: Callable[[RawSample], None]
    ) -> Callable[[], None]:
        def on_sample(sample: Any) -> None:
            try:
                if sample.kind == _PUT:
                    on_raw(_raw_of(sample))
            except Exception:  # never raise into Zenoh
                log.exception("%s: dropping a sample that could not be queued", key_expr)

        try:
            sub = self._session.declare_subscriber(key_expr, on_sample)
        except zenoh.ZError as err:
            raise TransportError(f"{key_expr}: subscribe failed: {err}") from err
        return self._undeclarer(sub)

    def _t_serve_latched(self, key: str) -> Callable[[], None]:
        def on_query(query: Any) -> None:
            try:
                entry = self._latched.get(key)
                if entry is not None:
                    query.reply(
                        key,
                        entry.raw.payload,
                        encoding=_Z.Encoding(entry.raw.encoding),
                        timestamp=entry.stamp,
                    )
            except Exception:
                log.exception("%s: could not answer a late-joiner query", key)

        q = self._session.declare_queryable(key, on_query, complete=True)
        return self._undeclarer(q)

    def _t_query(
        self,
        key_expr: str,
        timeout: float,
        on_reply: Callable[[RawSample], None],
        on_done: Callable[[], None],
    ) -> None:
        def on_zreply(reply: Any) -> None:
            try:
                sample = reply.ok
                if sample is not None:
                    on_reply(_raw_of(sample, latched=True))
            except Exception:
                log.exception("%s: dropping a query reply", key_expr)

        handler = _Z.handlers.Callback(on_zreply, on_done)
        try:
            self._session.get(
                key_expr,
                handler,
                target=_Z.QueryTarget.ALL,
                consolidation=_Z.ConsolidationMode.NONE,
                timeout=timeout,
            )
        except zenoh.ZError as err:
            raise TransportError(f"{key_expr}: query failed: {err}") from err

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
        keys = []
        for reply in self._session.liveliness().get(key_expr, timeout=timeout):
            if reply.ok is not None:
                keys.append(str(reply.ok.key_expr))
        return keys

    def _t_wait_matching(self, key: str, topic: Topic[Any], timeout: float) -> bool:
        pub = self._publisher(key, topic)
        matched = threading.Event()

        def on_status(status: Any) -> None:
            if status.matching:
                matched.set()

        listener = pub.declare_matching_listener(on_status)
        try:
            # matching_status is a MatchingStatus object (always truthy), not a bool
            if pub.matching_status.matching:
                return True
            return matched.wait(timeout)
        finally:
            listener.undeclare()

    def _t_close(self) -> None:
        gate, self._gate = self._gate, None
        if gate is not None:
            gate.close()
        with self._pub_lock:
            pubs = list(self._publishers.values())
            self._publishers.clear()
        for pub in pubs:
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        try:
            self._session.close()
        except zenoh.ZError as err:  # pragma: no cover - closing twice or a dead runtime
            log.debug("closing the Zenoh session: %s", err)

    def _undeclarer(self, entity: Any) -> Callable[[], None]:
        def undeclare() -> None:
            if not self._session.is_closed():
                entity.undeclare()

        return undeclare
