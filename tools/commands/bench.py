"""``antfield bench SUITE``: benchmarks that print ratios against a baseline run alongside."""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from tools.discovery import discover


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench",
        help="run a benchmark suite (planners, paper tables, movingai, sim, bus, record, mavlink)",
        description="Benchmarks. Every suite seeds its runs, prints medians and ratios against a "
        "baseline measured in the same run, and can write JSON (--json) and its own section of "
        "a Markdown file with the command, seeds, commit, date and machine (--markdown "
        "docs/benchmarks.md).",
    )
    suites = p.add_subparsers(dest="suite", metavar="SUITE", required=True)
    for name in discover("tools.bench"):
        importlib.import_module(f"tools.bench.{name}").register(suites)
