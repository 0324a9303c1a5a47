"""The launcher end to end: a graph that reaches its goal, recorded to MCAP.

``antfield launch`` runs as a subprocess on a free loopback port; the recording must
open with the mcap reader, hold every topic the launcher counted with the registry's
schema, the node logs as foxglove.Log, and afterwards no node process may be left.
"""

from __future__ import annotations

import contextlib
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from stack.messages.topics import TOPICS
from stack.recording.reader import iter_messages
from tests.helpers.procs import alive, free_port, run_launch

ROOT = Path(__file__).resolve().parents[2]
DEMO = ["scenarios/launch/demo.yaml", "scenario:=scenarios/u_trap.yaml", "controller:=dwa",
        "speed:=8"]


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
        mcap_summary = reader.get_summary()
        assert mcap_summary is not None
        channels = {c.topic: c for c in mcap_summary.channels.values()}
        schemas = mcap_summary.schemas
        counts: dict[str, int] = {}
        pids: set[int] = set()
        logs = 0
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    for message in iter_messages(mcap_path):  # the bus's JSON (the log is protobuf in the file)
        if message.topic.endswith("/launch/event"):
            ev = json.loads(message.data)
            if ev.get("pid"):
                pids.add(int(ev["pid"]))
        if message.topic.endswith("/log"):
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


# --- the recording never stops silently (issue 14 §2) ---------------------------------------


class Launcher:
    """``antfield launch ... --json --quiet`` in its own process group, output to files; the
    recorder found among its children; every process it started is stopped by PID."""

    def __init__(self, tmp_path: Path, *argv: str, timeout_s: float = 100.0) -> None:
        import subprocess

        self.out, self.err = tmp_path / "stdout", tmp_path / "stderr"
        with self.out.open("w") as out, self.err.open("w") as err:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "tools.cli", "launch", *argv, "--port", str(free_port()),
                 "--out", str(tmp_path / "out"), "--timeout", f"{timeout_s:g}", "--json",
                 "--quiet"], cwd=ROOT, stdout=out, stderr=err, process_group=0)
        self.seen: dict[int, int | None] = {}

    def children(self) -> list[int]:
        from tests.helpers.procs import started
        from tools.bench.bus import _children

        pids = _children(self.proc.pid)
        for pid in pids:
            self.seen.setdefault(pid, started(pid))
        return pids

    def recorder_pid(self) -> int | None:
        for pid in self.children():
            with contextlib.suppress(OSError):
                if b"stack.nodes.recorder" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return pid
        return None

    def finish(self, timeout_s: float = 150.0) -> tuple[int, dict[str, Any], str]:
        """Exit code, the JSON summary (last stdout line) and stderr."""
        import subprocess

        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the launcher ran past {timeout_s:g} s") from None
        lines = [ln for ln in self.out.read_text().splitlines() if ln.startswith("{")]
        return code, (json.loads(lines[-1]) if lines else {}), self.err.read_text()

    def close(self) -> None:
        import os
        import signal

        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(5)
        for pid, t in self.seen.items():
            if alive(pid, t):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        assert not [pid for pid, t in self.seen.items() if alive(pid, t)], "processes left"


def _kill_recorder_once_recording(run: Launcher, mcap: Path) -> int:
    import os
    import signal

    from tests.helpers.procs import wait_until

    wait_until(lambda: mcap.exists() and mcap.stat().st_size > 100_000, 60.0, step_s=0.05)
    pid = run.recorder_pid()
    assert pid is not None, "no recorder among the launcher's children"
    os.kill(pid, signal.SIGKILL)
    return pid


def _counts(*paths: Path) -> dict[str, int]:
    out: dict[str, int] = {}
    for path in paths:
        for m in iter_messages(path):
            name = m.topic.split("/", 2)[2]
            out[name] = out.get(name, 0) + 1
    return out


def test_a_recorder_killed_mid_mission_is_restarted_into_the_next_file_and_said(
    tmp_path: Path,
) -> None:
    import signal

    from stack.recording import inspect, recover

    mcap = tmp_path / "run.mcap"
    run = Launcher(tmp_path, *DEMO, "--record", str(mcap))
    try:
        _kill_recorder_once_recording(run, mcap)
        code, summary, stderr = run.finish()
    finally:
        run.close()
    assert code == 0, stderr[-2000:]
    assert summary["outcome"] == "reached"
    rec = summary["recording"]
    nxt = tmp_path / "run_001.mcap"
    assert rec["files"] == [str(mcap), str(nxt)] and rec["restarts"] == 1, rec
    assert rec["failed"] is None and rec["exit"] == 0
    assert rec["needs_recovery"] == [str(mcap)]
    gap = rec["gaps"][0]
    assert gap["recorder_exit"] == -signal.SIGKILL and gap["file"] == str(nxt)
    assert 0 < gap["gap_s"] < 10 and gap["missed_total"] == sum(gap["missed"].values())
    assert "[launch] recorder: exited killed by SIGKILL" in stderr
    assert f"recording into {nxt} after a gap of" in stderr
    assert "Traceback" not in stderr
    assert inspect(nxt).complete
    with nxt.open("rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["antfield.gap.1"]["missed_total"] == str(gap["missed_total"])
    recover(mcap, tmp_path / "run.recovered.mcap")
    got = _counts(tmp_path / "run.recovered.mcap", nxt)
    published = {k: n for k, n in summary["messages"].items()
                 if not k.startswith("_recorder_probe")}
    total = sum(published.values())
    kept = sum(min(got.get(k, 0), n) for k, n in published.items())
    print(f"published {total}, recorded {kept}, lost {total - kept}, "
          f"counted in the gap {gap['missed_total']} over {gap['gap_s']} s")
    # what is lost is the gap the launcher counted, plus what the dead recorder had not
    # flushed yet (at most its 0.5 s flush interval): under a second more at the gap's rate
    per_s = gap["missed_total"] / gap["gap_s"]
    assert total - kept <= gap["missed_total"] + per_s * 1.0, (total, kept, gap)


def test_a_required_recording_stops_the_graph_when_the_recorder_dies(tmp_path: Path) -> None:
    launch_file = tmp_path / "required.yaml"
    mcap = tmp_path / "run.mcap"
    launch_file.write_text(json.dumps({
        "name": "demo_required", "namespace": "demo", "use_sim_time": True, "speed": 8,
        "include": [{"file": str(ROOT / "scenarios/launch/demo.yaml"),
                     "args": {"scenario": "scenarios/u_trap.yaml", "controller": "dwa"}}],
        "record": {"path": str(mcap), "required": True},
    }))
    run = Launcher(tmp_path, str(launch_file))
    try:
        _kill_recorder_once_recording(run, mcap)
        code, summary, stderr = run.finish(60.0)
    finally:
        run.close()
    assert code == 1, stderr[-2000:]
    why = "recording failed: the recorder died (killed by SIGKILL; record.required)"
    assert summary["reason"] == why, summary["reason"]
    assert summary["outcome"] is None
    assert summary["recording"]["restarts"] == 0
    assert f"\n{why}\n" in f"\n{stderr}", stderr[-2000:]


@pytest.fixture
def tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 1 MB tmpfs (root; skipped where it cannot be mounted)."""
    import subprocess

    where = tmp_path / "tmpfs"
    where.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(where)],
                              capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as err:
        pytest.skip(f"cannot mount a tmpfs: {err}")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=10)


def test_a_full_disk_is_a_clear_failure_a_readable_file_and_a_non_zero_exit(
    tmp_path: Path, tmpfs: Path,
) -> None:
    import re
    import subprocess

    mcap = tmpfs / "run.mcap"
    run = Launcher(tmp_path, *DEMO, "--record", str(mcap))
    try:
        code, summary, stderr = run.finish()
    finally:
        run.close()
    assert code == 1, stderr[-2000:]
    assert summary["outcome"] == "reached"  # the mission went on
    assert "Traceback" not in stderr
    assert "[launch] recorder: exited exit code 3" in stderr
    failed = summary["recording"]["failed"]
    m = re.fullmatch(rf"{re.escape(str(mcap))}: cannot write: No space left on device after "
                     r"([\d,]+) bytes; closed it with its summary \(([\d,]+) messages\): "
                     "readable", failed or "")
    assert m is not None, failed
    assert f"\nrecording failed: {failed}\n" in f"\n{stderr}"
    assert int(m.group(1).replace(",", "")) == mcap.stat().st_size
    info = subprocess.run([sys.executable, "-m", "tools.cli", "info", str(mcap)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert info.returncode == 0, info.stdout + info.stderr
    kept = int(m.group(2).replace(",", ""))
    assert sum(_counts(mcap).values()) == kept > 1000
    print(f"kept {kept} of {sum(summary['messages'].values())} messages in "
          f"{mcap.stat().st_size} bytes")
