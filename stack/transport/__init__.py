"""The bus every node talks through: :class:`~stack.transport.zenoh_bus.ZenohBus` (Eclipse
Zenoh sessions) and :class:`~stack.transport.memory.InMemoryBus` (in-process, for node
unit tests), configured by :mod:`stack.transport.config`. Import each name from the
module that defines it (listed at the end); this package re-exports nothing.

Threading rule (zenoh-python's advice): a transport callback never runs user code and
never decodes. It copies the payload into the subscription's bounded queue (the oldest
sample is dropped and counted when full) and returns. Decoding happens on the thread
that reads the subscription:

- queue mode, ``sub = bus.subscribe("scan")``: the node thread calls
  ``sub.get(timeout)``, ``sub.latest()``, ``sub.drain()``, or ``bus.wait(timeout)``
  to sleep until any of its subscriptions has data;
- callback mode, ``bus.subscribe("scan", on_scan)``: the bus's dispatcher thread (one
  per bus) decodes and calls ``on_scan(sample)``; a ``queue.Queue`` works as callback
  too (``put_nowait``, counted as dropped when full);
- direct mode, ``bus.subscribe("scan", on_scan, wake=event)``: the transport callback
  only queues and sets ``event``; the thread that waits on it (a node's loop) calls
  ``bus.run_pending()``, which decodes and calls the handlers there. One thread
  hand-off fewer than callback mode (the scan -> command path), for cheap handlers on
  a thread that is never busy for long.

A payload that fails validation is counted in ``bus.stats[topic].decode_errors``, one
over its topic's ``max_payload_bytes`` in ``too_large`` before any parsing (a typed
Zenoh subscription checks before it copies the payload), and either is dropped with a
rate-limited warning on the ``stack.transport`` logger; it never raises into the node.
A bad payload costs time bounded by its topic's limit on whichever thread decodes it, its
error text is bounded, and a warning due on a real-time thread is written by a
background thread at normal scheduling (:mod:`stack.transport.ratelimit`).

A latched topic's publisher keeps its newest sample (``Topic.latched``,
or ``bus.declare_latched``) and a subscription to a latched topic gets it first,
so a late joiner has the current map or path without waiting for the next one; samples
lost on the way are counted per key (``bus.missed()``, and ``missed`` in ``bus.stats``):
see :mod:`stack.transport.latching`. Nodes announce themselves with a liveliness token
(``antfield/<ns>/@node/<name>``) that vanishes when the process dies; a recorder makes
itself known to its namespace's publishers by its presence subscription (``presence``).

The modules, one job each:

- ``protocol``: the ``Bus`` protocol a node is written against, ``Handle``, ``NodeToken``;
- ``bus``: ``BaseBus``, the behaviour both buses share over their transport primitives;
- ``samples``: ``RawSample``, ``Sample``, the decoding step;
- ``stats``: ``TopicStats``, ``BusStats`` (per-topic counters, missed samples per key);
- ``ratelimit``: ``RateLimiter``, rate-limited warnings, never written on a real-time thread;
- ``dispatch``: the dispatcher (where callbacks run) and the one delivery path;
- ``inbox``: the bounded queue behind every subscription;
- ``subscriptions``: ``Subscription``, ``RawSubscription`` and their handler types;
- ``latching``: latched topics, late joiners, missed samples (and the in-memory pieces);
- ``liveliness``: ``NodeEvent``, node token keys;
- ``presence``: the recorder's presence key (per namespace) and the gate that waits for it;
- ``namespaces``: which namespace a command works in, the one rule, and its flags;
- ``zenoh_bus``, ``memory``: the two buses; ``config``: ``TransportConfig`` and the flags.
- ``router``: a Zenoh router session (``antfield router``) and the links it reports.
"""
