"""A Zenoh router in this process: zenoh-python's own session opened in ``router`` mode.

A router is what links hosts: each host runs one, its nodes join it as clients (they
connect to it and nowhere else), and one router connects to the other's listen
endpoint. A router forwards every declaration and sample between its clients and the
routers it is linked to, so a node on one host hears a topic published on the other
without either knowing where the other is (docs/routers.md).

The configuration is :mod:`stack.transport.config`'s, as for every other session
(``--zenoh-config`` > ``ZENOH_CONFIG`` > defaults, flags on top), with the mode forced
to ``router``; a router listens on the hub endpoint unless told otherwise.
:class:`Router` reports every session that links to it or leaves (a router, peer or
client, by Zenoh id), so a cut link between hosts is one line on each side, and
:func:`serve` runs one until it is told to stop.
"""

from __future__ import annotations

import json
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from stack.errors import ConfigError, TransportError
from stack.transport.config import TransportConfig


@dataclass(frozen=True)
class LinkChange:
    """A remote session that linked to the router (``up``) or whose link closed."""

    zid: str
    whatami: str
    """``router``, ``peer`` or ``client``."""
    up: bool

    def line(self) -> str:
        return f"{'linked' if self.up else 'lost link to'} {self.whatami} {self.zid}"


def router_config(tc: TransportConfig) -> Any:
    """The ``zenoh.Config`` of a router from transport flags: their configuration with
    ``mode`` set to ``router`` whatever a file says."""
    return tc.model_copy(update={"mode": "router"}).to_zenoh()


def endpoints(conf: Any, key: str) -> list[str]:
    """The endpoints a configuration lists under ``listen`` or ``connect``."""
    got = json.loads(conf.get_json(f"{key}/endpoints"))
    if isinstance(got, dict):  # per-mode endpoints ({router: [...], peer: [...]})
        got = got.get("router", [])
    return [str(e) for e in got or []]


class Router:
    """An open router session; link changes go to ``on_change`` from a queue, never
    from inside Zenoh's callback. Context-managed; :meth:`close` is idempotent."""

    def __init__(self, conf: Any) -> None:
        self.listen = endpoints(conf, "listen")
        self.connect = endpoints(conf, "connect")
        self.changes: queue.Queue[LinkChange] = queue.Queue()
        try:
            self.session: Any = zenoh.open(conf)
        except zenoh.ZError as err:
            where = ", ".join(self.listen) or "(no listen endpoint)"
            raise TransportError(f"router: cannot open on {where}: {err}; is the port "
                                 "taken, or a certificate path wrong?") from None
        self.zid = str(self.session.info.zid())
        self._listener: Any = self.session.info.declare_transport_events_listener(
            self._on_event, history=True)

    def _on_event(self, event: Any) -> None:
        t = event.transport
        self.changes.put(LinkChange(str(t.zid), str(t.whatami).split(".")[-1].lower(),
                                    event.kind == zenoh.SampleKind.PUT))

    def linked(self) -> list[tuple[str, str]]:
        """(whatami, zid) of every session linked now."""
        return [(str(t.whatami).split(".")[-1].lower(), str(t.zid))
                for t in self.session.info.transports()]

    def close(self) -> None:
        listener, self._listener = self._listener, None
        if listener is not None:
            listener.undeclare()
            self.session.close()

    def __enter__(self) -> Router:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def serve(tc: TransportConfig, say: Callable[[str], None], stop: threading.Event,
          conf: Any | None = None) -> None:
    """Run a router of ``tc`` (or the ready ``conf``) until ``stop`` is set, saying where it
    listens and every link that comes or goes."""
    conf = router_config(tc) if conf is None else conf
    if not endpoints(conf, "listen") and not endpoints(conf, "connect"):
        raise ConfigError("router: no listen and no connect endpoint: give --listen "
                          "tcp/0.0.0.0:7447 (or --connect another router)")
    with Router(conf) as router:
        say(f"router {router.zid} listening on {', '.join(router.listen) or '(nothing)'}"
            + (f", connecting to {', '.join(router.connect)}" if router.connect else ""))
        while not stop.is_set():
            try:
                change = router.changes.get(timeout=0.2)
            except queue.Empty:
                continue
            say(f"router: {change.line()}")
