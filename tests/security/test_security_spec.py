"""The launch file's ``security:`` section: off by default, checked before anything
starts (a key folder, a mechanism, access control only with TLS), and a secured graph
whose keys are missing is one line naming the command that makes them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.launch.graph import plan_graph
from stack.launch.sessions import graph_sessions
from stack.launch.spec import load_launch
from stack.security.keys import init_keys
from stack.transport.hubs import HUBS_ENV

ROOT = Path(__file__).resolve().parents[2]


def _launch(tmp_path: Path, security: str) -> Path:
    p = tmp_path / "g.yaml"
    p.write_text("nodes: [{name: rover, type: rover, optional_inputs: [cmd_vel]}]\n"
                 f"security: {security}\n")
    return p


def test_security_is_off_by_default() -> None:
    launch = load_launch(ROOT / "scenarios/launch/demo.yaml")
    assert launch.spec.security.enabled is False


@pytest.mark.parametrize(("security", "message"), [
    ("{enabled: true}", "names no key folder"),
    ("{enabled: true, keys: k, tls: false, usrpwd: false}", "neither tls nor usrpwd"),
    ("{enabled: true, keys: k, tls: false}", "access_control needs tls"),
    ("{enabled: true, keys: k, kerberos: true}", "unknown key"),
])
def test_incoherent_security_sections_are_refused(
        tmp_path: Path, security: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_launch(_launch(tmp_path, security))


def test_a_node_without_keys_is_refused_before_anything_starts(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, ["launch", "recorder", "tools"])  # no certificate for the rover
    launch = load_launch(_launch(tmp_path, f"{{enabled: true, keys: {keys}}}"))
    with pytest.raises(ConfigError, match=r"no certificate for 'rover'.*antfield keys init"):
        graph_sessions(launch, "tcp/127.0.0.1:7999", plan_graph(launch))


def test_each_session_file_is_private_and_removed_with_the_graph(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    init_keys(keys, ["launch", "recorder", "tools", "rover"])
    launch = load_launch(_launch(tmp_path, f"{{enabled: true, keys: {keys}}}"))
    sessions = graph_sessions(launch, "tcp/127.0.0.1:7999", plan_graph(launch))
    folder = sessions.private_dir
    assert folder is not None and (folder.stat().st_mode & 0o777) == 0o700
    rover = Path(sessions.args("rover")[1])
    assert (rover.stat().st_mode & 0o777) == 0o600
    assert sessions.hub_endpoint == "tls/127.0.0.1:7999"
    assert "--connect" not in sessions.args("rover")  # the endpoint is in the file
    with pytest.raises(ConfigError, match="no session configuration"):
        sessions.args("intruder")
    sessions.close()
    assert not folder.exists()


def test_launch_of_a_secured_graph_without_keys_exits_2(tmp_path: Path) -> None:
    env = {**os.environ, HUBS_ENV: str(tmp_path / "runtime")}
    done = subprocess.run(
        [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo_secure.yaml",
         f"keys:={tmp_path / 'none'}", "--quiet", "--no-record", "--out", str(tmp_path / "o")],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "antfield keys init" in lines[0], done.stderr
    assert not (tmp_path / "o").exists()


def test_nodes_as_routers_are_refused(tmp_path: Path) -> None:
    p = tmp_path / "r.yaml"
    p.write_text("nodes: [{name: rover, type: rover, optional_inputs: [cmd_vel]}]\n"
                 "zenoh: {mode: router}\n")
    with pytest.raises(ConfigError, match=r"zenoh.mode: router: the nodes of a graph"):
        graph_sessions(load_launch(p), "tcp/127.0.0.1:7999", None, environ={})
