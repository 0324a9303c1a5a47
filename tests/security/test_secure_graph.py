"""``demo_secure.yaml`` end to end, attacked while it drives: the issue's four attacks
(a forged ``cmd_vel`` stream, a forged ``goal``, a forged ``mission/status`` "reached",
a ``clock/control`` pause), each from three sessions: one with no credentials, one
authenticated as the planner with its stolen certificate and password, one of the
read-only tools subject. The mission must reach the real goal with nothing forged in
the recording, which must hold no key or password either."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh
from mcap.reader import make_reader

from stack.messages import antfield as af
from stack.messages.topics import encode
from stack.recording.reader import iter_messages
from stack.security.acl import TOOLS
from stack.security.keys import CERTS, USERS, load_keys
from stack.security.session import SessionSecurity, tool_config
from stack.transport.config import TransportConfig
from stack.transport.hubs import HUBS_ENV
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port, wait_until
from tools.cli import main

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
FORGED_VX = -0.777
FORGED_GOAL_ID = 77
FORGED_REASON = "forged"


def _forgeries() -> list[tuple[str, bytes]]:
    return [
        ("cmd_vel", encode(af.VelocityCommand(stamp_ns=1, vx=FORGED_VX))),
        ("goal", encode(af.Goal(stamp_ns=1, x=1.0, y=1.0, goal_id=FORGED_GOAL_ID))),
        ("mission/status", encode(af.MissionStatus(stamp_ns=1, state="reached",
                                                   outcome="reached", reason=FORGED_REASON))),
        ("clock/control", encode(af.ClockControl(stamp_ns=1, action="pause"))),
    ]


def _plain(endpoint: str, ca: Path | None) -> Any:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    if ca is not None:
        conf.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca)))
    return conf


class Attack(threading.Thread):
    """Publishes every forgery from one session until stopped; counts what it sent."""

    def __init__(self, put: Any) -> None:
        super().__init__(daemon=True)
        self.put = put
        self.stop = threading.Event()
        self.sent = 0
        self.errors: list[str] = []

    def run(self) -> None:
        while not self.stop.wait(0.02):  # 50 Hz of each forgery
            for topic, payload in _forgeries():
                try:
                    self.put(f"antfield/demo/{topic}", payload)
                    self.sent += 1
                except Exception as err:  # a refused put must not end the attack
                    self.errors.append(str(err))


def test_secure_demo_reaches_its_goal_under_attack(tmp_path: Path) -> None:
    keys_dir = tmp_path / "keys"
    launch = ROOT / "scenarios/launch/demo_secure.yaml"
    assert main(["keys", "init", str(keys_dir), "--launch", str(launch)]) == 0
    keys = load_keys(keys_dir)
    port = free_port()
    hub = f"tls/127.0.0.1:{port}"
    mcap_path = tmp_path / "run.mcap"
    env = {**os.environ, HUBS_ENV: str(tmp_path / "runtime")}
    env.pop("ZENOH_CONFIG", None)
    argv = [sys.executable, "-m", "tools.cli", "launch", str(launch), f"keys:={keys_dir}",
            "speed:=8", "--port", str(port), "--record", str(mcap_path),
            "--out", str(tmp_path / "out"), "--timeout", "120", "--json", "--quiet"]
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, process_group=0)
    stolen: ZenohBus | None = None
    sessions: list[Any] = []
    attacks: list[Attack] = []
    odom_seen = threading.Event()
    try:
        # the planner's certificate and password, stolen: a peer like the planner itself
        conf = TransportConfig(mode="peer", connect=(hub,),
                               listen=("tls/127.0.0.1:0",)).to_zenoh()
        stolen = ZenohBus(SessionSecurity(keys).apply(conf, "planner"), namespace="demo")
        stolen.subscribe("odom", lambda s: odom_seen.set())  # an input of the planner's
        assert odom_seen.wait(90), "the stolen planner identity never joined the graph"
        tool = zenoh.open(tool_config(keys, TOOLS, hub))
        no_creds = zenoh.open(_plain(f"tcp/127.0.0.1:{port}", None))
        no_cert = zenoh.open(_plain(hub, keys.ca_certificate))
        sessions = [tool, no_creds, no_cert]
        # the tool is linked (its puts reach the hub and are refused there, not lost)
        wait_until(lambda: bool(list(tool.info.routers_zid()) or list(tool.info.peers_zid())),
                   10.0)
        bus = stolen
        attacks = [Attack(lambda k, p: bus.publish_raw(k, p, "application/json"))]
        attacks += [Attack(s.put) for s in sessions]
        for a in attacks:
            a.start()
        stdout, stderr = proc.communicate(timeout=150)
        for s in (no_creds, no_cert):
            assert list(s.info.peers_zid()) == [] and list(s.info.routers_zid()) == []
    finally:
        for a in attacks:
            a.stop.set()
        for a in attacks:
            a.join(5)
        for s in sessions:
            s.close()
        if stolen is not None:
            stolen.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 0, (stderr[-2000:], stdout[-2000:])
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["outcome"] == "reached" and FORGED_REASON not in summary["reason"]
    assert all(a.sent > 100 for a in attacks), [a.sent for a in attacks]

    goals, commands, statuses, clocks = [], [], [], []
    for m in iter_messages(mcap_path):
        data = json.loads(m.data) if m.topic.startswith("antfield/demo/") else None
        if data is None:
            continue
        name = m.topic.removeprefix("antfield/demo/")
        {"goal": goals, "cmd_vel": commands, "mission/status": statuses,
         "clock": clocks}.get(name, []).append(data)
        assert name != "clock/control", "a forged clock/control was delivered"
    assert commands and all(c["vx"] != FORGED_VX for c in commands)
    assert goals and all(g["goal_id"] != FORGED_GOAL_ID for g in goals)
    assert {(g["x"], g["y"]) for g in goals} == {(goals[0]["x"], goals[0]["y"])}
    assert statuses and all(s["reason"] != FORGED_REASON for s in statuses)
    assert clocks and not any(c["paused"] for c in clocks)
    _assert_no_secret(mcap_path, keys_dir)


def _assert_no_secret(mcap_path: Path, keys_dir: Path) -> None:
    """No password, private key or password dictionary anywhere in the file: messages,
    metadata (the recorder's argv, the launch file), attachments."""
    secrets = [line.split(":", 1)[1].encode()
               for line in (keys_dir / USERS).read_text().splitlines()]
    secrets += [p.read_text().splitlines()[1].encode() for p in (keys_dir / CERTS).glob("*.key")]
    secrets.append(b"PRIVATE KEY")
    blobs: list[bytes] = []
    with mcap_path.open("rb") as f:
        reader = make_reader(f)
        blobs += [m.data for _, _, m in reader.iter_messages()]
        blobs += [json.dumps(md.metadata).encode() for md in reader.iter_metadata()]
        blobs += [a.data for a in reader.iter_attachments()]
    assert blobs
    leaked = [s[:8] for s in secrets for b in blobs if s in b]
    assert leaked == []
