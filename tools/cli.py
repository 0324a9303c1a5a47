"""The ``antfield`` command: one subcommand per module in ``tools/commands/``.

Each module there defines ``register(subparsers)`` that adds its parser and sets
``func(args) -> int``; ``antfield bench`` takes its suites from ``tools/bench/``
the same way. Typed antfield errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import time
from collections.abc import Sequence

from stack import __version__
from stack.errors import AntfieldError

EXIT_USAGE = 2
STARTED = time.monotonic()
"""When this process started the command (the launcher's time zero)."""


def _discover(package: str) -> list[str]:
    pkg = importlib.import_module(package)
    return sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``only`` just that subcommand's (so ``antfield plan``
    does not import the bus, the recorder and the MAVLink stack)."""
    parser = argparse.ArgumentParser(
        prog="antfield",
        description="Plan and drive a ground rover: IACO/IAPF navigation, a Zenoh process "
        "graph, MCAP recording and a MAVLink bridge.",
    )
    parser.add_argument("--version", action="version", version=f"antfield {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    names = _discover("tools.commands")
    for name in [only] if only in names else names:
        importlib.import_module(f"tools.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=first)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except AntfieldError as err:
        print(f"antfield {args.command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"antfield {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # `antfield cat FILE | head`: the reader is done; say nothing more to it
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
