"""``antfield bench traps``: the trap scenarios load and are traps, IAPF escapes one within
the goal, and the bench prints its table, JSON lines and Markdown section (the full suite
is a benchmark, not a test)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from robot_sim.run import run_scenario
from stack.errors import ConfigError
from tools.bench import traps
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
MIRRORED = ROOT / "scenarios" / "traps" / "u_mirrored.yaml"


def test_every_trap_scenario_loads_and_blocks_the_straight_line() -> None:
    files = traps.trap_files([])
    assert len(files) >= 8 and any(f.name == "u_trap.yaml" for f in files)
    for f in files:
        trap = traps.load_trap(f)
        sc = trap.scenario
        assert sc.spec is not None and sc.spec.planner.name == "none", f
        assert not sc.grid.occupancy[sc.start] and not sc.grid.occupancy[sc.goal]
        (sx, sy), (gx, gy) = sc.grid.centre(sc.start), sc.grid.centre(sc.goal)
        assert trap.shortest.length_m > math.hypot(gx - sx, gy - sy) + 1.0, f  # a detour


def test_iapf_escapes_a_mirrored_u_within_the_goal_without_a_collision() -> None:
    trap = traps.load_trap(MIRRORED)
    run = run_scenario(trap.scenario, local_planner="iapf")
    r = run.result
    assert r.reached and not r.collisions
    assert r.path_length_m <= traps.GOAL_RATIO * trap.shortest.length_m
    assert r.escapes >= 1


def test_the_table_the_json_and_the_section(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    md, png = tmp_path / "benchmarks.md", tmp_path / "traps.png"
    args = ["bench", "traps", str(MIRRORED), "--local", "iapf", "--quiet"]
    code = main([*args, "--markdown", str(md), "--plot", str(png)])
    assert png.read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out.splitlines()
    rows = [ln.split() for ln in out if ln.startswith("u_mirrored")]
    assert [r[1] for r in rows] == ["iapf", traps.BASELINE]
    assert code == (0 if rows[0][-1] == "met" else 1)
    sec = md.read_text()
    assert "<!-- bench:traps -->" in sec and "## bench traps" in sec
    assert "| trap | planner | outcome |" in sec and "| u_mirrored | iapf |" in sec
    assert "Command: `antfield bench traps " in sec
    assert "](traps.png)" in sec

    assert main([*args, "--json"]) in (0, 1)
    lines = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    assert [ln["planner"] for ln in lines] == ["iapf", traps.BASELINE]
    assert all(ln["trap"] == "scenarios/traps/u_mirrored.yaml" for ln in lines)
    base = lines[1]
    assert base["baseline_ratio"] == pytest.approx(1.0)
    assert lines[0]["ratio"] == pytest.approx(lines[0]["length_m"] / lines[0]["shortest_m"])


def test_a_missing_scenario_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such scenario"):
        traps.trap_files([tmp_path / "nope.yaml"])
