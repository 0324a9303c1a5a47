"""``antfield view``: relay the bus to a Foxglove WebSocket server on 127.0.0.1 until Ctrl-C.

Same flags as ``python -m stack.nodes.foxglove_bridge`` (which the launcher starts for
``foxglove: true``): ``--namespace``, ``--port`` and the transport flags. Prints the
``ws://127.0.0.1:PORT`` URL and how to open it in the Foxglove app with the layout file.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

from stack.nodes.base import build_parser
from stack.nodes.foxglove_bridge import DEFAULT_PORT, HOST, FoxgloveBridgeNode
from stack.nodes.foxglove_bridge import run as run_bridge

DESCRIPTION = (
    f"Start a Foxglove WebSocket server on {HOST} (port {DEFAULT_PORT} by default) that relays "
    "every message under antfield/** (or antfield/NS/**) with the recordings' schemas. Open "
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
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return run_bridge(args, guide=True)
