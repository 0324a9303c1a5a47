"""A graph whose hub could not take 7447 is still found: the port reservation reuses a
port left in TIME_WAIT by a killed launcher, and a running launcher's hub file makes
tools connect to it without --connect."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from stack.launch.run import reserve_port
from stack.transport.config import HUB_ENDPOINT, TransportConfig, transport_config_from_argv
from stack.transport.hubs import HUBS_ENV, register_hub, running_hubs, unregister_hub
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port

ROOT = Path(__file__).resolve().parents[2]


def _time_wait_port() -> int:
    """A loopback port whose server side closed first: it sits in TIME_WAIT. The server
    sets SO_REUSEADDR as Zenoh's listener does (a TIME_WAIT socket keeps its owner's
    setting, and the kernel lets a new bind reuse only such a one)."""
    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = int(server.getsockname()[1])
    client = socket.create_connection(("127.0.0.1", port), timeout=5)
    conn, _ = server.accept()
    conn.close()  # the server side closes first: its end goes to TIME_WAIT
    client.recv(1)
    client.close()
    server.close()
    return port


def test_a_port_in_time_wait_is_reserved_again() -> None:
    port = _time_wait_port()
    plain = socket.socket()
    with pytest.raises(OSError):
        plain.bind(("127.0.0.1", port))  # what the old reservation did
    plain.close()
    reserved = reserve_port(port)
    try:
        assert reserved.getsockname()[1] == port
    finally:
        reserved.close()


def test_a_port_with_a_live_listener_is_not_taken() -> None:
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    port = int(busy.getsockname()[1])
    try:
        reserved = reserve_port(port)
        assert reserved.getsockname()[1] != port
        reserved.close()
    finally:
        busy.close()


def test_tools_connect_to_the_only_running_hub_and_never_to_two(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(HUBS_ENV, str(tmp_path))
    assert transport_config_from_argv([]).connect is None
    mine = register_hub("tcp/127.0.0.1:5555", "demo")
    dead = tmp_path / "hub-999999.json"  # a killed launcher's file: no such process
    dead.write_text(json.dumps({"endpoint": "tcp/127.0.0.1:6666", "namespace": "x",
                                "pid": 999_999}))
    assert [h.endpoint for h in running_hubs()] == ["tcp/127.0.0.1:5555"]
    assert not dead.exists()
    assert transport_config_from_argv([]).connect == ("tcp/127.0.0.1:5555",)
    # a second graph: connecting to both would join them into one, so the default stays
    other = tmp_path / "hub-1.json"
    other.write_text(json.dumps({"endpoint": "tcp/127.0.0.1:7777", "namespace": "y",
                                 "pid": 1}))  # pid 1 is alive
    assert transport_config_from_argv([]).connect is None
    assert transport_config_from_argv([]).endpoints()[0] == (HUB_ENDPOINT,)
    other.unlink()
    # an explicit --connect wins
    assert transport_config_from_argv(["--connect", "tcp/127.0.0.1:1"]).connect == (
        "tcp/127.0.0.1:1",)
    unregister_hub(mine)
    assert running_hubs() == []


def test_graph_finds_a_hub_off_7447_without_being_told(tmp_path: Path) -> None:
    port = free_port()
    hub = f"tcp/127.0.0.1:{port}"
    env = {**os.environ, HUBS_ENV: str(tmp_path)}
    with ZenohBus(TransportConfig(listen=(hub,), connect=()), namespace="found") as bus:
        token = bus.declare_node("lonely_node")
        os.environ[HUBS_ENV] = str(tmp_path)
        try:
            path = register_hub(hub, "found")
        finally:
            del os.environ[HUBS_ENV]
        try:
            out = subprocess.run(
                [sys.executable, "-m", "tools.cli", "graph", "--timeout", "2"],
                cwd=ROOT, env=env, capture_output=True, text=True, timeout=60,
            )
        finally:
            token.close()
            unregister_hub(path)
    assert out.returncode == 0, out.stderr
    assert "lonely_node" in out.stdout
