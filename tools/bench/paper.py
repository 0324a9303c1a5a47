"""``antfield bench paper``: the paper's tables, re-measured, written as Markdown, JSON and PNG."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from tools.bench import _report as report


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "paper",
        help="reproduce the paper's tables (1 global planners, 2 U trap, 3 fusion, dynamic)",
        description="Reproduce the paper's experiments on this project's seeded maps. Writes "
        "tableN.md, tableN.json (with every seed) and PNGs into --out.",
    )
    p.add_argument("--table", type=int, choices=[1, 2, 3], action="append", help="table number")
    p.add_argument("--dynamic", action="store_true", help="the moving-obstacle experiment")
    p.add_argument("--all", action="store_true", help="every table and experiment")
    p.add_argument("--runs", type=int, default=30,
                   help="runs per stochastic planner, Table 1 and --dynamic (default 30)")
    p.add_argument("--table3-runs", type=int, default=5,
                   help="seeded runs per stochastic method in Table 3 (default 5)")
    p.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    p.add_argument("--out", type=Path, default=Path("out/paper"), help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    report.add_markdown_option(p, "paper", "paper-table1 ... paper-dynamic")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from tools.experiments import table1

    tables = set(args.table or [])
    dynamic = args.dynamic or args.all
    if args.all:
        tables |= {1, 2, 3}
    if not tables and not dynamic:
        print("antfield bench paper: say --table N, --dynamic or --all", file=sys.stderr)
        return 2
    if args.runs < 1 or args.table3_runs < 1:
        print("antfield bench paper: --runs and --table3-runs must be at least 1", file=sys.stderr)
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
        md1 = table1.to_markdown(results)
        _report(md1, table1.write_outputs(results, args.out))
        _section(args, "table1", md1, f"{args.seed}..{args.seed + args.runs - 1} for the "
                 "stochastic planners, one per run; the exact planners take none.")
    if 2 in tables:
        from tools.experiments import table2

        with tqdm(total=len(table2.CONTROLLERS), desc="table 2", disable=args.quiet,
                  file=sys.stderr) as bar:
            results2 = table2.run_table2(seed=args.seed, progress=_ticker(bar))
        md2 = table2.to_markdown(results2)
        _report(md2, table2.write_outputs(results2, args.out))
        _section(args, "table2", md2, f"{args.seed} for every controller (the run is "
                 "deterministic).")
    if 3 in tables:
        from tools.experiments import table3

        total = table3.planned_runs(args.table3_runs)
        with tqdm(total=total, desc="table 3", disable=args.quiet, file=sys.stderr) as bar:
            results3 = table3.run_table3(
                runs=args.table3_runs, base_seed=args.seed, progress=_ticker(bar)
            )
        md3 = table3.to_markdown(results3)
        _report(md3, table3.write_outputs(results3, args.out))
        _section(args, "table3", md3, f"{args.seed}..{args.seed + args.table3_runs - 1}, one "
                 "per run of each stochastic method; the exact ones run once.")
    if dynamic:
        from tools.experiments import dynamic as dyn

        with tqdm(total=len(dyn.METHODS) * args.runs, desc="dynamic", disable=args.quiet,
                  file=sys.stderr) as bar:
            results_d = dyn.run_dynamic(runs=args.runs, base_seed=args.seed,
                                        progress=_ticker(bar))
        mdd = dyn.to_markdown(results_d)
        _report(mdd, dyn.write_outputs(results_d, args.out))
        _section(args, "dynamic", mdd, f"{args.seed}..{args.seed + args.runs - 1}, one per "
                 "run of each method (the obstacle phases, the LiDAR noise and the ant "
                 "planners).")
    return 0


def _ticker(bar: Any) -> Any:
    """A progress callback that advances the bar by one simulated run."""

    def tick(label: str) -> None:
        bar.set_postfix_str(label, refresh=False)
        bar.update()

    return tick


def _section(args: argparse.Namespace, table: str, markdown: str, seeds: str) -> None:
    """Section ``paper-TABLE`` of ``--markdown FILE``: the table's Markdown, its first
    heading as the section's title and the others one level down."""
    lines = markdown.strip("\n").split("\n")
    title = lines[0].lstrip("#").strip() if lines and lines[0].startswith("#") else table
    body = [("#" + ln if ln.startswith("#") else ln) for ln in lines[1:]]
    report.write(args, "\n".join(body), seeds=seeds, name=f"paper-{table}",
                 title=f"bench paper: {title}")


def _report(markdown: str, files: list[Path]) -> None:
    print(markdown)
    print("wrote " + ", ".join(str(f) for f in files))
