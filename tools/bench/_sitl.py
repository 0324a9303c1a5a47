"""ArduPilot Rover SITL, run by the benches and the tests: the real Rover firmware,
compiled for a PC (docs/mavlink.md#building-sitl).

The binary is the one ``ARDUPILOT_SITL`` names. Its defaults files (``rover.parm``, and
``rover-skid.parm`` on top of it for the skid-steered model) are taken from beside the
binary, or from the ArduPilot checkout it was built in
(``Tools/autotest/default_params/``), so a vehicle starts with the stock parameters of
its frame.

:func:`start_sitl` runs one vehicle in a scratch directory (SITL writes ``eeprom.bin``
and ``logs/`` into its working directory; ``-w`` wipes the parameters to those
defaults), sending MAVLink 2 to a free UDP port (open :attr:`Sitl.url`,
``udpin:127.0.0.1:PORT``). ``-I INSTANCE`` shifts the other local ports SITL opens by
10 * INSTANCE: the first instance of the given range whose ports are free is used, so
two benches, a test run and a SITL someone started by hand do not collide. The vehicle
is stopped by PID: SIGTERM, then SIGKILL.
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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from stack.errors import AntfieldError
from stack.vehicle.mavlink_link import open_connection

SITL_ENV = "ARDUPILOT_SITL"
HOME = "-35.363262,149.165237,584,353"
"""ArduPilot's own SITL home (CMAC, Canberra): latitude, longitude, altitude, heading."""
HOW_TO_GET = (
    f"build ArduPilot Rover SITL (in an ArduPilot checkout: ./waf configure --board sitl "
    f"&& ./waf rover) and set {SITL_ENV} to build/sitl/bin/ardurover"
)
Model = Literal["rover", "rover-skid"]
MODELS: tuple[Model, ...] = ("rover", "rover-skid")
DEFAULTS: dict[str, tuple[str, ...]] = {
    "rover": ("rover.parm",),
    "rover-skid": ("rover.parm", "rover-skid.parm"),
}


class SitlError(AntfieldError):
    """No SITL binary, no defaults files, no free instance, or a vehicle that never
    became ready."""


def sitl_binary(name: str | None = None) -> Path:
    """The SITL binary ``name`` (default: ``$ARDUPILOT_SITL``), an executable file."""
    name = (os.environ.get(SITL_ENV, "") if name is None else name).strip()
    if not name:
        raise SitlError(f"no ArduPilot SITL: {HOW_TO_GET}")
    path = Path(name).expanduser().resolve()  # SITL runs in a scratch directory
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise SitlError(f"{SITL_ENV}={name}: not an executable file; {HOW_TO_GET}")
    return path


def defaults_files(binary: Path, model: Model) -> list[Path]:
    """The defaults files of ``model``: beside the binary, else in the ArduPilot checkout
    it was built in (``build/sitl/bin/ardurover`` -> ``Tools/autotest/default_params``)."""
    if model not in DEFAULTS:
        raise SitlError(f"unknown SITL model {model!r}: use one of {', '.join(MODELS)}")
    names = DEFAULTS[model]
    places = [binary.parent]
    if len(binary.parents) > 3:
        places.append(binary.parents[3] / "Tools" / "autotest" / "default_params")
    for place in places:
        files = [place / n for n in names]
        if all(f.is_file() for f in files):
            return files
    raise SitlError(f"no {' and '.join(names)} beside {binary} (nor in its checkout's "
                    f"Tools/autotest/default_params): copy ArduPilot's stock files there")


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
    a position); returns the wall seconds waited."""
    t0 = time.monotonic()
    conn = open_connection(vehicle.url)
    seen: set[str] = set()
    try:
        while seen != {"HEARTBEAT", "LOCAL_POSITION_NED"}:
            if vehicle.proc.poll() is not None:
                raise SitlError(f"SITL exited with {vehicle.proc.returncode}:\n"
                                f"{vehicle.output()}")
            if time.monotonic() - t0 > timeout_s:
                raise SitlError(f"SITL not ready within {timeout_s:g} s (seen: "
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
    binary: Path | None = None,
    instances: Sequence[int] = range(20, 40),
    ready_timeout_s: float = 60.0,
    wait: bool = True,
    extra: tuple[str, ...] = (),
) -> Iterator[Sitl]:
    """Run a SITL vehicle of ``model`` for the ``with`` block, on the first free instance
    of ``instances``. With ``wait`` the block starts once the vehicle is ready
    (:func:`wait_ready`)."""
    binary = sitl_binary() if binary is None else binary
    files = defaults_files(binary, model)
    workdir = Path(tempfile.mkdtemp(prefix="sitl-"))
    vehicle: Sitl | None = None
    try:
        instance = next((i for i in instances if instance_ports_free(i)), None)
        if instance is None:
            raise SitlError(f"no free SITL instance in {instances[0]}..{instances[-1]}: "
                            f"their ports are all taken (stop the other SITLs)")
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
