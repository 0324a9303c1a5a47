"""Bad command-line input is one clear line and exit 2, before anything starts: no
traceback, no silently accepted value (issue 14's list: negative seeds, timeouts,
durations, counts and frame limits, ports out of range, binary and empty launch files,
a launch file's scenario that does not exist)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
DEMO = str(ROOT / "scenarios/launch/demo.yaml")
MAP1 = str(ROOT / "scenarios/maps/map1.yaml")


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["plan", MAP1, "--seed", "-1"], "argument --seed: must be >= 0, got -1"),
        (["sim", str(ROOT / "scenarios/static_0.yaml"), "--seed", "-3"], "--seed: must be >= 0"),
        (["sim", str(ROOT / "scenarios/static_0.yaml"), "--gif-frames", "-3"],
         "--gif-frames: must be >= 2"),
        (["graph", "--timeout", "-1"], "argument --timeout: must be > 0"),
        (["launch", DEMO, "--timeout", "-5", "--check"], "argument --timeout: must be >= 0"),
        (["launch", DEMO, "--port", "70000"], "must be a port from 0 to 65535, got 70000"),
        (["launch", DEMO, "--speed", "nan", "--check"], "must be finite"),
        (["cat", "--limit", "-1", "x.mcap"], "argument --limit: must be >= 1"),
        (["topic", "hz", "scan", "--duration", "-1"], "argument --duration: must be >= 0"),
        (["topic", "echo", "scan", "--count", "-5"], "argument --count: must be >= 0"),
        (["record", "--for", "-1", "-o", "x.mcap"], "argument --for: must be > 0 s"),
        (["replay", "x.mcap", "--rate", "-2"], "argument --rate: must be >= 0"),
        (["clock", "speed", "0"], "must be > 0"),
        (["plan", MAP1, "--planner", "iaco", "--set", "ants=1000000000"], "ants"),
        # the planner's own error on the user's map, not the warm-up's on its 3x3 one
        (["plan", MAP1, "--set", "max_ant_steps=1"], "goal 19,0 (COL,ROW) from start 0,19"),
        (["bench", "graph", "--zenoh-config", "/nonexistent.json5"],
         "--zenoh-config /nonexistent.json5: no such file"),
    ],
)
def test_a_bad_number_is_one_line_and_exit_2(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1 and "Traceback" not in err


def _launch_check(path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", "launch", str(path), *extra, "--check"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )


def test_a_binary_launch_file_is_refused_in_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(b"\x00\x01\xff\xfe")
    out = _launch_check(bad)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "not a launch file" in out.stderr and "UTF-8" in out.stderr


def test_an_empty_launch_file_has_no_nodes(tmp_path: Path) -> None:
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    out = _launch_check(empty)
    assert out.returncode == 2 and "no nodes" in out.stderr


def test_a_missing_scenario_fails_the_check_naming_the_node_and_field(tmp_path: Path) -> None:
    out = _launch_check(Path(DEMO), f"scenario:={tmp_path / 'nonexistent.yaml'}")
    assert out.returncode == 2, out.stdout
    assert "params.scenario" in out.stderr and "no such file" in out.stderr
