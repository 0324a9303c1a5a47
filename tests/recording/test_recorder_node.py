"""The recorder: in-memory bus for the rules, a real process on loopback Zenoh for signals."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.foxglove_proto import proto_schema
from stack.messages.topics import encode, json_schema_bytes
from stack.nodes.recorder import READY_PREFIX, RecorderNode, RecorderParams, main
from stack.recording import inspect, iter_messages, read_stats
from stack.recording.recorder import (
    AUTO_ALL_BELOW,
    VERSION_METADATA,
    ReceivedSample,
    Recorder,
    RecorderReport,
    stamp_of_payload,
)
from stack.recording.writer import McapRecorder
from stack.transport.config import TransportConfig
from stack.transport.memory import InMemoryBus
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port
from tests.helpers.recorder import (
    WALL,
    RecorderProcess,
    StatusWatch,
    laser_scan,
    publish_traffic,
    warm_up,
)

ROOT = Path(__file__).resolve().parents[2]

# --- in-memory bus ---------------------------------------------------------------------------


def started(bus: InMemoryBus, params: RecorderParams, *, name: str = "recorder",
            argv: list[str] | None = None) -> RecorderNode:
    """A recorder node on ``bus``, subscribed, announced and past its readiness probe."""
    node = RecorderNode(bus, params, name=name, argv=argv)
    node.start()
    assert node.probe_ok
    return node


def stopped(node: RecorderNode) -> RecorderReport:
    """Stop the node as SIGINT would: the file finished, its report."""
    node.close()
    assert node.fatal is None and node.report is not None
    return node.report


def test_payloads_stamps_schemas_and_invalid_counts(tmp_path: Path) -> None:
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("name: test\n")
    bus = InMemoryBus("robot")
    params = RecorderParams(path=str(tmp_path / "{name}.mcap"), scenario=str(scenario),
                            status_period_s=10.0)
    rec = started(bus, params, name="rec", argv=["--x"])
    bus.publish("scan", laser_scan(1))
    bus.publish("cmd_vel", af.VelocityCommand(stamp_ns=5, vx=0.25))  # simulated time
    bus.publish_raw(bus.key("odom"), b"{not json", "application/json;antfield.Odometry")
    bus.publish_raw("antfield/robot/custom", b'{"stamp_ns": 7}', "application/json")
    report = stopped(rec)
    path = tmp_path / "rec.mcap"
    assert report.paths == [path] and inspect(path).complete
    got = {m.topic: m for m in iter_messages(path)}
    assert got["antfield/robot/scan"].data == encode(laser_scan(1))
    assert got["antfield/robot/scan"].publish_time_ns == WALL + 1
    assert got["antfield/robot/scan"].schema_name == "foxglove.LaserScan"
    cmd = got["antfield/robot/cmd_vel"]
    assert cmd.schema_name == "antfield.VelocityCommand"
    assert rec.engine is not None
    assert cmd.publish_time_ns >= rec.engine.writer.wall_start_ns  # sim stamp moved to wall clock
    assert got["antfield/robot/custom"].schema_name == ""
    assert "antfield/robot/odom" not in got
    assert report.stats["antfield/robot/odom"].invalid == 1
    assert read_stats(path)["antfield/robot/odom"]["invalid"] == 1
    info = inspect(path)
    meta = dict(info.metadata)
    assert meta[VERSION_METADATA]["antfield_version"] and meta[VERSION_METADATA]["git_revision"]
    assert [a.name for a in info.attachments] == ["scenario/scenario.yaml"]
    schemas = {t.topic: t for t in info.topics}
    scan, cmd_vel = schemas["antfield/robot/scan"], schemas["antfield/robot/cmd_vel"]
    assert (scan.schema_encoding, scan.message_encoding) == ("protobuf", "protobuf")
    assert (cmd_vel.schema_encoding, cmd_vel.message_encoding) == ("jsonschema", "json")
    assert got["antfield/robot/scan"].recorded_encoding == "protobuf"
    bus.close()


def _bad_scans(n: int, every: int) -> list[ReceivedSample]:
    """n scans, every ``every``-th one with a payload that is JSON but not a scan."""
    enc = "application/json;foxglove.LaserScan"
    bad = json.dumps({"timestamp": {"sec": 1_700_000_000, "nsec": 0}, "ranges": "nope"})
    return [ReceivedSample("antfield/r/scan", bad.encode() if i % every == every - 1
                           else encode(laser_scan(i)), enc, WALL + i) for i in range(n)]


def _bad_odoms(n: int, every: int) -> list[ReceivedSample]:
    """n odometries (JSON channels), every ``every``-th one JSON but not an odometry."""
    enc = "application/json;antfield.Odometry"
    bad = json.dumps({"stamp_ns": WALL, "pose": "nope"})
    return [ReceivedSample("antfield/r/odom", bad.encode() if i % every == every - 1
                           else encode(af.Odometry(stamp_ns=WALL + i,
                                                   pose=af.Pose2DMsg(x=i, y=0.0))),
                           enc, WALL + i) for i in range(n)]


def test_auto_validation_checks_everything_while_the_writer_keeps_up(tmp_path: Path) -> None:
    """At the demo's rates (small batches) every payload is decoded: a bad one past the
    sampled first 20 is still caught. In a batch larger than AUTO_ALL_BELOW the recorder
    samples a JSON channel, and says how many it wrote unchecked; a protobuf channel (the
    scans) is decoded whatever the batch, since its payloads are re-encoded."""
    rec = Recorder(McapRecorder(tmp_path / "v.mcap"))
    assert rec.validate == "auto"
    for i in range(0, 100, 10):  # ten small batches: 100 odometries, 5 bad ones past the 20th
        rec.record_batch(_bad_odoms(100, 20)[i:i + 10])
    stats = rec.writer.stats()["antfield/r/odom"]
    assert (stats.written, stats.invalid, stats.unchecked) == (95, 5, 0)
    n = AUTO_ALL_BELOW + 100
    rec.record_batch(_bad_odoms(n, 20) + _bad_scans(n, 20))  # the bus outpaced the writer
    stats = rec.writer.stats()["antfield/r/odom"]
    assert stats.unchecked > 0.9 * n
    assert stats.written + stats.invalid == 100 + n
    scans = rec.writer.stats()["antfield/r/scan"]
    assert (scans.written, scans.invalid, scans.unchecked) == (n - n // 20, n // 20, 0)
    report = rec.finish()
    assert read_stats(tmp_path / "v.mcap")["antfield/r/odom"]["unchecked"] == stats.unchecked
    assert any("unchecked" in line for line in report.lines())


def test_schema_bytes_are_the_registry_ones(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    bus = InMemoryBus("r")
    rec = started(bus, RecorderParams(path=str(tmp_path / "s.mcap")))
    bus.publish("scan", laser_scan(0))
    bus.publish("odom", af.Odometry(stamp_ns=WALL, pose=af.Pose2DMsg(x=1.0, y=2.0)))
    stopped(rec)
    with (tmp_path / "s.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    schemas = {s.name: (s.encoding, s.data) for s in summary.schemas.values()}
    assert schemas["foxglove.LaserScan"] == ("protobuf", proto_schema("foxglove.LaserScan").data)
    assert schemas["antfield.Odometry"] == ("jsonschema", json_schema_bytes("odom"))
    bus.close()


def test_a_full_queue_drops_and_counts_per_topic(tmp_path: Path) -> None:
    writer = McapRecorder(tmp_path / "q.mcap")
    rec = Recorder(writer, queue_size=3)
    batch = [ReceivedSample("antfield/r/scan", encode(laser_scan(i)),
                            "application/json;foxglove.LaserScan", WALL + i) for i in range(5)]
    batch.append(ReceivedSample("antfield/r/goal", b"{}", "application/json;antfield.Goal", WALL))
    assert rec.record_batch(batch) == 3  # one drained batch longer than the queue bound
    report = rec.finish()
    assert report.stats["antfield/r/scan"].written == 3
    assert report.stats["antfield/r/scan"].dropped == 2
    assert report.stats["antfield/r/goal"].dropped == 1
    assert read_stats(tmp_path / "q.mcap")["antfield/r/scan"]["dropped"] == 2


def test_split_files_start_with_the_latched_map(tmp_path: Path) -> None:
    bus = InMemoryBus("r")
    rec = started(bus, RecorderParams(path=str(tmp_path / "s.mcap"), max_size_mb=0.002,
                                      chunk_size_kb=1, exclude=["node/.*"]))
    grid = fg.Grid(timestamp=fg.Time.from_ns(WALL), frame_id="map", pose=fg.Pose(),
                   column_count=2, cell_size=fg.Vector2(x=1.0, y=1.0), row_stride=2,
                   cell_stride=1, fields=(fg.PackedElementField(name="occ", offset=0,
                                                                type=fg.NumericType.UINT8),),
                   data=b"\x00\x64\x00\x00")
    bus.publish("map", grid)
    for i in range(60):
        bus.publish("scan", laser_scan(i))
    report = stopped(rec)
    assert len(report.paths) >= 3
    for p in report.paths:
        first = next(iter_messages(p))
        assert first.topic == "antfield/r/map" and first.data == encode(grid)
    merged = list(iter_messages(report.paths))
    assert sum(m.topic == "antfield/r/map" for m in merged) == 1
    assert sum(m.topic == "antfield/r/scan" for m in merged) == 60
    bus.close()


def test_stamp_is_read_without_decoding() -> None:
    assert stamp_of_payload(b'{"stamp_ns":42,"frame_id":"map"}') == 42
    assert stamp_of_payload(encode(laser_scan(3))) == WALL + 3
    assert stamp_of_payload(b"garbage") is None


def test_the_node_reports_its_counters_and_probes_are_not_recorded(tmp_path: Path) -> None:
    bus = InMemoryBus("r")
    rec = started(bus, RecorderParams(path=str(tmp_path / "c.mcap")), name="rec")
    bus.publish("scan", laser_scan(0))
    bus.publish_raw("antfield/r/_recorder_probe/other", b"{}", "application/json")
    deadline = time.monotonic() + 5.0
    while rec.status().counters.get("written:antfield/r/scan", 0) < 1:
        assert time.monotonic() < deadline, rec.status().counters
        time.sleep(0.01)
    status = rec.status()
    assert status.node == "rec" and status.state == "running"
    assert status.subscribes == ("antfield/**",)
    assert {"received", "written", "dropped", "invalid", "queued"} <= set(status.counters)
    report = stopped(rec)
    assert not any("_recorder_probe" in key for key in report.stats)
    assert not any("_recorder_probe" in m.topic for m in iter_messages(report.paths))


def test_the_engine_imports_no_transport() -> None:
    """stack.recording sits below the transport: the engine takes samples, not a bus."""
    code = ("import sys, stack.recording.recorder\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'zenoh'"
            " or m.startswith(('stack.transport', 'stack.nodes'))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_flags_that_meant_nothing_are_gone(capsys: pytest.CaptureFixture[str]) -> None:
    """The recorder stamps receive wall time and records keys as they came: no
    --use-sim-time, no --remap (they were accepted and ignored)."""
    for flag in (["--use-sim-time"], ["--remap", "scan:=x"]):
        with pytest.raises(SystemExit) as exc:
            main(flag)
        assert exc.value.code == 2
        assert "unrecognized arguments" in capsys.readouterr().err


# --- the process on loopback Zenoh -------------------------------------------------------------


@pytest.fixture
def recorder_bus(tmp_path: Path) -> Iterator[tuple[RecorderProcess, ZenohBus, StatusWatch]]:
    rec = RecorderProcess(tmp_path / "live.mcap")
    bus = rec.bus("robot")
    status = StatusWatch(bus)
    try:
        warm_up(bus, status)
        yield rec, bus, status
    finally:
        bus.close()
        if rec.proc.poll() is None:
            rec.proc.kill()
            rec.proc.wait(10)


def test_sigint_closes_a_complete_file_with_every_payload(
    recorder_bus: tuple[RecorderProcess, ZenohBus, StatusWatch],
) -> None:
    rec, bus, status = recorder_bus
    sent = publish_traffic(bus, status, 120)
    assert rec.stop(signal.SIGINT) == 0
    tail = rec.rest()
    assert any(line.startswith("recorded ") and "dropped 0" in line for line in tail), tail
    info = inspect(rec.out)
    assert info.complete, info.problem
    got: dict[str, list[bytes]] = {}
    for m in iter_messages(rec.out):
        got.setdefault(m.topic, []).append(m.data)
    for key, payloads in sent.items():
        assert got[key] == payloads  # byte-identical, same order per topic


def _tgkill(pid: int, tid: int, sig: int) -> None:
    """Send ``sig`` to one thread of another process (the kernel's choice, made here)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    if libc.syscall(234 if os.uname().machine == "x86_64" else 131, pid, tid, sig) != 0:
        raise OSError(ctypes.get_errno(), f"tgkill({pid}, {tid}) failed")


def test_sigterm_taken_by_another_thread_still_closes_the_file(
    recorder_bus: tuple[RecorderProcess, ZenohBus, StatusWatch],
) -> None:
    """A process's SIGTERM (the recorder's parent-death signal) may land on any thread,
    such as one of Zenoh's. CPython runs the handler on the main thread only, so a main
    thread blocked in a wait without a timeout never woke: the recorder recorded on
    alone (it hung a killed-launcher test). Now it closes the file and exits 0."""
    rec, bus, status = recorder_bus
    publish_traffic(bus, status, 20)
    threads = sorted(int(t) for t in os.listdir(f"/proc/{rec.proc.pid}/task"))
    other = next(t for t in threads if t != rec.proc.pid)
    _tgkill(rec.proc.pid, other, signal.SIGTERM)
    try:
        code = rec.proc.wait(10.0)
    except subprocess.TimeoutExpired:
        raise AssertionError("the recorder ignored a SIGTERM taken by another thread") from None
    assert code == 0
    info = inspect(rec.out)
    assert info.complete, info.problem


def test_sigkill_leaves_a_file_info_refuses_and_recover_repairs(
    recorder_bus: tuple[RecorderProcess, ZenohBus, StatusWatch],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from tools.cli import main

    rec, bus, status = recorder_bus
    sent = publish_traffic(bus, status, 60)
    deadline = time.monotonic() + 10
    while inspect(rec.out).message_count < 60 and time.monotonic() < deadline:
        threading.Event().wait(0.05)  # the writer flushes at least every 0.5 s
    assert rec.stop(signal.SIGKILL) == -signal.SIGKILL
    capsys.readouterr()
    assert main(["info", str(rec.out)]) == 2
    captured = capsys.readouterr()
    assert "NEEDS RECOVERY" in captured.out
    err = captured.err.strip()
    assert len(err.splitlines()) == 1 and "antfield recover" in err and "Traceback" not in err
    fixed = tmp_path / "fixed.mcap"
    assert main(["recover", str(rec.out), "-o", str(fixed)]) == 0
    assert main(["info", str(fixed)]) == 0
    got = [m.data for m in iter_messages(fixed, topics=[bus.key("scan")])]
    assert got == sent[bus.key("scan")]


def test_a_burst_right_after_ready_is_recorded_completely(tmp_path: Path) -> None:
    """The launcher's case: its hub session exists, the recorder joins it and is ready only
    once a probe from a fresh client session has come back through its subscription; 1000
    messages the hub publishes the moment the ready line appears are all on disk."""
    port = free_port()
    hub = ZenohBus(TransportConfig(listen=(f"tcp/127.0.0.1:{port}",), connect=()), "burst")
    out = tmp_path / "burst.mcap"
    argv = [sys.executable, "-m", "stack.nodes.recorder", "-o", str(out), "--json",
            "--connect", f"tcp/127.0.0.1:{port}", "--exclude", "antfield/default/node/status",
            "--all-namespaces"]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        ready = proc.stdout.readline()
        assert ready.startswith(READY_PREFIX) and "probe=ok" in ready, ready
        payloads = [encode(fg.Log(timestamp=fg.Time.from_ns(WALL + i), level=fg.LogLevel.INFO,
                                  message=f"b{i}", name="t")) for i in range(1000)]
        for payload in payloads:
            hub.publish_raw("antfield/burst/log", payload, "application/json;foxglove.Log")
        threading.Event().wait(0.5)
        os.kill(proc.pid, signal.SIGINT)
        assert proc.wait(20) == 0
    finally:
        hub.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    got = [m.data for m in iter_messages(out, topics=["antfield/burst/log"])]
    assert got == payloads
    assert not any("_recorder_probe" in m.topic for m in iter_messages(out))


NODE = """
import sys, time
from stack.messages.antfield import NodeStatus
from stack.messages.topics import NODE_STATUS
from stack.transport.config import transport_config_from_argv
from stack.transport.zenoh_bus import ZenohBus
name, n = sys.argv[1], int(sys.argv[2])
bus = ZenohBus(transport_config_from_argv(sys.argv[3:]), "nodes")
bus.advertise(NODE_STATUS)
for seq in range(n):
    bus.publish(NODE_STATUS, NodeStatus(stamp_ns=time.time_ns(), node=name, state="running",
                                        counters={"seq": seq}))
print("done", bus.recorder_wait_s, flush=True)
sys.stdin.read()
bus.close()
"""


def test_each_node_started_after_ready_has_its_first_status_recorded(tmp_path: Path) -> None:
    """The launcher's order: hub, recorder (ready), then node processes given
    ``--wait-for-recorder``, each publishing its first node/status the moment its session
    is open. Every node's statuses are in the file from the first (seq 0) on."""
    port = free_port()
    hub_ep = f"tcp/127.0.0.1:{port}"
    hub = ZenohBus(TransportConfig(listen=(hub_ep,), connect=()), "nodes")
    out = tmp_path / "nodes.mcap"
    argv = [sys.executable, "-m", "stack.nodes.recorder", "-o", str(out), "--connect", hub_ep,
            "--status-period", "0.05", "--namespace", "nodes"]
    rec = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    names, n = ("planner", "controller", "rover"), 50
    nodes: list[subprocess.Popen[str]] = []
    key = "antfield/nodes/node/status"
    try:
        statuses = hub.subscribe_raw(key)  # the recorder's own (and the nodes')
        assert rec.stdout is not None
        ready = rec.stdout.readline()
        assert ready.startswith(READY_PREFIX) and "probe=ok" in ready, ready
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        for name in names:
            nodes.append(subprocess.Popen(
                [sys.executable, "-c", NODE, name, str(n), "--connect", hub_ep,
                 "--wait-for-recorder", "2"],
                cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True))
        for node in nodes:
            assert node.stdout is not None
            line = node.stdout.readline()
            assert line.startswith("done") and line.split()[1] != "None", line
        written, deadline = 0, time.monotonic() + 20
        while written < len(names) * n and time.monotonic() < deadline:
            raw = statuses.get(timeout=0.2)
            if raw is not None:
                written = json.loads(raw.payload)["counters"].get(f"written:{key}", written)
        for node in nodes:
            assert node.stdin is not None
            node.stdin.close()
            node.wait(20)
        os.kill(rec.pid, signal.SIGINT)
        assert rec.wait(20) == 0
    finally:
        hub.close()
        for proc in [*nodes, rec]:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
            if proc.stdout is not None:
                proc.stdout.close()
    seqs: dict[str, list[int]] = {}
    for m in iter_messages(out, topics=[key]):
        status = json.loads(m.data)
        if status["node"] in names:  # not the recorder's own
            seqs.setdefault(status["node"], []).append(status["counters"]["seq"])
    assert seqs == {name: list(range(n)) for name in names}
