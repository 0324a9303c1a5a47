"""``antfield bench graph``: the verdict's arithmetic, and one seed through the process
graph beside the one-process run (the graph is launched and stopped by the bench)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tools.bench.graph import verdict

ROOT = Path(__file__).resolve().parents[2]


def _row(seed: int, base: tuple[str, float, float], g: tuple[str, float, float]) -> dict:
    def run(o: str, m: float, s: float) -> dict:
        return {"outcome": o, "length_m": m, "time_s": s, "collisions": 0}
    return {"seed": seed, "one_process": run(*base), "graph": run(*g)}


def test_the_verdict_wants_every_outcome_and_five_percent() -> None:
    good = [_row(0, ("reached", 30.0, 80.0), ("reached", 31.0, 82.0)),
            _row(1, ("LocalMinimum", 5.0, 10.0), ("LocalMinimum", 9.0, 30.0))]
    assert verdict("graph", good).endswith("meets the goal")
    assert "same outcome on 2/2" in verdict("graph", good)
    long = [*good, _row(2, ("reached", 30.0, 80.0), ("reached", 32.0, 80.0))]  # +6.7 %
    assert verdict("graph", long).endswith("misses the goal")
    other = [*good, _row(3, ("reached", 30.0, 80.0), ("NoProgress", 12.0, 40.0))]
    v = verdict("graph", other)
    assert "same outcome on 2/3" in v and v.endswith("misses the goal")


@pytest.mark.timeout(300)
def test_one_seed_through_the_process_graph(tmp_path: Path) -> None:
    """... with a --zenoh-config the bench hands to the launch it starts."""
    out_json = tmp_path / "graph.json"
    conf = tmp_path / "zenoh.json5"
    conf.write_text("{scouting: {multicast: {enabled: false}}}\n")
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "bench", "graph", "--scenario",
         "scenarios/u_trap.yaml", "--seeds", "1", "--only", "graph", "--speed", "8",
         "--json", str(out_json), "--quiet", "--zenoh-config", str(conf)],
        cwd=ROOT, capture_output=True, text=True, timeout=280)
    assert out.returncode == 0, out.stderr[-1500:]
    (row,) = json.loads(out_json.read_text())["runs"]
    assert row["one_process"]["outcome"] == "reached"
    assert row["graph"]["outcome"] == "reached", row["graph"]
    assert row["graph"]["length_m"] == pytest.approx(row["one_process"]["length_m"], rel=0.15)
    assert "graph: same outcome on 1/1 seeds" in out.stdout
