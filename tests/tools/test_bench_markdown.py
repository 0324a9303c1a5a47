"""``antfield bench SUITE --markdown FILE``: a suite's own section, replaced on a rerun, the
others and the header kept; the stamp (commit, date, machine); a real suite run."""

from __future__ import annotations

import datetime as dt
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import pytest

from stack.errors import ConfigError
from tools.bench import _report as report
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
STAMP = {"commit": "abc1234", "date": "2025-01-02 03:04 UTC", "cores": 2, "cpu": "CPU X",
         "python": "3.11.0"}


def _section(name: str, body: str) -> str:
    return report.render_section(name, f"bench {name}", body, command=f"antfield bench {name}",
                                 seeds="none.", stamp_=STAMP)


def _between(text: str, name: str) -> str:
    m = re.search(rf"<!-- bench:{name} -->\n(.*?)<!-- /bench:{name} -->", text, re.S)
    assert m is not None, f"no section {name}"
    return m.group(1)


def test_a_missing_file_is_created_with_the_header(tmp_path: Path) -> None:
    path = tmp_path / "docs" / "benchmarks.md"
    report.write_section(path, "sim", _section("sim", "| a |\n|---|\n| 1 |"))
    text = path.read_text()
    assert text.startswith(report.HEADER)
    assert "| 1 |" in _between(text, "sim")
    assert text.endswith("<!-- /bench:sim -->\n")


def test_a_rerun_replaces_only_its_own_section(tmp_path: Path) -> None:
    path = tmp_path / "benchmarks.md"
    report.write_section(path, "sim", _section("sim", "sim first"))
    report.write_section(path, "planners", _section("planners", "planners first"))
    report.write_section(path, "mavlink", _section("mavlink", "mavlink first"))
    path.write_text(path.read_text() + "\nA note after the sections.\n")
    before = path.read_text()

    report.write_section(path, "sim", _section("sim", "sim second"))
    after = path.read_text()
    assert "sim second" in _between(after, "sim") and "sim first" not in after
    assert after.startswith(report.HEADER)
    assert "planners first" in _between(after, "planners")
    assert "mavlink first" in _between(after, "mavlink")
    assert after.endswith("A note after the sections.\n")
    # everything outside the sim section is byte for byte what it was
    start, end = "<!-- bench:sim -->", "<!-- /bench:sim -->"

    def outside(t: str) -> str:
        return t[: t.index(start)] + t[t.index(end):]

    assert outside(after) == outside(before)
    assert after.count(start) == 1


def test_new_sections_go_in_suite_order(tmp_path: Path) -> None:
    path = tmp_path / "benchmarks.md"
    for name in ("mavlink", "planners", "sim", "paper-dynamic", "paper-table2", "bus",
                 "paper-table1", "sim-extra", "zzz"):
        report.write_section(path, name, _section(name, name))
    order = re.findall(r"<!-- bench:([\w.-]+) -->", path.read_text())
    assert order == ["planners", "paper-table1", "paper-table2", "paper-dynamic", "sim",
                     "sim-extra", "bus", "mavlink", "zzz"]


def test_broken_markers_are_refused_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "benchmarks.md"
    path.write_text(report.HEADER + "\n<!-- bench:sim -->\nhalf a section\n")
    with pytest.raises(ConfigError, match="section sim"):
        report.write_section(path, "sim", _section("sim", "new"))
    assert path.read_text().endswith("half a section\n")


def test_the_table_prints_and_writes_the_same_cells() -> None:
    table = report.Table(["case", "ms"], [-6, 6])
    line = table.add("a|b", "1.25")
    assert line == "a|b      1.25"
    assert table.text().splitlines() == ["case       ms", "a|b      1.25"]
    assert table.markdown().splitlines() == ["| case | ms |", "|---|---:|", "| a\\|b | 1.25 |"]


def test_the_stamp_names_commit_date_and_machine() -> None:
    st = report.stamp()
    assert set(st) == {"commit", "date", "cores", "cpu", "python"}
    assert re.fullmatch(r"[0-9a-f]{4,40}(-dirty)?|unknown", st["commit"])
    when = dt.datetime.strptime(st["date"], "%Y-%m-%d %H:%M UTC").replace(tzinfo=dt.UTC)
    assert abs((dt.datetime.now(dt.UTC) - when).total_seconds()) < 120
    assert st["cores"] == os.cpu_count()
    assert st["python"] == platform.python_version()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        names = [ln.split(":", 1)[1].strip() for ln in cpuinfo.read_text().splitlines()
                 if ln.split(":", 1)[0].strip() == "model name"]
        if names:
            assert st["cpu"] == " ".join(names[0].split())
    assert st["cpu"]


def test_dirty_means_a_tracked_change_other_than_the_file_written(tmp_path: Path) -> None:
    def git(*argv: str) -> str:
        return subprocess.run(["git", "-C", str(tmp_path), "-c", "user.name=t",
                               "-c", "user.email=t@example.invalid", *argv],
                              check=True, capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "benchmarks.md").write_text("# old\n")
    git("add", "code.py", "benchmarks.md")
    git("commit", "-q", "-m", "first")
    head = git("rev-parse", "--short", "HEAD")
    assert report.git_commit(root=tmp_path) == head
    (tmp_path / "untracked.txt").write_text("new\n")
    assert report.git_commit(root=tmp_path) == head
    (tmp_path / "benchmarks.md").write_text("# new\n")
    assert report.git_commit(tmp_path / "benchmarks.md", root=tmp_path) == head
    assert report.git_commit(root=tmp_path) == head + "-dirty"
    (tmp_path / "code.py").write_text("x = 2\n")
    assert report.git_commit(tmp_path / "benchmarks.md", root=tmp_path) == head + "-dirty"
    assert report.git_commit(root=tmp_path / "nowhere") == "unknown"


def test_bench_planners_writes_its_table_and_stamp(tmp_path: Path) -> None:
    """A real run, as a user types it: the section holds the printed rows, the exact
    command line, the seeds and the stamp."""
    path = tmp_path / "benchmarks.md"
    argv = ["bench", "planners", "--runs", "1", "--only", "iaco map1", "--markdown", str(path)]
    done = subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    printed = [ln for ln in done.stdout.splitlines() if ln.startswith("iaco map1")]
    assert len(printed) == 1
    median_ms = printed[0].split()[4]  # after the four words of the label
    text = path.read_text()
    assert text.startswith(report.HEADER)
    sec = _between(text, "planners")
    assert "| case | median ms | goal ms |" in sec
    row = next(ln for ln in sec.splitlines() if ln.startswith("| iaco map1"))
    assert row.split(" | ")[1] == median_ms
    assert f"Command: `antfield bench planners --runs 1 --only 'iaco map1' --markdown {path}`" \
        in sec
    assert "Seeds: timed run i (1..1) of each case uses plan seed 7 + i" in sec
    m = re.search(r"Measured at commit `([0-9a-f]+(-dirty)?|unknown)` on "
                  r"(\d{4}-\d\d-\d\d \d\d:\d\d UTC): (\d+) cores, (.+), Python (\S+)\.", sec)
    assert m is not None, sec
    assert int(m.group(4)) == os.cpu_count()
    assert m.group(6) == platform.python_version()


def test_an_in_process_run_rebuilds_its_command_and_keeps_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "benchmarks.md"
    scen = ROOT / "scenarios" / "maps" / "movingai" / "arena.map.scen"
    assert main(["bench", "movingai", str(scen), "--planner", "astar,dijkstra", "--limit", "3",
                 "--json", "--markdown", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6 and all(ln.startswith("{") for ln in lines)
    sec = _between(path.read_text(), "movingai")
    assert (f"Command: `antfield bench movingai {scen} --planner astar,dijkstra --limit 3 --json "
            f"--markdown {path}`") in sec
    assert "| astar | 3/3 | 1.000000 | 1.000000 |" in sec
    assert "Seeds: problem i (0..2) uses seed 0 + i" in sec
