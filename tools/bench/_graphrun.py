"""One run of a scenario, in one process or through a launched process graph, as the
graph benches compare them (``bench ardupilot``, ``bench graph``).

:func:`one_process` runs :func:`robot_sim.run.run_scenario` on a vehicle model
(:mod:`tools.vehicles`); :func:`launched` runs ``antfield launch FILE name:=value ...
--json`` in its own process group on a free hub port, bounded in wall time, kills the
group by PID if it outlives the bound, and reads the launcher's summary line. Both give
a :class:`Run`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from robot_sim.run import run_scenario
from stack.maps.scenario import load_scenario
from stack.transport.config import config_file, load_config_file
from tools.vehicles import vehicle_model

ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Run:
    """One run's figures: how it ended, what it drove, in what mission time, what it hit."""

    outcome: str
    length_m: float
    time_s: float
    collisions: int
    min_clearance_m: float
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.outcome == "reached" and self.collisions == 0

    def cells(self) -> list[str]:
        return [self.outcome, f"{self.length_m:.2f}", f"{self.time_s:.1f}", str(self.collisions)]


def one_process(scenario: Path, seed: int, vehicle: str = "unicycle") -> Run:
    """The run of ``seed`` in one process on ``vehicle`` (tools.vehicles)."""
    model, limits = vehicle_model(vehicle, "iapf")
    run = run_scenario(load_scenario(scenario), seed=seed, controller_params=limits,
                       vehicle=model)
    r = run.result
    return Run(r.outcome, r.path_length_m, r.travel_time_s, len(r.collisions),
               r.min_clearance_m, r.message)


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def add_zenoh_config_argument(p: argparse.ArgumentParser) -> None:
    """``--zenoh-config FILE`` for a bench that launches graphs: passed to each launch."""
    p.add_argument("--zenoh-config", type=Path, metavar="FILE",
                   help="Zenoh JSON5 configuration for every graph the bench launches "
                        "(default: $ZENOH_CONFIG, else the built-in loopback one; "
                        "stack/transport/config.py has the rule)")


def zenoh_config_of(args: argparse.Namespace) -> Path | None:
    """The bench's ``--zenoh-config``, checked before anything starts (ConfigError: one
    line, exit 2); ``ZENOH_CONFIG`` is checked too and reaches the launches itself."""
    flag: Path | None = args.zenoh_config
    found = config_file(flag)
    if found is not None:
        load_config_file(*found)
    return flag


def launched(launch: str, args: Mapping[str, object], *, timeout_s: float,
             keep: Path | None = None, zenoh_config: Path | None = None) -> Run:
    """The run of launch file ``launch`` with ``args`` (``name:=value``), stopped by its
    own ``--timeout`` or killed ``timeout_s + 30`` s later; with ``keep`` its recording,
    summary and picture go there; ``zenoh_config`` is the launch's ``--zenoh-config``."""
    argv = [sys.executable, "-m", "tools.cli", "launch", launch,
            *(f"{k}:={v}" for k, v in args.items()),
            "--port", str(free_tcp_port()), "--json", "--quiet", "--timeout", f"{timeout_s:.0f}"]
    if zenoh_config is not None:
        argv += ["--zenoh-config", str(zenoh_config)]
    with tempfile.TemporaryDirectory(prefix="antfield-bench-") as tmp:
        if keep is not None:
            keep.mkdir(parents=True, exist_ok=True)
            argv += ["--out", str(keep), "--record", str(keep / "run.mcap")]
        else:
            argv += ["--out", tmp, "--no-record"]
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, process_group=0)
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s + 30.0)
        except subprocess.TimeoutExpired:
            stdout, stderr = "", "the launcher did not stop by itself"
        finally:
            if proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return summary_run(stdout, stderr)


def summary_run(stdout: str, stderr: str) -> Run:
    """The :class:`Run` of a launcher's ``--json`` summary (its last stdout line)."""
    lines = stdout.strip().splitlines()
    try:
        s = json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        s = None
    if not isinstance(s, dict):
        tail = stderr.strip().splitlines()[-1:] or ["no output"]
        return Run("LaunchFailed", math.nan, math.nan, 0, math.nan, tail[0])
    status = str(s.get("reason") or "")
    outcome = s.get("outcome") or status.split(":", 1)[0] or "unknown"
    if outcome == "failed" and status.count(": ") >= 1:
        outcome = status.split(": ", 2)[1]
    clearance = s.get("min_clearance_m")
    return Run(str(outcome), float(s.get("path_length_m") or 0.0),
               float(s.get("travel_time_s") or math.nan), int(s.get("collisions") or 0),
               math.nan if clearance is None else float(clearance), status)


def ratio(a: Run, b: Run, what: str = "length_m") -> str:
    """``a``'s figure over ``b``'s, or a dash when either is missing."""
    x, y = getattr(a, what), getattr(b, what)
    if not (y > 0 and math.isfinite(x) and math.isfinite(y)):
        return "—"
    return f"{x / y:.3f}"
