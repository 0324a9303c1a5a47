"""A recorder process on its own loopback Zenoh port, and the peer side that drives it:
its status counters, a warm-up until the link is up both ways, and seeded traffic."""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.topics import encode
from stack.nodes.recorder import READY_PREFIX
from stack.transport.config import TransportConfig
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port

ROOT = Path(__file__).resolve().parents[2]
WALL = 1_700_000_000_000_000_000


def laser_scan(i: int) -> fg.LaserScan:
    """Scan ``i``: stamped ``WALL + i``, its first range ``1 + i``."""
    return fg.LaserScan(timestamp=fg.Time.from_ns(WALL + i), frame_id="map", pose=fg.Pose(),
                        start_angle=-1.0, end_angle=1.0, ranges=(1.0 + i, 2.0, float("inf")))


class RecorderProcess:
    """``python -m stack.nodes.recorder`` listening on its own loopback port."""

    def __init__(self, out: Path, *extra: str, timeout: float = 20.0) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.out = out
        argv = [sys.executable, "-m", "stack.nodes.recorder", "-o", str(out), "--name", "rec",
                "--listen", self.endpoint, "--cfg", "connect/endpoints:[]",
                "--status-period", "0.05", "--exclude", "antfield/default/node/status",
                "--all-namespaces", *extra]
        self.proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        self.ready = self.next_line(timeout)
        assert self.ready.startswith(READY_PREFIX), self.ready

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def next_line(self, timeout: float) -> str:
        try:
            return self.lines.get(timeout=timeout)
        except queue.Empty as empty:
            self.proc.kill()
            err = self.proc.stderr.read() if self.proc.stderr else ""
            raise AssertionError(
                f"no line from the recorder in {timeout} s; stderr: {err}"
            ) from empty

    def bus(self, namespace: str) -> ZenohBus:
        return ZenohBus(TransportConfig(connect=(self.endpoint,), listen=()), namespace)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        os.kill(self.proc.pid, sig)
        return self.proc.wait(timeout)

    def rest(self, timeout: float = 5.0) -> list[str]:
        out = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                out.append(self.lines.get(timeout=0.1))
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty():
                    break
        return out


class StatusWatch:
    """The recorder's node/status counters, seen from a peer."""

    def __init__(self, bus: ZenohBus) -> None:
        self.sub = bus.subscribe_raw("antfield/default/node/status")

    def wait(self, key: str, n: int, timeout: float = 20.0) -> dict[str, int]:
        deadline = time.monotonic() + timeout
        last: dict[str, int] = {}
        while time.monotonic() < deadline:
            raw = self.sub.get(timeout=0.2)
            if raw is None:
                continue
            last = json.loads(raw.payload)["counters"]
            if last.get(f"written:{key}", 0) >= n:
                return last
        raise AssertionError(f"recorder did not write {n} on {key} in {timeout} s: {last}")


def warm_up(
    bus: ZenohBus, status: StatusWatch, key: str = "antfield/warmup/log", timeout: float = 20.0
) -> None:
    """Publish a log on ``key`` until the recorder has written one: the link is up
    both ways (a new session learns of the recorder's subscriptions a few ms after it opens)."""
    deadline = time.monotonic() + timeout
    log = fg.Log(timestamp=fg.Time.from_ns(WALL), level=fg.LogLevel.INFO, message="w", name="t")
    while time.monotonic() < deadline:
        bus.publish_raw(key, encode(log), "application/json;foxglove.Log")
        try:
            status.wait(key, 1, timeout=0.3)
            return
        except AssertionError:
            continue
    raise AssertionError("the recorder never received the warm-up messages")


def publish_traffic(bus: ZenohBus, status: StatusWatch, n: int) -> dict[str, list[bytes]]:
    """Seeded messages on scan, odom, cmd_vel, in chunks the recorder confirms."""
    sent: dict[str, list[bytes]] = {}
    for chunk in range(n // 20):
        for j in range(20):
            i = chunk * 20 + j
            topic, msg = [
                ("scan", laser_scan(i)),
                ("odom", af.Odometry(stamp_ns=WALL + i, pose=af.Pose2DMsg(x=i * 0.1, y=1.0))),
                ("cmd_vel", af.VelocityCommand(stamp_ns=WALL + i, vx=i / 7)),
            ][i % 3]
            bus.publish(topic, msg)
            sent.setdefault(bus.key(topic), []).append(encode(msg))
        status.wait(bus.key("cmd_vel"), len(sent[bus.key("cmd_vel")]))
        status.wait(bus.key("scan"), len(sent[bus.key("scan")]))
        status.wait(bus.key("odom"), len(sent[bus.key("odom")]))
    return sent
