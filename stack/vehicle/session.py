"""The vehicle bridge's start-up / shutdown state machine over a :class:`MavlinkLink`.

Start-up (``VehicleSession.start``), each step bounded:

1. wait for a HEARTBEAT (LinkTimeout names the URL),
2. request telemetry rates (SET_MESSAGE_INTERVAL; a refused rate is asked again lower,
   down to the fastest the vehicle grants) and AUTOPILOT_VERSION,
3. wait for a position estimate (GPS_GLOBAL_ORIGIN or LOCAL_POSITION_NED; the origin is
   requested with REQUEST_MESSAGE, since ArduPilot sends it only once),
4. switch to GUIDED, then
5. arm, retrying with exponential backoff up to ``arm_timeout_s`` (90 s, counted on the
   vehicle's clock when it runs faster than wall time: :class:`Stopwatch`); a refusal
   raises :class:`ArmingFailed` with the vehicle's STATUSTEXT reasons.

While ACTIVE a streamer thread sends the last velocity command as a velocity + yaw rate
setpoint in MAV_FRAME_BODY_NED at ``setpoint_rate_hz`` (zero once the command is older
than ``command_timeout_s``): Rover takes the sign of the message's vx as forward or
reverse in every frame, so only the body frame, where vx is the forward speed, lets the
controller reverse, and never makes a rover facing south reverse when told south. The
command's age counts on ``command_clock`` (the graph's node time) and on the wall clock,
whichever is further on: a graph at four times real time stops the vehicle after
``command_timeout_s`` of its own time, as the direct rover does, not after four times
that, and a graph whose clock froze still stops it after ``command_timeout_s`` of wall
time. When
the link is lost (no HEARTBEAT for 3 s) it stops sending and the state becomes
LINK_LOST; when heartbeats return the state is LINK_RECOVERED and :meth:`rearm` must be
called explicitly. :meth:`shutdown` switches to HOLD, then disarms.
"""

from __future__ import annotations

import contextlib
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from stack.errors import VehicleError
from stack.nav.interfaces import Pose2D, Velocity
from stack.vehicle import convert
from stack.vehicle.mavlink_link import (
    RESULT_UNSUPPORTED,
    CommandRejected,
    CommandTimeout,
    LinkTimeout,
    MavlinkLink,
    result_name,
)


class SessionState(StrEnum):
    IDLE = "idle"
    CONNECTING = "connecting"
    CONFIGURING = "configuring"
    WAITING_ESTIMATE = "waiting_estimate"
    SETTING_MODE = "setting_mode"
    ARMING = "arming"
    ACTIVE = "active"
    LINK_LOST = "link_lost"
    LINK_RECOVERED = "link_recovered"
    STOPPING = "stopping"
    STOPPED = "stopped"
    FAILED = "failed"


class SessionConfig(BaseModel):
    """Bounds and rates of the bridge's session."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    heartbeat_timeout_s: float = Field(10.0, gt=0)
    estimate_timeout_s: float = Field(30.0, gt=0)
    arm_timeout_s: float = Field(90.0, gt=0)
    """How long arming is retried: a fresh ArduPilot refuses until its EKF uses GPS,
    about 41 s after boot. Counted on the vehicle's clock when that runs faster than
    wall time (a SITL at ``--speedup 5`` gets 90 s of its own time, 18 s of wall time)."""
    arm_backoff_initial_s: float = Field(0.5, gt=0)
    arm_backoff_max_s: float = Field(4.0, gt=0)
    min_rate_hz: float = Field(1.0, gt=0)
    """A refused message rate is asked again at 0.8 times the rate, down to this."""
    mode: str = "GUIDED"
    telemetry_rates_hz: dict[str, float] = Field(
        default_factory=lambda: {
            "LOCAL_POSITION_NED": 20.0,
            "ATTITUDE": 20.0,
            "GLOBAL_POSITION_INT": 5.0,
            "SYS_STATUS": 2.0,
        }
    )
    setpoint_rate_hz: float = Field(10.0, gt=0)
    command_timeout_s: float = Field(0.5, gt=0)
    shutdown_ack_timeout_s: float = Field(0.3, gt=0)
    """How long HOLD and disarm each wait for their COMMAND_ACK before a resend."""
    shutdown_budget_s: float = Field(0.8, gt=0)
    """Bound on the whole HOLD + disarm: within a launcher's 1 s SIGINT window."""


class RateMeter:
    """The rate of a message stream on the vehicle's clock: messages per second of their
    ``time_boot_ms`` over the last ``window_s`` of it, so a SITL at ``--speedup 5``
    streaming 40 Hz of its time measures 40 Hz, not 200."""

    def __init__(self, window_s: float = 3.0) -> None:
        self.window_s = window_s
        self._t: deque[float] = deque()
        self._lock = threading.Lock()

    def add(self, t_s: float) -> None:
        """One message stamped ``t_s`` seconds of vehicle time."""
        with self._lock:
            if self._t and t_s < self._t[-1] - self.window_s:  # the vehicle rebooted
                self._t.clear()
            elif self._t and t_s <= self._t[-1]:
                return
            self._t.append(t_s)
            while self._t[-1] - self._t[0] > self.window_s:
                self._t.popleft()

    def rate_hz(self, now_s: float | None = None) -> float | None:
        """Messages per vehicle second, None before two; 0 when none came for a window
        (``now_s``: the vehicle's clock now)."""
        with self._lock:
            if now_s is not None and self._t and now_s - self._t[-1] > self.window_s:
                return 0.0
            if len(self._t) < 2 or self._t[-1] <= self._t[0]:
                return None
            return (len(self._t) - 1) / (self._t[-1] - self._t[0])

    def span_s(self) -> float:
        """Vehicle seconds the measurement covers."""
        with self._lock:
            return self._t[-1] - self._t[0] if len(self._t) > 1 else 0.0


class Stopwatch:
    """Seconds since it was made, on the vehicle's clock or the session's, whichever went
    further: a vehicle faster than real time (SITL with ``--speedup``) is given its own
    time to get ready, and a silent or slow one still runs out on wall time. A vehicle
    time first known (or restarting) after the start counts on from the wall time
    elapsed until then."""

    def __init__(self, clock: Callable[[], float], vehicle: Callable[[], float | None]) -> None:
        self._clock = clock
        self._vehicle = vehicle
        self._t0 = clock()
        self._v0 = vehicle()
        self._last = 0.0

    def elapsed(self) -> float:
        wall = self._clock() - self._t0
        v = self._vehicle()
        if v is not None and (self._v0 is None or v < self._v0 + self._last - 1.0):
            self._v0 = v - max(wall, self._last)
        self._last = max(self._last, wall if v is None or self._v0 is None
                         else max(wall, v - self._v0))
        return self._last


class ArmingFailed(VehicleError):
    """The vehicle kept refusing to arm until the bound ran out."""

    def __init__(self, url: str, attempts: int, elapsed_s: float, reasons: list[str]) -> None:
        self.operation = "arm"
        self.attempts = attempts
        self.reasons = tuple(reasons)
        last = reasons[-1] if reasons else "no answer"
        super().__init__(
            f"arm: {url} refused {attempts} times in {elapsed_s:.1f} s; vehicle said: {last}"
        )


def setpoint_body(
    command: Velocity | None, age_s: float, timeout_s: float
) -> convert.BodyNedSetpoint:
    """The BODY_NED velocity + yaw rate setpoint to send: the body command as it is
    (forward speed signed, so reversing works; a turn in place reaches the vehicle too),
    or zero when there is no command or it is stale. It needs no heading: the vehicle
    applies its own, so a stale ATTITUDE cannot rotate the command wrongly."""
    if command is None or age_s > timeout_s:
        return convert.BodyNedSetpoint()
    return convert.body_command_to_body_ned(command)


class VehicleSession:
    """Drives one vehicle through start-up, setpoint streaming and shutdown."""

    def __init__(
        self,
        link: MavlinkLink,
        config: SessionConfig | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        command_clock: Callable[[], float] | None = None,
        on_state: Callable[[SessionState], None] | None = None,
    ) -> None:
        self.link = link
        self.config = config if config is not None else SessionConfig()
        self._clock = clock
        self._command_clock = command_clock if command_clock is not None else clock
        self._on_state = on_state
        self._state = SessionState.IDLE
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._command: Velocity | None = None
        self._command_t = -float("inf")
        self._command_node_t = -float("inf")
        self._streamer: threading.Thread | None = None
        self._stream_stop = threading.Event()
        self._shutdown_lock = threading.Lock()
        self.warnings: list[str] = []
        self.granted_rates: dict[str, float] = {}
        """The message rates (Hz, vehicle time) the vehicle accepted, by message name."""
        self.odom_meter = RateMeter()
        """LOCAL_POSITION_NED as received, on the vehicle's clock."""
        link.add_link_listener(self._on_link)
        link.add_listener(self._on_message)

    # -- state ---------------------------------------------------------------------------

    @property
    def state(self) -> SessionState:
        return self._state

    def _set(self, state: SessionState) -> None:
        with self._lock:
            if self._state == state:
                return
            self._state = state
        if self._on_state is not None:
            self._on_state(state)

    def _on_link(self, ok: bool) -> None:
        st = self._state
        if not ok and st not in (SessionState.IDLE, SessionState.STOPPED, SessionState.FAILED):
            self._set(SessionState.LINK_LOST)
        elif ok and st == SessionState.LINK_LOST:
            self._set(SessionState.LINK_RECOVERED)

    def _on_message(self, msg: Any) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            self.odom_meter.add(int(msg.time_boot_ms) / 1000.0)

    def odom_rate_hz(self) -> float | None:
        """LOCAL_POSITION_NED per second of vehicle time, as received (:class:`RateMeter`)."""
        return self.odom_meter.rate_hz(self.link.vehicle_time_s())

    def cancel(self) -> None:
        """Abort a running :meth:`start` at its next wait."""
        self._cancel.set()

    # -- start-up ------------------------------------------------------------------------

    def start(self) -> None:
        """Run the start-up sequence; on success the state is ACTIVE and streaming."""
        c = self.config
        try:
            self._set(SessionState.CONNECTING)
            self.link.wait_heartbeat(c.heartbeat_timeout_s)
            self._configure()
            self._wait_estimate()
            self._engage()
        except VehicleError:
            self._failed()
            raise
        self._start_streamer()

    def rearm(self) -> None:
        """After LINK_RECOVERED (or a stop): rates, mode and arming again, explicitly."""
        self._cancel.clear()
        try:
            self.link.wait_heartbeat(self.config.heartbeat_timeout_s)
            self._configure()
            self._engage()
        except VehicleError:
            self._failed()
            raise
        self._start_streamer()

    def _configure(self) -> None:
        self._set(SessionState.CONFIGURING)
        for name, hz in self.config.telemetry_rates_hz.items():
            self.request_rate(name, hz)
        with contextlib.suppress(CommandRejected, CommandTimeout):
            self.link.request_message("AUTOPILOT_VERSION")

    def request_rate(self, name: str, hz: float) -> float | None:
        """Ask for message ``name`` at ``hz``; the rate granted, or None.

        A vehicle may refuse a rate it cannot stream: ArduPilot denies more than 0.8 times
        its loop rate (40 Hz at the default SCHED_LOOP_RATE 50) and then keeps the
        stream at its old rate, 1 Hz by default. So a refused rate is asked again at 0.8
        times the last one, down to ``min_rate_hz``; what was refused and what was
        granted goes to :attr:`warnings`."""
        rate = hz
        refused: CommandRejected | None = None
        while True:
            try:
                self.link.set_message_interval(name, rate)
                break
            except CommandTimeout as err:
                self.warnings.append(str(err))
                return None
            except CommandRejected as err:
                refused = refused or err
                lower = round(rate * 0.8, 1)
                if hz <= 0 or err.result == RESULT_UNSUPPORTED or lower < self.config.min_rate_hz:
                    tail = "" if rate == hz else f"; refused down to {rate:g} Hz"
                    self.warnings.append(f"{refused}{tail}")
                    return None
                rate = lower
        if refused is not None:
            said = f" ({refused.reason})" if refused.reason else ""
            self.warnings.append(f"{name}: the vehicle refused {hz:g} Hz{said}; it granted "
                                 f"{rate:g} Hz")
        self.granted_rates[name] = rate
        return rate

    def _has_estimate(self) -> bool:
        return (
            self.link.latest("GPS_GLOBAL_ORIGIN") is not None
            or self.link.latest("LOCAL_POSITION_NED") is not None
        )

    def _wait_estimate(self) -> None:
        self._set(SessionState.WAITING_ESTIMATE)
        deadline = self._clock() + self.config.estimate_timeout_s
        while not self._has_estimate():
            if self._cancel.is_set():
                raise VehicleError(f"{self.link.url}: start-up cancelled")
            left = deadline - self._clock()
            if left <= 0:
                st = self.link.snapshot().last_statustext
                said = f"; last STATUSTEXT: {st.text!r}" if st else ""
                raise VehicleError(
                    f"{self.link.url}: no position estimate (GPS_GLOBAL_ORIGIN / "
                    f"LOCAL_POSITION_NED) within {self.config.estimate_timeout_s:g} s{said}"
                )
            with contextlib.suppress(CommandRejected, CommandTimeout):
                self.link.request_message("GPS_GLOBAL_ORIGIN")
            with contextlib.suppress(LinkTimeout):
                self.link.wait_message(
                    {"GPS_GLOBAL_ORIGIN", "LOCAL_POSITION_NED"}, min(1.0, max(left, 0.01))
                )

    def _engage(self) -> None:
        self._set(SessionState.SETTING_MODE)
        self.link.set_mode(self.config.mode)
        self._set(SessionState.ARMING)
        self._arm_with_retries()
        if self._cancel.is_set():  # shutdown ran meanwhile: do not drive a stopped vehicle
            raise VehicleError(f"{self.link.url}: start-up cancelled")
        self._set(SessionState.ACTIVE)

    def _failed(self) -> None:
        if self._state not in (SessionState.STOPPING, SessionState.STOPPED):
            self._set(SessionState.FAILED)

    def _stopwatch(self) -> Stopwatch:
        return Stopwatch(self._clock, self.link.vehicle_time_s)

    def _wait(self, seconds: float) -> None:
        """Sleep ``seconds`` as a :class:`Stopwatch` counts them, or until cancelled."""
        watch = self._stopwatch()
        while (left := seconds - watch.elapsed()) > 0 and not self._cancel.is_set():
            self._cancel.wait(min(left, 0.05))

    def _arm_with_retries(self) -> None:
        c = self.config
        watch = self._stopwatch()
        delay = c.arm_backoff_initial_s
        reasons: list[str] = []
        attempts = 0
        while True:
            attempts += 1
            try:
                self.link.arm()
                return
            except CommandRejected as err:
                reasons.append(err.reason or result_name(err.result))
            except CommandTimeout as err:
                reasons.append(str(err))
            elapsed = watch.elapsed()
            if elapsed + delay > c.arm_timeout_s or self._cancel.is_set():
                raise ArmingFailed(self.link.url, attempts, elapsed, reasons)
            self._wait(delay)
            delay = min(delay * 2.0, c.arm_backoff_max_s)

    # -- commands and streaming -----------------------------------------------------------

    def set_command(self, command: Velocity, *, send_now: bool = False) -> None:
        """The latest body-frame velocity command from the controller. With ``send_now``
        it also goes out at once as a setpoint (when ACTIVE), instead of waiting up to
        one streamer period: the bus-to-vehicle latency is then the link's, not 100 ms."""
        with self._lock:
            self._command = command
            self._command_t = self._clock()
            self._command_node_t = self._command_clock()
        if send_now and self._state == SessionState.ACTIVE and self.link.link_ok:
            self._send_setpoint()

    def command_age_s(self) -> float:
        """Age of the last command: the larger of its node-time and wall-time ages."""
        with self._lock:
            t, node_t = self._command_t, self._command_node_t
        return max(self._clock() - t, self._command_clock() - node_t)

    def current_setpoint(self) -> convert.BodyNedSetpoint:
        """The BODY_NED velocity + yaw rate setpoint to send now."""
        with self._lock:
            cmd = self._command
        return setpoint_body(cmd, self.command_age_s(), self.config.command_timeout_s)

    def _send_setpoint(self) -> None:
        setpoint = self.current_setpoint()
        with contextlib.suppress(OSError, VehicleError):
            self.link.send_velocity_body(setpoint)

    def _start_streamer(self) -> None:
        if self._streamer is not None and self._streamer.is_alive():
            return
        self._stream_stop.clear()
        self._streamer = threading.Thread(target=self._stream, name="setpoints", daemon=True)
        self._streamer.start()

    def _stream(self) -> None:
        period = 1.0 / self.config.setpoint_rate_hz
        next_t = self._clock()
        while not self._stream_stop.is_set():
            if self._state == SessionState.ACTIVE and self.link.link_ok:
                self._send_setpoint()
            next_t += period
            now = self._clock()
            if next_t < now:
                next_t = now
            self._stream_stop.wait(next_t - now)

    def odometry(self, origin: Pose2D) -> convert.MapOdometry | None:
        """The latest LOCAL_POSITION_NED + ATTITUDE as map-frame odometry."""
        lp = self.link.latest("LOCAL_POSITION_NED")
        att = self.link.latest("ATTITUDE")
        if lp is None or att is None:
            return None
        return convert.odometry_from_telemetry(
            convert.LocalNed(lp.x, lp.y, lp.z, lp.vx, lp.vy, lp.vz),
            convert.NedAttitude(att.yaw, att.yawspeed),
            origin,
        )

    # -- shutdown ------------------------------------------------------------------------

    def stop_streaming(self) -> None:
        self._stream_stop.set()
        if self._streamer is not None:
            self._streamer.join(timeout=2.0)
            self._streamer = None

    def shutdown(self) -> list[VehicleError]:
        """Stop streaming, HOLD, then disarm; returns the errors met (best effort).

        Each command waits ``shutdown_ack_timeout_s`` for its ACK and is resent while
        ``shutdown_budget_s`` lasts, so the whole sequence ends inside a launcher's
        SIGINT window even when the vehicle answers nothing."""
        self._cancel.set()
        # one shutdown at a time: a node stopping while its mission-end shutdown runs
        # waits for that one instead of commanding a vehicle that is already stopping
        if not self._shutdown_lock.acquire(timeout=self.config.shutdown_budget_s + 0.2):
            return [VehicleError(f"{self.link.url}: another shutdown is still running")]
        try:
            return self._shutdown()
        finally:
            self._shutdown_lock.release()

    def _shutdown(self) -> list[VehicleError]:
        self.stop_streaming()
        errors: list[VehicleError] = []
        if self._state == SessionState.STOPPED:
            return errors
        if self._state == SessionState.IDLE:
            self._set(SessionState.STOPPED)
            return errors
        self._set(SessionState.STOPPING)
        if self.link.link_ok:
            errors.extend(self._hold_and_disarm(self._clock() + self.config.shutdown_budget_s))
        else:
            errors.append(VehicleError(f"{self.link.url}: link lost, could not HOLD/disarm"))
        self._set(SessionState.STOPPED)
        return errors

    def _hold(self, timeout_s: float) -> None:
        self.link.set_mode("HOLD", timeout_s=timeout_s, retries=1)

    def _disarm(self, timeout_s: float) -> None:
        self.link.disarm(timeout_s=timeout_s, retries=1)

    def _hold_and_disarm(self, deadline: float) -> list[VehicleError]:
        """HOLD, then disarm, one short ACK wait each; what timed out is resent, in the
        same order, while the deadline allows. A refusal is final: it is reported."""
        pending: list[Callable[[float], None]] = [self._hold, self._disarm]
        errors: dict[Callable[[float], None], VehicleError] = {}
        while pending and (left := deadline - self._clock()) > 0.02:
            op = pending.pop(0)
            try:
                op(min(self.config.shutdown_ack_timeout_s, left))
                errors.pop(op, None)
            except CommandTimeout as err:
                errors[op] = err
                pending.append(op)
            except VehicleError as err:
                errors[op] = err
        left = deadline - self._clock()
        if not errors and left > 0.02:
            # the vehicle's state in a HEARTBEAT now, not up to 1 s later: the status
            # published (and recorded) at exit then shows HOLD and disarmed
            with self.link.subscribe({"HEARTBEAT"}) as q, contextlib.suppress(
                VehicleError, queue.Empty
            ):
                self.link.request_message(
                    "HEARTBEAT", timeout_s=min(self.config.shutdown_ack_timeout_s, left),
                    retries=1,
                )
                q.get(timeout=max(deadline - self._clock(), 0.01))
        return list(errors.values())
