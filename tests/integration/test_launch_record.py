"""The launcher end to end: a graph that reaches its goal, recorded to MCAP.

``antfield launch`` runs as a subprocess on a free loopback port; the recording must
open with the mcap reader, hold every topic the launcher counted with the registry's
schema, the node logs as foxglove.Log, and afterwards no node process may be left.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path

from mcap.reader import make_reader

from stack.messages.topics import TOPICS
from tests.helpers.procs import alive, free_port, run_launch

ROOT = Path(__file__).resolve().parents[2]






def test_launch_reaches_goal_and_records_every_topic(tmp_path: Path) -> None:
    mcap_path = tmp_path / "run.mcap"
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml",
            "scenario:=scenarios/u_trap.yaml", "controller:=dwa", "speed:=8",
            "--port", str(free_port()), "--record", str(mcap_path), "--out", str(out),
            "--timeout", "100", "--json", "--quiet"]
    returncode, stdout, stderr = run_launch(argv, 150, ROOT)
    assert returncode == 0, stderr[-2000:]
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "reached"
    assert summary["collisions"] == 0
    assert summary["first_cmd_vel_s"] is not None

    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        schemas = reader.get_summary().schemas
        counts: dict[str, int] = {}
        pids: set[int] = set()
        logs = 0
        for _schema, channel, message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic.endswith("/launch/event"):
                ev = json.loads(message.data)
                if ev.get("pid"):
                    pids.add(int(ev["pid"]))
            if channel.topic.endswith("/log"):
                log = json.loads(message.data)
                logs += log["name"] == "launch" and "started" in log["message"]
    for name, n in summary["messages"].items():
        if name in ("launch/event", "log"):
            continue  # published by the launcher itself around start and stop
        key = f"antfield/demo/{name}"
        assert key in channels, f"{key} missing from the recording"
        assert schemas[channels[key].schema_id].name == TOPICS[name].schema_name
        assert counts[key] >= 0.95 * n, (key, counts[key], n)
    assert logs >= 4  # the launcher's own start events, as foxglove.Log
    assert len(pids) >= 4
    assert not [p for p in pids if alive(p)]


def test_a_killed_launcher_leaves_no_recorder_and_a_closed_file(tmp_path: Path) -> None:
    """SIGKILL the launcher mid-run: the nodes die with it, and the recorder, told by
    SIGTERM, closes its file with a summary (before, it kept running alone)."""
    import os
    import signal
    import subprocess

    from tests.helpers.procs import describe, started, wait_until
    from tools.bench.bus import _children

    mcap_path = tmp_path / "run.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml", "speed:=1",
         "--port", str(free_port()), "--record", str(mcap_path), "--out", str(tmp_path / "out"),
         "--timeout", "120", "--quiet"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, process_group=0,
    )
    seen: dict[int, int | None] = {}  # PID -> start time: a reused PID is not ours

    def look() -> None:
        for pid in _children(proc.pid):
            seen.setdefault(pid, started(pid))

    def nodes_up() -> bool:
        look()
        return len(seen) >= 6 and mcap_path.exists()  # recorder, template, four nodes

    def survivors() -> list[int]:
        return [pid for pid, t in seen.items() if alive(pid, t)]

    try:
        wait_until(nodes_up, 60.0, step_s=0.1)
        wait_until(lambda: mcap_path.stat().st_size > 100_000, 60.0, step_s=0.1)
        look()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(5)
        with contextlib.suppress(AssertionError):
            wait_until(lambda: not survivors(), 15.0)
        assert not survivors(), "alive 15 s after the launcher's SIGKILL: " + "; ".join(
            describe(pid) for pid in survivors())
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        for pid in survivors():
            os.kill(pid, signal.SIGKILL)
        proc.wait(5)
    with mcap_path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count > 50
