"""Nodes placed behind routers: a node's (or the recorder's) ``zenoh: {mode, connect}``
gives that process its own endpoints instead of the hub's, in plain and secured graphs.
With access control the rules go to the routers, and every node must be behind one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import zenoh

from stack.errors import ConfigError
from stack.launch.graph import plan_graph
from stack.launch.routers import router_access, router_policy
from stack.launch.sessions import graph_sessions
from stack.launch.spec import load_launch
from stack.security.keys import init_keys

ROOT = Path(__file__).resolve().parents[2]
TWO_HOSTS = ROOT / "scenarios/launch/two_hosts.yaml"
HUB = "tcp/127.0.0.1:7999"
ROUTER = "tcp/127.0.0.1:7450"


def _launch(tmp_path: Path, extra: str = "") -> Path:
    p = tmp_path / "g.yaml"
    p.write_text(
        "nodes:\n"
        "  - {name: rover, type: rover}\n"
        f"  - {{name: planner, type: planner, zenoh: {{mode: client, connect: [{ROUTER}]}}}}\n"
        f"  - {{name: controller, type: controller, zenoh: {{connect: [{ROUTER}]}}}}\n"
        f"record: {{path: x.mcap, zenoh: {{mode: client, connect: [{ROUTER}]}}}}\n" + extra)
    return p


def _flag(args: list[str], name: str) -> list[str]:
    return [args[i + 1] for i, a in enumerate(args) if a == name]


def test_placed_nodes_connect_to_their_router_only(tmp_path: Path) -> None:
    s = graph_sessions(load_launch(_launch(tmp_path)), HUB, None, environ={})
    rover, planner = s.args("rover"), s.args("planner")
    assert _flag(rover, "--connect") == [HUB] and _flag(rover, "--mode") == ["peer"]
    assert _flag(planner, "--connect") == [ROUTER] and _flag(planner, "--mode") == ["client"]
    assert _flag(planner, "--listen") == []  # a client accepts no link
    # without a mode of its own a placed node takes the file's (peer, listening)
    controller = s.args("controller")
    assert _flag(controller, "--connect") == [ROUTER] and _flag(controller, "--mode") == ["peer"]
    assert _flag(controller, "--listen") == ["tcp/127.0.0.1:0"]
    assert _flag(s.args("recorder"), "--connect") == [ROUTER]


def test_a_bad_placement_endpoint_fails_before_anything_starts(tmp_path: Path) -> None:
    p = tmp_path / "g.yaml"
    p.write_text("nodes: [{name: rover, type: rover, zenoh: {connect: [nonsense]}}]\n")
    with pytest.raises(ConfigError, match="--connect"):
        graph_sessions(load_launch(p), HUB, None, environ={})


def test_an_unknown_placement_key_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "g.yaml"
    p.write_text("nodes: [{name: rover, type: rover, zenoh: {listen: [tcp/127.0.0.1:0]}}]\n")
    with pytest.raises(ConfigError, match=r"nodes\[0\]\.zenoh\.listen: unknown key"):
        load_launch(p)


def _keys(tmp_path: Path) -> Path:
    init_keys(tmp_path / "keys", ["launch", "recorder", "tools", "sensor_sim", "rover",
                                  "planner", "controller"])
    return tmp_path / "keys"


def test_secured_placement_is_tls_to_the_router(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    launch = load_launch(TWO_HOSTS, {"secure": "true", "keys": str(_keys(tmp_path)),
                                     "router_a": "tcp/127.0.0.1:7450",
                                     "router_b": "tcp/127.0.0.1:7451"})
    s = graph_sessions(launch, HUB, plan_graph(launch), environ={})
    try:
        def connect(name: str) -> list[str]:
            conf = zenoh.Config.from_json5(Path(s.args(name)[1]).read_text())
            return list(json.loads(conf.get_json("connect/endpoints")))

        assert connect("rover") == connect("sensor_sim") == ["tls/127.0.0.1:7450"]
        assert connect("planner") == connect("recorder") == ["tls/127.0.0.1:7451"]
        hub = s.hub_config  # the launcher's hub joins router B
        assert list(json.loads(hub.get_json("connect/endpoints"))) == ["tls/127.0.0.1:7451"]
    finally:
        s.close()


def test_access_control_behind_routers_is_the_routers(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every node behind a router: the sessions hold no rules, the routers hold them."""
    monkeypatch.chdir(ROOT)
    p = tmp_path / "g.yaml"
    p.write_text(f"include: [{{file: {TWO_HOSTS}}}]\n"
                 f"security: {{enabled: true, keys: {_keys(tmp_path)}}}\n")
    launch = load_launch(p)
    planned = plan_graph(launch)
    s = graph_sessions(launch, HUB, planned, environ={})
    try:
        for name in ("rover", "planner"):
            conf = zenoh.Config.from_json5(Path(s.args(name)[1]).read_text())
            assert json.loads(conf.get_json("access_control/enabled")) is False
    finally:
        s.close()
    rules = router_access(router_policy([TWO_HOSTS]), ["router_b"])
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(rules))  # Zenoh takes them
    planner = next(r for r in rules["rules"] if r["id"] == "planner/put")
    assert "antfield/demo/cmd_vel" not in planner["key_exprs"]
    assert {"id": "router_b", "cert_common_names": ["router_b"]} in rules["subjects"]
    with pytest.raises(ConfigError, match="--trust planner: that is a subject of the graph"):
        router_access(router_policy([TWO_HOSTS]), ["planner"])


def test_access_control_with_a_node_not_behind_a_router_is_one_clear_error(
        tmp_path: Path) -> None:
    keys = _keys(tmp_path)
    launch = load_launch(_launch(tmp_path, f"security: {{enabled: true, keys: {keys}}}\n"))
    with pytest.raises(ConfigError, match=r"needs every node behind one, and rover is not"):
        graph_sessions(launch, HUB, [], environ={})  # refused before the rules are made
