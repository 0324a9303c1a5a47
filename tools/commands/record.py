"""``antfield record``: record the bus to MCAP until Ctrl-C (the recorder node in the foreground).

Same flags as ``python -m stack.nodes.recorder`` (which the launcher starts for a
``record:`` section): ``-o``, ``--topics``, ``--regex``, ``--exclude``, ``--max-size``,
``--max-duration``, ``--compression``, ``--profile``, ``--for``, ``--json`` and the
transport flags. The profiles are :data:`stack.recording.profiles.PROFILES`
(``docs/recording.md``).
It records one namespace (``--namespace``, else the running graph's:
:mod:`stack.transport.namespaces`), every one only with ``--all-namespaces``.

A full disk stops it at once with one line on stderr (``recorder: error: recording failed:
PATH: cannot write: No space left on device after N bytes; closed it with its summary (M
messages): readable``) and exit 3; the file is cut back to its last whole record and
closed with its summary, so ``antfield info`` reads it.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

from stack.nodes.base import build_parser
from stack.nodes.recorder import RecorderNode
from stack.nodes.recorder import run as run_recorder

DESCRIPTION = (
    "Record every message under antfield/NS/** (one namespace: --namespace, else the "
    "running graph's; antfield/** with --all-namespaces), or the selected topics, to MCAP: "
    "the Foxglove-typed topics as protobuf with foxglove-sdk's schemas, the others as the "
    "JSON that came off the bus (--profile foxglove, the default; --profile json: every "
    "payload as it came; --profile ros2: a file rosbag2 reads, in ROS 2's types). "
    "Prints a ready line once subscribed and the per-topic counts "
    "(written, dropped, invalid) at the end."
)


def register(sub: Any) -> None:
    node = build_parser(RecorderNode, prog="antfield record")
    p: argparse.ArgumentParser = sub.add_parser(
        "record",
        parents=[node],
        add_help=False,
        help="record the bus to an MCAP file until Ctrl-C",
        description=textwrap.fill(DESCRIPTION, 79),
        epilog=node.epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return run_recorder(args)
