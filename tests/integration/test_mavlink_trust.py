"""The demo graph through MAVLink under attack from the same machine (issue 15 §5).

An attacker on 127.0.0.1 finds the rover's and the bridge's sockets the way any local
user can (``/proc/net/udp``) and, for a bounded time, sends every 20 ms: HEARTBEAT and
LOCAL_POSITION_NED claiming another system id to the bridge's port; the same claiming
the vehicle's own ids, unsigned and signed with a wrong key; and a disarm and a HOLD
(COMMAND_LONG, unsigned and wrongly signed, from the bridge's ids) to the rover's port.
Before the fix such traffic moved the odometry by more than 1 m hundreds of times and
the forged disarm failed the mission.

- the signed demo (its default): nothing forged is taken, every kind of forgery is
  counted in ``vehicle/status``, the odometry stays with the rover's true pose and the
  mission is reached;
- the unsigned demo (``key_dir:=""``) survives the other-system forgeries and the
  disarm (the rover's socket is connected to the bridge: the kernel drops the rest);
  what only signing stops is in tests/vehicle/test_trust.py;
- the rover's process binds loopback: its socket in ``/proc/net/udp``, found by the
  child's PID, is 127.0.0.1 and connected to the bridge's port.

Every process is started here and stopped by PID; every wait has a timeout.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from stack.recording.reader import iter_messages
from stack.vehicle.mavlink_link import signing_timestamp
from stack.vehicle.signing import signing_key_from_text
from tests.helpers.procs import free_port, run_launch, wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]

ROOT = Path(__file__).resolve().parents[2]
HOST = "127.0.0.1"
WRONG_KEY = signing_key_from_text("the attacker's guess")
ATTACK_S = 12.0
PERIOD_S = 0.02


def udp_table() -> list[tuple[tuple[str, int], tuple[str, int], int]]:
    """(local, remote, inode) of every IPv4 UDP socket, from /proc/net/udp."""

    def addr(text: str) -> tuple[str, int]:
        ip, port = text.split(":")
        return socket.inet_ntoa(bytes.fromhex(ip)[::-1]), int(port, 16)

    rows = []
    with open("/proc/net/udp") as f:
        next(f)
        for line in f:
            fields = line.split()
            rows.append((addr(fields[1]), addr(fields[2]), int(fields[9])))
    return rows


def socket_inodes(pid: int) -> set[int]:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(int(target[8:-1]))
    return out


def find_socket(pred: Callable[[tuple[str, int], tuple[str, int]], bool],
                timeout_s: float, running: Callable[[], bool],
                why: Callable[[], str]) -> tuple[tuple[str, int], tuple[str, int]]:
    """The first UDP socket matching ``pred``; fails at once, with ``why()``, when the
    graph ended before it appeared."""
    found: list[tuple[tuple[str, int], tuple[str, int]]] = []

    def look() -> bool:
        found[:] = [(loc, rem) for loc, rem, _ in udp_table() if pred(loc, rem)]
        if not found and not running():
            raise AssertionError(f"the launcher ended before the socket appeared: {why()}")
        return bool(found)

    wait_until(look, timeout_s, 0.05)
    return found[0]


class Attack:
    """Sends the forgeries every ``PERIOD_S`` for at most ``ATTACK_S`` or until stopped."""

    def __init__(self, bridge_port: int, rover_port: int, same_ids: bool) -> None:
        self.same_ids = same_ids
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.bridge = (HOST, bridge_port)
        self.rover = (HOST, rover_port)
        self.rounds = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @staticmethod
    def _encoder(system: int, component: int, key: bytes | None) -> Any:
        enc = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        if key is not None:
            enc.signing.secret_key, enc.signing.sign_outgoing = key, True
            enc.signing.timestamp = signing_timestamp()
        return enc

    def _run(self) -> None:
        other = self._encoder(7, 1, None)
        same = self._encoder(1, 1, None)
        same_wrong = self._encoder(1, 1, WRONG_KEY)
        gcs = self._encoder(255, 190, None)
        gcs_wrong = self._encoder(255, 190, WRONG_KEY)
        end = time.monotonic() + ATTACK_S
        while time.monotonic() < end and not self.stop.is_set():
            for enc in (other, same, same_wrong) if self.same_ids else (other,):
                hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GROUND_ROVER,
                                                   mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4,
                                                   mav.MAV_STATE_ACTIVE, 3)
                lp = mav.MAVLink_local_position_ned_message(
                    int(time.monotonic() * 1000) & 0xFFFFFFFF, 40.0, -40.0, 0.0, 3.0, 3.0, 0)
                self.sock.sendto(hb.pack(enc), self.bridge)
                self.sock.sendto(lp.pack(enc), self.bridge)
            for enc in (gcs, gcs_wrong):
                off = mav.MAVLink_command_long_message(
                    1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, 21196.0, 0, 0, 0, 0, 0)
                hold = mav.MAVLink_command_long_message(
                    1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1.0, 4.0, 0, 0, 0, 0, 0)
                self.sock.sendto(off.pack(enc), self.rover)
                self.sock.sendto(hold.pack(enc), self.rover)
            self.rounds += 1
            self.stop.wait(PERIOD_S)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.sock.close()


def run_attacked_demo(tmp_path: Path, *args: str,
                      same_ids: bool = True) -> tuple[dict[str, Any], Path, int]:
    port = free_port(socket.SOCK_DGRAM)
    mcap = tmp_path / "run.mcap"
    argv = [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo_mavlink.yaml",
            "scenario:=scenarios/u_trap.yaml", "speed:=8",
            f"mavlink_port:={port}", f"key_dir:={tmp_path / 'keys'}", *args,
            "--port", str(free_port()), "--json", "--quiet", "--out", str(tmp_path),
            "--record", str(mcap), "--timeout", "120"]
    attack: list[Attack] = []
    result: dict[str, Any] = {}

    def launch() -> None:
        result["run"] = run_launch(argv, 160, ROOT)

    runner = threading.Thread(target=launch, daemon=True)
    runner.start()
    try:
        # the sockets as any local user sees them: the bridge listens on the port, the
        # rover's socket is connected to it
        def why() -> str:
            runner.join(timeout=5)
            return str(result.get("run", ("", "", "no result"))[2])[-1500:]

        bridge, _ = find_socket(lambda loc, _rem: loc[1] == port, 60, runner.is_alive, why)
        rover, _ = find_socket(lambda _loc, rem: rem == (HOST, port), 60, runner.is_alive,
                               why)
        assert bridge[0] == HOST and rover[0] == HOST, (bridge, rover)
        attack.append(Attack(port, rover[1], same_ids))
        runner.join(timeout=170)
        assert not runner.is_alive(), "the launcher did not end"
    finally:
        for a in attack:
            a.close()
        runner.join(timeout=10)
    _code, stdout, stderr = result["run"]
    assert stdout.strip(), stderr[-2000:]
    rounds = attack[0].rounds
    print(f"\n{rounds} attack rounds")
    return json.loads(stdout.strip().splitlines()[-1]), mcap, rounds


def check_recording(mcap: Path) -> dict[str, int]:
    """The bridge's last counters; fails when an odometry sample strays over 1 m from
    the rover's true pose, or jumps over 1 m from the one before."""
    truth: tuple[float, float] | None = None
    last: tuple[float, float] | None = None
    counters: dict[str, int] = {}
    odoms = 0
    for m in iter_messages(mcap):
        topic = m.topic.rsplit("/", 2)
        name = "/".join(topic[-2:])
        d = json.loads(m.data)
        if name.endswith("/truth"):
            p = d["pose"]["position"]
            truth = (p["x"], p["y"])
        elif topic[-1] == "odom":
            odoms += 1
            xy = (d["pose"]["x"], d["pose"]["y"])
            if truth is not None:
                assert math.dist(xy, truth) < 1.0, (xy, truth)
            if last is not None:
                assert math.dist(xy, last) < 1.0, (xy, last)
            last = xy
        elif name == "vehicle/status":
            counters = d["counters"]
    assert odoms > 200, odoms
    return counters


def test_signed_demo_takes_nothing_forged_and_reaches_the_goal(tmp_path: Path) -> None:
    summary, mcap, rounds = run_attacked_demo(tmp_path)
    assert summary["outcome"] == "reached", summary["reason"]
    assert rounds > 100, rounds
    c = check_recording(mcap)
    assert c["signed"] == 1, c
    # 4 unsigned frames a round (system 7's and the vehicle's ids), 2 wrongly signed;
    # a signing link drops a frame before it looks at the ids: none counts as foreign
    assert c["unsigned_dropped"] >= 2 * rounds, (c, rounds)
    assert c["bad_signature_dropped"] >= rounds, (c, rounds)
    assert summary["restarts"]["mavlink_rover"] == 0


def test_unsigned_demo_drops_other_systems_and_the_rover_hears_only_its_bridge(
    tmp_path: Path,
) -> None:
    """Forgeries claiming the vehicle's own ids pass an unsigned link (that is what
    signing is for, see tests/vehicle/test_trust.py): this attack leaves them out."""
    summary, mcap, rounds = run_attacked_demo(tmp_path, "key_dir:=", same_ids=False)
    assert summary["outcome"] == "reached", summary["reason"]
    assert rounds > 100, rounds
    c = check_recording(mcap)
    assert c["signed"] == 0, c
    assert c["foreign_messages"] >= rounds, (c, rounds)  # 2 a round, system 7's
    # the unsigned disarm and HOLD sent to the rover's port every round never reached
    # the autopilot (its socket takes its bridge's datagrams only): the mission went on
    assert summary["restarts"]["mavlink_rover"] == 0


def test_rover_process_binds_loopback() -> None:
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind((HOST, 0))
    port = peer.getsockname()[1]
    proc = subprocess.Popen(
        [sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
         "--url", f"udpout:{HOST}:{port}", "--estimate-delay-s", "0.2"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE)
    try:
        peer.settimeout(20)
        peer.recvfrom(65535)  # its first HEARTBEAT: the socket is open
        mine = socket_inodes(proc.pid)
        rows = [(loc, rem) for loc, rem, inode in udp_table() if inode in mine]
        assert rows, "no UDP socket found for the rover's PID"
        for loc, rem in rows:
            assert loc[0] == HOST, rows
            assert rem == (HOST, port), rows
    finally:
        peer.close()
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5)
