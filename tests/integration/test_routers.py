"""Two hosts on loopback, one Zenoh router each (issue 15 §4), launched as two machines
would be (docs/routers.md): host A's launcher runs ``host_vehicle.yaml`` (the sensor
simulator and the rover) behind router A, host B's runs ``host_station.yaml`` (the
planner, the controller, the recorder) behind router B; every node is a client of its
own router only; router B connects to router A through a TCP relay the test can cut;
every link is TLS with client certificates and passwords (``antfield keys init``,
``antfield router --keys``), and the routers enforce the graph's access-control rules
(``--launch``, ``--trust``): two forgers on host A, one with the planner's stolen
identity and one with the tools subject, put ``cmd_vel`` all along, and none may arrive.

The mission must end as the single-hub run of the same scenario does. Then the link
between the routers is cut for 2 s while the rover drives: the rover must stop within
its command timeout (it stops on stale ``cmd_vel``), say so in its ``node/status``, both
routers must report the lost link, and the mission must resume and complete once the
relay lets router B reconnect."""

from __future__ import annotations

import contextlib
import json
import os
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

import pytest
import zenoh

from stack.messages import antfield as af
from stack.messages.topics import encode
from stack.nodes.rover import RoverNodeParams
from stack.recording.reader import iter_messages
from stack.security.acl import TOOLS
from stack.security.keys import load_keys
from stack.security.session import SessionSecurity, tool_config
from stack.transport.config import TransportConfig
from stack.transport.hubs import HUBS_ENV
from tests.helpers.procs import free_port, run_launch, wait_until
from tools.cli import main

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
VEHICLE = ROOT / "scenarios/launch/host_vehicle.yaml"
STATION = ROOT / "scenarios/launch/host_station.yaml"
SCENARIO = "scenarios/static_0.yaml"
CUT_S = 2.0
FORGED_VX = -0.777
CMD_TIMEOUT_S = RoverNodeParams().cmd_timeout_s
STOP_SLACK_S = 0.25
"""Node seconds past the command timeout the rover may take to stop, as the tool sees it."""


class Relay:
    """A TCP relay on 127.0.0.1 from its own port to ``target``, that :meth:`cut` breaks:
    every live connection closed, and new ones closed on arrival, until :meth:`restore`.
    Each connection is two pump threads; nothing here outlives :meth:`close`."""

    def __init__(self, target: int) -> None:
        self.target = target
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.server.getsockname()[1])
        self.lock = threading.Lock()
        self.open = True
        self.conns: list[socket.socket] = []
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    def _accept(self) -> None:
        while not self.done.is_set():
            ready, _, _ = select.select([self.server], [], [], 0.1)
            if not ready:
                continue
            client, _ = self.server.accept()
            with self.lock:
                if not self.open:
                    client.close()
                    continue
                try:
                    upstream = socket.create_connection(("127.0.0.1", self.target), timeout=2)
                except OSError:
                    client.close()
                    continue
                self.conns += [client, upstream]
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket) -> None:
        try:
            while data := src.recv(65536):
                dst.sendall(data)
        except OSError:
            pass
        for s in (src, dst):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)

    def cut(self) -> None:
        with self.lock:
            self.open = False
            conns, self.conns = self.conns, []
        for s in conns:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
            s.close()

    def restore(self) -> None:
        with self.lock:
            self.open = True

    def close(self) -> None:
        self.done.set()
        self.thread.join(2)
        self.cut()
        self.server.close()


class Router:
    """``antfield router`` as a process; its stdout lines collected as they come."""

    def __init__(self, args: list[str], env: dict[str, str]) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "tools.cli", "router", *args],
                                     cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, process_group=0)
        self.lines: list[str] = []
        assert self.proc.stdout is not None
        self.reader = threading.Thread(target=self._read, args=(self.proc.stdout,),
                                       daemon=True)
        self.reader.start()

    def _read(self, out: IO[str]) -> None:
        for line in out:
            self.lines.append(line.rstrip("\n"))

    def count(self, pattern: str, lines: list[str] | None = None) -> int:
        return sum(1 for line in list(self.lines if lines is None else lines)
                   if re.search(pattern, line))

    def zid(self) -> str:
        wait_until(lambda: self.count(r"^router \w+ listening") > 0, 15.0)
        head = next(line for line in self.lines if " listening on " in line)
        return head.split()[1]

    def stop(self) -> int:
        """SIGTERM by PID, as a user's Ctrl-C would; SIGKILL if it does not exit."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        self.reader.join(5)
        return self.proc.returncode


class Forger(threading.Thread):
    """Puts a forged ``cmd_vel`` every 10 ms from one session until stopped."""

    def __init__(self, session: Any) -> None:
        super().__init__(daemon=True)
        self.session = session
        self.stop = threading.Event()
        self.sent = 0

    def run(self) -> None:
        payload = encode(af.VelocityCommand(stamp_ns=1, vx=FORGED_VX))
        while not self.stop.wait(0.01):
            with contextlib.suppress(zenoh.ZError):
                self.session.put("antfield/demo/cmd_vel", payload)
                self.sent += 1


class HostAView:
    """What a read-only tool on host A (a client of router A) sees: odometry, commands
    and the rover's status, with the rover's node time of each arrival."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.odom: list[tuple[float, int, float]] = []
        """(wall time, stamp_ns, |vx| + |wz|) of every odometry message."""
        self.cmd_arrivals: list[tuple[float, int]] = []
        """(wall time, newest odometry stamp) at each cmd_vel's arrival."""
        self.rover_status: list[tuple[float, int, str]] = []
        self.forged = 0
        """Forged commands that reached host A's tool (none may)."""
        self.subs = [
            session.declare_subscriber("antfield/demo/odom", self._on_odom),
            session.declare_subscriber("antfield/demo/cmd_vel", self._on_cmd),
            session.declare_subscriber("antfield/demo/node/status", self._on_status),
        ]

    def _on_odom(self, sample: Any) -> None:
        m = json.loads(sample.payload.to_bytes())
        speed = abs(m["twist"]["vx"]) + abs(m["twist"]["wz"])
        with self.lock:
            self.odom.append((time.monotonic(), int(m["stamp_ns"]), speed))

    def _on_cmd(self, sample: Any) -> None:
        vx = json.loads(sample.payload.to_bytes())["vx"]
        with self.lock:
            self.forged += vx == FORGED_VX
            if self.odom:
                self.cmd_arrivals.append((time.monotonic(), self.odom[-1][1]))

    def _on_status(self, sample: Any) -> None:
        m = json.loads(sample.payload.to_bytes())
        if m["node"] == "rover":
            with self.lock:
                self.rover_status.append((time.monotonic(), int(m["stamp_ns"]), m["message"]))

    def driving_since(self, wall: float) -> bool:
        with self.lock:
            return any(t > wall and speed > 0.05 for t, _, speed in self.odom)

    def stopped_since(self, wall: float) -> bool:
        with self.lock:
            return any(t > wall and speed == 0.0 for t, _, speed in self.odom)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _summary(rc: int, out: str, err: str) -> dict[str, Any]:
    assert rc == 0, (err[-3000:], out[-2000:])
    result: dict[str, Any] = json.loads(out.strip().splitlines()[-1])
    return result


def _plain_peer(endpoint: str) -> Any:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", "[]")
    return conf


def test_two_routers_drive_the_mission_through_a_cut_link(tmp_path: Path) -> None:
    env = {**os.environ, HUBS_ENV: str(tmp_path / "runtime")}
    env.pop("ZENOH_CONFIG", None)
    # the single-hub run of the same scenario, planner and controller: the outcome to match
    rc, out, err = run_launch(
        [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml",
         f"scenario:={SCENARIO}", "planner:=astar", "speed:=8",
         "--no-record", "--port", str(free_port()), "--out", str(tmp_path / "hub"),
         "--timeout", "60", "--json", "--quiet"], 90, ROOT)
    hub_run = _summary(rc, out, err)
    assert hub_run["outcome"] == "reached"

    keys_dir = tmp_path / "keys"
    assert main(["keys", "init", str(keys_dir), "--launch", str(VEHICLE), "--launch",
                 str(STATION), "--name", "router_a", "--name", "router_b"]) == 0
    keys = load_keys(keys_dir)
    pa, pb = free_port(), free_port()
    relay = Relay(pa)
    routers: list[Router] = []
    sessions: list[Any] = []
    view: HostAView | None = None
    launchers: dict[str, subprocess.Popen[str]] = {}
    forgers: list[Forger] = []
    try:
        rules = ["--launch", str(VEHICLE), "--launch", str(STATION)]
        a = Router(["--keys", str(keys_dir), "--name", "router_a", *rules, "--trust", "router_b",
                    "--listen", f"tcp/127.0.0.1:{pa}"], env)
        routers.append(a)
        zid_a = a.zid()
        b = Router(["--keys", str(keys_dir), "--name", "router_b", *rules, "--trust", "router_a",
                    "--listen", f"tcp/127.0.0.1:{pb}",
                    "--connect", f"tcp/127.0.0.1:{relay.port}"], env)
        routers.append(b)
        zid_b = b.zid()
        wait_until(lambda: b.count(f"linked router {zid_a}") == 1, 15.0)
        wait_until(lambda: a.count(f"linked router {zid_b}") == 1, 15.0)
        assert any(line.startswith(f"router {zid_a} listening on tls/127.0.0.1:{pa}")
                   for line in a.lines), a.lines
        # the tool on host A: TLS with the tools certificate and password, router A only
        tool = zenoh.open(tool_config(keys, TOOLS, f"tcp/127.0.0.1:{pa}"))
        sessions.append(tool)
        no_creds = zenoh.open(_plain_peer(f"tcp/127.0.0.1:{pa}"))  # plain TCP: refused
        sessions.append(no_creds)
        view = HostAView(tool)
        # on host A, the planner's stolen certificate and password, and the tools subject,
        # put forged commands: router A's rules let neither send cmd_vel
        stolen = zenoh.open(SessionSecurity(keys).apply(TransportConfig(
            mode="client", connect=(f"tls/127.0.0.1:{pa}",), listen=()).to_zenoh(),
            "planner", accepts=False))
        other_tool = zenoh.open(tool_config(keys, TOOLS, f"tcp/127.0.0.1:{pa}"))
        sessions += [stolen, other_tool]  # (a session hears its own puts: not the viewer's)
        forgers += [Forger(stolen), Forger(other_tool)]
        for f in forgers:
            f.start()

        # each host launches its own half, as docs/routers.md says, against its own router
        mcap_path = tmp_path / "station.mcap"
        for host, file, port, extra in (
                ("vehicle", VEHICLE, pa, [f"scenario:={SCENARIO}", "speed:=8"]),
                ("station", STATION, pb, [f"scenario:={SCENARIO}", "planner:=astar",
                                          "--record", str(mcap_path)])):
            launchers[host] = subprocess.Popen(
                [sys.executable, "-m", "tools.cli", "launch", str(file), *extra,
                 "secure:=true", f"keys:={keys_dir}", f"router:=tcp/127.0.0.1:{port}",
                 "--port", str(free_port()), "--out", str(tmp_path / host),
                 "--timeout", "60", "--json", "--quiet"],
                cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                process_group=0)
        # the rover drives (commands from host B reach it), well before the goal
        t0 = time.monotonic()
        try:
            wait_until(lambda: view is not None and view.driving_since(t0)
                       and len(view.cmd_arrivals) > 50, 40.0)
        except AssertionError:
            raise AssertionError(
                f"no drive seen on host A: {len(view.odom)} odom, {len(view.cmd_arrivals)} "
                f"cmd_vel, launchers {[p.poll() for p in launchers.values()]}, "
                f"A {a.lines}, B {b.lines}") from None
        assert all(p.poll() is None for p in launchers.values()), "a graph ended before the cut"

        t_cut = time.monotonic()
        relay.cut()
        wait_until(lambda: b.count(f"lost link to router {zid_a}") == 1, CUT_S)
        stop_wall_s = wait_until(lambda: view is not None and view.stopped_since(t_cut), CUT_S)
        threading.Event().wait(max(0.0, CUT_S - (time.monotonic() - t_cut)))  # hold the cut
        t_back = time.monotonic()
        relay.restore()
        relink_s = wait_until(lambda: b.count(f"linked router {zid_a}") == 2, 15.0)
        drive_s = wait_until(lambda: view is not None and view.driving_since(t_back), 20.0)
        ends = {host: (*p.communicate(timeout=60), p.returncode)
                for host, p in launchers.items()}
        vehicle, routed = (_summary(rc, out, err) for out, err, rc in ends.values())
        seen_a, seen_b = list(a.lines), list(b.lines)  # before the routers stop
        assert list(no_creds.info.routers_zid()) == [] and list(no_creds.info.peers_zid()) == []
    finally:
        for proc in launchers.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        for f in forgers:
            f.stop.set()
        for f in forgers:
            f.join(5)
        if view is not None:
            view.close()
        for s in sessions:
            s.close()
        codes = [r.stop() for r in reversed(routers)]
        relay.close()
    assert codes == [0, 0] and all(r.count("^router stopped$") == 1 for r in routers), codes

    # nothing forged reached the rover's host or the recorder behind the other router
    assert all(f.sent > 100 for f in forgers) and view.forged == 0, (
        [f.sent for f in forgers], view.forged)
    commands = [json.loads(m.data)["vx"]
                for m in iter_messages(mcap_path, topics=["antfield/demo/cmd_vel"])]
    assert commands and FORGED_VX not in commands

    # the same outcome as the single hub. Not always the same route: the cut holds the
    # rover for 16 s of node time, longer than the controller's progress allowance, so on
    # the link's return it may ask for a new path from where it stopped
    assert routed["outcome"] == hub_run["outcome"] == "reached", routed["reason"]
    assert vehicle["outcome"] == "reached"  # host A's launcher saw the same mission end
    assert routed["collisions"] == hub_run["collisions"] == 0
    assert routed["path_length_m"] < 1.3 * hub_run["path_length_m"], (routed, hub_run)

    # the rover stopped within its command timeout of the last command it got: the timeout,
    # then its next tick (a 50 Hz step); the slack covers the tool seeing the command and
    # the odometry a few milliseconds of wall time (x8 in node time) after the rover did
    last_cmd = max(stamp for t, stamp in view.cmd_arrivals if t < t_cut + 0.5)
    first_stop = min(stamp for t, stamp, speed in view.odom if t > t_cut and speed == 0.0)
    stop_after_s = (first_stop - last_cmd) / 1e9
    assert CMD_TIMEOUT_S - 0.1 <= stop_after_s <= CMD_TIMEOUT_S + STOP_SLACK_S, stop_after_s
    # and stayed stopped until the link came back
    assert all(speed == 0.0 for t, stamp, speed in view.odom
               if first_stop <= stamp and t < t_back), "the rover moved during the cut"
    # it said why, on host A, during the cut
    assert any(t_cut < t < t_back and "no command" in msg
               for t, _, msg in view.rover_status), view.rover_status[-5:]
    # both routers reported the lost link and the link's return
    for router, other, seen in ((a, zid_b, seen_a), (b, zid_a, seen_b)):
        assert router.count(f"lost link to router {other}", seen) == 1, seen
        assert router.count(f"linked router {other}", seen) == 2, seen
    # every node is a client of its own router; the one peer of each is its host's hub
    assert a.count("linked client", seen_a) >= 3, seen_a  # sensor_sim, rover, the tool
    assert b.count("linked client", seen_b) >= 3, seen_b  # planner, controller, recorder
    assert a.count("linked peer", seen_a) == 1 and b.count("linked peer", seen_b) == 1

    # the recorder behind router B recorded host A's odometry before and after the cut
    stamps = [json.loads(m.data)["stamp_ns"]
              for m in iter_messages(mcap_path, topics=["antfield/demo/odom"])]
    assert stamps and min(stamps) < last_cmd < max(stamps)
    print(f"\nrover stopped {stop_after_s:.3f} s (node time) after its last command; "
          f"path {routed['path_length_m']:.2f} m vs {hub_run['path_length_m']:.2f} m on one "
          f"hub; wall {routed['wall_time_s']:.1f} s vs {hub_run['wall_time_s']:.1f} s; "
          f"stopped {stop_wall_s:.2f} s (wall) after the cut; relinked {relink_s:.2f} s and "
          f"driving {relink_s + drive_s:.2f} s after the relay reopened; "
          f"{routed['global_paths']} global paths vs {hub_run['global_paths']}")
