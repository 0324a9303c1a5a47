"""The MAVLink link to one vehicle: the only module in ``stack`` that imports pymavlink.

A :class:`MavlinkLink` opens a connection by pymavlink URL (``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT`` or a serial device with a
baud rate), speaks MAVLink 2 with the ``ardupilotmega`` dialect set explicitly on the
connection (never through ``MAVLINK20`` / ``MAVLINK_DIALECT`` environment variables),
optionally signs and verifies with a 32-byte key, and runs one receive thread that
parses every datagram, counts and drops bad frames, tracks the vehicle's HEARTBEAT
(link lost after ``heartbeat_timeout_s``), and sends the ground station's own
HEARTBEAT at 1 Hz. Send helpers cover what a ground-rover bridge needs: modes, arming,
message rates, velocity setpoints and the mission protocol. Command failures raise
:class:`CommandRejected` / :class:`CommandTimeout` carrying the operation, the
vehicle's result and its STATUSTEXT reason (MAVSDK's ActionError style).

Trust (docs/mavlink.md#trust): the link takes vehicle messages only from its target
system and component (``target_system`` 0: the first autopilot HEARTBEAT's), and counts
and drops the rest (:class:`LinkStats` ``foreign_messages``); with a key it takes only
messages signed with it (``unsigned_dropped``, ``bad_signature_dropped``). A UDP
server link (``udpin``) answers only the addresses its target's messages came from,
not every sender pymavlink has heard. Sockets bind loopback unless the URL says
otherwise: ``udpout`` binds 127.0.0.1 toward a loopback peer (pymavlink's own socket
would bind every interface at its first send) and is connected to its peer, so the
kernel drops datagrams from anyone else.

Raw hooks (``mavlink/raw``, recordings) never see a SETUP_SIGNING frame: it carries the
key in clear.

Listeners registered with :meth:`MavlinkLink.add_listener` run on the receive thread:
they must not block (hand data to a queue).
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import math
import queue
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from stack.errors import VehicleError
from stack.vehicle.convert import BodyNedSetpoint
from stack.vehicle.proximity import ObstacleDistance

MAV_TYPE_GROUND_ROVER = 10
ROVER_MODES: dict[str, int] = {
    str(k): int(v) for k, v in mavutil.mode_mapping_byname(MAV_TYPE_GROUND_ROVER).items()
}
ROVER_MODE_NAMES: dict[int, str] = {v: k for k, v in ROVER_MODES.items()}

TYPE_MASK_VELOCITY = 3527
"""Velocity only, with the acceleration-ignore bits ArduPilot Rover requires (0x0DC7)."""
TYPE_MASK_VELOCITY_YAW_RATE = 1479
"""Velocity + yaw rate (0x05C7). Rover takes the sign of the message's vx as the driving
direction in every frame, so send it in MAV_FRAME_BODY_NED (vx = forward speed)."""
TYPE_MASK_POSITION = 3576
ARM_FORCE_MAGIC = 21196.0
RESULT_UNSUPPORTED = mavlink2.MAV_RESULT_UNSUPPORTED

MSG_ID: dict[str, int] = {
    "HEARTBEAT": mavlink2.MAVLINK_MSG_ID_HEARTBEAT,
    "SYS_STATUS": mavlink2.MAVLINK_MSG_ID_SYS_STATUS,
    "ATTITUDE": mavlink2.MAVLINK_MSG_ID_ATTITUDE,
    "LOCAL_POSITION_NED": mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "GLOBAL_POSITION_INT": mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "GPS_GLOBAL_ORIGIN": mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    "HOME_POSITION": mavlink2.MAVLINK_MSG_ID_HOME_POSITION,
    "AUTOPILOT_VERSION": mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    "MISSION_CURRENT": mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT,
    "POSITION_TARGET_LOCAL_NED": mavlink2.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
}

_MISSION_TYPES = frozenset({"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"})


def _enum_name(enum: str, value: int) -> str:
    entry = mavlink2.enums.get(enum, {}).get(value)
    return str(entry.name) if entry is not None else f"{enum}({value})"


def command_name(command: int) -> str:
    """``MAV_CMD_COMPONENT_ARM_DISARM`` for 400, ``MAV_CMD(9999)`` for unknown ids."""
    return _enum_name("MAV_CMD", command)


def result_name(result: int) -> str:
    """``MAV_RESULT_DENIED`` for 2."""
    return _enum_name("MAV_RESULT", result)


def mission_result_name(result: int) -> str:
    return _enum_name("MAV_MISSION_RESULT", result)


def mode_number(mode: int | str) -> int:
    """A Rover mode by name (``"GUIDED"``) or number; unknown names raise VehicleError."""
    if isinstance(mode, int):
        return mode
    try:
        return ROVER_MODES[mode.upper()]
    except KeyError:
        known = ", ".join(sorted(ROVER_MODES))
        raise VehicleError(f"unknown Rover mode {mode!r}; known: {known}") from None


def mode_name(mode: int) -> str:
    return ROVER_MODE_NAMES.get(mode, f"MODE({mode})")


# --- errors ----------------------------------------------------------------------------


class CommandRejected(VehicleError):
    """The vehicle answered a command with a result other than ACCEPTED."""

    def __init__(self, operation: str, command: int, result: int, reason: str | None) -> None:
        self.operation = operation
        self.command = command
        self.result = result
        self.reason = reason
        text = f"{operation}: vehicle answered {command_name(command)} with {result_name(result)}"
        super().__init__(text + (f" ({reason!r})" if reason else ""))


class CommandTimeout(VehicleError):
    """No COMMAND_ACK arrived after all retries."""

    def __init__(self, operation: str, command: int, attempts: int, timeout_s: float) -> None:
        self.operation = operation
        self.command = command
        self.attempts = attempts
        super().__init__(
            f"{operation}: no COMMAND_ACK for {command_name(command)} after {attempts} "
            f"attempts of {timeout_s:g} s"
        )


class MissionError(VehicleError):
    """The mission protocol failed: a MISSION_ACK error or a timeout."""

    def __init__(self, operation: str, message: str, result: int | None = None) -> None:
        self.operation = operation
        self.result = result
        super().__init__(f"{operation}: {message}")


class LinkTimeout(VehicleError):
    """An expected message did not arrive in time."""


# --- configuration and state -----------------------------------------------------------


class LinkConfig(BaseModel):
    """How to reach the vehicle: the only system and component whose messages the link
    takes. ``target_system`` 0 (``target_component`` 0) locks onto the first autopilot
    HEARTBEAT's system (component). ``signing_key`` signs every frame and takes only
    frames signed with it (``allow_unsigned``: unsigned ones too)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    url: str
    baud: int = 115200
    source_system: int = Field(255, ge=1, le=255)
    source_component: int = Field(190, ge=0, le=255)
    target_system: int = Field(1, ge=0, le=255)
    target_component: int = Field(1, ge=0, le=255)
    signing_key: bytes | None = None
    allow_unsigned: bool = False
    heartbeat_timeout_s: float = Field(3.0, gt=0)
    gcs_heartbeat_hz: float = Field(1.0, ge=0)
    command_timeout_s: float = Field(1.0, gt=0)
    command_retries: int = Field(3, ge=1)

    @field_validator("signing_key")
    @classmethod
    def _key_len(cls, v: bytes | None) -> bytes | None:
        if v is not None and len(v) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(v)}")
        return v


@dataclass(frozen=True)
class StatusText:
    severity: int
    text: str
    t: float


@dataclass(frozen=True)
class RejectedCommand:
    operation: str
    command: str
    result: str
    reason: str | None
    t: float


@dataclass(frozen=True)
class LinkStats:
    """Counts of the link's traffic. ``bad_frames`` includes the signature drops."""

    rx_messages: int = 0
    rx_bytes: int = 0
    bad_frames: int = 0
    unknown_messages: int = 0
    foreign_messages: int = 0
    """Valid messages from a system or component other than the target, dropped."""
    unsigned_dropped: int = 0
    """Unsigned (or MAVLink 1) frames dropped by a signing link."""
    bad_signature_dropped: int = 0
    """Signed frames whose signature or timestamp did not verify, dropped."""
    tx_messages: int = 0
    tx_bytes: int = 0
    setpoints_sent: int = 0
    obstacle_distances_sent: int = 0
    link_losses: int = 0


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of what the link knows about the vehicle."""

    url: str
    system_id: int
    link_ok: bool
    heartbeat_age_s: float | None
    mode: int | None
    mode_name: str | None
    armed: bool
    system_status: int | None
    last_statustext: StatusText | None
    rejected_commands: tuple[RejectedCommand, ...]
    stats: LinkStats


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. For global frames ``x, y`` are degrees (sent as 1e7 ints)."""

    command: int = mavlink2.MAV_CMD_NAV_WAYPOINT
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    frame: int = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    autocontinue: bool = True


_GLOBAL_INT_FRAMES = frozenset(
    {
        mavlink2.MAV_FRAME_GLOBAL,
        mavlink2.MAV_FRAME_GLOBAL_INT,
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)


def velocity_ned_message(
    vn: float, ve: float, vd: float = 0.0, time_boot_ms: int = 0,
    target: tuple[int, int] = (1, 1),
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_LOCAL_NED, velocity only (3527).

    No yaw rate in this frame on purpose: with one (1479) Rover reverses whenever the
    message's vx, here the *north* component, is negative, whatever the vehicle faces."""
    if not all(math.isfinite(v) for v in (vn, ve, vd)):
        raise VehicleError(f"velocity setpoint is not finite: {(vn, ve, vd)}")
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, target[0], target[1], mavlink2.MAV_FRAME_LOCAL_NED, TYPE_MASK_VELOCITY,
        0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0,
    )


def velocity_body_message(
    setpoint: BodyNedSetpoint, time_boot_ms: int = 0, target: tuple[int, int] = (1, 1)
) -> Any:
    """SET_POSITION_TARGET_LOCAL_NED, MAV_FRAME_BODY_NED, velocity + yaw rate (1479):
    vx forward (negative = reverse), vy right, yaw rate clockwise positive (rad/s).
    Rover drives it as set_desired_turn_rate_and_speed(yaw_rate, sign(vx) * |(vx, vy)|)."""
    sp = setpoint
    if not all(math.isfinite(v) for v in (sp.vx, sp.vy, sp.yaw_rate)):
        raise VehicleError(f"velocity setpoint is not finite: {sp}")
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, target[0], target[1], mavlink2.MAV_FRAME_BODY_NED,
        TYPE_MASK_VELOCITY_YAW_RATE, 0.0, 0.0, 0.0, sp.vx, sp.vy, 0.0, 0.0, 0.0, 0.0, 0.0,
        sp.yaw_rate,
    )


def _xy_to_int(frame: int, v: float) -> int:
    return round(v * 1e7) if frame in _GLOBAL_INT_FRAMES else round(v * 1e4)


def _xy_from_int(frame: int, v: int) -> float:
    return v / 1e7 if frame in _GLOBAL_INT_FRAMES else v / 1e4


RawHook = Callable[[str, bytes, float], None]
"""``hook(direction, frame_bytes, wall_time)``: direction is ``"rx"`` or ``"tx"``."""
Listener = Callable[[Any], None]


def _text(raw: Any) -> str:
    if isinstance(raw, bytes | bytearray):
        return bytes(raw).split(b"\x00", 1)[0].decode("utf-8", "replace")
    return str(raw).split("\x00", 1)[0]


STATUSTEXT_CHUNK = 50
"""Characters in one STATUSTEXT. A longer text goes out in chunks that share a nonzero
``id`` and count up in ``chunk_seq``; the last chunk is shorter (NUL-terminated)."""
SEVERITY_WARNING = mavlink2.MAV_SEVERITY_WARNING
REASON_WINDOW_S = 0.2
"""How long a refused command waits after its ACK for the STATUSTEXT explaining it."""
REASON_QUIET_S = 0.05
"""... ending this long after the last text (ArduPilot sends one per failed check)."""
REASON_NEAR_S = 0.05
"""An information-level STATUSTEXT explains a refusal only this close to its ACK."""


class StatusTextJoiner:
    """Joins multi-part STATUSTEXTs (MAVLink 2 ``id`` and ``chunk_seq``).

    A text with ``id`` 0 is whole. Chunks with the same nonzero ``id`` form one text,
    complete at its first chunk shorter than :data:`STATUSTEXT_CHUNK` characters, or
    ``max_age_s`` after its last chunk when no such chunk comes (a text whose length is
    a multiple of 50, or a lost chunk). A joined text is stamped with its last chunk's
    time, so texts are in the order they were completed."""

    def __init__(self, max_age_s: float = 0.5) -> None:
        self.max_age_s = max_age_s
        self._parts: dict[int, tuple[int, dict[int, str], float]] = {}

    def feed(self, msg: Any, now: float) -> list[StatusText]:
        """The texts ``msg`` (a STATUSTEXT) completes, and any it makes overdue."""
        out = self.flush(now)
        text = _text(msg.text)
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:
            out.append(StatusText(int(msg.severity), text, now))
            return out
        severity, chunks, _ = self._parts.get(text_id, (int(msg.severity), {}, now))
        chunks[int(getattr(msg, "chunk_seq", 0) or 0)] = text
        if len(text) < STATUSTEXT_CHUNK:
            self._parts.pop(text_id, None)
            out.append(StatusText(severity, "".join(chunks[k] for k in sorted(chunks)), now))
        else:
            self._parts[text_id] = (severity, chunks, now)
        return out

    def flush(self, now: float, *, everything: bool = False) -> list[StatusText]:
        """Texts whose last chunk is ``max_age_s`` old (all of them with ``everything``)."""
        out = []
        for text_id, (severity, chunks, last) in list(self._parts.items()):
            if everything or now - last >= self.max_age_s:
                del self._parts[text_id]
                out.append(StatusText(severity, "".join(chunks[k] for k in sorted(chunks)),
                                      last))
        return out


def refusal_reason(
    before: Sequence[StatusText], after: Sequence[StatusText], t_ack: float,
    near_s: float = REASON_NEAR_S,
) -> str | None:
    """The vehicle's explanation of a refused command, from the STATUSTEXTs that arrived
    after the command was sent: ``before`` its COMMAND_ACK (received at ``t_ack``) and
    ``after`` it.

    ArduPilot queues the explanation while it handles the command and sends it just after
    the ACK, one line per failed check ("Arm: Gyros inconsistent", severity critical);
    a few refusals explain themselves just before the ACK, in the same burst ("Requested
    rate for message ID 32 too fast. Increase SCHED_LOOP_RATE", severity info). Other
    texts go on arriving meanwhile ("AHRS: DCM active", "EKF3 IMU0 origin set"). So: the
    warnings (and worse) after the ACK, joined with "; ", else the last warning before
    it; an information text counts only within ``near_s`` of the ACK."""

    def pick(texts: Sequence[StatusText]) -> list[StatusText]:
        worse = [t for t in texts if t.severity <= SEVERITY_WARNING]
        return worse or [t for t in texts if abs(t.t - t_ack) <= near_s]

    if chosen := pick(after):
        return "; ".join(dict.fromkeys(t.text for t in chosen))
    if chosen := pick(before):
        return chosen[-1].text
    return None


# --- connection ------------------------------------------------------------------------


def _is_setup_signing(frame: bytes) -> bool:
    """True for a MAVLink 2 SETUP_SIGNING frame (it carries the secret key in clear)."""
    return len(frame) >= 10 and frame[0] == mavlink2.PROTOCOL_MARKER_V2 and \
        frame[7] | (frame[8] << 8) | (frame[9] << 16) == mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING


class _TxFile:
    """The ``file`` a MAVLink encoder writes to: counts, hooks and forwards to the port."""

    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def write(self, buf: bytes | bytearray) -> None:
        self._link._on_tx(bytes(buf))


class _MAVLink(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's MAVLink 2 codec, verifying signatures as the MAVLink C library does.

    pymavlink's ``check_signature`` stores a frame's timestamp as its stream's newest
    before it checks the signature, so one forged frame with a far-future timestamp and
    the vehicle's link id, system and component would make every genuine frame after it
    "old" and cut the link. The C library (``mavlink_signature_check``) moves a stream's
    timestamp only for a frame whose signature verified; so does this."""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        stream = (msgbuf[-13], srcSystem, srcComponent)
        streams = self.signing.stream_timestamps
        before = streams.get(stream)
        ok = bool(super().check_signature(msgbuf, srcSystem, srcComponent))
        if not ok:
            if before is None:
                streams.pop(stream, None)
            else:
                streams[stream] = before
        return ok


def url_host(url: str) -> str | None:
    """The host of a network URL (``udpin:HOST:PORT``, ``tcp:HOST:PORT``, ...); None for
    a serial device."""
    kind, _, rest = url.partition(":")
    if kind not in ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin", "mcast"):
        return None
    host = rest.rsplit(":", 1)[0] if ":" in rest else rest
    return host.strip("[]")


def is_loopback_url(url: str) -> bool:
    """True when ``url`` reaches this machine only: a UDP/TCP URL whose host is a
    loopback address (``127.0.0.0/8``, ``::1``, ``localhost``). A serial device, a
    wildcard (``0.0.0.0``) or any other host reaches further."""
    host = url_host(url)
    if host is None:
        return False
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _pin_udp_output(conn: Any, url: str) -> None:
    """Bind a ``udpout`` socket to loopback toward a loopback peer and connect it to the
    peer: unbound, the kernel binds it to every interface at its first send, and an
    unconnected socket takes datagrams from any sender."""
    sock: socket.socket = conn.port
    host, port = conn.destination_addr
    try:
        if is_loopback_url(url):
            sock.bind(("127.0.0.1" if host.lower() == "localhost" else host, 0))
        sock.connect((host, int(port)))
    except OSError as err:
        sock.close()
        raise VehicleError(f"cannot open MAVLink connection {url!r}: {err}") from err


def open_connection(
    url: str,
    *,
    baud: int = 115200,
    source_system: int = 255,
    source_component: int = 190,
    signing_key: bytes | None = None,
    allow_unsigned: bool = False,
    initial_timestamp: int | None = None,
) -> Any:
    """A pymavlink connection for ``url`` fixed to MAVLink 2 / ardupilotmega.

    The connection's encoder is replaced by a MAVLink 2 ``ardupilotmega`` one with
    robust parsing (bad bytes become BAD_DATA, never exceptions), and protocol
    auto-detection is switched off so that pymavlink never flips its process-wide
    dialect through ``os.environ``. A ``udpout`` socket is bound to loopback toward a
    loopback peer and connected to its peer (:func:`_pin_udp_output`). With
    ``signing_key`` every frame goes out signed (link id 0) and only frames signed with
    the key are taken (``allow_unsigned``: unsigned ones too); ``initial_timestamp``
    (10 us units since 2015, pymavlink's default: now) starts the signing clock.
    """
    try:
        conn = mavutil.mavlink_connection(
            url,
            baud=baud,
            source_system=source_system,
            source_component=source_component,
            dialect="ardupilotmega",
            autoreconnect=False,
        )
    except (OSError, ValueError) as err:
        raise VehicleError(f"cannot open MAVLink connection {url!r}: {err}") from err
    if isinstance(conn, mavutil.mavudp) and not conn.udp_server and not conn.broadcast:
        _pin_udp_output(conn, url)
    mav = _MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
    mav.robust_parsing = True
    conn.mav = mav
    conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False
    if signing_key is not None:
        set_signing(conn, signing_key, allow_unsigned=allow_unsigned,
                    initial_timestamp=initial_timestamp)
    return conn


def set_signing(conn: Any, key: bytes | None, *, allow_unsigned: bool = False,
                initial_timestamp: int | None = None) -> None:
    """Sign and verify on ``conn`` with ``key`` (pymavlink ``setup_signing``, link id 0);
    ``None`` or an all-zero key turns signing off, as SETUP_SIGNING's all-zero key does
    on ArduPilot."""
    if key is None or not any(key):
        conn.disable_signing()
        return
    conn.setup_signing(
        key, sign_outgoing=True,
        allow_unsigned_callback=(lambda _mav, _msgid: True) if allow_unsigned else None,
        initial_timestamp=initial_timestamp or None, link_id=0,
    )


def signing_timestamp(wall_s: float | None = None) -> int:
    """A MAVLink 2 signing timestamp: 10 us units since 2015-01-01 UTC (the signing
    spec's clock), for ``wall_s`` seconds since the Unix epoch (default: now)."""
    epoch_2015 = 1420070400
    return int(max((time.time() if wall_s is None else wall_s) - epoch_2015, 0) * 100_000)


def read_datagram(conn: Any) -> tuple[bytes, Any]:
    """One non-blocking read of a UDP connection and the sender's address; (b"", None)
    when nothing is waiting. pymavlink's own ``recv`` drops the address."""
    try:
        data, addr = conn.port.recvfrom(65535)
    except BlockingIOError:
        return b"", None
    except OSError as err:
        if err.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
            return b"", None
        raise
    return bytes(data), addr


def is_datagram(conn: Any) -> bool:
    """True for UDP connections, where every read is one whole datagram."""
    return isinstance(conn, mavutil.mavudp)


def read_available(conn: Any) -> bytes:
    """One non-blocking read: a whole datagram for UDP, up to 4 KiB otherwise."""
    data = conn.recv() if is_datagram(conn) else conn.recv(4096)
    if isinstance(data, str):
        return data.encode("latin-1")
    return bytes(data)


SIGNATURE_REFUSED = "Invalid signature"
"""pymavlink's reason for a frame a signing link refuses (unsigned or wrongly signed)."""


class FrameParser:
    """Parses bytes into MAVLink messages, counting bad frames.

    For datagram transports a frame cut off at the end of a datagram is counted as
    bad and dropped, so that it cannot swallow the start of the next datagram.
    """

    def __init__(self, mav: Any, datagram: bool) -> None:
        self.mav = mav
        self.datagram = datagram
        self.bad_frames = 0
        self.unknown = 0
        self.unsigned = 0
        """Frames a signing link refused for carrying no signature (MAVLink 1 included)."""
        self.bad_signature = 0
        """Signed frames whose signature or timestamp did not verify."""
        self.last_bad_reason = ""

    def feed(self, data: bytes) -> list[Any]:
        out: list[Any] = []
        msgs = self.mav.parse_buffer(data) or []
        for m in msgs:
            t = m.get_type()
            if t == "BAD_DATA":
                self.bad_frames += 1
                self.last_bad_reason = str(m.reason)
                if self.last_bad_reason == SIGNATURE_REFUSED:
                    frame = bytes(m.data)
                    signed = len(frame) > 2 and frame[0] == mavlink2.PROTOCOL_MARKER_V2 \
                        and frame[2] & mavlink2.MAVLINK_IFLAG_SIGNED
                    if signed:
                        self.bad_signature += 1
                    else:
                        self.unsigned += 1
            elif t.startswith("UNKNOWN_"):
                self.unknown += 1
            else:
                out.append(m)
        if self.datagram and self.mav.buf_len() > 0:
            self.bad_frames += 1
            self.last_bad_reason = "truncated frame"
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        return out


# --- the link --------------------------------------------------------------------------


@dataclass
class _Subscription:
    types: frozenset[str]
    q: queue.SimpleQueue[Any] = field(default_factory=queue.SimpleQueue)


class MavlinkLink:
    """One MAVLink connection to one vehicle, with a receive thread.

    Use as a context manager, or call :meth:`start` and :meth:`close`.
    """

    def __init__(
        self, config: LinkConfig, *, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self._clock = clock
        self._conn: Any = None
        self._parser: FrameParser | None = None
        self._tx_lock = threading.Lock()
        self._io_lock = threading.Lock()
        """Around every socket read and write: a pymavlink ``udpin`` connection adds each
        new sender to a set in ``recv`` that ``write`` iterates (a set changing size
        mid-iteration killed the setpoint streamer when a stray datagram arrived)."""
        self._state_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._subs: list[_Subscription] = []
        self._listeners: list[Listener] = []
        self._link_listeners: list[Callable[[bool], None]] = []
        self._raw_hooks: list[RawHook] = []
        self._latest: dict[str, Any] = {}
        self._latest_t: dict[str, float] = {}
        self._statustexts: deque[StatusText] = deque(maxlen=32)
        self._joiner = StatusTextJoiner()
        self._rejected: deque[RejectedCommand] = deque(maxlen=32)
        self._target_system = config.target_system
        self._target_component = config.target_component
        self._foreign = 0
        self._foreign_sources: dict[tuple[int, int], int] = {}
        self._peers: dict[Any, float] = {}
        """UDP server links: the addresses the target's messages came from (last time)."""
        self._last_hb: float | None = None
        self._link_ok = False
        self._mode: int | None = None
        self._armed = False
        self._system_status: int | None = None
        self._rx_messages = 0
        self._rx_bytes = 0
        self._tx_messages = 0
        self._tx_bytes = 0
        self._setpoints = 0
        self._obstacle_distances = 0
        self._link_losses = 0
        self._boot = clock()
        self._vehicle_ms: int | None = None
        self._vehicle_ms_t = 0.0

    # -- lifetime ------------------------------------------------------------------------

    def start(self) -> MavlinkLink:
        if self._thread is not None:
            return self
        c = self.config
        self._conn = open_connection(
            c.url,
            baud=c.baud,
            source_system=c.source_system,
            source_component=c.source_component,
            signing_key=c.signing_key,
            allow_unsigned=c.allow_unsigned,
        )
        self._conn.mav.file = _TxFile(self)
        self._parser = FrameParser(self._conn.mav, is_datagram(self._conn))
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f"mavlink-rx {c.url}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()
            self._conn = None

    def __enter__(self) -> MavlinkLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def url(self) -> str:
        return self.config.url

    @property
    def target_system(self) -> int:
        """The vehicle's system id: the configured one, or the one locked onto (0 before)."""
        return self._target_system

    @property
    def signed(self) -> bool:
        """True while the link signs and verifies (a key given, or :meth:`setup_signing`)."""
        conn = self._conn
        if conn is None:
            return self.config.signing_key is not None
        return conn.mav.signing.secret_key is not None

    @property
    def target_component(self) -> int:
        """The vehicle's component id: the configured one, or the one locked onto."""
        return self._target_component

    def foreign_sources(self) -> dict[tuple[int, int], int]:
        """Dropped messages by (system, component) they claimed, up to 16 sources."""
        with self._state_lock:
            return dict(self._foreign_sources)

    def local_address(self) -> tuple[str, int] | None:
        """The bound local address of a UDP/TCP connection."""
        port = getattr(self._conn, "port", None)
        if port is None or not hasattr(port, "getsockname"):
            return None
        host, number = port.getsockname()[:2]
        return str(host), int(number)

    @property
    def local_port(self) -> int | None:
        """The bound local port of a UDP/TCP connection (useful with port 0)."""
        port = getattr(self._conn, "port", None)
        if port is None or not hasattr(port, "getsockname"):
            return None
        return int(port.getsockname()[1])

    # -- hooks ---------------------------------------------------------------------------

    def add_listener(self, fn: Listener) -> None:
        """``fn(msg)`` for every valid message, on the receive thread."""
        self._listeners.append(fn)

    def add_link_listener(self, fn: Callable[[bool], None]) -> None:
        """``fn(link_ok)`` on every link lost / recovered transition."""
        self._link_listeners.append(fn)

    def add_raw_hook(self, fn: RawHook) -> None:
        """``fn(direction, bytes, wall_time)`` for raw traffic in both directions."""
        self._raw_hooks.append(fn)

    @contextlib.contextmanager
    def subscribe(self, types: Iterable[str]) -> Iterator[queue.SimpleQueue[Any]]:
        """A queue receiving every message of ``types`` from the target while open."""
        sub = _Subscription(frozenset(types))
        with self._state_lock:
            self._subs.append(sub)
        try:
            yield sub.q
        finally:
            with self._state_lock:
                self._subs.remove(sub)

    # -- receive thread ------------------------------------------------------------------

    def _run(self) -> None:
        conn = self._conn
        assert conn is not None
        fd = conn.fd
        next_hb = self._clock()
        while not self._stop.is_set():
            now = self._clock()
            if self.config.gcs_heartbeat_hz > 0 and now >= next_hb:
                self._send_gcs_heartbeat()
                next_hb = now + 1.0 / self.config.gcs_heartbeat_hz
            self._check_link(now)
            with self._state_lock:
                self._statustexts.extend(self._joiner.flush(now))
            wait = max(0.0, min(0.05, next_hb - now))
            try:
                if fd is not None:
                    ready, _, _ = select.select([fd], [], [], wait)
                    if not ready:
                        continue
                else:
                    self._stop.wait(min(wait, 0.005))
                self._drain()
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                self._stop.wait(0.05)

    def _drain(self) -> None:
        conn = self._conn
        parser = self._parser
        assert conn is not None and parser is not None
        server = isinstance(conn, mavutil.mavudp) and conn.udp_server
        for _ in range(256):
            addr = None
            with self._io_lock:
                if server:
                    data, addr = read_datagram(conn)
                else:
                    data = read_available(conn)
            if not data:
                return
            wall = time.time()
            with self._state_lock:
                self._rx_bytes += len(data)
            msgs = parser.feed(data)
            if not any(m.get_type() == "SETUP_SIGNING" for m in msgs):  # carries a key
                for hook in self._raw_hooks:
                    hook("rx", data, wall)
            trusted = False
            for msg in msgs:
                trusted = self._dispatch(msg) or trusted
            if server and trusted:
                self._trust_peer(conn, addr)

    def _trust_peer(self, conn: Any, addr: Any) -> None:
        """A UDP server link answers the addresses its target's messages came from in the
        last ``heartbeat_timeout_s`` (at least the latest), never another sender's."""
        now = self._clock()
        self._peers[addr] = now
        keep = {a for a, t in self._peers.items()
                if now - t <= self.config.heartbeat_timeout_s} | {addr}
        self._peers = {a: t for a, t in self._peers.items() if a in keep}
        with self._io_lock:
            conn.clients = set(keep)

    def _is_vehicle_heartbeat(self, msg: Any) -> bool:
        """A HEARTBEAT of an autopilot (not a ground station, companion or peripheral)."""
        return int(msg.autopilot) != mavlink2.MAV_AUTOPILOT_INVALID and int(msg.type) not in (
            mavlink2.MAV_TYPE_GCS,
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink2.MAV_TYPE_GIMBAL,
            mavlink2.MAV_TYPE_ADSB,
        )

    def _from_target(self, msg: Any) -> bool:
        """Is ``msg`` from the vehicle? Locks onto the first autopilot HEARTBEAT's system
        (``target_system`` 0) and component (``target_component`` 0) first."""
        src, comp = int(msg.get_srcSystem()), int(msg.get_srcComponent())
        if (self._target_system == 0 or self._target_component == 0) and \
                msg.get_type() == "HEARTBEAT" and self._is_vehicle_heartbeat(msg) and \
                self._target_system in (0, src) and self._target_component in (0, comp):
            self._target_system, self._target_component = src, comp
        return (src == self._target_system != 0
                and comp == self._target_component != 0)

    def _drop_foreign(self, msg: Any) -> None:
        key = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
        with self._state_lock:
            self._foreign += 1
            if key in self._foreign_sources or len(self._foreign_sources) < 16:
                self._foreign_sources[key] = self._foreign_sources.get(key, 0) + 1

    def _dispatch(self, msg: Any) -> bool:
        """Take one valid message: True when it is the vehicle's, False when dropped."""
        t = msg.get_type()
        now = self._clock()
        if not self._from_target(msg):
            self._drop_foreign(msg)
            return False
        if t == "HEARTBEAT":
            with self._state_lock:
                self._last_hb = now
                self._mode = int(msg.custom_mode)
                self._armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                self._system_status = int(msg.system_status)
            self._check_link(now)
        with self._state_lock:
            self._rx_messages += 1
            self._latest[t] = msg
            self._latest_t[t] = now
            if t == "STATUSTEXT":
                self._statustexts.extend(self._joiner.feed(msg, now))
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None and (self._vehicle_ms is None or boot_ms > self._vehicle_ms
                                        or boot_ms < self._vehicle_ms - 10_000):
                self._vehicle_ms, self._vehicle_ms_t = int(boot_ms), now
            subs = [s for s in self._subs if t in s.types]
        for s in subs:
            s.q.put(msg)
        for fn in self._listeners:
            fn(msg)
        return True

    def _check_link(self, now: float) -> None:
        with self._state_lock:
            hb = self._last_hb
            ok = hb is not None and now - hb <= self.config.heartbeat_timeout_s
            changed = ok != self._link_ok
            self._link_ok = ok
            if changed and not ok:
                self._link_losses += 1
        if changed:
            for fn in self._link_listeners:
                fn(ok)

    # -- sending -------------------------------------------------------------------------

    def _on_tx(self, buf: bytes) -> None:
        conn = self._conn
        if conn is None:
            return
        with self._io_lock:
            conn.write(buf)
        self._tx_messages += 1
        self._tx_bytes += len(buf)
        if self._raw_hooks and not _is_setup_signing(buf):  # a key never reaches a hook
            wall = time.time()
            for hook in self._raw_hooks:
                hook("tx", buf, wall)

    def send(self, msg: Any) -> None:
        """Encode and send one pymavlink message (thread-safe)."""
        if self._conn is None:
            raise VehicleError(f"{self.url}: link is not started")
        with self._tx_lock:
            self._conn.mav.send(msg)

    def time_boot_ms(self) -> int:
        return int((self._clock() - self._boot) * 1000) & 0xFFFFFFFF

    def vehicle_time_s(self) -> float | None:
        """The vehicle's own clock now, in seconds since its boot: the newest
        ``time_boot_ms`` its messages carried (ATTITUDE, SYSTEM_TIME, ...), which counts
        simulated time on a SITL run faster than real time; None before the first one.
        It is not extrapolated: it stands still while the vehicle is silent."""
        with self._state_lock:
            return None if self._vehicle_ms is None else self._vehicle_ms / 1000.0

    def setup_signing(self, key: bytes, *, initial_timestamp: int | None = None) -> None:
        """Give the vehicle ``key`` with SETUP_SIGNING and sign with it from then on.

        The message goes out as the link sends now (unsigned on an unsigned link: the
        MAVLink spec asks for a secure channel, such as USB or loopback, for it), then the
        link signs every frame and takes only frames signed with ``key``. ArduPilot keeps
        the key in its storage and signs and verifies on every channel but the first
        serial one (USB), where it also takes unsigned frames. An all-zero key turns
        signing off on both ends."""
        if len(key) != 32:
            raise VehicleError(f"a signing key is 32 bytes, got {len(key)}")
        stamp = signing_timestamp() if initial_timestamp is None else initial_timestamp
        ts, tc = self._target()
        with self._tx_lock:
            if self._conn is None:
                raise VehicleError(f"{self.url}: link is not started")
            self._conn.mav.send(mavlink2.MAVLink_setup_signing_message(ts, tc, list(key), stamp))
            set_signing(self._conn, key, allow_unsigned=self.config.allow_unsigned,
                        initial_timestamp=stamp)

    def _send_gcs_heartbeat(self) -> None:
        with contextlib.suppress(OSError, VehicleError):
            self.send(
                mavlink2.MAVLink_heartbeat_message(
                    mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                    mavlink2.MAV_STATE_ACTIVE, 3,
                )
            )

    def _target(self) -> tuple[int, int]:
        return self._target_system, self._target_component

    # -- waiting -------------------------------------------------------------------------

    def wait_heartbeat(self, timeout_s: float) -> None:
        """Block until a HEARTBEAT from the target arrives; LinkTimeout names the URL."""
        with self.subscribe({"HEARTBEAT"}) as q:
            if self.link_ok:
                return
            try:
                q.get(timeout=timeout_s)
            except queue.Empty:
                raise LinkTimeout(
                    f"no HEARTBEAT from {self.url} (target system {self.config.target_system}) "
                    f"within {timeout_s:g} s: is the vehicle running and the URL right?"
                ) from None

    def wait_message(
        self,
        types: Iterable[str],
        timeout_s: float,
        predicate: Callable[[Any], bool] | None = None,
    ) -> Any:
        """The next message of ``types`` (matching ``predicate``) or LinkTimeout."""
        tset = frozenset(types)
        deadline = self._clock() + timeout_s
        with self.subscribe(tset) as q:
            while True:
                left = deadline - self._clock()
                if left <= 0:
                    break
                try:
                    m = q.get(timeout=left)
                except queue.Empty:
                    break
                if predicate is None or predicate(m):
                    return m
        raise LinkTimeout(f"{self.url}: no {'/'.join(sorted(tset))} within {timeout_s:g} s")

    def latest(self, msg_type: str) -> Any | None:
        """The last message of a type from the target, or None."""
        with self._state_lock:
            return self._latest.get(msg_type)

    def latest_age_s(self, msg_type: str) -> float | None:
        with self._state_lock:
            t = self._latest_t.get(msg_type)
        return None if t is None else self._clock() - t

    # -- commands ------------------------------------------------------------------------

    def command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        operation: str | None = None,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> int:
        """Send COMMAND_LONG and wait for its COMMAND_ACK; returns MAV_RESULT_ACCEPTED.

        Retries (with the confirmation counter incremented) when no ACK arrives; raises
        CommandRejected with the vehicle's STATUSTEXT reason (:func:`refusal_reason` of
        the texts after the command went out, those just after the ACK first) or
        CommandTimeout.
        """
        op = operation or command_name(command)
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        tmo = self.config.command_timeout_s if timeout_s is None else timeout_s
        tries = self.config.command_retries if retries is None else retries
        # only texts that arrive after the command went out explain it (joined here in
        # arrival order, so "before" and "after" the ACK are exact)
        joiner = StatusTextJoiner()
        before: list[StatusText] = []
        with self.subscribe({"COMMAND_ACK", "STATUSTEXT"}) as q:
            for attempt in range(tries):
                ts, tc = self._target()
                self.send(mavlink2.MAVLink_command_long_message(ts, tc, command, attempt, *p[:7]))
                deadline = self._clock() + tmo
                while True:
                    left = deadline - self._clock()
                    if left <= 0:
                        break
                    try:
                        m = q.get(timeout=left)
                    except queue.Empty:
                        break
                    if m.get_type() == "STATUSTEXT":
                        before.extend(joiner.feed(m, self._clock()))
                        continue
                    if m.command != command:
                        continue
                    result = int(m.result)
                    if result == mavlink2.MAV_RESULT_IN_PROGRESS:
                        deadline = self._clock() + tmo
                        continue
                    if result == mavlink2.MAV_RESULT_ACCEPTED:
                        return result
                    t_ack = self._clock()
                    reason = refusal_reason(before, self._texts_after_ack(q, joiner), t_ack)
                    with self._state_lock:
                        self._rejected.append(
                            RejectedCommand(
                                op, command_name(command), result_name(result), reason,
                                self._clock(),
                            )
                        )
                    raise CommandRejected(op, command, result, reason)
        raise CommandTimeout(op, command, tries, tmo)

    def _texts_after_ack(
        self, q: queue.SimpleQueue[Any], joiner: StatusTextJoiner,
        window_s: float = REASON_WINDOW_S, quiet_s: float = REASON_QUIET_S,
    ) -> list[StatusText]:
        """The STATUSTEXTs that follow a refusal's ACK: for at most ``window_s``, ending
        ``quiet_s`` after the last one (a refusal may explain itself in several lines)."""
        out: list[StatusText] = []
        end = self._clock() + window_s
        while (left := end - self._clock()) > 0:
            try:
                m = q.get(timeout=left)
            except queue.Empty:
                break
            if m.get_type() == "STATUSTEXT":
                out.extend(joiner.feed(m, self._clock()))
                if out:
                    end = min(end, self._clock() + quiet_s)
        return out + joiner.flush(self._clock(), everything=True)

    def set_mode(
        self, mode: int | str, *, timeout_s: float | None = None, retries: int | None = None
    ) -> None:
        """MAV_CMD_DO_SET_MODE with the custom-mode flag."""
        n = mode_number(mode)
        self.command_long(
            mavlink2.MAV_CMD_DO_SET_MODE,
            (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, n),
            operation=f"set mode {mode_name(n)}", timeout_s=timeout_s, retries=retries,
        )

    def arm(
        self, force: bool = False, *, timeout_s: float | None = None, retries: int | None = None
    ) -> None:
        self.command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0, ARM_FORCE_MAGIC if force else 0.0),
            operation="arm", timeout_s=timeout_s, retries=retries,
        )

    def disarm(
        self, force: bool = False, *, timeout_s: float | None = None, retries: int | None = None
    ) -> None:
        self.command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (0.0, ARM_FORCE_MAGIC if force else 0.0),
            operation="disarm", timeout_s=timeout_s, retries=retries,
        )

    def set_message_interval(self, message: int | str, rate_hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL; ``rate_hz`` <= 0 disables the message."""
        msg_id = MSG_ID[message] if isinstance(message, str) else message
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        self.command_long(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL,
            (msg_id, interval_us),
            operation=f"set interval of message {message}",
        )

    def request_message(
        self, message: int | str, *, timeout_s: float | None = None, retries: int | None = None
    ) -> None:
        """MAV_CMD_REQUEST_MESSAGE: the vehicle sends the message once."""
        msg_id = MSG_ID[message] if isinstance(message, str) else message
        self.command_long(
            mavlink2.MAV_CMD_REQUEST_MESSAGE, (msg_id,), operation=f"request message {message}",
            timeout_s=timeout_s, retries=retries,
        )

    def send_velocity_body(self, setpoint: BodyNedSetpoint) -> None:
        """Velocity + yaw rate in MAV_FRAME_BODY_NED (:func:`velocity_body_message`):
        Rover turns at the rate and drives forward, or reverses when ``setpoint.vx`` is
        negative. Fire and forget: the vehicle does not acknowledge."""
        self.send(velocity_body_message(setpoint, self.time_boot_ms(), self._target()))
        self._setpoints += 1

    def send_obstacle_distance(self, od: ObstacleDistance, time_usec: int) -> None:
        """One OBSTACLE_DISTANCE (:mod:`stack.vehicle.proximity`): the vehicle's proximity
        library (``PRX1_TYPE`` 2, MAVLink) takes it as a 360-degree sensor. Fire and
        forget."""
        self.send(mavlink2.MAVLink_obstacle_distance_message(
            time_usec & 0xFFFFFFFFFFFFFFFF, od.sensor_type, list(od.distances_cm),
            min(255, round(od.increment_deg)), od.min_distance_cm, od.max_distance_cm,
            od.increment_deg, od.angle_offset_deg, od.frame,
        ))
        self._obstacle_distances += 1

    # -- missions ------------------------------------------------------------------------

    def upload_mission(
        self, items: Sequence[MissionItem], *, timeout_s: float = 2.0, retries: int = 3
    ) -> None:
        """MISSION_COUNT, then answer MISSION_REQUEST(_INT) with MISSION_ITEM_INT until
        MISSION_ACK. ``items[0]`` is the home slot (ArduPilot overwrites it)."""
        op = "mission upload"
        ts, tc = self._target()
        count = len(items)
        with self.subscribe(_MISSION_TYPES) as q:
            self.send(mavlink2.MAVLink_mission_count_message(ts, tc, count, 0))
            silent = 0
            while True:
                try:
                    m = q.get(timeout=timeout_s)
                except queue.Empty:
                    silent += 1
                    if silent > retries:
                        raise MissionError(op, f"no answer from {self.url} after {retries} "
                                           f"resends of MISSION_COUNT") from None
                    self.send(mavlink2.MAVLink_mission_count_message(ts, tc, count, 0))
                    continue
                silent = 0
                if m.get_type() == "MISSION_ACK":
                    if int(m.type) == mavlink2.MAV_MISSION_ACCEPTED:
                        return
                    raise MissionError(
                        op, f"vehicle answered {mission_result_name(int(m.type))}", int(m.type)
                    )
                seq = int(m.seq)
                if not 0 <= seq < count:
                    raise MissionError(op, f"vehicle asked for item {seq} of {count}")
                it = items[seq]
                self.send(
                    mavlink2.MAVLink_mission_item_int_message(
                        ts, tc, seq, it.frame, it.command, 0, int(it.autocontinue),
                        *it.params, _xy_to_int(it.frame, it.x), _xy_to_int(it.frame, it.y),
                        it.z, 0,
                    )
                )

    def download_mission(self, *, timeout_s: float = 2.0) -> list[MissionItem]:
        """MISSION_REQUEST_LIST, then MISSION_REQUEST_INT for each item, then MISSION_ACK."""
        op = "mission download"
        ts, tc = self._target()
        with self.subscribe({"MISSION_COUNT", "MISSION_ITEM_INT"}) as q:
            self.send(mavlink2.MAVLink_mission_request_list_message(ts, tc, 0))
            try:
                m = q.get(timeout=timeout_s)
                while m.get_type() != "MISSION_COUNT":
                    m = q.get(timeout=timeout_s)
            except queue.Empty:
                raise MissionError(op, f"no MISSION_COUNT from {self.url}") from None
            items: list[MissionItem] = []
            for seq in range(int(m.count)):
                self.send(mavlink2.MAVLink_mission_request_int_message(ts, tc, seq, 0))
                try:
                    it = q.get(timeout=timeout_s)
                    while it.get_type() != "MISSION_ITEM_INT" or int(it.seq) != seq:
                        it = q.get(timeout=timeout_s)
                except queue.Empty:
                    raise MissionError(op, f"no MISSION_ITEM_INT {seq}") from None
                fr = int(it.frame)
                items.append(
                    MissionItem(
                        command=int(it.command), x=_xy_from_int(fr, int(it.x)),
                        y=_xy_from_int(fr, int(it.y)), z=float(it.z), frame=fr,
                        params=(float(it.param1), float(it.param2), float(it.param3),
                                float(it.param4)),
                        autocontinue=bool(it.autocontinue),
                    )
                )
            self.send(
                mavlink2.MAVLink_mission_ack_message(ts, tc, mavlink2.MAV_MISSION_ACCEPTED, 0)
            )
        return items

    # -- state ---------------------------------------------------------------------------

    @property
    def link_ok(self) -> bool:
        with self._state_lock:
            return self._link_ok

    @property
    def bad_frames(self) -> int:
        return 0 if self._parser is None else self._parser.bad_frames

    def statustexts(self) -> tuple[StatusText, ...]:
        with self._state_lock:
            return tuple(self._statustexts)

    def stats(self) -> LinkStats:
        p = self._parser
        with self._state_lock:
            return LinkStats(
                rx_messages=self._rx_messages,
                rx_bytes=self._rx_bytes,
                bad_frames=0 if p is None else p.bad_frames,
                unknown_messages=0 if p is None else p.unknown,
                foreign_messages=self._foreign,
                unsigned_dropped=0 if p is None else p.unsigned,
                bad_signature_dropped=0 if p is None else p.bad_signature,
                tx_messages=self._tx_messages,
                tx_bytes=self._tx_bytes,
                setpoints_sent=self._setpoints,
                obstacle_distances_sent=self._obstacle_distances,
                link_losses=self._link_losses,
            )

    def snapshot(self) -> VehicleState:
        stats = self.stats()
        now = self._clock()
        with self._state_lock:
            return VehicleState(
                url=self.url,
                system_id=self._target_system,
                link_ok=self._link_ok,
                heartbeat_age_s=None if self._last_hb is None else now - self._last_hb,
                mode=self._mode,
                mode_name=None if self._mode is None else mode_name(self._mode),
                armed=self._armed,
                system_status=self._system_status,
                last_statustext=self._statustexts[-1] if self._statustexts else None,
                rejected_commands=tuple(self._rejected),
                stats=stats,
            )

    def read_params(self, names: Iterable[str], timeout_s: float) -> dict[str, float]:
        """The vehicle's parameters ``names`` (name -> value), by PARAM_REQUEST_READ by
        name and the PARAM_VALUE answers, within ``timeout_s`` in all. Requests go out ten
        at a time (ArduPilot drops the answers to a long burst) and the unanswered ones are
        asked again each ``command_timeout_s``. ArduPilot does not answer a name it does
        not have: :class:`ParamsMissing` names the ones still unanswered at the deadline
        and carries the values that did arrive."""
        wanted = list(dict.fromkeys(names))
        got: dict[str, float] = {}
        deadline = self._clock() + timeout_s
        with self.subscribe({"PARAM_VALUE"}) as q:
            while (left := deadline - self._clock()) > 0:
                batch = [n for n in wanted if n not in got][:10]
                if not batch:
                    return got
                ts, tc = self._target()
                for name in batch:
                    self.send(mavlink2.MAVLink_param_request_read_message(
                        ts, tc, name.encode("ascii"), -1))
                until = self._clock() + min(self.config.command_timeout_s, left)
                while any(n not in got for n in batch) and (wait := until - self._clock()) > 0:
                    try:
                        m = q.get(timeout=wait)
                    except queue.Empty:
                        break
                    name = _text(m.param_id)
                    if name in wanted:
                        got[name] = float(m.param_value)
        missing = [n for n in wanted if n not in got]
        if missing:
            raise ParamsMissing(self.url, missing, got, timeout_s)
        return got


    def set_param(self, name: str, value: float, *, timeout_s: float = 2.0,
                  retries: int = 3) -> float:
        """Set the vehicle's parameter ``name`` (PARAM_SET, REAL32) and return the value it
        reports back in its PARAM_VALUE, the parameter protocol's acknowledgement; the
        set is sent again each ``timeout_s / retries`` until then. ArduPilot keeps the
        value in its EEPROM: it outlives the run. :class:`LinkTimeout` when no answer."""
        ts, tc = self._target()
        wanted = name.upper()
        msg = mavlink2.MAVLink_param_set_message(ts, tc, wanted.encode("ascii"), float(value),
                                                 mavlink2.MAV_PARAM_TYPE_REAL32)
        deadline = self._clock() + timeout_s
        with self.subscribe({"PARAM_VALUE"}) as q:
            for _ in range(max(retries, 1)):
                self.send(msg)
                until = min(deadline, self._clock() + timeout_s / max(retries, 1))
                while (wait := until - self._clock()) > 0:
                    try:
                        m = q.get(timeout=wait)
                    except queue.Empty:
                        break
                    if _text(m.param_id) == wanted:
                        return float(m.param_value)
        raise LinkTimeout(f"{self.url}: no PARAM_VALUE for {wanted} within {timeout_s:g} s "
                          f"(is it a parameter of this vehicle?)")

class ParamsMissing(LinkTimeout):
    """Parameters the vehicle did not report within the bound (:meth:`MavlinkLink.read_params`);
    ``values`` holds the ones it did."""

    def __init__(self, url: str, missing: Sequence[str], values: dict[str, float],
                 timeout_s: float) -> None:
        self.missing = tuple(missing)
        self.values = dict(values)
        super().__init__(
            f"{url}: no PARAM_VALUE for {', '.join(self.missing)} within {timeout_s:g} s "
            f"({len(self.values)} of {len(self.values) + len(self.missing)} parameters read)"
        )
