"""The bus over an Eclipse Zenoh session (``eclipse-zenoh`` 1.x).

Each topic gets one declared publisher with the registry's QoS (congestion control,
priority, express, reliability) and an encoding ``application/json;<schema>``. Every
publication carries a session timestamp (HLC, epoch nanoseconds). Latched topics are
answered by a queryable on their key; late joiners query with target ALL and no
consolidation and keep the newest answer. Node liveliness is a Zenoh liveliness token.

Zenoh callbacks only copy bytes into a subscription's queue (see
:mod:`stack.transport.bus`); nothing here blocks or raises inside a callback.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from stack.errors import TransportError
from stack.messages.topics import DEFAULT_NAMESPACE, Congestion, Priority, Reliability, Topic
from stack.transport.bus import BaseBus, RawSample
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


class ZenohBus(BaseBus):
    """A bus on its own Zenoh session. ``config`` is a TransportConfig (default: peer on
    loopback, see :mod:`stack.transport.config`) or a ready ``zenoh.Config``.

    ``open_s`` is how long opening the session took.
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
        pub = self._publisher(key, topic)
        try:
            if topic is not None and encoding == topic.encoding:
                pub.put(payload, timestamp=stamp)
            else:
                pub.put(payload, encoding=_Z.Encoding(encoding), timestamp=stamp)
        except zenoh.ZError as err:
            raise TransportError(f"{key}: publish failed: {err}") from err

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
