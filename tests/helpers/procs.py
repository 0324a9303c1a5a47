"""Helpers the multi-process tests share: free loopback ports, process liveness, and
waiting on a condition with a timeout."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that nothing listens on right now (TCP by default)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/PID/stat after the command name (state first), or None."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, IndexError, ProcessLookupError):
        return None


def started(pid: int) -> int | None:
    """The process's start time (clock ticks after boot), None if there is no such
    process: with the PID it names one process, even once the PID is reused (PIDs wrap
    at 32768 here, and every Zenoh thread takes one)."""
    fields = _stat(pid)
    return int(fields[19]) if fields is not None and len(fields) > 19 else None


def alive(pid: int, started_at: int | None = None) -> bool:
    """True while the process exists and is not a zombie; given ``started_at`` (see
    :func:`started`), only while it is that same process."""
    fields = _stat(pid)
    if fields is None or fields[0] in ("Z", "X"):
        return False
    return started_at is None or (len(fields) > 19 and int(fields[19]) == started_at)


def describe(pid: int) -> str:
    """``PID STATE command line`` for a failure message."""
    fields = _stat(pid)
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            cmd = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        cmd = "?"
    return f"{pid} {fields[0] if fields else '-'} {cmd[:160]}"


def wait_until(cond: Callable[[], bool], timeout_s: float, step_s: float = 0.02) -> float:
    """Seconds until ``cond()`` held; fails the test after ``timeout_s``."""
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(step_s)
    return time.monotonic() - t0


def run_launch(argv: Sequence[str], timeout_s: float, cwd: Path) -> tuple[int, str, str]:
    """Run an ``antfield launch`` process in its own group to the end (its own
    ``--timeout`` stops the graph first); SIGKILL the group after ``timeout_s``.
    Returns (exit code, stdout, stderr)."""
    proc = subprocess.Popen(list(argv), cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, process_group=0)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return proc.returncode, stdout, stderr
