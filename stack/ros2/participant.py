"""One ROS 2 participant on rmw_zenoh: a Zenoh session, a node, its publishers and
subscriptions, as ``rmw_zenoh_cpp`` declares them.

ros2/rmw_zenoh ``docs/design.md``: a context is one Zenoh session; a node is a liveliness
token of kind ``NN`` and nothing else; a publisher is a ``zenoh.ext`` advanced publisher
on the topic's data key expression plus an ``MP`` token, and a subscription a subscriber
plus an ``MS`` token (see :mod:`stack.ros2.names`). As ``rmw_publisher_data.cpp`` does:

- congestion control DROP (BLOCK only for reliable keep-all), reliability from the QoS;
- a transient-local publisher has a cache of ``depth`` samples and publisher detection,
  so a late-joining transient-local subscription (an advanced subscriber with history)
  gets the last samples when it appears; reliable + transient local adds sample-miss
  detection with a sporadic heartbeat of 0.5 s;
- every put carries the attachment of :mod:`stack.ros2.attachment` (sequence number from
  1, the wall-clock source timestamp, the publisher's GID).

Zenoh callbacks only hand bytes on (to the ``on_sample`` the caller gives, which must not
block); nothing here raises into Zenoh.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh
import zenoh.ext

from stack.errors import TransportError
from stack.ros2.attachment import Attachment
from stack.ros2.convert import RosTopic
from stack.ros2.names import (
    Durability,
    EntityKind,
    History,
    NodeInfo,
    Reliability,
    entity_gid,
    entity_token,
    fully_qualified,
    node_token,
    topic_keyexpr,
)

log = logging.getLogger("stack.ros2")

_Z: Any = zenoh
_ZX: Any = zenoh.ext

HEARTBEAT_S = 0.5
"""rmw_zenoh's ``SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD`` (500 ms), sporadic."""

OnSample = Callable[[bytes, bytes | None], None]
"""What a subscription hands on: the CDR payload and the attachment's bytes (or None)."""


class RosPublisher:
    """One ROS 2 publisher: :meth:`put` sends CDR bytes with rmw_zenoh's attachment."""

    def __init__(self, session: Any, node: NodeInfo, entity_id: int, topic: RosTopic) -> None:
        self.topic = topic
        self.keyexpr = topic_keyexpr(node.domain_id, topic.name, topic.msgtype, topic.type_hash)
        self.token_key = entity_token(node, entity_id, EntityKind.PUBLISHER, topic.name,
                                      topic.msgtype, topic.type_hash, topic.qos)
        self.gid = entity_gid(self.token_key)
        self.published = 0
        self._seq = 0
        self._lock = threading.Lock()
        qos = topic.qos
        reliable = qos.reliability != Reliability.BEST_EFFORT
        block = reliable and qos.history == History.KEEP_ALL
        kw: dict[str, Any] = {
            "congestion_control": _Z.CongestionControl.BLOCK if block
            else _Z.CongestionControl.DROP,
            "reliability": _Z.Reliability.RELIABLE if reliable else _Z.Reliability.BEST_EFFORT,
        }
        if qos.durability == Durability.TRANSIENT_LOCAL:
            kw["publisher_detection"] = True
            kw["cache"] = _ZX.CacheConfig(max(qos.depth, 1))
            if reliable:
                kw["sample_miss_detection"] = _ZX.MissDetectionConfig(
                    heartbeat=None, sporadic_heartbeat=HEARTBEAT_S
                )
        try:
            self._pub = _ZX.declare_advanced_publisher(session, self.keyexpr, **kw)
            self._token = session.liveliness().declare_token(self.token_key)
        except zenoh.ZError as err:
            raise TransportError(f"ROS 2 publisher {topic.name}: {err}") from err

    def put(self, cdr: bytes) -> None:
        """Publish one CDR message (thread-safe: sequence numbers leave in order)."""
        with self._lock:
            self._seq += 1
            att = Attachment(self._seq, time.time_ns(), self.gid).encode()
            try:
                self._pub.put(cdr, attachment=att)
            except zenoh.ZError as err:
                raise TransportError(f"ROS 2 publisher {self.topic.name}: {err}") from err
            self.published += 1

    def close(self) -> None:
        for entity in (self._token, self._pub):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()


class RosSubscription:
    """One ROS 2 subscription: a subscriber on the data key expression and its ``MS`` token."""

    def __init__(
        self, session: Any, node: NodeInfo, entity_id: int, topic: RosTopic, on_sample: OnSample
    ) -> None:
        self.topic = topic
        self.keyexpr = topic_keyexpr(node.domain_id, topic.name, topic.msgtype, topic.type_hash)
        self.token_key = entity_token(node, entity_id, EntityKind.SUBSCRIPTION, topic.name,
                                      topic.msgtype, topic.type_hash, topic.qos)
        self.gid = entity_gid(self.token_key)

        def callback(sample: Any) -> None:
            try:
                if sample.kind != _Z.SampleKind.PUT:
                    return
                att = sample.attachment
                on_sample(sample.payload.to_bytes(), None if att is None else att.to_bytes())
            except Exception:  # never raise into Zenoh
                log.exception("%s: dropping a sample that could not be handed on", topic.name)

        try:
            self._sub = session.declare_subscriber(self.keyexpr, callback)
            self._token = session.liveliness().declare_token(self.token_key)
        except zenoh.ZError as err:
            raise TransportError(f"ROS 2 subscription {topic.name}: {err}") from err

    def close(self) -> None:
        for entity in (self._token, self._sub):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()


class Participant:
    """A ROS 2 context with one node, on its own Zenoh session (``config``: a
    ``zenoh.Config``). ``name`` and ``namespace`` are the node's (``ros2 node list``
    shows ``<namespace>/<name>``). Context-managed; :meth:`close` is idempotent."""

    def __init__(
        self, config: Any, *, domain_id: int = 0, name: str, namespace: str = "/",
        enclave: str = "/",
    ) -> None:
        fully_qualified(name, namespace)  # validates both
        try:
            self._session: Any = _Z.open(config)
        except zenoh.ZError as err:
            raise TransportError(f"ROS 2 participant: cannot open a Zenoh session: {err}") from err
        self.node = NodeInfo(domain_id, str(self._session.zid()), 0, name, namespace, enclave)
        self._ids = itertools.count(1)
        self._entities: list[RosPublisher | RosSubscription] = []
        self._closed = False
        try:
            self._node_token = self._session.liveliness().declare_token(node_token(self.node))
        except zenoh.ZError as err:
            self._session.close()
            raise TransportError(f"ROS 2 node {name}: could not declare its token: {err}") from err

    @property
    def zid(self) -> str:
        return self.node.zid

    @property
    def node_token(self) -> str:
        return node_token(self.node)

    def publisher(self, topic: RosTopic) -> RosPublisher:
        pub = RosPublisher(self._session, self.node, next(self._ids), topic)
        self._entities.append(pub)
        return pub

    def subscribe(self, topic: RosTopic, on_sample: OnSample) -> RosSubscription:
        sub = RosSubscription(self._session, self.node, next(self._ids), topic, on_sample)
        self._entities.append(sub)
        return sub

    @property
    def own_gids(self) -> frozenset[bytes]:
        """The GIDs of this participant's publishers (to ignore its own samples)."""
        return frozenset(e.gid for e in self._entities if isinstance(e, RosPublisher))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for e in reversed(self._entities):
            e.close()
        with contextlib.suppress(zenoh.ZError):
            self._node_token.undeclare()
        with contextlib.suppress(zenoh.ZError):
            self._session.close()

    def __enter__(self) -> Participant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
