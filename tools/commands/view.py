"""``antfield view``: relay the bus to a Foxglove WebSocket server on 127.0.0.1 until Ctrl-C.

Same flags as ``python -m stack.nodes.foxglove_bridge`` (which the launcher starts for
``foxglove: true``): ``--namespace``, ``--port`` and the transport flags. Prints the
``ws://127.0.0.1:PORT`` URL and how to open it in the Foxglove app with the layout file.
"""

from __future__ import annotations

import argparse
from typing import Any

from stack.nodes.foxglove_bridge import DEFAULT_PORT, HOST, add_bridge_arguments, view_main
from stack.transport.config import add_transport_arguments


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "view",
        help="show the bus live in Foxglove (WebSocket server on 127.0.0.1)",
        description=f"Start a Foxglove WebSocket server on {HOST} (port {DEFAULT_PORT} by "
        "default) that relays every message under antfield/** (or antfield/NS/**) with the "
        "recordings' schemas. Open the printed ws:// URL in the Foxglove app and import the "
        "layout scenarios/foxglove/antfield.json.",
    )
    p.add_argument("--name", default="foxglove_bridge", help="node name for liveliness")
    p.add_argument("--namespace", default=None,
                   help="relay only this namespace (default: every namespace)")
    p.add_argument("--params-json", default="{}", help="bridge parameters as JSON")
    add_bridge_arguments(p)
    add_transport_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return view_main(args, guide=True)
