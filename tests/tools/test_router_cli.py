"""``antfield router``: a Zenoh router a client joins, that says where it listens and each
link, stops cleanly on SIGINT, and refuses bad input in one line with exit 2."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import zenoh

from stack.transport.config import TransportConfig
from stack.transport.hubs import HUBS_ENV
from tests.helpers.procs import free_port, wait_until
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_help_explains_the_two_host_set_up(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["router", "--help"]) == 0
    out = capsys.readouterr().out
    assert "host B:  antfield router --listen tcp/0.0.0.0:7447 --connect tcp/10.0.0.1:7447" in out
    assert "zenoh: {mode: client, connect: [tcp/127.0.0.1:7447]}" in out


@pytest.mark.parametrize(("argv", "says"), [
    (["--mode", "client"], "a router's mode is router"),
    (["--keys", "/nonexistent/keys"], "/nonexistent/keys"),
    (["--listen", "nonsense"], "--listen"),
    (["--cfg", "listen/endpoints:[]"], "no listen and no connect endpoint"),
    (["--launch", "scenarios/launch/two_hosts.yaml"], "access control needs --keys DIR"),
    (["--keys", "k", "--trust", "router_b"], "give the graph's --launch FILE too"),
])
def test_bad_input_is_one_line_and_exit_2(argv: list[str], says: str,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["router", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and says in err, err


def test_a_taken_port_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert main(["router", "--listen", f"tcp/127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot open on tcp/127.0.0.1:" in err, err


def test_a_client_joins_it_and_sigint_stops_it(tmp_path: Path) -> None:
    port = free_port()
    env = {**os.environ, HUBS_ENV: str(tmp_path / "runtime")}
    env.pop("ZENOH_CONFIG", None)
    proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "router", "--listen",
                             f"tcp/127.0.0.1:{port}"], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, process_group=0)
    lines: list[str] = []
    assert proc.stdout is not None
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout or []), daemon=True)
    reader.start()
    try:
        wait_until(lambda: any(" listening on " in line for line in lines), 15.0)
        zid = lines[0].split()[1]
        assert lines[0].startswith(f"router {zid} listening on tcp/127.0.0.1:{port}")
        client = zenoh.open(TransportConfig(mode="client",
                                            connect=(f"tcp/127.0.0.1:{port}",)).to_zenoh())
        try:
            assert [str(z) for z in client.info.routers_zid()] == [zid]
            me = str(client.info.zid())
            wait_until(lambda: any(f"linked client {me}" in line for line in lines), 10.0)
        finally:
            client.close()
        wait_until(lambda: any(f"lost link to client {me}" in line for line in lines), 10.0)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    reader.join(5)
    assert lines[-1].strip() == "router stopped", lines
    assert all("Traceback" not in line for line in lines), lines
