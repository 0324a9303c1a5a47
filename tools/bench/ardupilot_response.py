"""``antfield bench ardupilot-response``: ArduPilot Rover's GUIDED response, measured on
SITL, beside the simulated MAVLink rover's (docs/mavlink.md#measured-response).

Every sequence (:data:`SEQUENCES`) is a list of setpoints held for a time, sent at
10 Hz of vehicle time as SET_POSITION_TARGET_LOCAL_NED: velocity + yaw rate (mask
1479) in MAV_FRAME_BODY_NED, as the vehicle bridge sends them, or velocity only (3527)
for the setpoints behind the vehicle. On SITL it records LOCAL_POSITION_NED and ATTITUDE
at 40 Hz (the most SITL grants) in vehicle time, from rest, one sequence after another.
The simulated rover (:class:`robot_sim.mavlink_rover.RoverAutopilot` with the same
frame, stepped at 50 Hz in this process) gets the same setpoints at the same vehicle
times. Both traces are put in the frame of their own start pose (forward, right,
heading change), and the table gives, for each frame, the figures the response is
described by: time constants, overshoot, accelerations, yaw rates reached, turning
radii, what a yaw rate standing still and a setpoint behind do, and the error of the
simulated rover over the mixed 20 s sequence (:func:`compare`).

SITL is either started here, one vehicle per frame, from ``ARDUPILOT_SITL`` (the
``ardurover`` binary, defaults files beside it), at ``--speedup`` and instance
``--instance``, from a temporary directory, and stopped by PID; or it is one running
vehicle at ``--url`` (its frame is read from its servo functions). ``--plots DIR``
draws ``ardupilot_response_FRAME.png`` there (SITL and the simulated rover side by
side), ``--markdown FILE`` writes the table's section.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from robot_sim.mavlink_rover import AutopilotConfig, Frame, RoverAutopilot
from stack.errors import AntfieldError, VehicleError
from stack.vehicle.limits import has_skid_steering
from stack.vehicle.mavlink_link import (
    TYPE_MASK_VELOCITY,
    TYPE_MASK_VELOCITY_YAW_RATE,
    open_connection,
)
from tools.bench import _report as report
from tools.bench._sitl import SITL_ENV, start_sitl

SITL_FRAMES: tuple[Frame, ...] = ("rover", "rover-skid")
SETPOINT_HZ = 10.0
TELEMETRY_HZ = 40.0
SIM_DT = 0.02


@dataclass(frozen=True)
class Segment:
    """One setpoint held for ``duration_s``: forward speed ``vx`` (m/s, negative =
    reverse) and NED yaw rate (rad/s, clockwise positive) with the velocity + yaw rate
    mask in BODY_NED; or, with ``velocity_only``, the velocity vector alone (mask 3527),
    ``vx`` long, pointing ``bearing_deg`` clockwise from the vehicle's heading: in
    BODY_NED (re-aimed from the current heading in every message) or, with ``local``, in
    LOCAL_NED from the heading at the sequence's start (a fixed direction)."""

    duration_s: float
    vx: float
    yaw_rate: float = 0.0
    velocity_only: bool = False
    bearing_deg: float = 0.0
    local: bool = False


def _s(*rows: tuple[float, ...]) -> tuple[Segment, ...]:
    return tuple(Segment(*r) for r in rows)  # type: ignore[arg-type]


SEQUENCES: dict[str, tuple[Segment, ...]] = {
    "speed_steps": _s((2, 0.0), (6, 0.5), (6, 1.0), (6, 0.0)),
    "yaw_steps_moving": _s((3, 0.5), (5, 0.5, 0.5), (5, 0.5, 1.0), (5, 0.5, -1.0), (4, 0.5),
                           (3, 0.0)),
    "yaw_steps_standing": _s((5, 0.0, 0.5), (5, 0.0, 1.0), (5, 0.0, -1.0), (3, 0.0)),
    "turns": _s((8, 0.25, 1.0), (8, 0.25, 2.0), (8, 0.5, 0.5), (8, 0.5, 1.0), (8, 0.5, 2.0),
                (8, 1.0, 1.0), (8, 1.0, 2.0), (3, 0.0)),
    "reverse": _s((6, -0.5), (6, -0.5, 0.5), (4, 0.0)),
    "behind_body": (Segment(8, 0.5, velocity_only=True, bearing_deg=180.0), Segment(3, 0.0)),
    "behind_local": (Segment(12, 0.5, velocity_only=True, bearing_deg=170.0, local=True),
                     Segment(3, 0.0)),
    "mixed_20s": _s((2, 0.5), (3, 0.5, 0.4), (2, 0.3, -0.6), (1.5, 0.0, 0.8), (3, 0.6),
                    (2, 0.2, 0.8), (2, -0.3, 0.3), (3, 0.5, -0.3), (1.5, 0.4)),
}
"""The measured sequences; ``mixed_20s`` is a controller-like 20 s output (straights,
turns both ways, a turn standing still, a short reverse) for the comparison."""
TURN_PAIRS = [(s.vx, s.yaw_rate) for s in SEQUENCES["turns"][:-1]]


def duration(segments: Sequence[Segment]) -> float:
    return float(sum(s.duration_s for s in segments))


def segment_at(segments: Sequence[Segment], t: float) -> Segment:
    end = 0.0
    for s in segments:
        end += s.duration_s
        if t < end - 1e-9:
            return s
    return segments[-1]


def setpoint(seg: Segment, start_yaw: float, t_ms: int = 0) -> Any:
    """The SET_POSITION_TARGET_LOCAL_NED of a segment (``start_yaw``: NED heading at the
    sequence's start, for a ``local`` one)."""
    if not seg.velocity_only:
        return mav.MAVLink_set_position_target_local_ned_message(
            t_ms, 1, 1, mav.MAV_FRAME_BODY_NED, TYPE_MASK_VELOCITY_YAW_RATE, 0, 0, 0, seg.vx,
            0.0, 0, 0, 0, 0, 0, seg.yaw_rate)
    b = math.radians(seg.bearing_deg) + (start_yaw if seg.local else 0.0)
    frame = mav.MAV_FRAME_LOCAL_NED if seg.local else mav.MAV_FRAME_BODY_NED
    return mav.MAVLink_set_position_target_local_ned_message(
        t_ms, 1, 1, frame, TYPE_MASK_VELOCITY, 0, 0, 0, seg.vx * math.cos(b),
        seg.vx * math.sin(b), 0, 0, 0, 0, 0, 0)


# --- traces ------------------------------------------------------------------------------------


@dataclass
class Trace:
    """One sequence as driven: times (s from the first setpoint), NED position and
    heading (unwrapped), forward speed and NED yaw rate; ``sends`` the setpoint times."""

    t: np.ndarray
    north: np.ndarray
    east: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    yaw_rate: np.ndarray
    sends: list[float] = field(default_factory=list)

    def relative(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, heading change) from the start pose."""
        y0 = float(self.yaw[0])
        dn, de = self.north - self.north[0], self.east - self.east[0]
        c, s = math.cos(y0), math.sin(y0)
        return c * dn + s * de, -s * dn + c * de, self.yaw - y0

    def path_length(self) -> float:
        return float(np.sum(np.hypot(np.diff(self.north), np.diff(self.east))))

    def turned(self) -> float:
        """Total heading change, every turn counted (rad)."""
        return float(np.sum(np.abs(np.diff(self.yaw))))

    def to_json(self) -> dict[str, Any]:
        return {k: (v.round(5).tolist() if isinstance(v, np.ndarray) else v)
                for k, v in asdict(self).items()}


def _trace(rows: list[tuple[float, float, float, float, float, float]],
           sends: list[float]) -> Trace:
    a = np.array(rows, dtype=float).reshape(-1, 6)
    return Trace(a[:, 0], a[:, 1], a[:, 2], np.unwrap(a[:, 3]), a[:, 4], a[:, 5], sends)


# --- SITL --------------------------------------------------------------------------------------


class SitlDriver:
    """Drives one SITL vehicle through sequences in its own time (pymavlink)."""

    def __init__(self, url: str, *, log: Any = None) -> None:
        self.conn = open_connection(url, source_system=255, source_component=190)
        self.t_ms = 0
        self.armed = False
        self.mode = -1
        self.att: list[tuple[int, float, float]] = []
        self.pos: list[tuple[int, float, float, float, float]] = []
        self.params: dict[str, float] = {}
        self.log = log

    def close(self) -> None:
        self.conn.close()

    def _cmd(self, command: int, *p: float) -> None:
        q = [*p, *[0.0] * (7 - len(p))]
        self.conn.mav.command_long_send(1, 1, command, 0, *q)

    def pump(self, timeout: float = 0.02) -> None:
        msg = self.conn.recv_match(blocking=True, timeout=timeout)
        while msg is not None:
            kind = msg.get_type()
            if msg.get_srcSystem() == 1:
                if kind == "ATTITUDE":
                    self.t_ms = max(self.t_ms, msg.time_boot_ms)
                    self.att.append((msg.time_boot_ms, msg.yaw, msg.yawspeed))
                elif kind == "LOCAL_POSITION_NED":
                    self.t_ms = max(self.t_ms, msg.time_boot_ms)
                    self.pos.append((msg.time_boot_ms, msg.x, msg.y, msg.vx, msg.vy))
                elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
                    self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                    self.mode = int(msg.custom_mode)
                elif kind == "PARAM_VALUE":
                    name = msg.param_id
                    if isinstance(name, bytes):
                        name = name.decode(errors="replace")
                    self.params[name.split("\x00", 1)[0]] = float(msg.param_value)
                elif kind == "STATUSTEXT" and self.log is not None:
                    text = msg.text if isinstance(msg.text, str) else msg.text.decode()
                    print(f"  SITL {self.t_ms / 1000:7.2f}: {text}", file=self.log)
            msg = self.conn.recv_match(blocking=False)

    def ready(self, timeout_s: float = 180.0) -> None:
        """Telemetry at 40 Hz, GUIDED and armed (SITL refuses to arm for about 41 s of
        vehicle time after boot)."""
        t0 = time.monotonic()
        last = -math.inf
        while not (self.armed and self.mode == 15):
            self.pump(0.1)
            if time.monotonic() - last > 0.5:
                last = time.monotonic()
                for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE, mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                    self._cmd(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / TELEMETRY_HZ)
                self._cmd(mav.MAV_CMD_DO_SET_MODE, 1, 15)
                self._cmd(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if time.monotonic() - t0 > timeout_s:
                raise VehicleError(f"SITL not armed in GUIDED within {timeout_s:g} s")

    def read_params(self, names: Sequence[str], timeout_s: float = 5.0) -> dict[str, float]:
        t0 = time.monotonic()
        for n in names:
            self.conn.mav.param_request_read_send(1, 1, n.encode(), -1)
        while not all(n in self.params for n in names) and time.monotonic() - t0 < timeout_s:
            self.pump(0.05)
        return {n: self.params[n] for n in names if n in self.params}

    def _drive(self, segments: Sequence[Segment], seconds: float, start_yaw: float) -> tuple[
            int, list[float]]:
        t0 = self.t_ms
        nxt = t0
        sends: list[float] = []
        while self.t_ms - t0 < seconds * 1000:
            self.pump(0.01)
            if self.t_ms >= nxt:
                t = (self.t_ms - t0) / 1000.0
                self.conn.mav.send(setpoint(segment_at(segments, t), start_yaw, self.t_ms))
                sends.append(t)
                nxt += round(1000 / SETPOINT_HZ)
                if nxt < self.t_ms:
                    nxt = self.t_ms + round(1000 / SETPOINT_HZ)
        return t0, sends

    def settle(self, timeout_s: float = 30.0) -> None:
        """Zero setpoints until the vehicle stands still (speed and yaw rate < 0.02)."""
        stop = (Segment(1.0, 0.0),)
        self._drive(stop, 1.0, 0.0)
        for _ in range(int(timeout_s)):
            n_att, n_pos = len(self.att), len(self.pos)
            self._drive(stop, 1.0, 0.0)
            att, pos = self.att[n_att:], self.pos[n_pos:]
            if (pos and att and max(math.hypot(p[3], p[4]) for p in pos) < 0.02
                    and max(abs(a[2]) for a in att) < 0.02):
                return

    def run(self, segments: Sequence[Segment]) -> Trace:
        """One sequence from rest; the trace at the LOCAL_POSITION_NED times."""
        self.settle()
        start_yaw = self.att[-1][1] if self.att else 0.0
        n_att, n_pos = len(self.att), len(self.pos)
        t0, sends = self._drive(segments, duration(segments), start_yaw)
        att = np.array(self.att[max(n_att - 4, 0):], dtype=float)
        pos = np.array([p for p in self.pos[n_pos:] if p[0] >= t0], dtype=float)
        yaw = np.interp(pos[:, 0], att[:, 0], np.unwrap(att[:, 1]))
        rate = np.interp(pos[:, 0], att[:, 0], att[:, 2])
        fwd = np.cos(yaw) * pos[:, 3] + np.sin(yaw) * pos[:, 4]
        rows = list(zip((pos[:, 0] - t0) / 1000.0, pos[:, 1], pos[:, 2], yaw, fwd, rate,
                        strict=True))
        return _trace(rows, sends)


# --- the simulated rover -----------------------------------------------------------------------

_GCS = mav.MAVLink(None, srcSystem=255, srcComponent=190)


def _received(msg: Any) -> Any:
    return _GCS.decode(bytearray(msg.pack(_GCS)))


def simulate(frame: Frame, segments: Sequence[Segment], sends: Sequence[float] | None = None,
             params: dict[str, float] | None = None) -> Trace:
    """The sequence on the simulated rover of ``frame`` (GUIDED, armed, from rest, facing
    north), the setpoints at the times ``sends`` (default: every 0.1 s)."""
    ap = RoverAutopilot(AutopilotConfig(frame=frame, params=params or {},
                                        estimate_delay_s=0.0, start=(0.0, 0.0, math.pi / 2)))
    now = 0.0
    ap.tick(now, 0.0)
    for command, p1, p2 in ((mav.MAV_CMD_DO_SET_MODE, 1, 15),
                            (mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0)):
        msg = mav.MAVLink_command_long_message(1, 1, command, 0, p1, p2, 0, 0, 0, 0, 0)
        ap.handle(_received(msg), now)
    assert ap.armed and ap.mode == 15
    total = duration(segments)
    times = list(sends) if sends is not None else [
        k / SETPOINT_HZ for k in range(math.ceil(total * SETPOINT_HZ))]
    _, _, start_yaw = ap.local()
    rows = []
    k = 0
    steps = round(total / SIM_DT)
    for i in range(steps + 1):
        t = i * SIM_DT
        while k < len(times) and times[k] <= t + 1e-9:
            seg = segment_at(segments, times[k])
            ap.handle(_received(setpoint(seg, start_yaw)), t)
            k += 1
        n, e, yaw = ap.local()
        v = ap.state.velocity
        rows.append((t, n, e, yaw, v.vx, -v.wz))
        if i < steps:
            ap.tick(t + SIM_DT, SIM_DT)
    return _trace(rows, list(times))


# --- figures -----------------------------------------------------------------------------------


def _window(tr: Trace, t0: float, t1: float) -> np.ndarray:
    return (tr.t >= t0) & (tr.t < t1)


def _steady(tr: Trace, t0: float, t1: float, what: str) -> float:
    """Mean of ``what`` over the second half of [t0, t1)."""
    m = _window(tr, (t0 + t1) / 2, t1)
    return float(np.mean(getattr(tr, what)[m])) if m.any() else math.nan


def _rise(tr: Trace, t0: float, t1: float, what: str, start: float, end: float) -> float:
    """Time from t0 to 90 % of the change from ``start`` to ``end``."""
    m = _window(tr, t0, t1)
    x, t = getattr(tr, what)[m], tr.t[m]
    goal = start + 0.9 * (end - start)
    hit = np.nonzero((x - goal) * np.sign(end - start) >= 0)[0]
    return float(t[hit[0]] - t0) if hit.size else math.nan


def _overshoot(tr: Trace, t0: float, t1: float, what: str, start: float, end: float) -> float:
    m = _window(tr, t0, t1)
    x = getattr(tr, what)[m]
    if not x.size or end == start:
        return math.nan
    peak = np.max((x - start) * np.sign(end - start))
    return float(100.0 * (peak / abs(end - start) - 1.0))


def _accel(tr: Trace, t0: float, t1: float) -> float:
    """Largest |d speed / dt| in the window (over 0.2 s)."""
    m = _window(tr, t0, t1)
    t, v = tr.t[m], tr.speed[m]
    if t.size < 10:
        return math.nan
    k = max(1, int(round(0.2 / float(np.median(np.diff(t))))))
    return float(np.max(np.abs(v[k:] - v[:-k]) / (t[k:] - t[:-k])))


def compare(sitl: Trace, sim: Trace) -> dict[str, float]:
    """The simulated rover's error over a sequence, against SITL's trace, both in the
    frame of their own start pose at the sequence's end:

    - ``position_error``: the distance between the two end points, over SITL's path
      length;
    - ``distance_error``: the difference of the two path lengths, over SITL's;
    - ``heading_error``: the difference of the two heading changes (wrapped to +-pi),
      over the heading SITL turned through in all (every turn counted).

    Each is a fraction (0.1 = 10 %)."""
    f1, r1, h1 = sitl.relative()
    f2, r2, h2 = sim.relative()
    t_end = min(float(sitl.t[-1]), float(sim.t[-1]))
    a = [float(np.interp(t_end, sitl.t, x)) for x in (f1, r1, h1)]
    b = [float(np.interp(t_end, sim.t, x)) for x in (f2, r2, h2)]
    length = sitl.path_length()
    dh = math.remainder(b[2] - a[2], 2 * math.pi)
    return {
        "position_error": math.hypot(b[0] - a[0], b[1] - a[1]) / length,
        "distance_error": abs(sim.path_length() - length) / length,
        "heading_error": abs(dh) / sitl.turned(),
        "sitl_path_m": length,
        "sim_path_m": sim.path_length(),
        "sitl_heading_deg": math.degrees(a[2]),
        "sim_heading_deg": math.degrees(b[2]),
        "sitl_turned_deg": math.degrees(sitl.turned()),
        "end_gap_m": math.hypot(b[0] - a[0], b[1] - a[1]),
    }


def _starts(segments: Sequence[Segment]) -> list[float]:
    out, t = [], 0.0
    for s in segments:
        out.append(t)
        t += s.duration_s
    return [*out, t]


def figures(name: str, tr: Trace) -> list[tuple[str, float, str]]:
    """(what, value, unit) of one sequence's trace."""
    segs = SEQUENCES[name]
    b = _starts(segs)
    out: list[tuple[str, float, str]] = []
    if name == "speed_steps":
        out += [
            ("0 -> 0.5 m/s: time to 90 %", _rise(tr, b[1], b[2], "speed", 0.0, 0.5), "s"),
            ("0 -> 0.5 m/s: overshoot", _overshoot(tr, b[1], b[2], "speed", 0.0, 0.5), "%"),
            ("0 -> 0.5 m/s: largest acceleration", _accel(tr, b[1], b[2]), "m/s^2"),
            ("0.5 -> 1 m/s: time to 90 %", _rise(tr, b[2], b[3], "speed", 0.5, 1.0), "s"),
            ("0.5 -> 1 m/s: overshoot", _overshoot(tr, b[2], b[3], "speed", 0.5, 1.0), "%"),
            ("1 -> 0 m/s: time to 90 %", _rise(tr, b[3], b[4], "speed", 1.0, 0.0), "s"),
            ("1 -> 0 m/s: largest deceleration", _accel(tr, b[3], b[4]), "m/s^2"),
        ]
    elif name in ("yaw_steps_moving", "yaw_steps_standing"):
        at = "at 0.5 m/s" if name == "yaw_steps_moving" else "standing still"
        first = 1 if name == "yaw_steps_moving" else 0
        for i in range(first, first + 3):
            cmd = segs[i].yaw_rate
            out.append((f"yaw rate {at}, {cmd:+.1f} rad/s asked", _steady(
                tr, b[i], b[i + 1], "yaw_rate"), "rad/s"))
        steady = _steady(tr, b[first], b[first + 1], "yaw_rate")
        out.append((f"yaw rate {at}: time to 90 % of the first step", _rise(
            tr, b[first], b[first + 1], "yaw_rate", 0.0, steady)
            if abs(steady) > 0.02 else math.nan, "s"))
    elif name == "turns":
        for i, (v, w) in enumerate(TURN_PAIRS):
            spd = _steady(tr, b[i], b[i + 1], "speed")
            rate = _steady(tr, b[i], b[i + 1], "yaw_rate")
            out.append((f"turn {v:g} m/s, {w:g} rad/s asked: radius", abs(spd / rate)
                        if abs(rate) > 1e-3 else math.inf, "m"))
    elif name == "reverse":
        out += [
            ("reverse -0.5 m/s: speed", _steady(tr, b[0], b[1], "speed"), "m/s"),
            ("reverse -0.5 m/s, +0.5 rad/s asked: yaw rate", _steady(tr, b[1], b[2], "yaw_rate"),
             "rad/s"),
            ("reverse: overshoot", _overshoot(tr, b[0], b[1], "speed", 0.0, -0.5), "%"),
        ]
    elif name == "behind_body":
        out += [
            ("0.5 m/s behind (BODY_NED, velocity only): speed", _steady(tr, b[0], b[1], "speed"),
             "m/s"),
            ("0.5 m/s behind (BODY_NED, velocity only): |yaw rate|",
             abs(_steady(tr, b[0], b[1], "yaw_rate")), "rad/s"),
        ]
    elif name == "behind_local":
        _, _, head = tr.relative()
        goal = math.radians(170.0)
        hit = np.nonzero(np.abs(head - goal) < math.radians(10.0))[0]
        m = _window(tr, 0.0, float(tr.t[hit[0]]) if hit.size else b[1])
        turning = m & (tr.t >= 1.0)
        out += [
            ("0.5 m/s at 170 deg (LOCAL_NED): time to turn to it", float(tr.t[hit[0]])
             if hit.size else math.nan, "s"),
            ("0.5 m/s at 170 deg (LOCAL_NED): mean speed while turning (after 1 s)",
             float(np.mean(tr.speed[turning])) if turning.any() else math.nan, "m/s"),
        ]
    return out


# --- plots -------------------------------------------------------------------------------------


def plot(frame: Frame, sitl: dict[str, Trace], sim: dict[str, Trace], path: Path) -> None:
    """One row per sequence: speed, yaw rate and path, SITL and the simulated rover."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in SEQUENCES if n in sitl]
    fig, axes = plt.subplots(len(names), 3, figsize=(13, 2.6 * len(names)), squeeze=False)
    for row, name in zip(axes, names, strict=True):
        segs = SEQUENCES[name]
        edges = _starts(segs)
        cmd_v = [s.vx if not s.velocity_only else math.nan for s in segs]
        cmd_w = [s.yaw_rate if not s.velocity_only else math.nan for s in segs]
        for ax, what, cmd, unit in ((row[0], "speed", cmd_v, "m/s"),
                                    (row[1], "yaw_rate", cmd_w, "rad/s")):
            ax.step(edges, [*cmd, cmd[-1]], where="post", color="0.6", lw=1, label="setpoint")
            ax.plot(sitl[name].t, getattr(sitl[name], what), color="C0", label="SITL")
            if name in sim:
                ax.plot(sim[name].t, getattr(sim[name], what), color="C1", ls="--",
                        label="simulated")
            ax.set_ylabel(f"{what.replace('_', ' ')} ({unit})")
            ax.grid(alpha=0.3)
        row[0].set_title(name, loc="left", fontsize=10)
        for tr, style in ((sitl.get(name), dict(color="C0")),
                          (sim.get(name), dict(color="C1", ls="--"))):
            if tr is not None:
                fwd, right, _ = tr.relative()
                row[2].plot(right, fwd, **style)
        row[2].set_aspect("equal", adjustable="datalim")
        row[2].set_xlabel("right (m)")
        row[2].set_ylabel("forward (m)")
        row[2].grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="lower right")
    axes[-1][0].set_xlabel("t (s)")
    axes[-1][1].set_xlabel("t (s)")
    fig.suptitle(f"ArduPilot Rover SITL '{frame}' (solid) and the simulated rover "
                 f"(dashed), GUIDED setpoints at 10 Hz", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=70)
    plt.close(fig)


# --- the suite ---------------------------------------------------------------------------------


def measure(url: str, names: Sequence[str], *,
            log: Any = None) -> tuple[Frame, dict[str, Trace]]:
    """Every sequence of ``names`` on the SITL vehicle at ``url``; returns its frame
    (from its servo functions) and the traces."""
    drv = SitlDriver(url, log=log)
    try:
        drv.ready()
        params = drv.read_params(["SERVO1_FUNCTION", "SERVO3_FUNCTION"])
        frame: Frame = "rover-skid" if has_skid_steering(params) else "rover"
        traces = {}
        for n in names:
            traces[n] = drv.run(SEQUENCES[n])
            if log is not None:
                print(f"  {frame}: {n} done ({len(traces[n].t)} samples)", file=log)
        return frame, traces
    finally:
        drv.close()


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "ardupilot-response",
        help="measure ArduPilot Rover SITL's GUIDED response beside the simulated rover's",
        description="Speed and yaw-rate steps, turns, turns standing still, reverse and "
        "setpoints behind the vehicle on ArduPilot Rover SITL (both frames: the Ackermann "
        "'rover' and the skid-steered 'rover-skid'), and the same setpoints on the "
        "simulated MAVLink rover of the same frame; prints the figures side by side.",
    )
    p.add_argument("--url", help="a running SITL vehicle to measure (default: start one per "
                   f"frame from ${SITL_ENV})")
    p.add_argument("--frame", choices=[*SITL_FRAMES, "both"], default="both",
                   help="frames to start (default both; ignored with --url)")
    p.add_argument("--speedup", type=float, default=5.0, help="SITL --speedup (default 5)")
    p.add_argument("--instance", type=int, default=20,
                   help="SITL -I of the first vehicle started (default 20)")
    p.add_argument("--sequence", action="append", choices=list(SEQUENCES),
                   help="only these sequences (repeatable; default all)")
    p.add_argument("--plots", type=Path, metavar="DIR",
                   help="draw ardupilot_response_FRAME.png into DIR (e.g. docs)")
    p.add_argument("--json", type=Path, metavar="FILE", help="write figures and traces")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    report.add_markdown_option(p, "ardupilot-response")
    p.set_defaults(func=run)


def _cell(v: float) -> str:
    return "n/a" if math.isnan(v) else f"{v:.3g}"


def run(args: argparse.Namespace) -> int:
    names = args.sequence or list(SEQUENCES)
    log = None if args.quiet else sys.stderr
    measured: dict[Frame, dict[str, Trace]] = {}
    try:
        if args.url:
            frame, traces = measure(args.url, names, log=log)
            measured[frame] = traces
        else:
            frames = SITL_FRAMES if args.frame == "both" else (args.frame,)
            for k, frame in enumerate(frames):
                with start_sitl(frame, args.speedup, instances=range(args.instance + k, 40),
                                wait=False) as vehicle:
                    _, measured[frame] = measure(vehicle.url, names, log=log)
    except AntfieldError as err:
        print(f"antfield bench ardupilot-response: {err}", file=sys.stderr)
        return 1
    table = report.Table(["frame", "figure", "SITL", "simulated", "unit"],
                         [-10, -58, 8, 9, -6])
    out: dict[str, Any] = {}
    print(table.header())
    for frame, traces in measured.items():
        sims = {n: simulate(frame, SEQUENCES[n], tr.sends)
                for n, tr in traces.items()}
        out[frame] = {"figures": [], "traces": {n: {"sitl": tr.to_json(),
                                                     "sim": sims[n].to_json()}
                                                 for n, tr in traces.items()}}
        for n in names:
            for (what, a, unit), (_, b, _) in zip(figures(n, traces[n]), figures(n, sims[n]),
                                                  strict=True):
                print(table.add(frame, what, _cell(a), _cell(b), unit))
                out[frame]["figures"].append({"figure": what, "sitl": a, "sim": b, "unit": unit})
        if "mixed_20s" in traces:
            gap = compare(traces["mixed_20s"], sims["mixed_20s"])
            out[frame]["mixed_20s"] = gap
            for key, label in (("position_error", "end-point gap / SITL path length"),
                               ("distance_error", "path length difference / SITL's"),
                               ("heading_error", "end heading difference / SITL's total turn")):
                print(table.add(frame, f"mixed 20 s: {label}", "", f"{100 * gap[key]:.1f}",
                                "%"))
            for key, label, unit in (("sitl_path_m", "path length", "m"),
                                     ("sitl_heading_deg", "heading change", "deg")):
                sim_key = key.replace("sitl", "sim")
                print(table.add(frame, f"mixed 20 s: {label}", f"{gap[key]:.3g}",
                                f"{gap[sim_key]:.3g}", unit))
        if args.plots:
            path = args.plots / f"ardupilot_response_{frame}.png"
            plot(frame, traces, sims, path)
            if log is not None:
                print(f"  wrote {path}", file=log)
    if args.json:
        args.json.write_text(json.dumps(out, default=float))
    body = "\n".join([
        "ArduPilot Rover SITL (GUIDED, SET_POSITION_TARGET_LOCAL_NED at 10 Hz, telemetry "
        "at 40 Hz, vehicle time) beside the simulated MAVLink rover of the same frame "
        "(`RoverAutopilot(frame=...)`) given the same setpoints at the same times. "
        "See docs/mavlink.md#measured-response.",
        "",
        table.markdown(),
    ])
    report.write(args, body, seeds="none (SITL's own sensor noise; the simulated rover is "
                 "deterministic)")
    return 0
