"""ArduPilot Rover SITL as a test peer: the real Rover firmware, compiled for a PC.

The binary is the one ``ARDUPILOT_SITL`` names (``make test`` sets the variable when it
finds one at a documented place; see docs/mavlink.md#building-sitl). Its defaults files
(``rover.parm``, and ``rover-skid.parm`` for the skid-steered model) are taken from
beside the binary, or from the ArduPilot checkout the binary was built in
(``Tools/autotest/default_params/``). Without a binary, or without its defaults files,
:func:`require_sitl` skips the test with one line saying how to get SITL.

:func:`start_sitl` runs one vehicle in a temporary directory (SITL writes
``eeprom.bin`` and ``logs/`` into its working directory), sending MAVLink 2 to a free
UDP port (open ``vehicle.url``, ``udpin:127.0.0.1:PORT``). ``-I INSTANCE`` shifts the
other local ports SITL opens by 10 * INSTANCE; instances from 10 to 19 are used here,
the first one whose ports are free, so a SITL someone started by hand (instance 0, or
20 and up) does not collide. It waits until the vehicle is ready (a HEARTBEAT and a
LOCAL_POSITION_NED seen, within a bounded time) and stops it by PID: SIGTERM, then
SIGKILL.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import pytest

from stack.vehicle.mavlink_link import open_connection

SITL_ENV = "ARDUPILOT_SITL"
HOME = "-35.363262,149.165237,584,353"
"""ArduPilot's own SITL home (CMAC, Canberra): latitude, longitude, altitude, heading."""
INSTANCES = range(10, 20)
HOW_TO_GET = (
    f"ArduPilot SITL not available: build it (in an ArduPilot checkout: "
    f"./waf configure --board sitl && ./waf rover) and set {SITL_ENV} to "
    f"build/sitl/bin/ardurover"
)
Model = Literal["rover", "rover-skid"]
DEFAULTS: dict[str, tuple[str, ...]] = {
    "rover": ("rover.parm",),
    "rover-skid": ("rover.parm", "rover-skid.parm"),
}


def sitl_binary() -> Path | None:
    """The SITL binary ``ARDUPILOT_SITL`` names, if it is an executable file."""
    name = os.environ.get(SITL_ENV, "").strip()
    if not name:
        return None
    path = Path(name).expanduser().resolve()  # SITL runs in a scratch directory
    return path if path.is_file() and os.access(path, os.X_OK) else None


def defaults_files(binary: Path, model: Model) -> list[Path] | None:
    """The defaults files of ``model``: beside the binary, else in the ArduPilot checkout
    it was built in (``build/sitl/bin/ardurover`` -> ``Tools/autotest/default_params``)."""
    names = DEFAULTS[model]
    places = [binary.parent]
    if len(binary.parents) > 3:
        places.append(binary.parents[3] / "Tools" / "autotest" / "default_params")
    for place in places:
        files = [place / n for n in names]
        if all(f.is_file() for f in files):
            return files
    return None


def require_sitl(model: Model = "rover-skid") -> tuple[Path, list[Path]]:
    """The binary and the defaults files of ``model``, or skip the test (one line)."""
    binary = sitl_binary()
    files = None if binary is None else defaults_files(binary, model)
    if binary is None or files is None:
        pytest.skip(HOW_TO_GET)
    return binary, files


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def instance_ports_free(instance: int) -> bool:
    """Whether the local ports SITL instance ``instance`` opens are free: its simulator
    input (UDP 5501 + 10 I), the ones beside it, the IRLock port (UDP 9005 + 10 I) and
    the serial TCP ports 5760-5763 + 10 I (a SITL started without ``--serial* none``)."""
    off = 10 * instance
    udp = [5501 + off, 5502 + off, 5503 + off, 9005 + off]
    tcp = [5760 + off + k for k in range(4)]
    return all(_port_free(p, socket.SOCK_DGRAM) for p in udp) and all(
        _port_free(p, socket.SOCK_STREAM) for p in tcp
    )


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Sitl:
    """One running SITL vehicle."""

    proc: subprocess.Popen[bytes]
    port: int
    instance: int
    speedup: float
    model: Model
    workdir: Path
    ready_s: float = 0.0
    """Wall seconds from the start to ready (HEARTBEAT and LOCAL_POSITION_NED)."""

    @property
    def url(self) -> str:
        """The pymavlink URL to open: the vehicle sends to this UDP port."""
        return f"udpin:127.0.0.1:{self.port}"

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self, tail: int = 2000) -> str:
        """The end of SITL's own console output."""
        with contextlib.suppress(OSError):
            return (self.workdir / "sitl.out").read_text(errors="replace")[-tail:]
        return ""

    def stop(self) -> None:
        """SIGTERM to its PID, then SIGKILL after 5 s."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)


def wait_ready(vehicle: Sitl, timeout_s: float) -> float:
    """Block until the vehicle has sent a HEARTBEAT and a LOCAL_POSITION_NED (its EKF has
    a position); returns the wall seconds waited. Fails the test after ``timeout_s``."""
    t0 = time.monotonic()
    conn = open_connection(vehicle.url)
    seen: set[str] = set()
    try:
        while seen != {"HEARTBEAT", "LOCAL_POSITION_NED"}:
            if vehicle.proc.poll() is not None:
                raise AssertionError(f"SITL exited with {vehicle.proc.returncode}:\n"
                                     f"{vehicle.output()}")
            if time.monotonic() - t0 > timeout_s:
                raise AssertionError(f"SITL not ready within {timeout_s:g} s (seen: "
                                     f"{sorted(seen)}):\n{vehicle.output()}")
            msg = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True,
                                  timeout=0.2)
            if msg is not None and msg.get_srcComponent() == 1:
                seen.add(msg.get_type())
    finally:
        conn.close()
    return time.monotonic() - t0


@contextlib.contextmanager
def start_sitl(
    model: Model = "rover-skid",
    speedup: float = 5,
    *,
    ready_timeout_s: float = 60.0,
    wait: bool = True,
    extra: tuple[str, ...] = (),
) -> Iterator[Sitl]:
    """Run a SITL vehicle for the ``with`` block (skips the test where there is none).

    With ``wait`` the block starts once the vehicle is ready (:func:`wait_ready`, 10 s
    of vehicle time after boot: 2 s of wall time at speedup 5)."""
    binary, files = require_sitl(model)
    workdir = Path(tempfile.mkdtemp(prefix="sitl-"))
    vehicle: Sitl | None = None
    try:
        instance = next((i for i in INSTANCES if instance_ports_free(i)), None)
        if instance is None:
            pytest.fail(f"no free SITL instance in {INSTANCES}: their ports are all taken")
        port = free_udp_port()
        argv = [str(binary), "--model", model, "--defaults", ",".join(map(str, files)), "-w",
                "--serial0", f"udpclient:127.0.0.1:{port}", "--serial1", "none",
                "--serial2", "none", "--speedup", f"{speedup:g}", "-I", str(instance),
                "--home", HOME, *extra]
        with open(workdir / "sitl.out", "wb") as out:
            proc = subprocess.Popen(argv, cwd=workdir, stdin=subprocess.DEVNULL, stdout=out,
                                    stderr=subprocess.STDOUT)
        vehicle = Sitl(proc, port, instance, float(speedup), model, workdir)
        if wait:
            vehicle.ready_s = wait_ready(vehicle, ready_timeout_s)
        yield vehicle
    finally:
        if vehicle is not None:
            vehicle.stop()
        shutil.rmtree(workdir, ignore_errors=True)
