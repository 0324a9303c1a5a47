"""``antfield bench paper``: the paper's tables, re-measured, written as Markdown, JSON and PNG."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "paper",
        help="reproduce the paper's tables (Table 1 global planners, ...)",
        description="Reproduce the paper's experiments on this project's seeded maps. Writes "
        "tableN.md, tableN.json (with every seed) and PNGs into --out.",
    )
    p.add_argument("--table", type=int, choices=[1], action="append", help="table number")
    p.add_argument("--all", action="store_true", help="every table and experiment")
    p.add_argument("--runs", type=int, default=30, help="runs per stochastic planner (default 30)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.experiments import table1

    tables = set(args.table or [])
    if args.all:
        tables |= {1}
    if not tables:
        print("antfield bench paper: say --table N or --all", file=sys.stderr)
        return 2
    if args.runs < 1:
        print("antfield bench paper: --runs must be at least 1", file=sys.stderr)
        return 2
    if 1 in tables:
        total = len(table1.MAPS) * (
            len(table1.STOCHASTIC) * args.runs + len(table1.EXACT) * 5
        )
        with tqdm(total=total, desc="table 1", disable=args.quiet, file=sys.stderr) as bar:

            def tick(label: str) -> None:
                bar.set_postfix_str(label, refresh=False)
                bar.update()

            results = table1.run_table1(runs=args.runs, base_seed=args.seed, progress=tick)
        files = table1.write_outputs(results, args.out)
        print(table1.to_markdown(results))
        print("wrote " + ", ".join(str(f) for f in files))
    return 0
