"""``antfield bench families`` on tiny settings: the problems and their seeds, the printed
table, the JSON lines and the Markdown section (the full suite is a benchmark, not a test)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.nav.mapgen import connected
from tools.bench import families
from tools.cli import main

ARGS = ["bench", "families", "--sizes", "16", "--pairs", "3", "--maps", "2",
        "--families", "random20,maze", "--planners", "astar,theta_star,iaco", "--quiet"]


def test_problems_spread_over_the_maps_with_their_seeds() -> None:
    probs = families.problems("rooms", 24, pairs=5, maps=2, base_seed=10)
    assert [(p.index, p.map_seed, p.pair) for p in probs] == [
        (0, 10, 0), (1, 10, 1), (2, 10, 2), (3, 11, 0), (4, 11, 1)]
    again = families.problems("rooms", 24, pairs=5, maps=2, base_seed=10)
    assert [(p.start, p.goal) for p in probs] == [(p.start, p.goal) for p in again]
    assert all(connected(p.grid, p.start, p.goal) for p in probs)
    assert len(families.problems("maze", 24, pairs=2, maps=9, base_seed=0)) == 2


def test_the_table_the_json_and_the_section(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    md, png = tmp_path / "benchmarks.md", tmp_path / "families.png"
    code = main([*ARGS, "--markdown", str(md), "--plot", str(png)])
    assert png.read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out.splitlines()
    rows = [ln.split() for ln in out if ln.startswith(("random20", "maze"))]
    assert [r[:3] for r in rows] == [["random20", "16", "3"], ["maze", "16", "3"]]
    assert code == (0 if all(r[-1] == "met" for r in rows) else 1)
    sec = md.read_text()
    assert "<!-- bench:families -->" in sec and "## bench families" in sec
    assert "| family | size | pairs | astar mean / worst |" in sec
    assert "| iaco from ants | goal |" in sec
    assert re.search(r"\| maze \| 16 \| 3 \| \d\.\d{4} / \d\.\d{4} \|", sec)
    assert "Seeds: map j (0..1) of every family and size is generated with seed 0 + j" in sec
    assert "Command: `antfield bench families " in sec and "--sizes 16" in sec

    assert main([*ARGS, "--json", "--seed", "4"]) in (0, 1)
    lines = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    assert len(lines) == 2 * 3 * 3  # families x pairs x planners
    first = lines[0]
    assert first["map_seed"] == 4 and first["pair_seed"] == [4, 0]
    assert first["corner_rule"] == "strict" and first["reference_m"] > 0
    by = {(ln["index"], ln["planner"]): ln for ln in lines if ln["family"] == "maze"}
    assert by[(2, "iaco")]["plan_seed"] == 6 and by[(2, "astar")]["plan_seed"] is None
    for ln in lines:
        assert ln["ratio"] is None or ln["ratio"] >= 1.0 - 1e-9


def test_bad_options_are_reported(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "families", "--families", "caves"]) != 0
    assert "unknown family 'caves'" in capsys.readouterr().err
    assert main(["bench", "families", "--sizes", "big"]) != 0
    assert "--sizes" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="unknown map family"):
        families.problems("caves", 16, 1, 1, 0)
