"""Supervision with real child processes: respawn, required nodes, escalation, no orphans."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from stack.launch.spec import Respawn
from stack.launch.supervisor import Event, ProcessSpec, Supervisor
from tests.helpers.procs import alive

PY = sys.executable




def _wait_until(cond: object, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(0.02)
    return False


def test_on_failure_respawns_up_to_the_limit_then_required_stops_graph() -> None:
    events: list[Event] = []
    out = io.StringIO()
    sup = Supervisor(
        [
            ProcessSpec("flaky", [PY, "-c", "print('hello'); raise SystemExit(3)"],
                        respawn=Respawn(policy="on-failure", max_restarts=2, delay_s=0.01),
                        required=True),
            ProcessSpec("steady", [PY, "-c", "import time; time.sleep(30)"]),
        ],
        on_event=events.append,
        out=out,
        colour=False,
    )
    result = threading.Thread(target=lambda: setattr(sup, "result", sup.run()))
    result.start()
    result.join(timeout=20)
    assert not result.is_alive()
    outcome = sup.result  # type: ignore[attr-defined]
    assert outcome.restarts["flaky"] == 2
    assert outcome.returncodes["flaky"] == 3
    assert "required node flaky exited with code 3" in outcome.reason
    assert [e.kind for e in events if e.node == "flaky"].count("started") == 3
    assert out.getvalue().count("[flaky ] hello") == 3
    assert outcome.returncodes["steady"] is not None  # stopped, not left running


def test_shutdown_escalates_to_sigkill_for_a_node_that_ignores_signals() -> None:
    script = ("import signal, time, sys\n"
              "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
              "signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
              "print('ready', flush=True)\n"
              "time.sleep(60)\n")
    ready = threading.Event()
    sup = Supervisor([ProcessSpec("stubborn", [PY, "-c", script])],
                     on_line=lambda n, k, line: ready.set() if line == "ready" else None,
                     out=io.StringIO(), sigint_timeout_s=0.3, sigterm_timeout_s=0.3)
    t = threading.Thread(target=sup.run)
    t.start()
    assert ready.wait(10)
    pid = sup.pids()["stubborn"]
    assert pid is not None
    t0 = time.monotonic()
    sup.request_stop("test")
    t.join(timeout=10)
    assert not t.is_alive()
    assert time.monotonic() - t0 < 2.0
    assert not alive(pid)
    assert any(e.kind == "killed" for e in sup.events)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")
def test_children_die_when_the_launcher_is_killed(tmp_path: Path) -> None:
    pidfile = tmp_path / "child.pid"
    child = tmp_path / "child.py"
    child.write_text(f"import os, time\nopen({str(pidfile)!r}, 'w').write(str(os.getpid()))\n"
                     "time.sleep(60)\n")
    launcher = (
        "from stack.launch.supervisor import ProcessSpec, Supervisor\n"
        f"Supervisor([ProcessSpec('sleeper', [{PY!r}, {str(child)!r}])]).run()\n"
    )
    proc = subprocess.Popen([PY, "-c", launcher], cwd=Path(__file__).resolve().parents[2],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        assert _wait_until(lambda: pidfile.exists() and pidfile.read_text().strip(), 15)
        child = int(pidfile.read_text())
        assert alive(child)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
        assert _wait_until(lambda: not alive(child), 5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if pidfile.exists() and pidfile.read_text().strip():
            try:
                os.kill(int(pidfile.read_text()), signal.SIGKILL)
            except ProcessLookupError:
                pass


class _ClosedPipe(io.StringIO):
    """A stdout whose reader has gone (``antfield launch ... | head``)."""

    def write(self, s: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_stdout_does_not_stop_supervision() -> None:
    """The launcher's status thread writes through write_line: an exception there once
    killed the thread that ends the graph when the mission is over."""
    quiet = Supervisor([], out=_ClosedPipe(), colour=False)
    quiet.write_line("status", "mission driving")
    quiet.write_line("status", "mission reached")  # dropped, not raised
    sup = Supervisor(
        [ProcessSpec("talker", [PY, "-c", "print('a'); print('b'); raise SystemExit(4)"],
                     required=True)],
        out=_ClosedPipe(), colour=False,
    )
    outcome = sup.run()
    assert outcome.returncodes["talker"] == 4
    assert "required node talker exited with code 4" in outcome.reason
