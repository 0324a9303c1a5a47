"""Namespaces that isolate (issue 15 §3).

``antfield launch FILE --namespace NS`` (or ``namespace:=NS``) moves a graph without
editing its file; the recorder records its own namespace (every one only with
``--all-namespaces``); every command picks its namespace by one rule
(:mod:`stack.transport.namespaces`). The end-to-end test runs three graphs of one launch
file on one shared hub, in three namespaces, and checks that each recording holds its
own complete graph (map, goal, scans: every topic its nodes publish) and nothing of the
other two. Before, each recording held all three graphs, and one lost its own map and
goal: its nodes took another graph's recorder for theirs.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from stack.errors import ConfigError
from stack.launch.graph import graph_namespaces, plan_graph, process_specs, with_namespace
from stack.launch.registry import NODE_TYPES
from stack.launch.spec import load_launch
from stack.messages import antfield as af
from stack.messages.topics import encode
from stack.recording.reader import iter_messages
from stack.recording.recorder import ReceivedSample, Recorder
from stack.recording.replay import TopicSelector
from stack.recording.writer import McapRecorder
from stack.transport.config import TransportConfig
from stack.transport.hubs import HUBS_ENV, register_hub, unregister_hub
from stack.transport.namespaces import resolve_namespace
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import alive, free_port
from tools.cli import main
from tools.commands.launch import load_with_namespace

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "scenarios/launch/demo.yaml"
SHORT = ["scenario:=scenarios/u_trap.yaml", "controller:=dwa", "speed:=8",
         "controller_priority:=0", "sim_priority:=0"]
"""A short mission (the U trap with DWA), and no SCHED_FIFO: three graphs share 2 cores."""
WALL = 1_700_000_000_000_000_000
EVENTS = {"sim/collision", "path/blocked"}
"""Topics the graph's nodes publish only when it happens (then the launcher counted them)."""


# --- the launch file's namespace -------------------------------------------------------------


def _argv_namespace(argv: list[str]) -> str:
    return argv[argv.index("--namespace") + 1]


def test_the_flag_and_the_argument_move_every_node_and_the_recorder() -> None:
    assert load_launch(DEMO).spec.namespace == "demo"
    for items, flag in (([], "r1"), (["namespace:=r1"], None), (["namespace:=r1"], "r1")):
        launch = load_with_namespace(DEMO, [*SHORT, *items], flag)
        assert launch.spec.namespace == "r1" and launch.args["controller"] == "dwa"
        specs = process_specs(launch, plan_graph(launch), [])
        assert {_argv_namespace(s.argv) for s in specs} == {"r1"}
        assert graph_namespaces(launch) == ["r1"]


def test_a_bad_or_contradicting_namespace_is_one_clear_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(ConfigError, match=r"--namespace 'a/b': .*letters, digits"):
        with_namespace(load_launch(DEMO), "a/b")
    with pytest.raises(ConfigError, match="disagree"):
        load_with_namespace(DEMO, ["namespace:=r2"], "r1")
    for argv in (["--namespace", "a.b"], ["namespace:=9x"]):
        assert main(["launch", str(DEMO), "--check", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "namespace" in err and "Traceback" not in err


def test_a_nodes_own_namespace_stays(tmp_path: Path) -> None:
    file = tmp_path / "two.yaml"
    file.write_text(yaml.safe_dump({"name": "two", "namespace": "base", "nodes": [
        {"name": "planner", "module": "stack.nodes.planner"},
        {"name": "other", "module": "stack.nodes.planner", "namespace": "fixed"}]}))
    launch = load_with_namespace(file, [], "moved")
    specs = {s.name: _argv_namespace(s.argv) for s in process_specs(launch, plan_graph(launch),
                                                                    [])}
    assert specs == {"planner": "moved", "other": "fixed"}
    assert graph_namespaces(launch) == ["moved", "fixed"]


# --- the one rule of the commands ------------------------------------------------------------


def test_the_rule_flag_then_the_running_graph_then_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setenv(HUBS_ENV, str(tmp_path))
    assert resolve_namespace(None) == "default"  # nothing runs here
    hub = register_hub("tcp/127.0.0.1:1", "r7")
    try:
        assert resolve_namespace(None) == "r7"
        assert resolve_namespace("r1") == "r1"
        assert resolve_namespace(None, all_namespaces=True) is None
    finally:
        unregister_hub(hub)
    with pytest.raises(ConfigError, match=r"3 namespaces .*\(r1, r2, r3\).*--namespace"):
        resolve_namespace(None, found=["r2", "r1", "r3"])
    with pytest.raises(ConfigError, match="contradict"):
        resolve_namespace("r1", all_namespaces=True)
    with pytest.raises(ConfigError, match=r"--namespace 'a/b'"):
        resolve_namespace("a/b")


def test_a_selection_of_one_namespace_takes_nothing_of_another() -> None:
    one = TopicSelector.of(namespace="r1")
    assert one.key_exprs() == ["antfield/r1/**"]
    assert one.matches("antfield/r1/map") and not one.matches("antfield/r2/map")
    regex = TopicSelector.of(regex=[".*scan"], namespace="r1")
    assert regex.matches("antfield/r1/scan") and not regex.matches("antfield/r2/scan")
    named = TopicSelector.of(topics=["scan", "antfield/r2/goal"], namespace="r1")
    assert named.matches("antfield/r1/scan") and named.matches("antfield/r2/goal")
    assert not named.matches("antfield/r2/scan")
    assert TopicSelector.of().matches("antfield/r2/scan")  # every namespace


@pytest.mark.parametrize("argv", [["graph"], ["topic", "list"], ["record", "-o", "x.mcap"],
                                  ["view"]])
def test_commands_refuse_to_guess_among_running_graphs(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    """Two launchers here in two namespaces, and no --namespace: one line, exit 2, before
    anything joins the bus."""
    env = {**os.environ, HUBS_ENV: str(tmp_path)}
    sleepers = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
                for _ in range(2)]
    try:
        for ns, proc in zip(("r1", "r2"), sleepers, strict=True):
            (tmp_path / f"hub-{proc.pid}.json").write_text(json.dumps(
                {"endpoint": f"tcp/127.0.0.1:{free_port()}", "namespace": ns, "pid": proc.pid}))
        done = subprocess.run([sys.executable, "-m", "tools.cli", *argv], cwd=tmp_path,
                              env={**env, "PYTHONPATH": str(ROOT)}, capture_output=True,
                              text=True, timeout=60)
    finally:
        for proc in sleepers:
            proc.kill()
            proc.wait(5)
    assert done.returncode == 2, done.stdout + done.stderr
    err = done.stderr.strip()
    assert len(err.splitlines()) == 1 and "(r1, r2)" in err and "--all-namespaces" in err, err
    assert not (tmp_path / "x.mcap").exists()


def _two_namespace_recording(path: Path) -> None:
    """Ten odometries in r1 and ten in r2, one file (what --all-namespaces records)."""
    rec = Recorder(McapRecorder(path))
    rec.record_batch([ReceivedSample(f"antfield/{ns}/odom", encode(af.Odometry(
        stamp_ns=WALL + i, pose=af.Pose2DMsg(x=float(i), y=0.0))),
        "application/json;antfield.Odometry", WALL + i) for i in range(10)
        for ns in ("r1", "r2")])
    rec.finish()


def test_replay_takes_one_namespace_of_a_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    path = tmp_path / "two.mcap"
    _two_namespace_recording(path)
    hub = f"tcp/127.0.0.1:{free_port()}"
    base = ["replay", str(path), "--rate", "0", "--wait-subscribers", "0", "--connect", hub]
    assert main(base) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "(r1, r2)" in err and "--namespace" in err, err
    with ZenohBus(TransportConfig(listen=(hub,), connect=()), "hub") as bus:
        sub = bus.subscribe_raw("antfield/**")
        for argv, want in ((["--namespace", "r2"], {"antfield/r2/odom": 10}),
                           (["--regex", "antfield/r1/.*"], {"antfield/r1/odom": 10}),
                           (["--all-namespaces"], {"antfield/r1/odom": 10,
                                                   "antfield/r2/odom": 10})):
            # the replay session learns of the hub's subscription as it opens; wait for it
            assert main([*base, "--wait-subscribers", "5", *argv]) == 0, capsys.readouterr()
            got: dict[str, int] = {}
            while sum(got.values()) < sum(want.values()) and (raw := sub.get(2.0)) is not None:
                got[raw.key] = got.get(raw.key, 0) + 1
            assert got == want, argv


def test_topic_and_graph_show_one_namespace_or_every_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setenv(HUBS_ENV, str(tmp_path))  # no launcher of this machine counts
    hub = f"tcp/127.0.0.1:{free_port()}"
    stop = threading.Event()
    with ZenohBus(TransportConfig(listen=(hub,), connect=()), "r1") as r1, \
            ZenohBus(TransportConfig(connect=(hub,), listen=()), "r2") as r2:
        tokens = [r1.declare_node("planner"), r2.declare_node("planner")]

        def publish() -> None:
            i = 0
            while not stop.wait(0.02):
                for bus in (r1, r2):
                    bus.publish("odom", af.Odometry(stamp_ns=WALL + i,
                                                    pose=af.Pose2DMsg(x=0.0, y=0.0)))
                i += 1

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            connect = ["--connect", hub]
            assert main(["topic", "list", "-n", "r2", "--duration", "1", *connect]) == 0
            listed = capsys.readouterr().out.split()
            assert "odom" in listed and "r1/odom" not in listed
            assert main(["topic", "list", "-A", "--duration", "1", *connect]) == 0
            listed = capsys.readouterr().out.split()
            assert {"r1/odom", "r2/odom"} <= set(listed)
            assert main(["graph", "-n", "r1", *connect]) == 0
            out = capsys.readouterr().out
            assert out.splitlines()[0] == "r1/planner" and "r2/" not in out
            assert main(["graph", "--all-namespaces", *connect]) == 0
            shown = [ln for ln in capsys.readouterr().out.splitlines() if "/" in ln
                     and not ln.startswith(" ")]
            assert shown == ["r1/planner", "r2/planner"]
        finally:
            stop.set()
            thread.join(5)
            for token in tokens:
                token.close()


# --- three graphs on one hub -----------------------------------------------------------------


def _shared(tmp_path: Path, hub: str) -> Path:
    """The demo's launch file with every node also connected to the shared hub: the
    graphs' sessions then meet there and gossip into one bus."""
    data = yaml.safe_load(DEMO.read_text())
    for node in data["nodes"]:
        node["args"] = [*node.get("args", []), "--connect", hub]
    path = tmp_path / "shared.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_three_graphs_on_one_hub_each_record_their_own_graph_alone(tmp_path: Path) -> None:
    hub = f"tcp/127.0.0.1:{free_port()}"
    file = _shared(tmp_path, hub)
    names = ("r1", "r2", "r3")
    env = {**os.environ, HUBS_ENV: str(tmp_path / "hubs"), "PYTHONPATH": str(ROOT)}
    seen: set[str] = set()
    stop = threading.Event()
    with ZenohBus(TransportConfig(listen=(hub,), connect=()), "hub") as bus:
        everything = bus.subscribe_raw("antfield/**")

        def watch() -> None:
            while not stop.is_set():
                seen.update(raw.key.split("/")[1] for raw in everything.drain())
                stop.wait(0.1)

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        procs = []
        for i, ns in enumerate(names):
            form = ["--namespace", ns] if i != 1 else [f"namespace:={ns}"]  # both forms
            argv = [sys.executable, "-m", "tools.cli", "launch", str(file), *SHORT, *form,
                    "--port", str(free_port()), "--record", str(tmp_path / f"{ns}.mcap"),
                    "--out", str(tmp_path / f"out-{ns}"), "--timeout", "75", "--json",
                    "--quiet"]
            out = (tmp_path / f"{ns}.out").open("w")
            err = (tmp_path / f"{ns}.err").open("w")
            procs.append(subprocess.Popen(argv, cwd=ROOT, env=env, stdout=out, stderr=err,
                                          process_group=0))
        try:
            deadline = time.monotonic() + 110
            for proc in procs:
                proc.wait(max(deadline - time.monotonic(), 1.0))
        finally:
            for proc in procs:
                if proc.poll() is None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait(10)
            stop.set()
            watcher.join(5)
    assert {"r1", "r2", "r3"} <= seen, seen  # the three graphs did share the hub
    for ns, proc in zip(names, procs, strict=True):
        stderr = (tmp_path / f"{ns}.err").read_text()
        assert proc.returncode is not None, ns
        summary = json.loads((tmp_path / f"{ns}.out").read_text().strip().splitlines()[-1])
        assert summary["namespace"] == ns, stderr[-2000:]
        assert summary["recording"]["failed"] is None, summary["recording"]
        counts: dict[str, int] = {}
        for m in iter_messages(tmp_path / f"{ns}.mcap"):
            counts[m.topic] = counts.get(m.topic, 0) + 1
        others = sorted(k for k in counts if not k.startswith(f"antfield/{ns}/"))
        assert not others, f"{ns}.mcap holds other namespaces' keys: {others[:5]}"
        launch = load_with_namespace(file, SHORT, ns)
        published = {t for n in launch.spec.nodes if n.type for t in NODE_TYPES[n.type].publishes}
        assert {"map", "goal", "scan", "path", "cmd_vel", "odom"} <= published
        missing = sorted(t for t in published - EVENTS
                         if counts.get(f"antfield/{ns}/{t}", 0) == 0)
        assert not missing, f"{ns}.mcap lacks its own {missing} ({summary['outcome']})"
        for name, n in summary["messages"].items():  # what the launcher counted, recorded
            if name not in ("launch/event", "log"):
                assert counts.get(f"antfield/{ns}/{name}", 0) >= 0.95 * n, (ns, name, n)
    leftovers = [p.pid for p in procs if alive(p.pid)]
    assert not leftovers
