"""The link trusts only its vehicle (docs/mavlink.md#trust), tried as a local attacker would.

The simulated rover (``run_rover`` on a thread) and a :class:`MavlinkLink` talk over
loopback UDP; the attacker is a plain UDP socket on 127.0.0.1 sending MAVLink frames it
encodes itself, a bounded burst each time:

- sockets: ``udpout`` binds 127.0.0.1 (not every interface) and takes datagrams from its
  peer only; ``udpin`` answers only the address its vehicle speaks from;
- identity: HEARTBEAT / LOCAL_POSITION_NED claiming another system or component are
  counted and dropped; ``target_system`` 0 locks onto an autopilot, never a ground station;
- signing: with the same system id (which identity cannot tell apart) unsigned and
  wrongly signed frames are counted and dropped on a signed link, and go through an
  unsigned one (the control that shows the forgery works); a forged far-future
  timestamp does not cut the signed link; the rover refuses a forged disarm when signed;
  SETUP_SIGNING turns signing on at both ends.
"""

from __future__ import annotations

import select
import socket
import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.mavlink_rover import AutopilotConfig, RoverAutopilot
from robot_sim.nodes.mavlink_rover import run_rover
from stack.errors import ConfigError
from stack.nodes.vehicle_bridge import VehicleBridgeNode, VehicleBridgeParams
from stack.vehicle.mavlink_link import (
    LinkConfig,
    MavlinkLink,
    _MAVLink,
    is_loopback_url,
    open_connection,
    signing_timestamp,
)
from stack.vehicle.signing import signing_key_from_text
from tests.helpers.procs import free_port, wait_until

pytestmark = pytest.mark.timeout(60)

HOST = "127.0.0.1"
KEY = signing_key_from_text("antfield trust test key")
WRONG_KEY = signing_key_from_text("not the key")
FAR = 200.0  # metres: where the forged positions put the vehicle
BURST = 40


def heartbeat(mav_type: int = mav.MAV_TYPE_GROUND_ROVER,
              autopilot: int = mav.MAV_AUTOPILOT_ARDUPILOTMEGA) -> Any:
    return mav.MAVLink_heartbeat_message(mav_type, autopilot, 0, 4, mav.MAV_STATE_ACTIVE, 3)


def position(x: float = FAR) -> Any:
    return mav.MAVLink_local_position_ned_message(1000, x, x, 0.0, 5.0, 5.0, 0.0)


def disarm(target: int = 1) -> Any:
    return mav.MAVLink_command_long_message(target, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            0.0, 21196.0, 0, 0, 0, 0, 0)


class Attacker:
    """A UDP socket on 127.0.0.1 that sends frames claiming any system and component,
    unsigned or signed with a key and timestamp of its choosing."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, 0))
        self.sent = 0

    def send(self, port: int, make: Callable[[], Any], *, system: int, component: int = 1,
             key: bytes | None = None, timestamp: int | None = None, count: int = BURST,
             link_id: int = 0) -> None:
        enc = mav.MAVLink(None, srcSystem=system, srcComponent=component)
        if key is not None:
            enc.signing.secret_key = key
            enc.signing.sign_outgoing = True
            enc.signing.link_id = link_id
            enc.signing.timestamp = signing_timestamp() if timestamp is None else timestamp
        for _ in range(count):
            self.sock.sendto(make().pack(enc), (HOST, port))
            self.sent += 1

    def received(self, wait_s: float) -> int:
        """Datagrams that reached the attacker within ``wait_s``."""
        n = 0
        while select.select([self.sock], [], [], wait_s)[0]:
            self.sock.recv(65535)
            n += 1
            wait_s = 0.05
        return n

    def close(self) -> None:
        self.sock.close()


class Rover:
    """The simulated rover served on a thread; ``counters`` are its drop counts."""

    def __init__(self, url: str, key: bytes | None = None) -> None:
        self.autopilot = RoverAutopilot(AutopilotConfig(estimate_delay_s=0.2))
        self.counters: dict[str, int] = {}
        self.bound: list[tuple[str, int]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=run_rover, args=(self.autopilot, url),
            kwargs={"signing_key": key, "stop": self.stop, "counters": self.counters,
                    "on_bound": self.bound.append}, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)


@pytest.fixture
def peers() -> Iterator[Callable[..., tuple[MavlinkLink, Rover, list[Any]]]]:
    """``make(key=..., rover_key=..., **link)``: a link on udpin:127.0.0.1:0, the rover
    sending to it, and the list of every message the link took as the vehicle's."""
    made: list[Any] = []

    def make(key: bytes | None = None, rover_key: bytes | None = None,
             **link_kw: Any) -> tuple[MavlinkLink, Rover, list[Any]]:
        link = MavlinkLink(LinkConfig(url=f"udpin:{HOST}:0", signing_key=key, **link_kw))
        taken: list[Any] = []
        link.add_listener(taken.append)
        link.start()
        made.append(link)
        rover = Rover(f"udpout:{HOST}:{link.local_port}", rover_key)
        made.append(rover)
        link.wait_heartbeat(10)
        return link, rover, taken

    try:
        yield make
    finally:
        for m in reversed(made):
            m.close()


@pytest.fixture
def attacker() -> Iterator[Attacker]:
    a = Attacker()
    try:
        yield a
    finally:
        a.close()


def forged_positions(taken: list[Any]) -> int:
    return sum(1 for m in list(taken)
               if m.get_type() == "LOCAL_POSITION_NED" and abs(m.x) > FAR / 2)


def port_of(link: MavlinkLink) -> int:
    port = link.local_port
    assert port is not None
    return port


# --- sockets ----------------------------------------------------------------------------


def test_udpout_binds_loopback_and_hears_only_its_peer(attacker: Attacker) -> None:
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind((HOST, 0))
    conn = open_connection(f"udpout:{HOST}:{peer.getsockname()[1]}")
    try:
        assert conn.port.getsockname()[0] == HOST  # pymavlink alone: 0.0.0.0 at first send
        assert conn.port.getpeername() == peer.getsockname()
        me = conn.port.getsockname()
        attacker.sock.sendto(b"forged", me)
        peer.sendto(b"genuine", me)
        assert select.select([conn.port], [], [], 2.0)[0]
        assert conn.port.recv(100) == b"genuine"  # the kernel dropped the attacker's
        assert not select.select([conn.port], [], [], 0.2)[0]
    finally:
        conn.close()
        peer.close()


def test_rover_socket_is_bound_to_loopback(peers: Any) -> None:
    _link, rover, _ = peers()
    assert rover.bound and rover.bound[0][0] == HOST


def test_udpin_answers_only_its_vehicle(peers: Any, attacker: Attacker) -> None:
    """pymavlink's ``udpin`` sends to every address it has heard from; the link answers
    only where its vehicle's messages came from."""
    link, _rover, _ = peers(gcs_heartbeat_hz=20.0)
    attacker.send(port_of(link), heartbeat, system=7)
    attacker.send(port_of(link), position, system=7)
    # the link heard the attacker, but sends its 20 Hz heartbeats to the vehicle only
    wait_until(lambda: link.stats().foreign_messages >= 2 * BURST, 5.0)
    assert attacker.received(0.5) == 0
    signed, _rover, _ = peers(key=KEY, rover_key=KEY, gcs_heartbeat_hz=20.0)
    attacker.send(port_of(signed), heartbeat, system=1)  # the vehicle's ids, unsigned
    wait_until(lambda: signed.stats().unsigned_dropped >= BURST, 5.0)
    assert attacker.received(0.5) == 0


def test_loopback_urls() -> None:
    assert is_loopback_url("udpin:127.0.0.1:14550") and is_loopback_url("tcp:localhost:5760")
    assert is_loopback_url("udpout:[::1]:14550") and is_loopback_url("udpin:127.0.0.2:1")
    for url in ("udpin:0.0.0.0:14550", "udpout:192.168.1.5:14550", "/dev/ttyUSB0",
                "tcp:vehicle.example:5760", "udpin::14550"):
        assert not is_loopback_url(url), url


# --- identity ---------------------------------------------------------------------------


def test_other_systems_and_components_are_counted_and_dropped(
    peers: Any, attacker: Attacker,
) -> None:
    link, _rover, taken = peers()
    port = port_of(link)
    attacker.send(port, heartbeat, system=7)
    attacker.send(port, position, system=7)
    attacker.send(port, position, system=1, component=50)  # the vehicle's id, another part
    wait_until(lambda: link.stats().foreign_messages >= 3 * BURST, 5.0)
    assert forged_positions(taken) == 0
    assert link.foreign_sources() == {(7, 1): 2 * BURST, (1, 50): BURST}
    assert (link.target_system, link.target_component) == (1, 1)
    wait_until(lambda: link.latest("LOCAL_POSITION_NED") is not None, 5.0)
    assert abs(link.latest("LOCAL_POSITION_NED").x) < 1.0  # the vehicle's own


def test_target_zero_locks_onto_an_autopilot_not_a_ground_station(
    peers: Any, attacker: Attacker,
) -> None:
    link = MavlinkLink(LinkConfig(url=f"udpin:{HOST}:0", target_system=0)).start()
    taken: list[Any] = []
    link.add_listener(taken.append)
    rover: Rover | None = None
    try:
        port = port_of(link)
        attacker.send(port, lambda: heartbeat(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID),
                      system=9, count=5)
        attacker.send(port, position, system=9, count=5)
        wait_until(lambda: link.stats().foreign_messages >= 10, 5.0)
        assert link.target_system == 0 and not taken  # nothing taken before a vehicle
        rover = Rover(f"udpout:{HOST}:{port}")
        link.wait_heartbeat(10)
        assert (link.target_system, link.target_component) == (1, 1)
    finally:
        if rover is not None:
            rover.close()
        link.close()


# --- signing ----------------------------------------------------------------------------


def test_same_system_forgeries_pass_an_unsigned_link(peers: Any, attacker: Attacker) -> None:
    """The control: identity alone cannot tell a forgery claiming the vehicle's own ids."""
    link, _rover, taken = peers()
    attacker.send(port_of(link), position, system=1)
    wait_until(lambda: forged_positions(taken) >= BURST // 2, 5.0)


def test_signed_link_drops_unsigned_and_wrongly_signed(peers: Any, attacker: Attacker) -> None:
    link, _rover, taken = peers(key=KEY, rover_key=KEY)
    port = port_of(link)
    attacker.send(port, heartbeat, system=1)
    attacker.send(port, position, system=1)
    attacker.send(port, position, system=1, key=WRONG_KEY)
    attacker.send(port, heartbeat, system=1, key=WRONG_KEY)
    wait_until(lambda: link.stats().unsigned_dropped >= 2 * BURST
               and link.stats().bad_signature_dropped >= 2 * BURST, 5.0)
    assert forged_positions(taken) == 0
    before = len(taken)
    wait_until(lambda: len(taken) > before + 2, 5.0)  # the vehicle's own still come in
    assert link.link_ok and link.stats().foreign_messages == 0


def test_forged_future_timestamp_does_not_cut_a_signed_link(
    peers: Any, attacker: Attacker,
) -> None:
    """pymavlink's own check stores a frame's timestamp before checking its signature:
    one bad frame stamped in the far future made every genuine one after it "old"."""
    link, _rover, taken = peers(key=KEY, rover_key=KEY)
    attacker.send(port_of(link), position, system=1, key=WRONG_KEY,
                  timestamp=(1 << 48) - 1, count=5)
    wait_until(lambda: link.stats().bad_signature_dropped >= 5, 5.0)
    n = sum(1 for m in list(taken) if m.get_type() == "HEARTBEAT")
    wait_until(lambda: sum(1 for m in list(taken) if m.get_type() == "HEARTBEAT") >= n + 2,
               5.0)
    assert forged_positions(taken) == 0


def test_codec_keeps_the_stream_timestamp_of_a_frame_that_fails() -> None:
    genuine = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    genuine.signing.secret_key, genuine.signing.sign_outgoing = KEY, True
    genuine.signing.timestamp = signing_timestamp()
    forger = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    forger.signing.secret_key, forger.signing.sign_outgoing = WRONG_KEY, True
    forger.signing.timestamp = (1 << 48) - 1
    rx = _MAVLink(None, srcSystem=255, srcComponent=190)
    rx.robust_parsing = True
    rx.signing.secret_key = KEY
    got = rx.parse_buffer(position().pack(forger)) or []
    assert [m.get_type() for m in got] == ["BAD_DATA"]
    got = rx.parse_buffer(heartbeat().pack(genuine)) or []
    assert [m.get_type() for m in got] == ["HEARTBEAT"]


def test_signed_rover_refuses_a_forged_disarm(attacker: Attacker) -> None:
    for key, disarmed in ((KEY, False), (None, True)):  # signed, then the unsigned control
        port = free_port(socket.SOCK_DGRAM)
        rover = Rover(f"udpin:{HOST}:{port}", key)
        link = MavlinkLink(LinkConfig(url=f"udpout:{HOST}:{port}", signing_key=key)).start()
        try:
            link.wait_heartbeat(10)
            wait_until(lambda r=rover: r.autopilot.has_estimate, 5.0)
            link.set_mode("GUIDED")
            link.arm()
            assert rover.autopilot.armed
            attacker.send(port, disarm, system=255, component=190, count=5)
            attacker.send(port, disarm, system=255, component=190, key=WRONG_KEY, count=5)
            if disarmed:
                wait_until(lambda r=rover: not r.autopilot.armed, 5.0)
                continue
            wait_until(lambda r=rover: r.counters.get("unsigned_dropped", 0) >= 5
                       and r.counters.get("bad_signature_dropped", 0) >= 5, 5.0)
            assert rover.autopilot.armed
            link.disarm()  # the genuine, signed one still works
            assert not rover.autopilot.armed
        finally:
            link.close()
            rover.close()


def test_setup_signing_turns_signing_on_at_both_ends(peers: Any, attacker: Attacker) -> None:
    link, rover, taken = peers()
    raw: list[bytes] = []
    link.add_raw_hook(lambda _d, data, _t: raw.append(data))
    assert not link.signed
    link.setup_signing(KEY)
    assert link.signed
    wait_until(lambda: rover.counters.get("signing") == 1, 5.0)
    n = len(taken)
    wait_until(lambda: len(taken) > n + 3, 5.0)  # the rover's frames are signed now
    attacker.send(port_of(link), position, system=1)
    wait_until(lambda: link.stats().unsigned_dropped >= BURST, 5.0)
    assert forged_positions(taken) == 0
    assert raw and not any(KEY in frame for frame in raw)  # the key never reaches a hook


# --- the bridge's parameters ------------------------------------------------------------


def test_bridge_refuses_an_unsigned_link_beyond_this_machine(tmp_path: Any) -> None:
    for url in ("udpin:0.0.0.0:14550", "udpout:192.0.2.10:14550", "/dev/ttyUSB0"):
        with pytest.raises(ConfigError, match="reaches beyond this machine and the link is "
                           "unsigned: give signing_key_file"):
            VehicleBridgeParams(url=url).link_config()
        assert VehicleBridgeParams(url=url, insecure=True).link_config().signing_key is None
        signed = VehicleBridgeParams(url=url, run_key_dir=str(tmp_path)).link_config()
        assert signed.signing_key is not None and len(signed.signing_key) == 32
    assert VehicleBridgeParams(url="udpin:127.0.0.1:0").link_config().signing_key is None


def test_bridge_flags_insecure_and_key_file(tmp_path: Any) -> None:
    from stack.nodes.base import build_parser
    from stack.vehicle.signing import load_signing_key, write_signing_key

    key_file = write_signing_key(tmp_path)
    parser = build_parser(VehicleBridgeNode)
    args = parser.parse_args(["--params-json", '{"url": "udpin:0.0.0.0:1"}', "--insecure"])
    params = VehicleBridgeNode.params_from_args(args)
    assert isinstance(params, VehicleBridgeParams) and params.insecure
    args = parser.parse_args(["--params-json", '{"url": "udpin:0.0.0.0:1"}',
                              "--signing-key-file", str(key_file)])
    params = VehicleBridgeNode.params_from_args(args)
    assert isinstance(params, VehicleBridgeParams)
    assert params.link_config().signing_key == load_signing_key(key_file)


def test_bridge_cli_exits_2_on_an_insecure_url(capsys: pytest.CaptureFixture[str]) -> None:
    from stack.nodes.vehicle_bridge import main
    from stack.transport.memory import InMemoryBus

    bus = InMemoryBus("trust")
    code = main(["--params-json", '{"url": "udpin:0.0.0.0:0"}'], bus=bus)
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "reaches beyond this machine" in err[0] and "--insecure" in err[0]


def test_rover_cli_exits_2_on_a_bad_key_file(tmp_path: Any,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from robot_sim.nodes.mavlink_rover import main

    code = main(["--no-bus", "--url", f"udpout:{HOST}:9", "--signing-key-file",
                 str(tmp_path / "none.key")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "none.key: no such file" in err[0], err


def test_bridge_reports_drops_in_its_status_and_log(attacker: Attacker) -> None:
    from stack.messages import foxglove as fg
    from stack.messages.topics import LOG, VEHICLE_STATUS
    from stack.transport.memory import InMemoryBus

    bus = InMemoryBus("trust", synchronous=False)
    probe = InMemoryBus("trust", network=bus.network, synchronous=False)
    got: dict[str, list[Any]] = {VEHICLE_STATUS.name: [], LOG.name: []}
    for topic in (VEHICLE_STATUS, LOG):
        probe.subscribe(topic, lambda s, n=topic.name: got[n].append(s.msg))
    node = VehicleBridgeNode(bus, VehicleBridgeParams(
        url=f"udpin:{HOST}:0", signing_key=KEY.hex(), drop_log_interval_s=0.2,
        connect_timeout_s=10, arm_timeout_s=5, publish_raw=False))
    node.start()
    spin = threading.Thread(target=node.spin, daemon=True)
    spin.start()
    rover: Rover | None = None
    try:
        port = port_of(node.link)
        rover = Rover(f"udpout:{HOST}:{port}", KEY)
        node.link.wait_heartbeat(10)
        attacker.send(port, position, system=1)
        attacker.send(port, position, system=1, key=WRONG_KEY)

        def counted() -> bool:
            st = got[VEHICLE_STATUS.name]
            c = st[-1].counters if st else {}
            return bool(c.get("signed") == 1 and c.get("unsigned_dropped", 0) >= BURST
                        and c.get("bad_signature_dropped", 0) >= BURST)

        wait_until(counted, 10.0)
        wait_until(lambda: any(
            m.level == fg.LogLevel.WARNING and "dropped MAVLink messages" in m.message
            and "unsigned" in m.message and "bad signature" in m.message
            for m in list(got[LOG.name])), 10.0)
        assert node.counters["unsigned_dropped"] >= BURST  # node/status carries them too
    finally:
        node.request_stop()
        spin.join(timeout=5)
        node.close()
        if rover is not None:
            rover.close()
        probe.close()
