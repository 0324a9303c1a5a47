"""The bridge and the simulated rover against real MAVLink peers, on loopback UDP.

- MAVProxy (a real ground station and router) between the bridge and the rover:
  GUIDED, arming and velocity setpoints move the rover through it, a short AUTO mission
  reaches its goal through it, the bridge's SIGINT shutdown leaves the rover in HOLD and
  disarmed inside the launcher's 1 s SIGINT window, and faults behind the router: a
  SIGSTOPped rover (MAVProxy keeps running) is link loss within 3.5 s and recovers,
  garbage on the bridge's port is counted and dropped, a refused arm ends with the
  vehicle's reason.
- MAVSDK (mavsdk-grpc's asyncio API and its bundled ``mavsdk_server``): an independent
  client connects to the simulated rover, arms, runs offboard velocity, the rover
  moves, and disarms.

Every process is started here and stopped by PID in ``finally``; every wait has a
timeout. Ports come from the kernel (bind to port 0 on 127.0.0.1).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from stack.messages import antfield as af
from stack.messages.topics import CMD_VEL, LOG, ODOM, PATH, VEHICLE_STATUS
from stack.nav.interfaces import Velocity
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.transport.config import TransportConfig
from stack.transport.memory import InMemoryBus
from stack.transport.zenoh_bus import ZenohBus
from stack.vehicle.mavlink_link import LinkConfig, MavlinkLink
from stack.vehicle.session import ArmingFailed, SessionConfig, SessionState, VehicleSession
from tests.helpers.procs import wait_until

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
HOST = "127.0.0.1"
MODE_HOLD, MODE_GUIDED = 4, 15
MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM = 176, 400


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])




class Proc:
    """A child process stopped by its PID: SIGCONT (if paused), ``first`` signal, then
    SIGKILL after ``grace_s``."""

    def __init__(self, argv: list[str], name: str, **kw: Any) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            argv, cwd=kw.pop("cwd", ROOT), stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, **kw,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            self.lines.append(raw.decode("utf-8", "replace").rstrip())

    @property
    def pid(self) -> int:
        return self.proc.pid

    def send(self, sig: int) -> None:
        os.kill(self.proc.pid, sig)

    def stop(self, first: int = signal.SIGTERM, grace_s: float = 3.0) -> int | None:
        if self.proc.poll() is None:
            self.send(signal.SIGCONT)
            self.send(first)
            try:
                self.proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._reader.join(timeout=2)
        return self.proc.returncode

    def output(self) -> str:
        return "\n".join(self.lines[-40:])


def start_rover(port: int, *extra: str) -> Proc:
    return Proc([sys.executable, "-m", "robot_sim.nodes.mavlink_rover", "--no-bus",
                 "--url", f"udpout:{HOST}:{port}", "--estimate-delay-s", "0.3", *extra],
                "rover")


def mavproxy_exe() -> str:
    exe = shutil.which("mavproxy.py", path=str(BIN)) or shutil.which("mavproxy.py")
    if exe is None:
        pytest.skip("MAVProxy is not installed (pip install MAVProxy==1.8.75)")
    return exe


def start_mavproxy(master: int, outs: list[int], state_dir: Path) -> Proc:
    """MAVProxy with its default modules as a ground station and router: the rover's
    udpout reaches ``master``, every ``outs`` port gets the vehicle's traffic."""
    argv = [mavproxy_exe(), f"--master=udpin:{HOST}:{master}",
            *[f"--out=udpout:{HOST}:{p}" for p in outs],
            "--daemon", "--non-interactive", f"--state-basedir={state_dir}"]
    return Proc(argv, "mavproxy", cwd=state_dir)


class Router:
    """rover -> MAVProxy -> (bridge ports): each piece stopped by PID in ``close``."""

    def __init__(self, tmp: Path, outs: int = 1, *rover_args: str) -> None:
        self.master = free_port()
        self.outs = [free_port() for _ in range(outs)]
        self.procs: list[Proc] = []
        self.mavproxy = start_mavproxy(self.master, self.outs, tmp)
        self.procs.append(self.mavproxy)
        self.rover = start_rover(self.master, *rover_args)
        self.procs.append(self.rover)

    def close(self) -> None:
        for p in reversed(self.procs):
            p.stop()

    def diagnostics(self) -> str:
        return "\n".join(f"--- {p.name} (rc {p.proc.returncode}):\n{p.output()}"
                         for p in self.procs)


@pytest.fixture
def router(tmp_path: Path) -> Iterator[Callable[..., Router]]:
    made: list[Router] = []

    def make(outs: int = 1, *rover_args: str) -> Router:
        r = Router(tmp_path, outs, *rover_args)
        made.append(r)
        return r

    try:
        yield make
    finally:
        for r in made:
            r.close()


class BridgeHarness:
    """The bridge node on an InMemoryBus with a probe session beside it."""

    def __init__(self, **params: Any) -> None:
        self.bus = InMemoryBus("p", synchronous=False)
        self.probe = InMemoryBus("p", network=self.bus.network, synchronous=False)
        self.got: dict[str, list[Any]] = {t.name: [] for t in (ODOM, VEHICLE_STATUS, LOG)}
        for topic in (ODOM, VEHICLE_STATUS, LOG):
            self.probe.subscribe(topic, lambda s, n=topic.name: self.got[n].append(s.msg))
        base: dict[str, Any] = {"arm_timeout_s": 5.0, "connect_timeout_s": 20.0}
        self.node = VehicleBridgeNode(self.bus, VehicleBridgeParams(**{**base, **params}))
        self.node.start()
        self.thread = threading.Thread(target=self.node.spin, daemon=True)
        self.thread.start()

    def status(self) -> af.VehicleStatus | None:
        s = self.got[VEHICLE_STATUS.name]
        return s[-1] if s else None

    def state_is(self, state: str) -> bool:
        st = self.status()
        return st is not None and st.system_status == state

    def odom(self) -> af.Odometry:
        return self.got[ODOM.name][-1]  # type: ignore[no-any-return]

    def close(self) -> None:
        self.node.request_stop()
        self.thread.join(timeout=5)
        self.node.close()
        self.probe.close()


@pytest.fixture
def bridge() -> Iterator[Callable[..., BridgeHarness]]:
    made: list[BridgeHarness] = []

    def make(**params: Any) -> BridgeHarness:
        h = BridgeHarness(**params)
        made.append(h)
        return h

    try:
        yield make
    finally:
        for h in made:
            h.close()


# --- MAVProxy ---------------------------------------------------------------------------------


def test_bridge_drives_the_rover_through_mavproxy(
    router: Callable[..., Router], bridge: Callable[..., BridgeHarness]
) -> None:
    r = router()
    h = bridge(url=f"udpin:{HOST}:{r.outs[0]}", origin=(0.0, 0.0, 0.0))
    try:
        wait_until(lambda: h.state_is("active"), 20)
    except AssertionError:
        pytest.fail(f"bridge never became active through MAVProxy\n{r.diagnostics()}")
    wait_until(lambda: (s := h.status()) is not None and s.armed and s.mode == "GUIDED", 2.5)
    st = h.status()
    assert st is not None and st.link == "ok" and st.counters["rx_messages"] > 0
    wait_until(lambda: bool(h.got[ODOM.name]), 3)
    x0 = h.odom().pose.x

    def moved() -> bool:  # the controller keeps commanding forward (the rover faces +x)
        h.probe.publish(CMD_VEL, af.VelocityCommand(stamp_ns=time.time_ns(), vx=0.5))
        return h.odom().pose.x - x0 > 1.0

    wait_until(moved, 8, step_s=0.05)
    assert abs(h.odom().pose.y) < 0.15
    assert h.node.link.stats().bad_frames == 0  # MAVProxy forwards whole frames


def test_mission_reaches_its_goal_through_mavproxy(
    router: Callable[..., Router], bridge: Callable[..., BridgeHarness]
) -> None:
    r = router()
    h = bridge(url=f"udpin:{HOST}:{r.outs[0]}", origin=(0.0, 0.0, 0.0), mission=True,
               mission_speed_m_s=1.0)
    goal = (2.0, 2.0)
    h.probe.declare_latched(PATH, af.GlobalPath(
        stamp_ns=1, points=((0.0, 0.0), (2.0, 0.0), goal), planner="test", length_m=4.0,
        plan_id=1))
    wait_until(lambda: h.node.mission_uploads == 1, 20)
    wait_until(lambda: (s := h.status()) is not None and s.mode == "AUTO", 3)

    def at_goal() -> bool:
        o = h.odom()
        return math.hypot(o.pose.x - goal[0], o.pose.y - goal[1]) < 0.6

    wait_until(at_goal, 15)
    wait_until(lambda: h.state_is("stopped"), 10)  # mission complete: HOLD, then disarm
    wait_until(lambda: (s := h.status()) is not None and not s.armed and s.mode == "HOLD", 3)


def test_sigint_leaves_the_rover_in_hold_and_disarmed_within_one_second(
    router: Callable[..., Router],
) -> None:
    """The bridge as its own process on Zenoh, stopped by SIGINT as the launcher does;
    a second MAVProxy output lets the test watch the vehicle's answers and HEARTBEAT."""
    r = router(2)
    hub = f"tcp/{HOST}:{free_port(socket.SOCK_STREAM)}"
    bus = ZenohBus(TransportConfig(listen=(hub,), connect=()), "mp")
    statuses: list[af.VehicleStatus] = []
    bus.subscribe(VEHICLE_STATUS, lambda s: statuses.append(s.msg))
    seen: queue.SimpleQueue[tuple[float, Any]] = queue.SimpleQueue()
    watch = MavlinkLink(LinkConfig(url=f"udpin:{HOST}:{r.outs[1]}", gcs_heartbeat_hz=0))
    watch.add_listener(lambda m: seen.put((time.monotonic(), m))
                       if m.get_type() in ("COMMAND_ACK", "HEARTBEAT") else None)
    params = {"url": f"udpin:{HOST}:{r.outs[0]}", "origin": [0.0, 0.0, 0.0],
              "arm_timeout_s": 5.0, "connect_timeout_s": 20.0}
    proc = Proc([sys.executable, "-m", "stack.nodes.vehicle_bridge", "--name", "vehicle_bridge",
                 "--namespace", "mp", "--params-json", json.dumps(params), "--connect", hub],
                "vehicle_bridge", env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        watch.start()
        try:
            wait_until(lambda: bool(statuses) and statuses[-1].system_status == "active", 25)
        except AssertionError:
            pytest.fail(f"bridge not active\n{proc.output()}\n{r.diagnostics()}")
        wait_until(lambda: watch.snapshot().armed and watch.snapshot().mode == MODE_GUIDED, 3)
        while not seen.empty():
            seen.get_nowait()
        t_int = time.monotonic()
        proc.send(signal.SIGINT)
        acks: dict[int, float] = {}
        hb_ok: float | None = None
        exited: float | None = None
        deadline = t_int + 3.0
        while (hb_ok is None or exited is None) and time.monotonic() < deadline:
            if exited is None and proc.proc.poll() is not None:
                exited = time.monotonic() - t_int
            try:
                t, m = seen.get(timeout=0.01)
            except queue.Empty:
                continue
            if m.get_type() == "COMMAND_ACK" and int(m.result) == 0:
                acks.setdefault(int(m.command), t - t_int)
            elif m.get_type() == "HEARTBEAT" and MAV_CMD_COMPONENT_ARM_DISARM in acks \
                    and int(m.custom_mode) == MODE_HOLD and not int(m.base_mode) & 128:
                hb_ok = t - t_int
        assert MAV_CMD_DO_SET_MODE in acks and MAV_CMD_COMPONENT_ARM_DISARM in acks, acks
        assert acks[MAV_CMD_DO_SET_MODE] <= acks[MAV_CMD_COMPONENT_ARM_DISARM] < 1.0, acks
        assert hb_ok is not None, "the rover's HEARTBEAT never said HOLD + disarmed"
        assert exited is not None and exited < 1.0, exited  # before the launcher's SIGTERM
        assert proc.proc.returncode == 0, proc.output()
        print(f"SIGINT -> HOLD ack {acks[MAV_CMD_DO_SET_MODE]:.3f} s, disarm ack "
              f"{acks[MAV_CMD_COMPONENT_ARM_DISARM]:.3f} s, exit {exited:.3f} s, "
              f"HEARTBEAT HOLD+disarmed {hb_ok:.3f} s")
    finally:
        proc.stop(first=signal.SIGINT)
        watch.close()
        bus.close()


# --- faults behind the router -------------------------------------------------------------------


def test_faults_through_mavproxy_link_loss_garbage_recovery(
    router: Callable[..., Router],
) -> None:
    r = router()
    link = MavlinkLink(LinkConfig(url=f"udpin:{HOST}:{r.outs[0]}"))
    session = VehicleSession(link, SessionConfig(heartbeat_timeout_s=20, arm_timeout_s=5))
    try:
        link.start()
        session.start()
        assert session.state == SessionState.ACTIVE
        # garbage and truncated frames on the bridge's own port: counted, dropped
        port = link.local_port
        assert port is not None
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(30):
                s.sendto(os.urandom(20 + i), (HOST, port))
                s.sendto(bytes([0xFD, 30, 0, 0, 0, 1, 1, 84, 0, 0, 1, 2]), (HOST, port))
        wait_until(lambda: link.bad_frames >= 30, 3)
        assert session.state == SessionState.ACTIVE and link.link_ok
        # the rover paused for 5 s while MAVProxy keeps running (and sending its own
        # HEARTBEATs upstream): the vehicle's silence is link loss within 3.5 s
        r.rover.send(signal.SIGSTOP)
        t_stop = time.monotonic()
        lost = wait_until(lambda: session.state == SessionState.LINK_LOST, 4.0)
        assert lost <= 3.5 and not link.link_ok
        sent = link.stats().setpoints_sent
        session.set_command(Velocity(0.3))
        wait_until(lambda: time.monotonic() - t_stop >= 5.0, 6.0)
        assert link.stats().setpoints_sent == sent  # nothing streamed into a lost link
        r.rover.send(signal.SIGCONT)
        wait_until(lambda: session.state == SessionState.LINK_RECOVERED, 3.0)
        session.rearm()  # explicitly, as the bridge does on a new goal
        assert session.state == SessionState.ACTIVE
        wait_until(lambda: link.snapshot().armed, 2.0)
        assert session.shutdown() == []
        wait_until(lambda: not link.snapshot().armed and link.snapshot().mode == MODE_HOLD, 2.5)
        assert link.stats().link_losses == 1
    finally:
        session.cancel()
        link.close()


def test_refused_arm_through_mavproxy_names_the_reason(router: Callable[..., Router]) -> None:
    r = router(1, "--arm-refusal", "Hardware safety switch")
    link = MavlinkLink(LinkConfig(url=f"udpin:{HOST}:{r.outs[0]}"))
    session = VehicleSession(link, SessionConfig(
        heartbeat_timeout_s=20, arm_timeout_s=1.5, arm_backoff_initial_s=0.2,
        arm_backoff_max_s=0.4))
    try:
        link.start()
        link.wait_heartbeat(20)
        t0 = time.monotonic()
        with pytest.raises(ArmingFailed, match="PreArm: Hardware safety switch"):
            session.start()
        assert time.monotonic() - t0 < 8.0 and session.state == SessionState.FAILED
    finally:
        link.close()


# --- MAVSDK -----------------------------------------------------------------------------------


def test_mavsdk_arms_runs_offboard_velocity_and_disarms() -> None:
    mavsdk_grpc = pytest.importorskip(
        "mavsdk_grpc", reason="mavsdk-grpc is not installed (pip install mavsdk-grpc==4.0.5)")
    from mavsdk_grpc.offboard import VelocityNedYaw

    server_bin = Path(mavsdk_grpc.__file__).parent / "bin" / "mavsdk_server"
    if not os.access(server_bin, os.X_OK):
        pytest.skip(f"mavsdk-grpc has no runnable bundled server at {server_bin}")
    udp, grpc_port = free_port(), free_port(socket.SOCK_STREAM)
    server = Proc([str(server_bin), "-p", str(grpc_port), f"udpin://{HOST}:{udp}"],
                  "mavsdk_server")
    rover = start_rover(udp)

    async def drive() -> dict[str, Any]:
        drone = mavsdk_grpc.System(mavsdk_server_address=HOST, port=grpc_port)
        await drone.connect()
        async for cs in drone.core.connection_state():
            if cs.is_connected:
                break
        async for health in drone.telemetry.health():
            if health.is_local_position_ok and health.is_home_position_ok:
                break
        await drone.action.arm()
        async for armed in drone.telemetry.armed():
            if armed:
                break
        async for pv in drone.telemetry.position_velocity_ned():
            start = pv.position
            break
        await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.5, 0.0, 90.0))
        await drone.offboard.start()
        async for mode in drone.telemetry.flight_mode():
            offboard_mode = str(mode)
            break
        t0 = time.monotonic()
        async for pv in drone.telemetry.position_velocity_ned():
            moved_east = pv.position.east_m - start.east_m
            if moved_east > 1.0 or time.monotonic() - t0 > 6.0:
                drift_north = abs(pv.position.north_m - start.north_m)
                break
        await drone.offboard.stop()
        await drone.action.disarm()
        async for armed in drone.telemetry.armed():
            if not armed:
                break
        return {"mode": offboard_mode, "east": moved_east, "north": drift_north}

    try:
        try:
            got = asyncio.run(asyncio.wait_for(drive(), 30))
        except TimeoutError:
            pytest.fail(f"MAVSDK did not finish within 30 s\n{server.output()}\n"
                        f"{rover.output()}")
        assert got["mode"] == "OFFBOARD"  # MAVSDK's name for Rover GUIDED
        assert got["east"] > 1.0 and got["north"] < 0.2, got
        assert "Arming motors" in server.output()  # the rover's STATUSTEXT reached MAVSDK
    finally:
        rover.stop()
        server.stop()
