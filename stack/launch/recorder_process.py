"""The graph's recorder as a supervised child process of the launcher.

Started before every other node and stopped after them, so the first and the last
messages of the graph are in the file; it gets SIGTERM when the launcher dies (even by
SIGKILL) and then closes its file with a summary.

It is supervised like a node (:class:`GraphRecorder`): when it dies the launcher says so
at once (a ``launch/event`` and a line on stderr) and, by the ``record:`` section's
``respawn`` policy, starts a new recorder into the next split file of the same recording
(``NAME_001.mcap`` after ``NAME.mcap``, ``NAME_004.mcap`` after ``NAME_003.mcap``; same
``recording_id``). Once the new one is ready, the gap goes into its file's metadata as
``antfield.gap.<restart>`` (and into every later split file): when the old one died,
when the new one was started and ready, the old one's exit code and last file, and the
messages the launcher's monitor counted per topic meanwhile, which the recording lacks
(counted from the death, so the at most ``flush_interval`` of messages the dead recorder
had not written yet are not in it). With ``record: {required: true}`` the graph stops
instead. A recorder that exits 3 (its recording failed: a full disk) is not restarted.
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
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from stack.errors import ConfigError
from stack.launch.prefork import die_with_parent, set_nice
from stack.launch.spec import RecordSpec, ResolvedLaunch
from stack.launch.supervisor import Event
from stack.nodes.ready import RECORDER_FILE, RECORDER_READY

EXIT_RECORDING_FAILED = 3
"""The recorder's exit code when its recording failed (``stack.nodes.recorder``)."""
GAP_METADATA = "antfield.gap"
"""Metadata ``antfield.gap.<restart>``: a restarted recorder's gap (module doc)."""
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_PROBES = "_recorder_probe"


def _recorder_setup(nice: int) -> None:
    """In the recorder before exec: SIGTERM when the launcher dies (even by SIGKILL), so
    it writes the file's summary and exits instead of recording an empty graph."""
    die_with_parent(signal.SIGTERM)
    set_nice(nice)


def describe_exit(code: int | None) -> str:
    """``exit code 3``, ``killed by SIGKILL``."""
    if code is None:
        return "running"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-code).name}"
    return f"exit code {code}"


class RecorderProcess:
    """One recorder process: its output lines, the ready line's paths and the files it
    announced, metadata lines to its stdin."""

    def __init__(self, argv: list[str], nice: int) -> None:
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, process_group=0,
                                     preexec_fn=lambda: _recorder_setup(nice))
        self.started_ns = time.time_ns()
        self.path: str | None = None
        """The first file (from the ready line)."""
        self.base: str | None = None
        """What its split files are named after (from the ready line)."""
        self.files: list[str] = []
        self.lines: list[str] = []
        self._ready = threading.Event()
        self._reader = threading.Thread(target=self._pump, daemon=True)

    def _read(self) -> None:
        """Start reading its output (not in the constructor: the launcher forks the
        prefork template after starting the recorder, and wants no thread then)."""
        if not self._reader.is_alive() and self._reader.ident is None:
            self._reader.start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.lines.append(line)
            words = {k: v for k, eq, v in (w.partition("=") for w in line.split()) if eq}
            if line.startswith(RECORDER_READY):
                paths = [p for p in words.get("path", "").split(",") if p]
                self.path = paths[0] if paths else None
                self.base = words.get("base", self.path)
                self.files.extend(p for p in paths if p not in self.files)
                self._ready.set()
            elif line.startswith(RECORDER_FILE) and "path" in words:
                self.files.append(words["path"])

    def wait_ready(self, timeout: float) -> bool:
        """True once it printed its ready line; False when it exited or ``timeout`` passed."""
        self._read()
        deadline = time.monotonic() + timeout
        while not self._ready.wait(0.05):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self._reader.join(0.5)  # its last lines
                return self._ready.is_set()
        return True

    def join_output(self, timeout: float) -> None:
        """Wait until its last output lines are read (it exited)."""
        if self._reader.ident is not None:
            self._reader.join(timeout)

    def error(self) -> str | None:
        """Its last error line (``recorder: error: ...``), without the prefix."""
        for line in reversed(self.lines):
            _, sep, rest = line.partition(": error: ")
            if sep:
                return rest.removeprefix("recording failed: ")
        return None

    def tail(self, n: int = 3) -> str:
        return "; ".join(self.lines[-n:]) or "no output"

    def send_metadata(self, name: str, data: Mapping[str, str]) -> bool:
        """One metadata record for its open file (``metadata_stdin``); False if it is gone."""
        if self.proc.stdin is None:
            return False
        try:
            self.proc.stdin.write(json.dumps({"metadata": name, "data": dict(data)}) + "\n")
            self.proc.stdin.flush()
        except (OSError, ValueError):
            return False
        return True

    def stop(self, timeout: float = 3.0) -> int | None:
        """SIGINT (the recorder finishes its file), then SIGKILL after ``timeout``."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self._reader.ident is not None:
            self._reader.join(timeout=1.0)
        if self.proc.stdin is not None:
            with contextlib.suppress(OSError, ValueError):
                self.proc.stdin.close()
        return self.proc.returncode


@dataclass(frozen=True)
class RecordingGap:
    """What a restart of the recorder lost: times (wall-clock epoch ns) and the messages
    the launcher counted meanwhile, per topic."""

    restart: int
    died_ns: int
    restarted_ns: int
    ready_ns: int
    recorder_exit: int | None
    previous_file: str | None
    file: str | None
    missed: dict[str, int]

    @property
    def gap_s(self) -> float:
        return (self.ready_ns - self.died_ns) / 1e9

    @property
    def missed_total(self) -> int:
        return sum(self.missed.values())

    def as_dict(self) -> dict[str, Any]:
        return {"restart": self.restart, "died_ns": self.died_ns,
                "restarted_ns": self.restarted_ns, "ready_ns": self.ready_ns,
                "gap_s": round(self.gap_s, 3), "recorder_exit": self.recorder_exit,
                "previous_file": self.previous_file, "file": self.file,
                "missed_total": self.missed_total, "missed": dict(sorted(self.missed.items()))}

    def metadata(self) -> dict[str, str]:
        """The ``antfield.gap.<restart>`` record: strings, ``missed`` as JSON."""
        out = {k: ("" if v is None else str(v)) for k, v in self.as_dict().items()}
        out["missed"] = json.dumps(dict(sorted(self.missed.items())))
        out["counted_by"] = "launcher monitor, from the recorder's death to the new one's ready"
        return out


@dataclass(frozen=True)
class RecordingSummary:
    """The summary's ``recording`` entry."""

    path: str | None
    files: list[str]
    restarts: int
    gaps: list[RecordingGap]
    failed: str | None
    exit: int | None
    needs_recovery: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"path": self.path, "files": self.files, "restarts": self.restarts,
                "gaps": [g.as_dict() for g in self.gaps], "failed": self.failed,
                "exit": self.exit, "needs_recovery": self.needs_recovery}


def _closed(path: str) -> bool:
    """Whether the file ends with MCAP's magic (written last, after its summary)."""
    try:
        with open(path, "rb") as f:
            f.seek(-len(_MCAP_MAGIC), os.SEEK_END)
            return f.read() == _MCAP_MAGIC
    except OSError:
        return False


FINISH_TIMEOUT_S = 15.0
"""How long the recorder has at the graph's stop to drain what it holds and write its
file's summary before it is killed. A killed recorder leaves a file without a summary
(``antfield recover`` mends it) and fails the recording, so the allowance is generous:
on a loaded host, draining and closing a secured session took more than 3 s."""

EventKind = Literal["started", "exited", "restarting", "gave_up", "stopping", "killed"]


class GraphRecorder:
    """The graph's recorder, supervised like a node (module doc).

    Construct it to start the first recorder; :meth:`wait_ready`, then :meth:`watch` once
    the graph's bus and supervisor exist; :meth:`stop` after the nodes; :meth:`summary`.
    """

    def __init__(self, launch: ResolvedLaunch, record: RecordSpec, transport: list[str],
                 path: str | None) -> None:
        self.record = record
        params: dict[str, Any] = record.model_dump(mode="json")
        self._nice = int(params.pop("nice"))
        for key in ("required", "respawn", "zenoh"):  # the launcher's, not the recorder's
            params.pop(key)
        if path:
            params["path"] = path
        params["path"] = str(params["path"]).replace("{name}", launch.spec.name)
        params["launch_file"] = str(launch.source)
        scenario = next((n.params.get("scenario") for n in launch.spec.nodes
                         if n.type == "sensor_sim"), None)
        if scenario:
            params["scenario"] = str(scenario)
        params["recording_id"] = uuid.uuid4().hex
        params["metadata_stdin"] = True
        self._params = params
        self._head = [sys.executable, "-m", "stack.nodes.recorder", "--name", "recorder",
                      "--namespace", launch.spec.namespace]
        self._transport = transport
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._watcher: threading.Thread | None = None
        self.processes = [self._spawn(params)]
        self.restarts = 0
        self.gaps: list[RecordingGap] = []
        self.failed: str | None = None
        """Why the recording failed (the launcher then exits non-zero), or None."""
        self._counts: Callable[[], Mapping[str, int]] = dict
        self._on_event: Callable[[Event], None] = lambda ev: None
        self._stop_graph: Callable[[str], None] = lambda why: None

    def _spawn(self, params: Mapping[str, Any]) -> RecorderProcess:
        argv = [*self._head, "--params-json", json.dumps(params), *self._transport]
        return RecorderProcess(argv, self._nice)

    @property
    def current(self) -> RecorderProcess:
        return self.processes[-1]

    @property
    def path(self) -> str | None:
        """The recording's first file."""
        return self.processes[0].path

    def wait_ready(self, timeout: float) -> None:
        """Wait for the first recorder; ConfigError with its last lines if it is not ready."""
        first = self.processes[0]
        if not first.wait_ready(timeout):
            first.stop(1.0)
            raise ConfigError(f"the recorder did not report ready within {timeout:g} s "
                              f"({first.tail()})")

    def discard(self) -> None:
        """Stop a recorder whose graph will not run, and remove its (empty) file."""
        first = self.processes[0]
        first.wait_ready(5.0)
        first.stop(1.0)
        if first.path:
            Path(first.path).unlink(missing_ok=True)

    # --- supervision ------------------------------------------------------------------------
    def watch(self, counts: Callable[[], Mapping[str, int]],
              on_event: Callable[[Event], None], stop_graph: Callable[[str], None]) -> None:
        """Supervise from now on: ``counts`` is the launcher's message count per topic,
        ``on_event`` gets the recorder's events, ``stop_graph(reason)`` stops the graph."""
        self._counts, self._on_event, self._stop_graph = counts, on_event, stop_graph
        self._watcher = threading.Thread(target=self._watch, name="recorder-watch", daemon=True)
        self._watcher.start()

    def _event(self, kind: EventKind, detail: str, rec: RecorderProcess) -> None:
        self._on_event(Event(time.time(), "recorder", kind, detail, rec.proc.pid,
                             rec.proc.returncode))

    def _snapshot(self) -> dict[str, int]:
        for _ in range(10):  # the bus thread may add a key while we copy
            with contextlib.suppress(RuntimeError):
                return {k: int(v) for k, v in self._counts().items()
                        if not k.startswith(_PROBES)}
        return {}

    def _fail(self, why: str, rec: RecorderProcess) -> None:
        self.failed = why
        self._event("gave_up", f"recording failed: {why}", rec)
        if self.record.required:
            self._stop_graph(f"recording failed: {why}")

    def _watch(self) -> None:
        died: tuple[int, dict[str, int], int | None, str | None] | None = None
        while True:
            rec = self.current
            code = rec.proc.wait()
            if self._stopping.is_set():
                return
            died_ns, before = time.time_ns(), self._snapshot()
            rec.join_output(0.5)
            if died is None:
                last = rec.files[-1] if rec.files else rec.path
                died = (died_ns, before, code, last)
            self._event("exited", describe_exit(code), rec)
            policy = self.record.respawn
            if code == EXIT_RECORDING_FAILED:
                self._fail(rec.error() or describe_exit(code), rec)
                return
            if self.record.required:
                self._fail(f"the recorder died ({describe_exit(code)}; record.required)", rec)
                return
            wants = policy.policy == "always" or (policy.policy == "on-failure" and code != 0)
            if not wants or self.restarts >= policy.max_restarts:
                used = f", {policy.max_restarts} restarts used" if wants else ""
                self._fail(f"the recorder died ({describe_exit(code)}{used})", rec)
                return
            delay = policy.delay_for(self.restarts)
            self.restarts += 1
            part = self._next_part()
            params = {**self._params, "path": self._escaped_base(), "first_part": part}
            self._event("restarting", f"restart {self.restarts}/{policy.max_restarts} in "
                        f"{delay:.2f} s into {self._part_path(part)}", rec)
            if self._stopping.wait(delay):
                return
            with self._lock:
                if self._stopping.is_set():
                    return
                new = self._spawn(params)
                self.processes.append(new)
            restarted_ns = time.time_ns()
            if not new.wait_ready(15.0):
                if new.proc.poll() is None and not self._stopping.is_set():
                    new.stop(1.0)  # never ready: counts as another death
                continue
            gap = RecordingGap(
                restart=self.restarts, died_ns=died[0], restarted_ns=restarted_ns,
                ready_ns=time.time_ns(), recorder_exit=died[2], previous_file=died[3],
                file=new.path, missed={k: n - died[1].get(k, 0) for k, n in
                                       self._snapshot().items() if n > died[1].get(k, 0)})
            died = None
            self.gaps.append(gap)
            new.send_metadata(f"{GAP_METADATA}.{gap.restart}", gap.metadata())
            self._event("started", f"pid {new.proc.pid}: recording into {new.path} after a "
                        f"gap of {gap.gap_s:.2f} s ({gap.missed_total} messages not recorded)",
                        new)

    def _base(self) -> Path:
        first = self.processes[0]
        return Path(first.base or first.path or str(self._params["path"]))

    def _escaped_base(self) -> str:
        return str(self._base()).replace("{", "{{").replace("}", "}}")

    def _part_path(self, index: int) -> Path:
        base = self._base()
        return base.with_name(f"{base.stem}_{index:03d}{base.suffix}")

    def _next_part(self) -> int:
        """One past the last split index written so far, and not an existing file."""
        base = self._base()
        used = [0]
        for rec in self.processes:
            for f in rec.files:
                stem = Path(f).stem
                head, _, index = stem.rpartition("_")
                if head == base.stem and index.isdigit():
                    used.append(int(index))
        part = max(used) + 1
        while self._part_path(part).exists():
            part += 1
        return part

    # --- the end ----------------------------------------------------------------------------
    def stop(self, timeout: float = FINISH_TIMEOUT_S) -> int | None:
        """Stop supervising, then the recorder (SIGINT: it finishes its file). A recorder
        that exits non-zero here (its last summary failed) fails the recording."""
        self._stopping.set()
        with self._lock:
            rec = self.current
        code = rec.stop(timeout)
        if self._watcher is not None:
            self._watcher.join(timeout)
        if code != 0 and self.failed is None:
            self.failed = rec.error() or f"the recorder {describe_exit(code)} at the stop"
        return code

    def summary(self) -> RecordingSummary:
        files = [f for rec in self.processes for f in rec.files]
        return RecordingSummary(
            path=str(self._base()) if self.path else None, files=files,
            restarts=self.restarts, gaps=list(self.gaps), failed=self.failed,
            exit=self.current.proc.returncode,
            needs_recovery=[f for f in files if Path(f).exists() and not _closed(f)],
        )
