"""The prefork template: forked nodes run their module as ``__main__`` with their own
argv, environment, pipes, PID and process group, share what the template imported,
report their exit codes, and die with the template and with the launcher."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from stack.launch.prefork import Prefork
from stack.launch.spec import Respawn
from stack.launch.supervisor import Event, ProcessSpec, Supervisor
from tests.helpers.procs import alive, wait_until

PY = sys.executable
CHILD = "tests.helpers.prefork_child"
ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="PR_SET_PDEATHSIG and SCM_RIGHTS on Linux")


@pytest.fixture()
def template() -> object:
    pf = Prefork(["numpy", CHILD], warm=False)
    assert pf.wait_ready(30), pf.stderr_lines
    yield pf
    pf.close()
    assert not alive(pf.pid)


def test_a_forked_child_runs_its_module_as_main_with_its_own_process(
        template: Prefork, tmp_path: Path) -> None:
    env = {**os.environ, "AF_PREFORK_TEST": "seen"}
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        child = template.spawn([PY, "-m", CHILD, "exit", "7"], env)
    finally:
        os.chdir(cwd)
    assert child is not None, template.error
    assert child.stdout is not None and child.stderr is not None
    info = json.loads(child.stdout.readline())
    assert child.wait(10) == 7
    assert child.poll() == 7
    assert info["name"] == "__main__"
    assert info["argv"] == ["exit", "7"]
    assert info["env"] == "seen"
    assert info["pid"] == child.pid
    assert info["pgid"] == child.pid, "its own process group, so killpg reaches only it"
    assert info["ppid"] == template.pid
    assert info["numpy_preloaded"], "the child starts with what the template imported"
    assert info["cwd"] == str(tmp_path)
    assert child.stderr.readline() == b"to stderr\n"


def test_a_signalled_child_reports_the_signal_and_the_template_death_kills_children(
        template: Prefork) -> None:
    a = template.spawn([PY, "-m", CHILD, "sleep", "0"], dict(os.environ))
    b = template.spawn([PY, "-m", CHILD, "sleep", "0"], dict(os.environ))
    assert a is not None and b is not None and a.stdout is not None and b.stdout is not None
    a.stdout.readline()
    b.stdout.readline()
    os.killpg(a.pid, signal.SIGKILL)
    assert a.wait(10) == -signal.SIGKILL
    assert alive(b.pid)
    os.kill(template.pid, signal.SIGKILL)
    assert b.wait(10) == -signal.SIGKILL
    wait_until(lambda: not alive(b.pid), 5)
    assert template.spawn([PY, "-m", CHILD, "exit", "0"], dict(os.environ)) is None


def test_a_respawn_after_the_template_died_is_execd_and_says_so(template: Prefork) -> None:
    out = io.StringIO()
    killed: list[int] = []

    def on_event(ev: Event) -> None:
        if ev.kind == "exited" and not killed:  # the first run ended: now the template dies
            killed.append(template.pid)
            os.kill(template.pid, signal.SIGKILL)
            wait_until(lambda: not template.alive, 5)

    sup = Supervisor(
        [ProcessSpec("flaky", [PY, "-m", CHILD, "exit", "3"], required=True,
                     respawn=Respawn(policy="on-failure", max_restarts=1, delay_s=0.01))],
        on_event=on_event, out=out, colour=False, prefork=template,
    )
    outcome = sup.run()
    assert outcome.restarts["flaky"] == 1 and outcome.returncodes["flaky"] == 3
    started = [e.detail for e in sup.events if e.kind == "started"]
    assert "forked" in started[0] and "forked" not in started[1], started
    assert "flaky: not forked" in out.getvalue()


def test_what_the_template_cannot_run_is_left_to_exec(template: Prefork) -> None:
    assert template.spawn([PY, "-c", "pass"], dict(os.environ)) is None
    assert template.spawn(["/bin/true"], dict(os.environ)) is None


def test_fork_mode_refuses_a_threaded_caller() -> None:
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        with pytest.raises(RuntimeError, match="single-threaded"):
            Prefork([CHILD], fork=True, warm=False)
    finally:
        stop.set()
        t.join()


def test_the_supervisor_forks_respawns_and_reports_exit_codes(template: Prefork) -> None:
    events: list[Event] = []
    out = io.StringIO()
    sup = Supervisor(
        [ProcessSpec("flaky", [PY, "-m", CHILD, "exit", "3"],
                     respawn=Respawn(policy="on-failure", max_restarts=1, delay_s=0.01),
                     required=True),
         ProcessSpec("execd", [PY, "-c", "import time; time.sleep(30)"])],
        on_event=events.append, out=out, colour=False, prefork=template,
    )
    outcome = sup.run()
    assert outcome.returncodes["flaky"] == 3
    assert outcome.restarts["flaky"] == 1
    started = [e.detail for e in events if e.kind == "started"]
    assert sum("forked" in d for d in started) == 2, started
    assert sum("forked" not in d for d in started) == 1, started
    assert out.getvalue().count("[flaky] to stderr") == 2
    assert outcome.returncodes["execd"] is not None


def test_no_orphans_when_the_launcher_is_killed(tmp_path: Path) -> None:
    """A launcher that forked its template (fork=True) and a node from it is SIGKILLed:
    the template dies with it and the node with the template."""
    pids = tmp_path / "pids"
    script = (
        "import json, os, sys, time\n"
        "from stack.launch.prefork import Prefork\n"
        f"pf = Prefork([{CHILD!r}], fork=True, warm=False)\n"
        "assert pf.wait_ready(30)\n"
        f"c = pf.spawn([sys.executable, '-m', {CHILD!r}, 'sleep', '0'], dict(os.environ))\n"
        "c.stdout.readline()\n"
        f"open({str(pids)!r}, 'w').write(json.dumps([pf.pid, c.pid]))\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([PY, "-c", script], cwd=ROOT, stdout=subprocess.DEVNULL)
    victims: list[int] = []
    try:
        wait_until(lambda: pids.exists() and bool(pids.read_text()), 30)
        victims = json.loads(pids.read_text())
        assert all(alive(p) for p in victims)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=5)
        wait_until(lambda: not any(alive(p) for p in victims), 5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for p in victims:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_a_forked_child_shows_its_own_command_line(template: Prefork) -> None:
    """ps, top and pgrep -f see the node, not the command line of the launcher it was
    forked from."""
    child = template.spawn([PY, "-m", CHILD, "sleep", "0"], dict(os.environ))
    assert child is not None and child.stdout is not None
    child.stdout.readline()
    try:
        cmdline = Path(f"/proc/{child.pid}/cmdline").read_bytes().replace(b"\0", b" ")
        assert cmdline.strip() == f"{PY} -m {CHILD} sleep 0".encode()
        title = Path(f"/proc/{template.pid}/cmdline").read_bytes()
        assert title.startswith(b"antfield prefork template")
    finally:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait(10)


def test_nodes_take_their_niceness_forked_or_execd(template: Prefork) -> None:
    """A launch file's ``nice: 5`` lowers a node's priority the same way whether the
    node is forked from the template or exec'd."""
    base = os.nice(0)
    probe = "import os; print(os.nice(0))"
    lines: dict[str, str] = {}

    def first_stdout(node: str, kind: str, line: str) -> None:
        if kind == "stdout":
            lines.setdefault(node, line)

    sup = Supervisor(
        [ProcessSpec("forked", [PY, "-m", CHILD, "exit", "0"], nice=5),
         ProcessSpec("execd", [PY, "-c", probe], nice=3)],
        on_line=first_stdout,
        out=io.StringIO(), colour=False, prefork=template,
    )
    sup.run()
    assert int(lines["execd"]) == base + 3
    forked = json.loads(lines["forked"])
    assert forked["nice"] == base + 5


def _may_use_fifo() -> bool:
    """Whether a child of this process may take SCHED_FIFO (root, or an RLIMIT_RTPRIO)."""
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([PY, "-c", probe], capture_output=True, timeout=30).returncode == 0


def test_realtime_nodes_run_fifo_forked_or_execd_threads_included(template: Prefork) -> None:
    """``realtime: 10`` puts a node under SCHED_FIFO at priority 10, forked or exec'd, and
    threads it starts afterwards (Zenoh's) inherit it; where the privilege is missing
    the node says so on stderr and runs at normal priority instead of failing."""
    probe = ("import os, threading, json\n"
             "out = []\n"
             "t = threading.Thread(target=lambda: out.append(os.sched_getscheduler(0)))\n"
             "t.start(); t.join()\n"
             "print(json.dumps([os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,"
             " out[0]]))\n")
    lines: dict[str, list[str]] = {}

    def collect(node: str, kind: str, line: str) -> None:
        lines.setdefault(f"{node}.{kind}", []).append(line)

    sup = Supervisor(
        [ProcessSpec("forked", [PY, "-m", CHILD, "exit", "0"], realtime=10),
         ProcessSpec("execd", [PY, "-c", probe], realtime=10),
         ProcessSpec("normal", [PY, "-m", CHILD, "exit", "0"])],
        on_line=collect, out=io.StringIO(), colour=False, prefork=template,
    )
    sup.run()
    forked = json.loads(lines["forked.stdout"][0])
    execd = json.loads(lines["execd.stdout"][0])
    assert json.loads(lines["normal.stdout"][0])["sched"] == [os.SCHED_OTHER, 0]
    if _may_use_fifo():
        assert forked["sched"] == [os.SCHED_FIFO, 10]
        assert execd == [os.SCHED_FIFO, 10, os.SCHED_FIFO]
    else:
        assert forked["sched"] == [os.SCHED_OTHER, 0]
        assert execd[:2] == [os.SCHED_OTHER, 0]
        for node in ("forked", "execd"):
            assert any("cannot run at realtime priority 10" in ln
                       for ln in lines[f"{node}.stderr"])


def test_a_refused_realtime_priority_is_a_warning_not_a_failure() -> None:
    """Without the privilege (here: root dropping to nobody, whose RLIMIT_RTPRIO is 0)
    ``set_realtime`` warns with the priority and the reason, and the process goes on."""
    code = ("import os, sys\n"
            "from stack.launch.prefork import set_realtime\n"
            "if os.getuid() == 0:\n"
            "    os.setgid(65534); os.setuid(65534)\n"
            "set_realtime(20)\n"
            "print(os.sched_getscheduler(0))\n")
    done = subprocess.run([PY, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert int(done.stdout) == os.SCHED_OTHER
    assert "cannot run at realtime priority 20 (SCHED_FIFO): Operation not permitted" in (
        done.stderr)


def test_the_warm_up_compiles_every_kernel_a_mission_calls() -> None:
    """A kernel first called mid-mission compiles there, for seconds, while the node
    misses its period: after warm_kernels, 30 s of the dynamic scenario (moving discs,
    so the tracker and the speed chooser run) and a plan on map1 add no signature."""
    probe = (
        "import sys\n"
        "from numba.core.registry import CPUDispatcher\n"
        "import stack.nodes.controller, stack.nodes.planner, robot_sim.nodes.sensor_sim\n"
        "from stack.launch.prefork import warm_kernels\n"
        "def sigs():\n"
        "    return {f'{n}.{a}': len(o.signatures) for n, m in list(sys.modules.items())\n"
        "            if n.startswith(('stack', 'robot_sim'))\n"
        "            for a, o in vars(m).items() if isinstance(o, CPUDispatcher)}\n"
        "warm_kernels()\n"
        "before = sigs()\n"
        "from stack.maps.scenario import load_scenario\n"
        "from robot_sim.run import run_scenario\n"
        "run_scenario(load_scenario('scenarios/dynamic.yaml'), seed=1, max_time_s=30.0)\n"
        "after = sigs()\n"
        "print(sorted(k for k in after if after[k] > before.get(k, 0)))\n"
    )
    out = subprocess.run([PY, "-c", probe], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
