"""``--markdown FILE``: every bench suite writes its own section of a Markdown file.

A section holds the suite's result table (the cells it prints), the command line that
produced it, the seeds and a stamp (git commit, UTC date, machine). It lies between
``<!-- bench:NAME -->`` and ``<!-- /bench:NAME -->``: a rerun replaces only its own
section, and a new one goes in suite order among the others. Everything outside the
markers (the header of a new file, text around the sections) is left as it is.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import shlex
import subprocess
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stack.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
ORDER = ("planners", "paper-table1", "paper-table2", "paper-table3", "paper-dynamic",
         "movingai", "sim", "bus", "record", "mavlink")
"""Order of the sections in the file; another ``SUITE-X`` sorts after ``SUITE``'s."""

HEADER = """\
# Benchmarks

Measured figures of `antfield bench`, one section per suite. Each section is written by
`antfield bench SUITE --markdown docs/benchmarks.md` (a rerun replaces only its own
section) and holds the command line, the seeds and the commit, date and machine it was
measured on. Do not edit the sections by hand: rerun the suite.
"""

_NAME = r"[A-Za-z0-9_.-]+"
_OPEN = re.compile(rf"<!-- bench:({_NAME}) -->")


def add_markdown_option(p: argparse.ArgumentParser, suite: str, sections: str = "") -> None:
    """The ``--markdown FILE`` option of suite ``suite`` (``sections``: the help's name
    for them when the suite writes several)."""
    p.add_argument("--markdown", type=Path, metavar="FILE",
                   help=f"write (or replace) this suite's section of FILE, e.g. "
                        f"docs/benchmarks.md (markers <!-- bench:{sections or suite} -->)")
    p.set_defaults(bench_suite=suite, bench_parser=p)


# --- tables ------------------------------------------------------------------------------------


@dataclass
class Table:
    """Rows of formatted cells, printed as fixed-width text and written as Markdown, so
    both show the same numbers. A negative width left-aligns its column."""

    headers: Sequence[str]
    widths: Sequence[int]
    rows: list[list[str]] = field(default_factory=list)

    def add(self, *cells: object) -> str:
        """Append a row; returns its text line (for suites that print as they measure)."""
        if len(cells) != len(self.headers):
            raise ValueError(f"{len(cells)} cells for {len(self.headers)} columns")
        self.rows.append([str(c) for c in cells])
        return self._line(self.rows[-1])

    def _line(self, cells: Sequence[str]) -> str:
        return " ".join(f"{c:<{-w}}" if w < 0 else f"{c:>{w}}"
                        for c, w in zip(cells, self.widths, strict=True)).rstrip()

    def header(self) -> str:
        return self._line(self.headers)

    def text(self) -> str:
        return "\n".join([self.header(), *(self._line(r) for r in self.rows)])

    def markdown(self) -> str:
        def line(cells: Iterable[str]) -> str:
            return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

        rule = "|" + "|".join("---" if w < 0 else "---:" for w in self.widths) + "|"
        return "\n".join([line(self.headers), rule, *(line(r) for r in self.rows)])


# --- the stamp ---------------------------------------------------------------------------------


def _git(root: Path, *argv: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *argv], capture_output=True, text=True,
                              timeout=10, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def git_commit(exclude: Path | None = None, root: Path = ROOT) -> str:
    """Short hash of HEAD, ``-dirty`` when a tracked file differs from it (``exclude``,
    the Markdown file being written, does not count); ``unknown`` outside a checkout."""
    head = _git(root, "rev-parse", "--short", "HEAD")
    if head is None:
        return "unknown"
    spec = ["."]
    if exclude is not None:
        try:
            spec.append(f":(exclude){exclude.resolve().relative_to(root.resolve())}")
        except ValueError:
            pass  # outside the checkout: it cannot make the tree dirty
    changes = _git(root, "status", "--porcelain", "--untracked-files=no", "--", *spec)
    return head + ("-dirty" if changes is None or changes else "")


def cpu_model() -> str:
    """``model name`` of the first CPU in /proc/cpuinfo (Linux), else platform's guess."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            key, sep, value = line.partition(":")
            if sep and key.strip() == "model name":
                return " ".join(value.split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def stamp(exclude: Path | None = None) -> dict[str, Any]:
    """Where and when a figure was measured: commit, UTC date, cores, CPU, Python."""
    return {
        "commit": git_commit(exclude),
        "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cores": os.cpu_count() or 0,
        "cpu": cpu_model(),
        "python": platform.python_version(),
    }


# --- the command line --------------------------------------------------------------------------


def command_line(args: argparse.Namespace) -> str:
    """The command that ran: this process's argv when it is an ``antfield bench SUITE``
    command, else (a call of ``tools.cli.main`` with its own list) one rebuilt from the
    parsed options that differ from their defaults."""
    suite = args.bench_suite
    argv = sys.argv[1:]
    if "bench" in argv and suite in argv[argv.index("bench") + 1:]:
        return shlex.join(["antfield", *argv])
    parser: argparse.ArgumentParser = args.bench_parser
    positional: list[str] = []
    options: list[str] = []
    for action in parser._actions:
        if action.dest in ("help", argparse.SUPPRESS):
            continue
        value = getattr(args, action.dest, None)
        if not action.option_strings:
            positional += [str(v) for v in (value if isinstance(value, list) else [value])]
            continue
        if value == action.default or value is None:
            continue
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            options.append(flag)
        elif isinstance(action, argparse._AppendAction):
            for v in value:
                options += [flag, str(v)]
        else:
            options += [flag, str(value)]
    return shlex.join(["antfield", "bench", suite, *positional, *options])


# --- sections ----------------------------------------------------------------------------------


def _order(name: str) -> tuple[int, int, str]:
    if name in ORDER:
        return (ORDER.index(name), 0, name)
    base = name.split("-", 1)[0]
    known = [i for i, n in enumerate(ORDER) if n.split("-", 1)[0] == base]
    return (max(known), 1, name) if known else (len(ORDER), 0, name)


def render_section(name: str, title: str, body: str, *, command: str, seeds: str,
                   stamp_: dict[str, Any]) -> str:
    """One section, markers included (``body``: Markdown, its headings below ``##``)."""
    return "\n".join([
        f"<!-- bench:{name} -->",
        f"## {title}",
        "",
        f"Command: `{command}`",
        "",
        body.strip("\n"),
        "",
        f"Seeds: {seeds}",
        "",
        f"Measured at commit `{stamp_['commit']}` on {stamp_['date']}: {stamp_['cores']} "
        f"cores, {stamp_['cpu']}, Python {stamp_['python']}.",
        f"<!-- /bench:{name} -->",
    ]) + "\n"


def replace_section(text: str, name: str, section: str) -> str:
    """``text`` with section ``name`` replaced by ``section`` (markers included), or with
    ``section`` inserted before the first section that comes after it in suite order."""
    if not re.fullmatch(_NAME, name):
        raise ValueError(f"bad section name {name!r}")
    start_tag, end_tag = f"<!-- bench:{name} -->", f"<!-- /bench:{name} -->"
    starts, ends = text.count(start_tag), text.count(end_tag)
    if starts != ends or starts > 1:
        raise ConfigError(f"section {name}: {starts} start and {ends} end markers "
                          f"(want one each, or none); fix the file by hand")
    if starts:
        i, j = text.index(start_tag), text.index(end_tag)
        if j < i:
            raise ConfigError(f"section {name}: its end marker comes before its start")
        j += len(end_tag)
        if text[j:j + 1] == "\n":
            j += 1
        return text[:i] + section + text[j:]
    for m in _OPEN.finditer(text):
        if _order(m.group(1)) > _order(name):
            return text[:m.start()] + section + "\n" + text[m.start():]
    return text.rstrip("\n") + "\n\n" + section if text.strip() else section


def write_section(path: Path, name: str, section: str) -> None:
    """Create ``path`` (with :data:`HEADER`) or replace section ``name`` in it, atomically."""
    try:
        old = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        old = ""
    if not old.strip():
        old = HEADER
    new = replace_section(old, name, section)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(new, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write(args: argparse.Namespace, body: str, *, seeds: str, name: str | None = None,
          title: str | None = None, command: str | None = None) -> None:
    """Write this suite's section if ``--markdown FILE`` was given (else nothing); the
    name defaults to the suite's, the title to ``bench SUITE``, the command to
    :func:`command_line` (a suite that rewrites its options takes it before)."""
    path: Path | None = getattr(args, "markdown", None)
    if path is None:
        return
    name = name or args.bench_suite
    section = render_section(name, title or f"bench {args.bench_suite}", body,
                             command=command or command_line(args), seeds=seeds,
                             stamp_=stamp(exclude=path))
    write_section(path, name, section)
    print(f"antfield bench {args.bench_suite}: wrote section {name} of {path}", file=sys.stderr)
