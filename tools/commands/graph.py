"""``antfield graph``: the running nodes (from liveliness) and the topics each uses.

The nodes of one namespace (``--namespace``, else the running graph's:
:mod:`stack.transport.namespaces`), or of every one with ``--all-namespaces``."""

from __future__ import annotations

import argparse
from typing import Any

from stack.launch.registry import NODE_TYPES
from stack.transport.config import add_transport_arguments, transport_config_from_args
from stack.transport.namespaces import add_namespace_arguments, resolve_namespace
from stack.transport.zenoh_bus import ZenohBus
from tools.argtypes import positive_float


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "graph",
        help="list the live nodes of a running graph and their topics",
        description="Ask the bus which nodes hold a liveliness token (every node declares one) "
        "and print each with the topics its node type publishes and subscribes to.",
    )
    add_namespace_arguments(p, spans=True)
    p.add_argument("--timeout", type=positive_float, default=1.0,
                   help="seconds to wait for answers")
    add_transport_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    namespace = resolve_namespace(args.namespace, args.all_namespaces)
    with ZenohBus(transport_config_from_args(args)) as bus:
        nodes = bus.list_nodes(timeout=args.timeout, namespace=namespace)
    if not nodes:
        where = f"namespace {namespace}" if namespace else "any namespace"
        print(f"no live nodes in {where} (is a graph running? check --namespace and --connect)")
        return 1
    for ev in sorted(nodes, key=lambda e: (e.namespace, e.name)):
        kind = next((t for t in NODE_TYPES.values() if t.name == ev.name), None)
        print(f"{ev.namespace}/{ev.name}")
        if kind is not None:
            print(f"    publishes:  {', '.join(kind.publishes)}")
            print(f"    subscribes: {', '.join(kind.subscribes)}")
    return 0
