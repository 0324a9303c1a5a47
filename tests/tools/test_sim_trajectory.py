"""``antfield sim --trajectory FILE``: a CSV with the header t,x,y,yaw,v,w, one row per
step, consistent with the JSON summary; ``--json`` reports loops and min_clearance_m."""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

import pytest

from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_sim_writes_the_trajectory_csv_and_reports_loops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run" / "traj.csv"
    assert main(["sim", str(ROOT / "scenarios/static_0.yaml"), "--seed", "1", "--json",
                 "--trajectory", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert isinstance(summary["loops"], int) and summary["loops"] >= 0
    assert math.isfinite(summary["min_clearance_m"])
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "x", "y", "yaw", "v", "w"]
    data = [[float(v) for v in r] for r in rows[1:]]
    assert len(data) == summary["steps"] + 1
    assert data[0][0] == 0.0 and data[-1][0] == pytest.approx(summary["travel_time_s"])
    length = sum(math.hypot(b[1] - a[1], b[2] - a[2]) for a, b in itertools.pairwise(data))
    assert length == pytest.approx(summary["path_length_m"], rel=1e-4)
    # v is the forward speed the rover had: the distance of each step at most v_max dt
    assert max(abs(r[4]) for r in data) <= 0.5 + 1e-9
