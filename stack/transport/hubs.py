"""Where running graphs' hubs listen, so tools find them without being told.

A launcher whose hub is not on the default port (7447 taken, say by a port still in
TIME_WAIT after a killed launcher) would otherwise be invisible to ``antfield topic``
and ``antfield graph``. Each launcher writes one small JSON file
``hub-<pid>.json`` (endpoint, namespace, pid) into a per-user runtime folder
(``$XDG_RUNTIME_DIR/antfield``, else ``/tmp/antfield-<uid>``, mode 0700) while its hub
is open and removes it when it stops. :func:`running_hubs` lists the files whose launcher
is still alive (a file left by a SIGKILLed launcher is removed on sight). A tool uses a
hub from here only when it is the only one running
(:func:`stack.transport.config.transport_config_from_args`).
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

HUBS_ENV = "ANTFIELD_RUNTIME_DIR"
"""Overrides the runtime folder (tests give each run its own)."""


@dataclass(frozen=True)
class Hub:
    endpoint: str
    namespace: str
    pid: int


def runtime_dir() -> Path:
    """The per-user folder of hub files."""
    env = os.environ.get(HUBS_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base:
        return Path(base) / "antfield"
    return Path(tempfile.gettempdir()) / f"antfield-{os.getuid()}"


def register_hub(endpoint: str, namespace: str) -> Path | None:
    """Write this process's hub file; None when the folder cannot be written (the graph
    runs all the same, only tools must then be told its endpoint)."""
    folder = runtime_dir()
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        path = folder / f"hub-{os.getpid()}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"endpoint": endpoint, "namespace": namespace,
                                   "pid": os.getpid()}))
        tmp.replace(path)
    except OSError:
        return None
    return path


def unregister_hub(path: Path | None) -> None:
    if path is not None:
        with contextlib.suppress(OSError):
            path.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def running_hubs() -> list[Hub]:
    """The hubs of launchers still running, oldest file first."""
    folder = runtime_dir()
    try:
        files = sorted(folder.glob("hub-*.json"), key=lambda p: p.stat().st_mtime)
    except OSError:
        return []
    hubs = []
    for f in files:
        try:
            data = json.loads(f.read_text())
            hub = Hub(str(data["endpoint"]), str(data["namespace"]), int(data["pid"]))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if _alive(hub.pid):
            hubs.append(hub)
        else:
            with contextlib.suppress(OSError):
                f.unlink()
    return hubs
