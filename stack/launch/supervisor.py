"""Start, supervise and stop a graph of node processes.

Each node is its own OS process in its own process group, so a terminal's Ctrl-C
reaches only the launcher, which then stops the nodes in order: SIGINT, then SIGTERM,
then SIGKILL after timeouts. Every child also gets ``PR_SET_PDEATHSIG`` (Linux), so
it is killed even when the launcher itself is SIGKILLed: no orphans.

Output lines of every node are prefixed with its name (coloured on a terminal) and
handed to ``on_line`` as well, so the recorder can keep them as logs.

With a :class:`~stack.launch.prefork.Prefork` template, ``python -m MODULE`` nodes are
forked from it instead of exec'd (same process group, pipes and death signal; the
template reaps them and reports their exit codes); anything else is exec'd.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Literal

from stack.launch.prefork import ForkedProcess, Prefork, child_setup, module_of
from stack.launch.spec import Respawn

COLOURS = ("\033[36m", "\033[33m", "\033[35m", "\033[32m", "\033[34m", "\033[91m", "\033[96m")
RESET = "\033[0m"
ChildProcess = subprocess.Popen[bytes] | ForkedProcess


@dataclass(frozen=True)
class ProcessSpec:
    """One process to run: name, argv, extra environment, policies."""

    name: str
    argv: Sequence[str]
    env: dict[str, str] = field(default_factory=dict)
    respawn: Respawn = field(default_factory=Respawn)
    required: bool = False
    nice: int = 0
    realtime: int = 0


@dataclass(frozen=True)
class Event:
    """Something the supervisor did or saw, for the status line and the recording."""

    t: float
    node: str
    kind: Literal["started", "exited", "restarting", "gave_up", "stopping", "killed"]
    detail: str = ""
    pid: int | None = None
    returncode: int | None = None


@dataclass
class _Child:
    spec: ProcessSpec
    proc: ChildProcess | None = None
    restarts: int = 0
    restart_at: float | None = None
    done: bool = False
    readers: list[threading.Thread] = field(default_factory=list)


@dataclass(frozen=True)
class Outcome:
    """Why the graph stopped and what each node's last exit code was."""

    reason: str
    stopped_by: str
    returncodes: dict[str, int | None]
    restarts: dict[str, int]


class Supervisor:
    """Runs processes, restarts them per policy and stops them all on request."""

    def __init__(
        self,
        processes: Sequence[ProcessSpec],
        *,
        on_line: Callable[[str, str, str], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
        out: IO[str] | None = None,
        colour: bool | None = None,
        sigint_timeout_s: float = 1.0,
        sigterm_timeout_s: float = 0.5,
        poll_s: float = 0.02,
        prefork: Prefork | None = None,
        prefork_timeout_s: float = 10.0,
    ) -> None:
        self._children = [_Child(p) for p in processes]
        self._on_line = on_line
        self._on_event = on_event
        self._out: IO[str] | None = out or sys.stdout
        self._colour = self._out.isatty() if colour is None else colour
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._stop_reason = ""
        self._stopped_by = ""
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self.poll_s = poll_s
        self._width = max((len(p.name) for p in processes), default=4)
        names = [p.name for p in processes]
        self._colours = dict(zip(names, itertools.cycle(COLOURS), strict=False))
        self.events: list[Event] = []
        self.prefork = prefork
        self.prefork_timeout_s = prefork_timeout_s

    # --- public -----------------------------------------------------------------------------
    def pids(self) -> dict[str, int | None]:
        """The current PID of each node (None while it is not running)."""
        return {c.spec.name: (c.proc.pid if c.proc and c.proc.poll() is None else None)
                for c in self._children}

    def request_stop(self, reason: str, by: str = "request") -> None:
        """Ask the run loop to stop every node (safe from signal handlers and threads)."""
        if not self._stop.is_set():
            self._stop_reason, self._stopped_by = reason, by
            self._stop.set()

    def run(self) -> Outcome:
        """Start everything, supervise until a stop is requested or a required node ends,
        then stop all nodes. Returns why it stopped."""
        if self.prefork is not None and not self.prefork.wait_ready(self.prefork_timeout_s):
            detail = "; ".join(self.prefork.stderr_lines[-2:]) or "not ready"
            self.write_line("launch", f"prefork template unavailable ({detail}): exec'ing nodes")
            self.prefork = None
        for child in self._children:
            self._start(child)
        try:
            while not self._stop.wait(self.poll_s):
                self._supervise()
        finally:
            self.shutdown()
        return Outcome(
            reason=self._stop_reason,
            stopped_by=self._stopped_by,
            returncodes={c.spec.name: (c.proc.returncode if c.proc else None)
                         for c in self._children},
            restarts={c.spec.name: c.restarts for c in self._children},
        )

    def shutdown(self) -> None:
        """SIGINT every running node, then SIGTERM, then SIGKILL, each after a timeout."""
        running = [c for c in self._children if c.proc and c.proc.poll() is None]
        for c in running:
            self._event(c.spec.name, "stopping", "SIGINT", c.proc)
            self._signal(c, signal.SIGINT)
        for sig, timeout in ((signal.SIGTERM, self.sigint_timeout_s),
                             (signal.SIGKILL, self.sigterm_timeout_s)):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in running
                                                      if c.proc):
                time.sleep(0.01)
            for c in running:
                if c.proc and c.proc.poll() is None:
                    self._event(c.spec.name, "killed" if sig == signal.SIGKILL else "stopping",
                                sig.name, c.proc)
                    self._signal(c, sig)
        for c in running:
            if c.proc:
                c.proc.wait()
        for c in self._children:
            if c.proc:
                self._signal(c, signal.SIGKILL)  # anything the node itself left in its group
            for t in c.readers:
                t.join(timeout=0.5)

    # --- internals ----------------------------------------------------------------------------
    def _signal(self, c: _Child, sig: signal.Signals) -> None:
        if c.proc is None:
            return
        try:
            os.killpg(c.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def _event(self, node: str, kind: Literal["started", "exited", "restarting", "gave_up",
               "stopping", "killed"], detail: str = "",
               proc: ChildProcess | None = None) -> None:
        ev = Event(time.time(), node, kind, detail, proc.pid if proc else None,
                   proc.returncode if proc else None)
        self.events.append(ev)
        if self._on_event:
            self._on_event(ev)

    def _start(self, child: _Child) -> None:
        env = {**os.environ, **child.spec.env, "PYTHONUNBUFFERED": "1"}
        nice, realtime = child.spec.nice, child.spec.realtime
        forked = (self.prefork.spawn(child.spec.argv, env, nice=nice, realtime=realtime)
                  if self.prefork else None)
        if self.prefork is not None and forked is None and module_of(child.spec.argv):
            why = self.prefork.error or "the template is gone"
            self.write_line("launch", f"{child.spec.name}: not forked ({why}); exec'ing it")
        child.proc = forked or subprocess.Popen(
            list(child.spec.argv),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            process_group=0,
            preexec_fn=(lambda: child_setup(nice, realtime)),
        )
        child.restart_at = None
        child.readers = [
            threading.Thread(target=self._pump, args=(child.spec.name, s, kind), daemon=True)
            for s, kind in ((child.proc.stdout, "stdout"), (child.proc.stderr, "stderr"))
        ]
        for t in child.readers:
            t.start()
        module = module_of(child.spec.argv)
        what = f"python -m {module}" if module else " ".join(child.spec.argv[:2])
        self._event(child.spec.name, "started",
                    f"pid {child.proc.pid}{', forked' if forked else ''}: {what}", child.proc)

    def _pump(self, name: str, stream: IO[bytes] | None, kind: str) -> None:
        if stream is None:
            return
        for raw in iter(stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self.write_line(name, line)
            if self._on_line:
                self._on_line(name, kind, line)
        stream.close()

    def write_line(self, name: str, line: str) -> None:
        """Print one line prefixed by the node name."""
        prefix = f"[{name:<{self._width}}]"
        if self._colour:
            prefix = f"{self._colours.get(name, '')}{prefix}{RESET}"
        with self._lock:
            if self._out is None:
                return
            try:
                self._out.write(f"{prefix} {line}\n")
                self._out.flush()
            except (BrokenPipeError, ValueError):
                # the reader went away (``antfield launch ... | head``): keep supervising
                self._out = None

    def _supervise(self) -> None:
        now = time.monotonic()
        for c in self._children:
            if c.done or c.proc is None:
                continue
            if c.restart_at is not None:
                if now >= c.restart_at:
                    self._start(c)
                continue
            rc = c.proc.poll()
            if rc is None:
                continue
            self._event(c.spec.name, "exited", f"exit code {rc}", c.proc)
            pol = c.spec.respawn
            wants = pol.policy == "always" or (pol.policy == "on-failure" and rc != 0)
            if wants and c.restarts < pol.max_restarts:
                delay = pol.delay_for(c.restarts)
                c.restarts += 1
                c.restart_at = now + delay
                self._event(c.spec.name, "restarting",
                            f"restart {c.restarts}/{pol.max_restarts} in {delay:.2f} s", c.proc)
                continue
            if wants:
                self._event(c.spec.name, "gave_up", f"{pol.max_restarts} restarts used", c.proc)
            c.done = True
            if c.spec.required:
                self.request_stop(f"required node {c.spec.name} exited with code {rc}",
                                  c.spec.name)
        if all(c.done for c in self._children):
            self.request_stop("every node exited", "all")
