"""``antfield bench mavlink`` names the vehicle it measured: the simulated rover in its own
process by default (the real-vehicle path, ``--url``, runs against SITL in
tests/integration/test_sitl.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_mavlink_measures_and_names_the_simulated_rover() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "bench", "mavlink", "-n", "30", "--bus", "memory",
         "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-1500:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["vehicle"].startswith("simulated rover")
    assert result["bridge"]["n"] == 30 and result["bridge"]["lost"] == 0
    assert result["bridge"]["odom_rate_hz"] > 10.0
