"""``antfield clock`` against a real sensor simulator process over Zenoh on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers.procs import free_port

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable


def _clock(hub: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [PY, "-m", "tools.cli", "clock", *argv, "-n", "ctest", "--connect", hub,
         "--timeout", "15"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )


def test_pause_speed_and_resume_reach_the_clock_master() -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    params = {"scenario": "scenarios/u_trap.yaml", "speed": 2.0}
    sim = subprocess.Popen(
        [PY, "-m", "robot_sim.nodes.sensor_sim", "--name", "sensor_sim", "--namespace", "ctest",
         "--params-json", json.dumps(params), "--listen", hub, "--connect", hub],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, process_group=0,
    )
    try:
        status = _clock(hub, "status")
        assert status.returncode == 0, status.stdout + status.stderr
        assert "running at 2x" in status.stdout
        paused = _clock(hub, "pause")
        assert paused.returncode == 0, paused.stdout + paused.stderr
        assert "clock paused" in paused.stdout
        assert "clock paused" in _clock(hub, "status").stdout
        resumed = _clock(hub, "resume")
        assert "running at 2x" in resumed.stdout, resumed.stdout + resumed.stderr
        faster = _clock(hub, "speed", "5")
        assert faster.returncode == 0 and "running at 5x" in faster.stdout, faster.stdout
        bad = _clock(hub, "speed", "0")
        assert bad.returncode == 2 and "factor: must be > 0, got 0" in bad.stderr
    finally:
        os.killpg(sim.pid, signal.SIGINT)
        try:
            sim.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(sim.pid, signal.SIGKILL)
            sim.wait()


def test_no_master_is_a_clear_error() -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    out = subprocess.run(
        [PY, "-m", "tools.cli", "clock", "pause", "-n", "nobody", "--listen", hub,
         "--connect", hub, "--timeout", "0.5"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )
    assert out.returncode == 1
    assert "no clock on antfield/nobody/clock within 0.5 s" in out.stdout
