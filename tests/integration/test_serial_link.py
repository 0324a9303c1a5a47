"""The bridge's link over a serial device: two pseudo-terminals joined by a byte relay
in this process stand in for a telemetry radio pair; the simulated rover opens one end,
the vehicle session the other, and it arms and drives as over UDP."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import tty
from collections.abc import Iterator
from pathlib import Path

import pytest

from stack.nav.interfaces import Velocity
from stack.vehicle.mavlink_link import LinkConfig, MavlinkLink
from stack.vehicle.session import SessionConfig, SessionState, VehicleSession
from tests.helpers.procs import wait_until

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux ptys")


class RadioPair:
    """Two ptys whose masters are wired together, bounded by ``stop``: what one side
    writes to its device the other reads from its own, as over a radio link."""

    def __init__(self) -> None:
        self.masters: list[int] = []
        self.devices: list[str] = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)
            self.masters.append(master)
            self.devices.append(os.ttyname(slave))
            os.close(slave)  # each side opens its device by name
        self.relayed = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        a, b = self.masters
        peer = {a: b, b: a}
        while not self._stop.is_set():
            ready, _, _ = select.select([a, b], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:  # no side has the device open (yet, or any more)
                    continue
                os.write(peer[fd], data)
                self.relayed += len(data)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for fd in self.masters:
            os.close(fd)


@pytest.fixture
def radio() -> Iterator[RadioPair]:
    pair = RadioPair()
    yield pair
    pair.close()


def test_the_session_arms_and_drives_over_a_serial_device(radio: RadioPair) -> None:
    vehicle_dev, ground_dev = radio.devices
    rover = subprocess.Popen(
        [sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
         "--url", vehicle_dev, "--estimate-delay-s", "0.5"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        link = MavlinkLink(LinkConfig(url=ground_dev, baud=57600)).start()
        with link:
            session = VehicleSession(link, SessionConfig(heartbeat_timeout_s=15, arm_timeout_s=5))
            session.start()
            assert session.state == SessionState.ACTIVE
            wait_until(lambda: link.snapshot().armed, 2.5)
            start = link.latest("LOCAL_POSITION_NED")
            assert start is not None

            def moved() -> bool:
                session.set_command(Velocity(0.4, 0.0, 0.0))
                now = link.latest("LOCAL_POSITION_NED")
                return now is not None and abs(now.y - start.y) + abs(now.x - start.x) > 0.3

            wait_until(moved, 5.0, step_s=0.05)
            assert session.shutdown() == []
            assert link.stats().setpoints_sent >= 5
        assert radio.relayed > 1000
    finally:
        if rover.poll() is None:
            rover.send_signal(signal.SIGTERM)
            try:
                rover.wait(timeout=5)
            except subprocess.TimeoutExpired:
                rover.kill()
                rover.wait(timeout=5)
