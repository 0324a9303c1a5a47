"""The graph's recorder as a child process of the launcher.

Started before every other node and stopped after them, so the first and the last
messages of the graph are in the file; it gets SIGTERM when the launcher dies (even by
SIGKILL) and then closes its file with a summary.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from stack.errors import ConfigError
from stack.launch.prefork import die_with_parent, set_nice
from stack.launch.spec import RecordSpec, ResolvedLaunch
from stack.nodes.ready import RECORDER_READY


def _recorder_setup(nice: int) -> None:
    """In the recorder before exec: SIGTERM when the launcher dies (even by SIGKILL), so
    it writes the file's summary and exits instead of recording an empty graph."""
    die_with_parent(signal.SIGTERM)
    set_nice(nice)


class RecorderProcess:
    """The recorder, started before every other node and stopped after them, so the
    first and the last messages of the graph are in the file."""

    def __init__(self, launch: ResolvedLaunch, record: RecordSpec, transport: list[str],
                 path: str | None) -> None:
        params: dict[str, Any] = record.model_dump(mode="json")
        nice = int(params.pop("nice"))
        if path:
            params["path"] = path
        params["path"] = str(params["path"]).replace("{name}", launch.spec.name)
        params["launch_file"] = str(launch.source)
        scenario = next((n.params.get("scenario") for n in launch.spec.nodes
                         if n.type == "sensor_sim"), None)
        if scenario:
            params["scenario"] = str(scenario)
        argv = [sys.executable, "-m", "stack.nodes.recorder", "--name", "recorder",
                "--namespace", launch.spec.namespace,
                "--params-json", json.dumps(params), *transport]
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, process_group=0,
                                     preexec_fn=lambda: _recorder_setup(nice))
        self.path: str | None = None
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
            if line.startswith(RECORDER_READY):
                self.path = next((w[5:] for w in line.split() if w.startswith("path=")), None)
                self._ready.set()

    def wait_ready(self, timeout: float) -> None:
        self._read()
        if not self._ready.wait(timeout):
            self.stop(1.0)
            tail = "; ".join(self.lines[-3:]) or "no output"
            raise ConfigError(f"the recorder did not report ready within {timeout:g} s ({tail})")

    def discard(self) -> None:
        """Stop a recorder whose graph will not run, and remove its (empty) file."""
        self._read()
        self._ready.wait(5.0)
        self.stop(1.0)
        if self.path:
            Path(self.path).unlink(missing_ok=True)

    def stop(self, timeout: float = 3.0) -> int | None:
        """SIGINT (the recorder finishes its file), then SIGKILL after ``timeout``."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        if self._reader.ident is not None:
            self._reader.join(timeout=1.0)
        return self.proc.returncode
