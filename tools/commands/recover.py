"""``antfield recover FILE [-o OUT]``: rebuild a complete, indexed file from a damaged one."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.recording import recover


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "recover",
        help="repair a truncated or partly corrupt MCAP recording",
        description="Keep every intact chunk and record of FILE and write them, indexed and with "
        "a summary, to OUT (default FILE with .recovered.mcap). Damaged chunks are reported.",
    )
    p.add_argument("file", help="damaged MCAP file")
    p.add_argument("-o", "--output", help="output file (default: NAME.recovered.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    src = Path(args.file)
    dst = Path(args.output) if args.output else src.with_name(f"{src.stem}.recovered.mcap")
    if dst.resolve() == src.resolve():
        raise ConfigError(f"{dst}: output must differ from the input")
    if dst.exists() and not args.force:
        raise ConfigError(f"{dst} exists already, not overwriting (use --force)")
    report = recover(src, dst)
    print(report.summary())
    return 0
