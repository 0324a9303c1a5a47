"""Zenoh's access control as the launcher generates it, session by session (no node
processes): the sessions of ``demo_secure.yaml``'s hub, rover, controller and planner,
opened from the very configuration files the launcher passes them, on a free loopback
TLS port. Each test repeats one attack and checks that the same path carries the
legitimate message, so a refusal is the rules' and not a broken link."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh

from stack.launch.graph import plan_graph
from stack.launch.sessions import GraphSessions, graph_sessions
from stack.launch.spec import load_launch
from stack.messages import antfield as af
from stack.messages.topics import encode
from stack.security.acl import TOOLS
from stack.security.keys import init_keys
from stack.security.session import tool_config
from stack.transport.config import TransportConfig
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port, wait_until

ROOT = Path(__file__).resolve().parents[2]
FORGED_VX = -0.777
"""A reversing command no controller of the demo sends: its arrival is the attack's."""


def _cmd(vx: float) -> af.VelocityCommand:
    return af.VelocityCommand(stamp_ns=1, vx=vx)


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[GraphSessions, Path, str]]:
    keys = tmp_path_factory.mktemp("keys")
    launch = load_launch(ROOT / "scenarios/launch/demo_secure.yaml", {"keys": str(keys)})
    init_keys(keys, ["launch", "recorder", "tools", *(n.name for n in launch.spec.nodes)])
    hub = f"tcp/127.0.0.1:{free_port()}"
    sessions = graph_sessions(launch, hub, plan_graph(launch))
    try:
        yield sessions, keys, sessions.hub_endpoint
    finally:
        sessions.close()


def _bus(sessions: GraphSessions, name: str) -> ZenohBus:
    path = Path(sessions.args(name)[1])
    return ZenohBus(TransportConfig(zenoh_config=path), namespace="demo")


@pytest.fixture
def buses(graph: tuple[GraphSessions, Path, str]) -> Iterator[dict[str, ZenohBus]]:
    sessions = graph[0]
    opened: dict[str, ZenohBus] = {}
    try:
        opened["launch"] = ZenohBus(sessions.hub_config, namespace="demo")
        for name in ("rover", "controller", "planner"):
            opened[name] = _bus(sessions, name)
        _wait_for_mesh(opened, 20.0)
        yield opened
    finally:
        for bus in opened.values():
            bus.close()


def _wait_for_mesh(buses: dict[str, ZenohBus], timeout_s: float) -> None:
    """Until every session is linked to every other (peers route nothing for each other:
    each pair needs its own link, which gossip over the hub sets up in the background)."""
    zids = {name: bus.zid for name, bus in buses.items()}

    def missing() -> dict[str, list[str]]:
        return {name: gaps for name, bus in buses.items()
                if (gaps := [o for o, z in zids.items() if o != name and z not in bus.peers()])}

    try:
        wait_until(lambda: not missing(), timeout_s)
    except AssertionError:
        raise AssertionError(f"sessions not linked within {timeout_s} s: {missing()}") from None


class Received:
    """Velocity commands one subscription got, and an event per wanted value."""

    def __init__(self, bus: ZenohBus, topic: str = "cmd_vel") -> None:
        self.values: list[float] = []
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        bus.subscribe(topic, self._on)

    def _on(self, sample: Any) -> None:
        with self.cond:
            self.values.append(float(getattr(sample.msg, "vx", 0.0)))
            self.cond.notify_all()

    def wait_any(self, timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: bool(self.values), timeout_s)

    def wait_for(self, vx: float, timeout_s: float) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: vx in self.values, timeout_s)


def deliver(bus: ZenohBus, got: Received, vx: float, timeout_s: float = 15.0) -> bool:
    """Publish a command of ``vx`` every 20 ms until ``got`` has it (a new subscription
    takes a moment to reach the publisher's session); False after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        bus.publish("cmd_vel", _cmd(vx))
        if got.wait_for(vx, 0.02):
            return True
    return False


def test_the_planner_cannot_drive_but_the_controller_can(buses: dict[str, ZenohBus]) -> None:
    got = Received(buses["rover"])
    assert buses["controller"].wait_for_subscribers("cmd_vel", 10.0)
    for _ in range(50):
        buses["planner"].publish("cmd_vel", _cmd(FORGED_VX))
    assert deliver(buses["controller"], got, 0.25), "the controller's command never came"
    # the planner's session is linked and may publish its own output
    assert buses["planner"].peers()
    path = af.GlobalPath(stamp_ns=1, planner="iaco", points=((0.0, 0.0), (1.0, 1.0)),
                         length_m=1.414)
    paths = Received(buses["controller"], "path")
    deadline = time.monotonic() + 15.0
    while not paths.wait_any(0.02) and time.monotonic() < deadline:
        buses["planner"].publish("path", path)
    assert paths.values, "the planner's path never reached the controller"
    assert FORGED_VX not in got.values


def test_the_planner_cannot_subscribe_to_what_it_does_not_use(
        buses: dict[str, ZenohBus]) -> None:
    """A subscription outside a subject's inputs is refused on arrival: nothing is sent
    to it, while the rover (whose input cmd_vel is) gets every command."""
    spy = Received(buses["planner"])
    got = Received(buses["rover"])
    assert deliver(buses["controller"], got, 0.3)
    assert spy.values == []


def test_a_session_without_credentials_is_refused(
        graph: tuple[GraphSessions, Path, str], buses: dict[str, ZenohBus]) -> None:
    _, keys, hub = graph
    got = Received(buses["rover"])
    port = hub.rsplit(":", 1)[1]
    attempts = []
    plain = zenoh.Config()  # plain TCP to the TLS port
    attempts.append((plain, f"tcp/127.0.0.1:{port}"))
    no_cert = zenoh.Config()  # TLS that trusts the CA but shows no certificate
    no_cert.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(keys / "ca.pem")))
    attempts.append((no_cert, hub))
    for conf, endpoint in attempts:
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("listen/endpoints", "[]")
        with zenoh.open(conf) as session:
            for _ in range(20):
                session.put("antfield/demo/cmd_vel", encode(_cmd(FORGED_VX)))
            assert list(session.info.peers_zid()) == []
            assert list(session.info.routers_zid()) == []
    assert deliver(buses["controller"], got, 0.35)
    assert FORGED_VX not in got.values


def test_a_tool_reads_but_cannot_publish_anything(
        graph: tuple[GraphSessions, Path, str], buses: dict[str, ZenohBus]) -> None:
    _, keys, hub = graph
    from stack.security.keys import load_keys

    conf = tool_config(load_keys(keys), TOOLS, hub)
    got = Received(buses["rover"])
    statuses: list[str] = []
    buses["launch"].subscribe("mission/status", lambda s: statuses.append(s.msg.reason))
    tool = ZenohBus(conf, namespace="demo")
    try:
        seen = Received(tool)  # read-only: it may subscribe to cmd_vel
        assert deliver(buses["controller"], seen, 0.4), "the tool could not read"
        for _ in range(20):
            tool.publish("cmd_vel", _cmd(FORGED_VX))
            tool.publish("mission/status", af.MissionStatus(
                stamp_ns=1, state="reached", outcome="reached", reason="forged"))
        done = af.MissionStatus(stamp_ns=2, state="driving", reason="real")
        assert deliver(buses["controller"], got, 0.45)
        deadline = time.monotonic() + 15.0
        while "real" not in statuses and time.monotonic() < deadline:
            buses["controller"].publish("mission/status", done)
            got.wait_for(-1.0, 0.02)  # a 20 ms pause on the subscription's condition
        assert "real" in statuses
    finally:
        tool.close()
    assert FORGED_VX not in got.values
    assert "forged" not in statuses


def test_generated_rules_name_exactly_each_nodes_outputs(
        graph: tuple[GraphSessions, Path, str]) -> None:
    access = graph[0].access
    assert access is not None
    planner = set(access.allowed_puts("planner"))
    assert planner == {"antfield/demo/path", "antfield/demo/node/status",
                       "antfield/demo/node/params"}
    assert "antfield/demo/cmd_vel" in access.allowed_puts("controller")
    assert access.allowed_puts(TOOLS) == ()
    rules = access.to_zenoh()
    assert rules["default_permission"] == "deny"
    tools_rules = [r for r in rules["rules"] if r["id"].startswith(f"{TOOLS}/")]
    assert tools_rules and all(
        not {"put", "delete", "reply", "liveliness_token", "declare_queryable"}
        & set(r["messages"]) for r in tools_rules)


def test_passwords_alone_refuse_a_session_without_one(tmp_path: Path) -> None:
    """``usrpwd`` without TLS (plain ``tcp/`` links): a session with a graph password
    links, one without, or with a wrong one, does not."""
    from stack.security.keys import init_keys as make
    from stack.security.session import SessionSecurity

    keys = make(tmp_path, ["launch", "rover"])
    sec = SessionSecurity(keys, tls=False, usrpwd=True)
    hub = f"tcp/127.0.0.1:{free_port()}"
    hub_conf = sec.apply(TransportConfig(listen=(hub,), connect=()).to_zenoh(), "launch")
    with zenoh.open(hub_conf) as hub_session:
        good = sec.apply(TransportConfig(connect=(hub,), listen=()).to_zenoh(), "rover")
        with zenoh.open(good) as session:
            wait_until(lambda: bool(list(session.info.peers_zid())), 10.0)
        for password in (None, "wrong"):
            conf = TransportConfig(connect=(hub,), listen=()).to_zenoh()
            if password is not None:
                conf.insert_json5("transport/auth/usrpwd",
                                  json.dumps({"user": "rover", "password": password}))
            with zenoh.open(conf) as session:
                session.put("antfield/demo/cmd_vel", encode(_cmd(FORGED_VX)))
                assert list(session.info.peers_zid()) == []
        assert len(list(hub_session.info.peers_zid())) == 0
