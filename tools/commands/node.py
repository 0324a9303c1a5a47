"""``antfield node NAME [node flags ...]``: run one node in this process."""

from __future__ import annotations

import argparse
from typing import Any

from stack.launch.registry import NODE_TYPES, run_node_type


def register(sub: Any) -> None:
    kinds = "\n".join(f"  {t.name:<15} {t.summary}" for t in NODE_TYPES.values())
    p: argparse.ArgumentParser = sub.add_parser(
        "node",
        help="run one node (what the launcher starts as a process)",
        description="Run one node in the foreground. Every flag after the node type goes to "
        "the node: see `antfield node TYPE --help`.",
        epilog=f"node types:\n{kinds}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("type", help="node type")
    p.add_argument("node_args", nargs=argparse.REMAINDER, help="flags for the node")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return int(run_node_type(args.type, args.node_args))
