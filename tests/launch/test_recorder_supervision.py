"""The graph's recorder is supervised like a node: killed, it is restarted into the next
split file of the same recording with the gap in that file's metadata; with
``required`` the graph is stopped instead; restarts are bounded. Real recorder processes
on their own loopback port, no graph: the launcher's message counts are a stand-in."""

from __future__ import annotations

import json
import os
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from stack.launch.recorder_process import GraphRecorder
from stack.launch.spec import load_launch
from stack.launch.supervisor import Event
from stack.recording import inspect
from stack.recording.reader import iter_messages
from stack.transport.config import TransportConfig
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import alive, free_port, wait_until
from tests.helpers.recorder import laser_scan


class Watch:
    """What the launcher would get: events, a stop request, its message counts."""

    def __init__(self) -> None:
        self.events: list[Event] = []
        self.stopped: list[str] = []
        self.changed = threading.Condition()
        self.calls = 0

    def on_event(self, ev: Event) -> None:
        with self.changed:
            self.events.append(ev)
            self.changed.notify_all()

    def stop_graph(self, why: str) -> None:
        with self.changed:
            self.stopped.append(why)
            self.changed.notify_all()

    def counts(self) -> dict[str, int]:
        """10 scans at the death, 25 (and a probe) at the new recorder's ready."""
        self.calls += 1
        return {"scan": 10 + 15 * (self.calls > 1), "_recorder_probe/recorder": self.calls}

    def kinds(self) -> list[str]:
        return [e.kind for e in self.events]

    def wait_for(self, kind: str, n: int = 1, timeout: float = 40.0) -> None:
        with self.changed:
            ok = self.changed.wait_for(lambda: self.kinds().count(kind) >= n, timeout)
        assert ok, f"no {n} {kind!r} events in {timeout} s: {self.events}"


def _recorder(tmp_path: Path, record: dict[str, Any]) -> tuple[GraphRecorder, str]:
    launch_file = tmp_path / "graph.yaml"
    launch_file.write_text(json.dumps({
        "name": "rec", "namespace": "rt", "nodes": [{"name": "planner", "type": "planner"}],
        "record": {"path": str(tmp_path / "run.mcap"), **record},
    }))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    transport = ["--listen", endpoint, "--cfg", "connect/endpoints:[]"]
    rec = GraphRecorder(load_launch(launch_file), load_launch(launch_file).spec.record
                        or pytest.fail("no record section"), transport, None)
    return rec, endpoint


@pytest.fixture
def cleanup() -> Iterator[list[GraphRecorder]]:
    made: list[GraphRecorder] = []
    yield made
    for rec in made:
        rec.stop(2.0)
        for p in rec.processes:
            if p.proc.poll() is None:
                p.proc.kill()
                p.proc.wait(5)


def _kill(rec: GraphRecorder) -> int:
    pid = rec.current.proc.pid
    os.kill(pid, signal.SIGKILL)
    return pid


def test_a_killed_recorder_continues_the_split_series_with_the_gap_in_metadata(
    tmp_path: Path, cleanup: list[GraphRecorder]
) -> None:
    rec, endpoint = _recorder(tmp_path, {"max_size_mb": 0.02})
    cleanup.append(rec)
    rec.wait_ready(30.0)
    watch = Watch()
    rec.watch(watch.counts, watch.on_event, watch.stop_graph)
    bus = ZenohBus(TransportConfig(connect=(endpoint,), listen=()), "rt")
    try:
        i = 0

        def rolled() -> bool:
            nonlocal i
            for _ in range(50):
                bus.publish("scan", laser_scan(i))
                i += 1
            return len(rec.current.files) >= 2

        wait_until(rolled, 30.0, step_s=0.02)  # run_000.mcap, run_001.mcap (announced)
        first = rec.current
        killed = _kill(rec)
        watch.wait_for("started")
    finally:
        bus.close()
    assert watch.kinds() == ["exited", "restarting", "started"]
    assert watch.events[0].pid == killed and watch.events[0].returncode == -signal.SIGKILL
    assert not watch.stopped
    n = len(first.files)
    new = rec.current
    assert new.path == str(tmp_path / f"run_{n:03d}.mcap"), (first.files, new.path)
    assert rec.stop() == 0
    summary = rec.summary()
    assert summary.failed is None and summary.restarts == 1 and summary.exit == 0
    assert summary.files == [*first.files, new.path]
    assert summary.needs_recovery == [first.files[-1]]  # the one it was writing when killed
    gap = summary.gaps[0]
    assert gap.restart == 1 and gap.recorder_exit == -signal.SIGKILL
    assert gap.previous_file == first.files[-1] and gap.file == new.path
    assert gap.missed == {"scan": 15}  # probes are not messages
    assert gap.died_ns < gap.restarted_ns < gap.ready_ns
    info = inspect(new.path)
    assert info.complete
    meta = {m.name: m.metadata for m in _metadata(Path(new.path))}
    assert meta["antfield.gap.1"]["recorder_exit"] == str(-signal.SIGKILL)
    assert json.loads(meta["antfield.gap.1"]["missed"]) == {"scan": 15}
    assert meta["antfield.gap.1"]["previous_file"] == first.files[-1]
    first_id = {m.name: m.metadata for m in _metadata(Path(first.files[0]))}
    assert meta["antfield.recording"]["recording_id"] == (
        first_id["antfield.recording"]["recording_id"])
    assert meta["antfield.recording"]["part"] == str(n)
    assert not alive(killed)
    assert list(iter_messages(Path(first.files[0])))  # the closed split files are whole


def test_a_required_recorder_that_dies_stops_the_graph(
    tmp_path: Path, cleanup: list[GraphRecorder]
) -> None:
    rec, _ = _recorder(tmp_path, {"required": True})
    cleanup.append(rec)
    rec.wait_ready(30.0)
    watch = Watch()
    rec.watch(watch.counts, watch.on_event, watch.stop_graph)
    _kill(rec)
    watch.wait_for("gave_up")
    assert watch.stopped == ["recording failed: the recorder died (killed by SIGKILL; "
                             "record.required)"]
    assert len(rec.processes) == 1 and rec.restarts == 0
    rec.stop()
    assert rec.summary().failed == watch.stopped[0].removeprefix("recording failed: ")


def test_restarts_are_bounded_then_the_recording_fails_and_the_graph_goes_on(
    tmp_path: Path, cleanup: list[GraphRecorder]
) -> None:
    rec, _ = _recorder(tmp_path, {"respawn": {"policy": "on-failure", "max_restarts": 1}})
    cleanup.append(rec)
    rec.wait_ready(30.0)
    watch = Watch()
    rec.watch(watch.counts, watch.on_event, watch.stop_graph)
    _kill(rec)
    watch.wait_for("started")
    _kill(rec)
    watch.wait_for("gave_up")
    assert watch.kinds() == ["exited", "restarting", "started", "exited", "gave_up"]
    assert not watch.stopped  # not required: the mission goes on, unrecorded
    rec.stop()
    summary = rec.summary()
    assert summary.failed == "the recorder died (killed by SIGKILL, 1 restarts used)"
    assert summary.files == [str(tmp_path / "run.mcap"), str(tmp_path / "run_001.mcap")]
    assert summary.needs_recovery == summary.files


def _metadata(path: Path) -> list[Any]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        return list(make_reader(f).iter_metadata())
