"""``antfield info FILE``: what a recording holds and whether it is whole (like ``mcap info``)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

from stack.recording import format_info, inspect


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "info",
        help="summarise an MCAP recording; exit 2 if it needs recovery",
        description="Duration, start, end, per-topic count, frequency and schema, compression, "
        "metadata and attachments. A file cut short or with a damaged chunk is reported with "
        "the reason and exits 2: repair it with `antfield recover`.",
    )
    p.add_argument("file", help="MCAP file")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    info = inspect(args.file)
    if args.json:
        data = asdict(info)
        data["path"] = str(info.path)
        data["status"] = info.status
        data["duration_ns"] = info.duration_ns
        print(json.dumps(data, default=str, separators=(",", ":")))
    else:
        print(format_info(info))
    info.require_complete()
    return 0
