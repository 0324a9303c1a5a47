"""Node time: wall time, the simulation clock master, and its followers.

A node reads time from one :class:`NodeClock`:

- :class:`WallClock`: epoch nanoseconds, never paused.
- :class:`SimClockMaster`: the one clock master (the sensor simulator). Simulated time
  starts at 0 and advances at ``speed`` x wall time unless paused; :meth:`message` is
  what it publishes on the ``clock`` topic.
- :class:`SimClockFollower`: a node with ``use_sim_time``. Its time is the latest clock
  message, advanced between messages at the message's ``rate`` from the wall time the
  message was stamped at, for at most ``max_extrapolation_s`` of wall time (a master
  that went silent freezes the follower instead of letting it run on). A paused
  message stops it; before the first message it is not started.
- :class:`VehicleClock`: a vehicle's own clock (the vehicle bridge with
  ``clock_master``): its boot time, as the ``time_boot_ms`` of its messages says,
  advanced between them at the rate measured; what the bridge publishes on ``clock``
  then lets the whole graph run at the rate of a SITL started with ``--speedup``.
- :class:`ManualClock`: set by hand, for tests.

``wall_s_until(t_ns)`` converts a node-time deadline into the wall seconds a loop
should sleep (``inf`` when the clock is stopped), so a fixed-rate loop stays at its
rate in simulated time at any real-time factor.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Protocol

from stack.errors import ConfigError
from stack.messages import antfield as af


class NodeClock(Protocol):
    """What a node loop needs from its time source."""

    @property
    def running(self) -> bool:
        """Started and not paused: node time advances."""

    def now_ns(self) -> int: ...

    def wall_s_until(self, t_ns: int) -> float: ...


class WallClock:
    """Epoch wall time."""

    running = True

    def now_ns(self) -> int:
        return time.time_ns()

    def wall_s_until(self, t_ns: int) -> float:
        return max(0.0, (t_ns - time.time_ns()) / 1e9)


class SimClockMaster:
    """Simulated time from 0 at ``speed`` x wall time; pause, resume and change speed.

    With ``max_step_s`` the clock never jumps: when more wall time than that passed since
    it was last read (the process was stopped, or the host took the CPU), it advances by
    ``max_step_s`` x ``speed`` only and drops the rest, so simulated time resumes where
    it stopped instead of leaping ahead with everything that moves on it. The dropped
    wall time and the number of such stalls are kept (``skipped_wall_ns``, ``stalls``)
    for node/status. The clock is read at least at its publishing rate, so only a real
    stall is longer than a few publishing periods."""

    def __init__(
        self,
        speed: float = 1.0,
        *,
        paused: bool = False,
        start_ns: int = 0,
        max_step_s: float | None = None,
        wall_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ConfigError(f"clock speed must be a positive real-time factor, got {speed}")
        if max_step_s is not None and not (math.isfinite(max_step_s) and max_step_s > 0):
            raise ConfigError(f"clock max_step_s must be > 0 s, got {max_step_s}")
        self._lock = threading.Lock()
        self._wall = wall_ns
        self._speed = float(speed)
        self._base_sim = int(start_ns)
        self._base_wall = self._wall()
        self._last_wall = self._base_wall
        self._max_step_ns = None if max_step_s is None else round(max_step_s * 1e9)
        self._paused = paused
        self.skipped_wall_ns = 0
        """Wall time dropped over stalls (ns)."""
        self.stalls = 0
        """How often more than ``max_step_s`` of wall time passed between two reads."""

    @property
    def speed(self) -> float:
        return self._speed

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def running(self) -> bool:
        return not self._paused

    def now_ns(self) -> int:
        with self._lock:
            return self._now_locked(self._wall())

    def _now_locked(self, wall: int) -> int:
        if self._paused:
            return self._base_sim
        if self._max_step_ns is not None:
            gap = wall - self._last_wall
            if gap > self._max_step_ns:  # a stall: keep one step of it, drop the rest
                skip = gap - self._max_step_ns
                self._base_wall += skip
                self.skipped_wall_ns += skip
                self.stalls += 1
            self._last_wall = max(self._last_wall, wall)
        return self._base_sim + int((wall - self._base_wall) * self._speed)

    def _rebase(self) -> None:
        wall = self._wall()
        self._base_sim = self._now_locked(wall)
        self._base_wall = wall

    def pause(self) -> None:
        with self._lock:
            self._rebase()
            self._paused = True

    def resume(self) -> None:
        with self._lock:
            self._base_wall = self._last_wall = self._wall()
            self._paused = False

    def set_speed(self, speed: float) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ConfigError(f"clock speed must be a positive real-time factor, got {speed}")
        with self._lock:
            self._rebase()
            self._speed = float(speed)

    def wall_s_until(self, t_ns: int) -> float:
        with self._lock:
            if self._paused:
                return math.inf
            return max(0.0, (t_ns - self._now_locked(self._wall())) / 1e9 / self._speed)

    def message(self) -> af.Clock:
        """The clock message to publish now (``stamp_ns`` is epoch wall time)."""
        with self._lock:
            wall_epoch = time.time_ns()
            sim = self._now_locked(self._wall())
            return af.Clock(
                stamp_ns=wall_epoch, sim_time_ns=sim, rate=self._speed, paused=self._paused
            )


class SimClockFollower:
    """Node time from clock messages (see the module doc); ``update`` is called by the
    clock subscription, from any thread."""

    def __init__(self, max_extrapolation_s: float = 0.5) -> None:
        self.max_extrapolation_ns = int(max_extrapolation_s * 1e9)
        self._lock = threading.Lock()
        self._last: af.Clock | None = None
        self._floor_ns = 0

    def update(self, msg: af.Clock) -> None:
        with self._lock:
            last = self._last
            if last is not None and msg.stamp_ns < last.stamp_ns:
                return
            self._last = msg

    @property
    def started(self) -> bool:
        return self._last is not None

    @property
    def paused(self) -> bool:
        last = self._last
        return last is None or last.paused or last.rate <= 0.0

    @property
    def running(self) -> bool:
        return not self.paused

    @property
    def rate(self) -> float:
        """The master's real-time factor (1.0 before the first message)."""
        last = self._last
        return 1.0 if last is None or last.rate <= 0 else last.rate

    def now_ns(self) -> int:
        """Monotonic node time (a master restarted behind us does not move it back)."""
        with self._lock:
            t = self._extrapolate(time.time_ns())
            self._floor_ns = max(self._floor_ns, t)
            return self._floor_ns

    def _extrapolate(self, wall: int) -> int:
        last = self._last
        if last is None:
            return 0
        if last.paused:
            return last.sim_time_ns
        ahead = min(max(wall - last.stamp_ns, 0), self.max_extrapolation_ns)
        return last.sim_time_ns + int(ahead * last.rate)

    def wall_s_until(self, t_ns: int) -> float:
        last = self._last
        if last is None or last.paused or last.rate <= 0:
            return math.inf
        return max(0.0, (t_ns - self.now_ns()) / 1e9 / last.rate)


class VehicleClock:
    """Node time on a vehicle's clock.

    :meth:`observe` takes each ``time_boot_ms`` the vehicle sends (ATTITUDE,
    LOCAL_POSITION_NED, SYSTEM_TIME, ...) with the wall time it arrived. Node time is the
    newest vehicle time advanced at ``rate``, the vehicle seconds per wall second
    measured over the last ``window_s`` (1 until a quarter window is measured). It is
    not running before the first observation; after that it keeps running, also while
    the vehicle is silent, so a node on it goes on reporting a lost link. Node time
    never goes back: when the vehicle speaks again after more than ``stale_s``, or
    after a reboot, node time goes on from where it is and the vehicle's time is
    offset to match. :meth:`message` is the clock to publish, None while the vehicle
    is silent (followers then stop after their own extrapolation bound)."""

    def __init__(self, *, window_s: float = 2.0, stale_s: float = 1.0) -> None:
        self.window_ns = int(window_s * 1e9)
        self.stale_ns = int(stale_s * 1e9)
        self._lock = threading.Lock()
        self._samples: deque[tuple[int, int]] = deque()
        """(monotonic ns, vehicle ns) since the last re-anchoring, over the window."""
        self._offset_ns = 0
        self._rate = 1.0
        self._floor_ns = 0
        self._started = False
        self.reanchors = 0

    def observe(self, time_boot_ms: int, mono_ns: int | None = None) -> None:
        """The vehicle said ``time_boot_ms`` (at ``mono_ns``, ``time.monotonic_ns()``)."""
        wall = time.monotonic_ns() if mono_ns is None else mono_ns
        v = int(time_boot_ms) * 1_000_000
        with self._lock:
            if self._samples:
                w_last, v_last = self._samples[-1]
                if v < v_last - 1_000_000_000 or wall - w_last > self.stale_ns:
                    self._floor_ns = max(self._floor_ns, self._extrapolate(wall))
                    self._offset_ns = self._floor_ns - v
                    self._samples.clear()
                    self.reanchors += 1
                elif v <= v_last:
                    return  # the same instant again, or a message overtaken on the way
            self._started = True
            self._samples.append((wall, v))
            while len(self._samples) > 2 and wall - self._samples[0][0] > self.window_ns:
                self._samples.popleft()
            w0, v0 = self._samples[0]
            if wall - w0 >= self.window_ns // 4:
                self._rate = min(max((v - v0) / (wall - w0), 0.01), 1000.0)

    def _extrapolate(self, wall: int) -> int:
        if not self._samples:
            return self._floor_ns
        w, v = self._samples[-1]
        return v + self._offset_ns + int((wall - w) * self._rate)

    @property
    def rate(self) -> float:
        """Vehicle seconds per wall second, as measured."""
        return self._rate

    @property
    def running(self) -> bool:
        return self._started

    def fresh(self) -> bool:
        """The vehicle spoke within ``stale_s``."""
        with self._lock:
            return bool(self._samples) and (
                time.monotonic_ns() - self._samples[-1][0] <= self.stale_ns)

    def now_ns(self) -> int:
        with self._lock:
            self._floor_ns = max(self._floor_ns, self._extrapolate(time.monotonic_ns()))
            return self._floor_ns

    def wall_s_until(self, t_ns: int) -> float:
        if not self._started:
            return math.inf
        return max(0.0, (t_ns - self.now_ns()) / 1e9 / self._rate)

    def message(self) -> af.Clock | None:
        """The clock message to publish now, None before the first observation and while
        the vehicle is silent."""
        if not self.fresh():
            return None
        return af.Clock(stamp_ns=time.time_ns(), sim_time_ns=self.now_ns(), rate=self._rate)


class ManualClock:
    """A clock the test sets; ``wall_s_until`` is 0 so loops never sleep on it."""

    def __init__(self, t_ns: int = 0, *, running: bool = True) -> None:
        self.t_ns = t_ns
        self.running = running

    def advance_s(self, dt_s: float) -> None:
        self.t_ns += round(dt_s * 1e9)

    def now_ns(self) -> int:
        return self.t_ns

    def wall_s_until(self, t_ns: int) -> float:
        return 0.0
