"""``antfield topic list|echo|hz``: look at a running graph's topics.

In one namespace (``--namespace``, else the running graph's: :mod:`stack.transport.namespaces`);
``topic list --all-namespaces`` lists every namespace's topics as ``NS/TOPIC``."""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import time
from collections import Counter
from typing import Any

from stack.errors import TransportError
from stack.messages.topics import DEFAULT_NAMESPACE, KEY_ROOT, TOPICS, get_topic, split_key
from stack.transport.config import add_transport_arguments, transport_config_from_args
from stack.transport.namespaces import add_namespace_arguments, resolve_namespace
from stack.transport.zenoh_bus import ZenohBus
from tools.argtypes import non_negative_float, non_negative_int


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "topic",
        help="list, echo or measure the rate of topics on a running graph",
        description="Connect to a running graph (by default the launcher's hub on "
        "tcp/127.0.0.1:7447) and look at its topics.",
    )
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    for name, helptext in (("list", "topics seen on the bus, with counts and schema"),
                           ("echo", "print a topic's messages as JSON lines"),
                           ("hz", "measure a topic's publication rate")):
        v = verbs.add_parser(name, help=helptext, description=helptext)
        add_namespace_arguments(v, spans=name == "list")
        if name != "list":
            v.add_argument("topic", help=f"topic name, one of: {', '.join(sorted(TOPICS))}")
        if name == "echo":
            v.add_argument("--once", action="store_true", help="print one message and exit")
            v.add_argument("--count", type=non_negative_int, default=0,
                           help="stop after N messages")
        v.add_argument("--duration", type=non_negative_float,
                       default=2.0 if name != "echo" else 0.0,
                       help="seconds to listen (list/hz default 2; echo default: until Ctrl-C)")
        add_transport_arguments(v)
        v.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    namespace = resolve_namespace(args.namespace, getattr(args, "all_namespaces", False))
    with ZenohBus(transport_config_from_args(args),
                  namespace=namespace or DEFAULT_NAMESPACE) as bus:
        if args.verb == "list":
            return _list(bus, args, namespace)
        topic = get_topic(args.topic)
        if args.verb == "echo":
            return _echo(bus, args, topic.name)
        return _hz(bus, args, topic.name)


def _list(bus: ZenohBus, args: argparse.Namespace, namespace: str | None) -> int:
    """Topics seen, by name (``NS/name`` when listing every namespace)."""
    counts: Counter[tuple[str, str]] = Counter()
    expr = f"{KEY_ROOT}/{namespace or '*'}/**"
    sub = bus.subscribe_raw(expr)
    end = time.monotonic() + args.duration
    while (left := end - time.monotonic()) > 0:
        raw = sub.get(timeout=left)
        if raw is None:
            continue
        try:
            counts[split_key(raw.key)] += 1
        except TransportError:
            counts[("", raw.key)] += 1
    for ns, name in sorted(counts):
        t = TOPICS.get(name)
        schema = t.schema_name if t else "?"
        shown = name if namespace is not None else f"{ns}/{name}"
        print(f"{shown:<18} {counts[(ns, name)] / args.duration:8.1f} Hz  {schema}")
    if not counts:
        print(f"no messages in {args.duration:g} s on {expr} "
              "(is a graph running? check --namespace and --connect)")
        return 1
    return 0


def _echo(bus: ZenohBus, args: argparse.Namespace, name: str) -> int:
    sub = bus.subscribe(name)
    n = 0
    end = time.monotonic() + args.duration if args.duration else None
    while end is None or time.monotonic() < end:
        sample = sub.get(timeout=0.5 if end is None else max(0.0, end - time.monotonic()))
        if sample is None:
            continue
        print(json.dumps(sample.msg.model_dump(mode="json"), separators=(",", ":")), flush=True)
        n += 1
        if args.once or (args.count and n >= args.count):
            break
    return 0 if n else 1


def _hz(bus: ZenohBus, args: argparse.Namespace, name: str) -> int:
    sub = bus.subscribe_raw(bus.key(name))
    times: list[int] = []
    end = time.monotonic() + args.duration
    while (left := end - time.monotonic()) > 0:
        raw = sub.get(timeout=left)
        if raw is not None:
            times.append(raw.received_ns)
    if len(times) < 2:
        print(f"{name}: {len(times)} message(s) in {args.duration:g} s; no rate")
        return 1
    gaps = [(b - a) / 1e9 for a, b in itertools.pairwise(times)]
    mean = statistics.fmean(gaps)
    missed = bus.missed().get(bus.key(name), 0)
    print(f"{name}: {1 / mean:.2f} Hz over {len(times)} messages; period min "
          f"{min(gaps) * 1e3:.1f} ms max {max(gaps) * 1e3:.1f} ms std "
          f"{statistics.pstdev(gaps) * 1e3:.2f} ms; missed {missed}")
    return 0
