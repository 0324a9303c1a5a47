"""``antfield view``: relay the bus to a Foxglove WebSocket server on 127.0.0.1 until Ctrl-C.

Same flags as ``python -m stack.nodes.foxglove_bridge`` (which the launcher starts for
``foxglove: true``): ``--namespace``, ``--port`` and the transport flags. Prints the
``ws://127.0.0.1:PORT`` URL and how to open it in the Foxglove app with the layout file.
It relays one namespace (``--namespace``, else the running graph's:
:mod:`stack.transport.namespaces`), every one only with ``--all-namespaces``.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

from stack.nodes.base import build_parser
from stack.nodes.foxglove_bridge import DEFAULT_PORT, HOST, FoxgloveBridgeNode
from stack.nodes.foxglove_bridge import run as run_bridge
from stack.transport.namespaces import add_namespace_arguments, resolve_namespace

DESCRIPTION = (
    f"Start a Foxglove WebSocket server on {HOST} (port {DEFAULT_PORT} by default) that relays "
    "every message under antfield/NS/** (or antfield/** with --all-namespaces) with the "
    "recordings' schemas. Open "
    "the printed ws:// URL in the Foxglove app and import the layout "
    "scenarios/foxglove/antfield.json."
)


def register(sub: Any) -> None:
    node = build_parser(FoxgloveBridgeNode, prog="antfield view")
    p: argparse.ArgumentParser = sub.add_parser(
        "view",
        parents=[node],
        add_help=False,
        help="show the bus live in Foxglove (WebSocket server on 127.0.0.1)",
        description=textwrap.fill(DESCRIPTION, 79),
        epilog=node.epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        conflict_handler="resolve",  # --namespace: the command's rule, not the node's default
    )
    add_namespace_arguments(p, spans=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    args.namespace = resolve_namespace(args.namespace, args.all_namespaces)
    return run_bridge(args, guide=True)
