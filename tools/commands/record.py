"""``antfield record``: record the bus to MCAP until Ctrl-C (the recorder node in the foreground).

Same flags as ``python -m stack.nodes.recorder`` (which the launcher starts for a
``record:`` section): ``-o``, ``--topics``, ``--regex``, ``--exclude``, ``--max-size``,
``--max-duration``, ``--compression`` and the transport flags.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from stack.nodes.recorder import add_recorder_arguments, record_main
from stack.transport.config import add_transport_arguments


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "record",
        help="record the bus to an MCAP file until Ctrl-C",
        description="Record every message under antfield/** (or the selected topics) to MCAP, "
        "payloads as they came off the bus. Prints a ready line once subscribed and the "
        "per-topic counts (written, dropped, invalid) at the end.",
    )
    p.add_argument("--name", default="recorder", help="node name for liveliness and status")
    p.add_argument("--namespace", default=None,
                   help="namespace of relative --topics names (default: every namespace)")
    p.add_argument("--params-json", default="{}", help="recorder parameters as JSON")
    p.add_argument("--for", dest="for_s", type=float, metavar="S",
                   help="stop after this many seconds")
    p.add_argument("--json", action="store_true", help="final report as one JSON line")
    add_recorder_arguments(p)
    add_transport_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return record_main(args, sys.argv[1:])
