"""``antfield bench ros2`` measures both paths with nothing lost and every outbound topic
reaching the ROS 2 side (the full run is the one docs/benchmarks.md holds)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]


def test_bench_ros2_measures_scan_and_cmd_vel_through_the_bridge_process() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "bench", "ros2", "--duration", "2", "-n", "20",
         "--json"], cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert out.returncode == 0, out.stderr[-1500:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    scan, cmd = result["scan"], result["cmd_vel"]
    assert scan["bridge"]["n"] == scan["scans"] > 0 and scan["bridge"]["lost"] == 0
    assert cmd["bridge"]["n"] == 20 and cmd["bridge"]["lost"] == 0
    assert all(n > 0 for n in scan["received"].values()), scan["received"]
    assert 0.0 < scan["cpu_percent"] < 100.0
