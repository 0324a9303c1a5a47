"""The ``antfield`` command: one subcommand per module in ``tools/commands/``.

Each module there defines ``register(subparsers)`` that adds its parser and sets
``func(args) -> int``; ``antfield bench`` takes its suites from ``tools/bench/``
the same way. Typed antfield errors become one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from collections.abc import Sequence
from typing import NoReturn

from stack import __version__
from stack.errors import AntfieldError
from tools.discovery import command_summary, discover

EXIT_USAGE = 2


class CommandParser(argparse.ArgumentParser):
    """argparse, with a usage mistake as one line (what, where, and where to read more)
    and exit code 2; subcommands' parsers are of this class too."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``only`` just that subcommand's (so ``antfield plan``
    does not import the bus, the recorder and the MAVLink stack). Without a known
    subcommand (``antfield --help``) the others are listed from their source, not
    imported."""
    parser = CommandParser(
        prog="antfield",
        description="Plan and drive a ground rover: IACO/IAPF navigation, a Zenoh process "
        "graph, MCAP recording and a MAVLink bridge.",
    )
    parser.add_argument("--version", action="version", version=f"antfield {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    names = discover("tools.commands")
    if only in names:
        importlib.import_module(f"tools.commands.{only}").register(sub)
        return parser
    for name in names:
        text = command_summary(name)
        if text is None:
            importlib.import_module(f"tools.commands.{name}").register(sub)
        else:
            sub.add_parser(name, help=text)
    return parser


def _terminated(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(only=first)
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit as done:  # --help, --version, or a usage mistake already said
        return int(done.code or 0) if not isinstance(done.code, str) else EXIT_USAGE
    # ``name:=value`` overrides may follow options (``launch F --quiet speed:=2``), as
    # ``ros2 launch`` takes them; argparse stops collecting a positional at the first option
    late = [a for a in extra if ":=" in a and not a.startswith("-")]
    if late and isinstance(getattr(args, "overrides", None), list):
        args.overrides += late
        extra = [a for a in extra if a not in late]
    if extra:
        print(f"antfield: error: unrecognized arguments: {' '.join(extra)} (see `antfield "
              f"{args.command} --help`)", file=sys.stderr)
        return EXIT_USAGE
    if threading.current_thread() is threading.main_thread():
        # SIGTERM unwinds like Ctrl-C, so a command's finally blocks stop what it started
        # (a bench's launcher, a replay's session); commands that supervise install their own
        signal.signal(signal.SIGTERM, _terminated)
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
