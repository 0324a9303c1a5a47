"""Put a recording back on the bus at its original timing (``antfield replay``).

Two layers, so the timing logic is tested without a bus or a real clock:

- :func:`schedule` is pure: recorded messages in, :class:`Scheduled` items out, each with
  the wall-clock offset (from the start of replay) at which it is due. It applies the
  window (``start_offset``, ``duration``), the rate (``rate`` 0 = every item due at once),
  loops, remaps, the clock ticks of ``--clock`` and the latched values a late start needs.
- :class:`Player` sends the items through a ``publish`` callable on a :class:`ReplayClock`
  (:class:`MonotonicClock` for real runs, :class:`FakeClock` in tests), supports pause,
  resume and single steps, and measures its own timing error (the time its publish call
  returned minus the due time).

Several files are merged by log time (:func:`stack.recording.reader.iter_messages`).
Payload bytes are published exactly as recorded; the Zenoh encoding is
``application/json;<schema name>`` as on the live bus.

:class:`TopicSelector` is the topic vocabulary shared with the recorder: exact names
(``scan``, relative to a namespace) or keys (``antfield/robot/scan``), regular expressions
and exclusions, each matched in full against the key or the name after the namespace.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import os
import re
import statistics
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from stack.errors import ConfigError, RecordingError
from stack.messages import antfield as af
from stack.messages.topics import (
    JSON_ENCODING,
    KEY_ROOT,
    encode,
    key_for,
)
from stack.recording.reader import (
    LATCHED_CHANNEL_KEY,
    NeedsRecovery,
    RecordedMessage,
    RecordingFileError,
    _check_readable,
    channel_key,
    iter_messages,
    open_reader,
)

NS = 1_000_000_000
CLOCK_TOPIC = "clock"


# ---------------------------------------------------------------------------------------------
# Topic selection (shared with the recorder)
# ---------------------------------------------------------------------------------------------


def _split(key: str) -> tuple[str, str] | None:
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == KEY_ROOT and parts[1] and parts[2]:
        return parts[1], parts[2]
    return None


def _compile(patterns: Iterable[str], flag: str) -> tuple[re.Pattern[str], ...]:
    out = []
    for p in patterns:
        try:
            out.append(re.compile(p))
        except re.error as err:
            raise ConfigError(f"{flag} {p!r}: not a regular expression: {err}") from err
    return tuple(out)


@dataclass(frozen=True)
class TopicSelector:
    """Which keys to take. Nothing given: everything under ``antfield/<namespace>/**``
    (``antfield/**`` when ``namespace`` is None: every namespace).

    ``topics``: registered or relative names (``scan``, ``mission/status``), resolved in
    ``namespace`` (None: any namespace), or full keys (``antfield/robot/scan``, taken
    whatever their namespace: they were named). ``regex`` and ``exclude``: patterns
    matched in full against the key or the name, ``regex`` within ``namespace``.
    """

    topics: tuple[str, ...] = ()
    regex: tuple[str, ...] = ()
    exclude: tuple[str, ...] = ()
    namespace: str | None = None
    _regex: tuple[re.Pattern[str], ...] = field(default=(), repr=False, compare=False)
    _exclude: tuple[re.Pattern[str], ...] = field(default=(), repr=False, compare=False)

    def __post_init__(self) -> None:
        for t in self.topics:
            if not t or t.startswith("/") or t.endswith("/") or "//" in t:
                raise ConfigError(f"--topics {t!r}: expected a name such as scan or a key "
                                  f"such as {KEY_ROOT}/default/scan")
        object.__setattr__(self, "_regex", _compile(self.regex, "--regex"))
        object.__setattr__(self, "_exclude", _compile(self.exclude, "--exclude"))

    @classmethod
    def of(
        cls,
        topics: Iterable[str] | None = None,
        regex: Iterable[str] | None = None,
        exclude: Iterable[str] | None = None,
        namespace: str | None = None,
    ) -> TopicSelector:
        return cls(tuple(topics or ()), tuple(regex or ()), tuple(exclude or ()), namespace)

    @property
    def everything(self) -> bool:
        return not self.topics and not self.regex

    def key_exprs(self) -> list[str]:
        """Zenoh key expressions to subscribe to (then filtered with :meth:`matches`)."""
        if self.everything or self.regex:
            return [f"{KEY_ROOT}/{self.namespace}/**" if self.namespace else f"{KEY_ROOT}/**"]
        out: list[str] = []
        for t in self.topics:
            ns = self.namespace or "*"
            expr = t if t.startswith(KEY_ROOT + "/") else f"{KEY_ROOT}/{ns}/{t}"
            if expr not in out:
                out.append(expr)
        return out

    def matches(self, key: str) -> bool:
        parts = _split(key)
        name = parts[1] if parts is not None else key
        candidates = (key, name)
        if any(p.fullmatch(c) for p in self._exclude for c in candidates):
            return False
        if key in self.topics:
            return True  # a full key, named
        if self.namespace is not None and (parts is None or parts[0] != self.namespace):
            return False
        if self.everything:
            return True
        if parts is not None and parts[1] in self.topics:
            return True
        return any(p.fullmatch(c) for p in self._regex for c in candidates)


def remap_key(key: str, remaps: Mapping[str, str]) -> str:
    """Where ``key`` goes: an exact key remap, else a name remap kept in the key's namespace."""
    if not remaps:
        return key
    if key in remaps:
        return remaps[key]
    parts = _split(key)
    if parts is not None and parts[1] in remaps:
        target = remaps[parts[1]]
        if target.startswith(KEY_ROOT + "/"):
            return target
        try:
            return key_for(parts[0], target)
        except Exception as err:
            raise ConfigError(f"--remap {parts[1]}:={target}: {err}") from err
    return key


def zenoh_encoding(schema_name: str, message_encoding: str) -> str:
    """The Zenoh encoding a recorded message had on the live bus."""
    if message_encoding == "json":
        return f"{JSON_ENCODING};{schema_name}" if schema_name else JSON_ENCODING
    return message_encoding or "application/octet-stream"


# ---------------------------------------------------------------------------------------------
# The pure scheduling core
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ReplayOptions:
    """How to play. Times in seconds on the command line, nanoseconds inside."""

    rate: float = 1.0
    loop: bool = False
    max_loops: int | None = None
    """With ``loop``: stop after this many passes (None: until stopped)."""
    start_offset_s: float = 0.0
    duration_s: float | None = None
    remaps: Mapping[str, str] = field(default_factory=dict)
    clock: bool = False
    clock_hz: float = 100.0
    clock_namespace: str = "default"
    paused: bool = False

    def __post_init__(self) -> None:
        if not self.rate >= 0.0 or self.rate != self.rate or self.rate == float("inf"):
            raise ConfigError(f"--rate {self.rate}: must be a finite number >= 0 (0: fast)")
        if self.start_offset_s < 0:
            raise ConfigError(f"--start-offset {self.start_offset_s}: must be >= 0 s")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError(f"--duration {self.duration_s}: must be > 0 s")
        if not self.clock_hz > 0:
            raise ConfigError(f"clock rate {self.clock_hz} Hz must be > 0")
        if self.max_loops is not None and self.max_loops < 1:
            raise ConfigError(f"max_loops {self.max_loops} must be >= 1")


@dataclass(frozen=True, slots=True)
class Scheduled:
    """One thing to send: ``due_ns`` after replay start (wall clock, before pauses)."""

    due_ns: int
    key: str
    payload: bytes
    encoding: str
    log_time_ns: int
    """The recording time this item stands for (a clock tick's simulated time)."""
    loop: int = 0
    is_clock: bool = False
    latched: bool = False
    """A latched value published first because the window starts after it."""


@dataclass(frozen=True)
class Window:
    """The slice of the recording to play, in recording (log) time: [start_ns, end_ns)."""

    start_ns: int
    end_ns: int

    @property
    def length_ns(self) -> int:
        return self.end_ns - self.start_ns

    @classmethod
    def of(cls, first_ns: int, last_ns: int, options: ReplayOptions) -> Window:
        """The window of a recording spanning [first_ns, last_ns] under ``options``."""
        start = first_ns + round(options.start_offset_s * NS)
        end = last_ns + 1
        if options.duration_s is not None:
            end = min(end, start + round(options.duration_s * NS))
        if start >= end:
            raise RecordingError(
                f"--start-offset {options.start_offset_s} s is past the end of the recording "
                f"({(last_ns - first_ns) / NS:.3f} s long)"
            )
        return cls(start, end)


def _due(rec_offset_ns: int, rate: float) -> int:
    return 0 if rate == 0 else round(rec_offset_ns / rate)


def clock_payload(sim_time_ns: int, rate: float, *, paused: bool = False,
                  stamp_ns: int | None = None) -> bytes:
    """The ``antfield.Clock`` payload of a tick at ``sim_time_ns``."""
    return encode(
        af.Clock(
            stamp_ns=time.time_ns() if stamp_ns is None else stamp_ns,
            sim_time_ns=max(sim_time_ns, 0),
            rate=rate,
            paused=paused,
        ),
        CLOCK_TOPIC,
    )


def schedule(
    source: Callable[[], Iterable[RecordedMessage]],
    window: Window,
    options: ReplayOptions,
    *,
    latched: Sequence[RecordedMessage] = (),
) -> Iterator[Scheduled]:
    """The items of a replay, in due order.

    ``source()`` yields the recording's messages in log-time order (it is called again for
    every loop and may yield messages outside the window, which are skipped). ``latched``
    are values published at due time 0 of the first pass, before the window's messages.
    Clock ticks (``options.clock``) run at ``clock_hz`` of wall time at rates above 0 and
    before each message at rate 0; the recording's own clock messages are then left out.
    """
    rate = options.rate
    clock_key = key_for(options.clock_namespace, CLOCK_TOPIC)
    clock_encoding = f"{JSON_ENCODING};{af.Clock.SCHEMA_NAME}"
    tick_rec_ns = max(1, round(rate * NS / options.clock_hz)) if rate > 0 else NS // 100
    period = window.length_ns
    passes: Iterable[int] = (
        itertools.count() if options.loop and options.max_loops is None
        else range(options.max_loops if options.loop and options.max_loops else 1)
    )
    for loop in passes:
        base = loop * period
        if loop == 0:
            for m in latched:
                if options.clock and m.topic.endswith("/" + CLOCK_TOPIC):
                    continue
                yield Scheduled(0, remap_key(m.topic, options.remaps), m.data,
                                zenoh_encoding(m.schema_name, m.message_encoding),
                                m.log_time_ns, loop, latched=True)
        next_tick = window.start_ns
        emitted = False
        for m in source():
            t = m.log_time_ns
            if t < window.start_ns:
                continue
            if t >= window.end_ns:
                break
            if options.clock:
                if m.topic.endswith("/" + CLOCK_TOPIC):
                    continue
                if rate > 0:
                    while next_tick <= t:
                        yield Scheduled(_due(base + next_tick - window.start_ns, rate),
                                        clock_key, b"", clock_encoding, next_tick, loop,
                                        is_clock=True)
                        next_tick += tick_rec_ns
                elif t >= next_tick:
                    yield Scheduled(0, clock_key, b"", clock_encoding, t, loop, is_clock=True)
                    next_tick = t + tick_rec_ns
            emitted = True
            yield Scheduled(
                _due(base + t - window.start_ns, rate),
                remap_key(m.topic, options.remaps),
                m.data,
                zenoh_encoding(m.schema_name, m.message_encoding),
                t,
                loop,
            )
        if not emitted:
            return


# ---------------------------------------------------------------------------------------------
# Clocks and the player
# ---------------------------------------------------------------------------------------------


class ReplayClock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, t_ns: int, cancel: threading.Event) -> None:
        """Return at ``t_ns`` (of this clock) or as soon as ``cancel`` is set."""


class MonotonicClock:
    """``perf_counter_ns`` on a fixed schedule: sleeps on the cancel event until ``spin_ns``
    before the target, then spins the rest (checking ``cancel``), yielding the GIL and the
    CPU (``sleep(0)``) unless ``yield_spin`` is off.

    The sleep is precise once the thread's timer slack is small (:func:`timer_slack`, which
    :class:`Player` applies): Linux otherwise lets a timed wait end up to its default slack
    of 50 us late, plus the wake-up itself, so the spin covers slack and wake-up. A spin is
    CPU taken from the other processes of the graph for every item, so it is kept just
    long enough for that; what it cannot cover is time the host itself takes from the
    guest (``bench record`` reports it beside the replay's timing error)."""

    def __init__(self, spin_ns: int = 300_000, *, yield_spin: bool = True) -> None:
        self.spin_ns = spin_ns
        self.yield_spin = yield_spin
        """Yield (``sleep(0)``) while spinning: right for a normal-priority thread, which
        the scheduler penalises for a pure spin under load; a SCHED_FIFO player spins pure."""

    def now_ns(self) -> int:
        return time.perf_counter_ns()

    def sleep_until(self, t_ns: int, cancel: threading.Event) -> None:
        now = time.perf_counter_ns
        left = t_ns - now()
        while left > self.spin_ns:
            if cancel.wait((left - self.spin_ns) / NS):
                return
            left = t_ns - now()
        while now() < t_ns:
            if cancel.is_set():
                return
            if self.yield_spin:
                time.sleep(0)


_PR_SET_TIMERSLACK, _PR_GET_TIMERSLACK = 29, 30


@contextlib.contextmanager
def timer_slack(slack_ns: int = 1) -> Iterator[bool]:
    """The calling thread's timer slack set to ``slack_ns`` (Linux ``prctl``, no privilege
    needed) and restored afterwards; yields whether it was set (False elsewhere)."""
    prctl = None
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            prctl = ctypes.CDLL(None, use_errno=True).prctl
    old = prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0) if prctl is not None else -1
    if prctl is None or old < 0 or prctl(_PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) != 0:
        yield False
        return
    try:
        yield True
    finally:
        prctl(_PR_SET_TIMERSLACK, old, 0, 0, 0)


@contextlib.contextmanager
def quiet_gc() -> Iterator[None]:
    """No automatic garbage collection while playing: what exists is collected once and
    frozen (left out of later collections), and the collector is off, so it cannot stop
    the publishing thread (or the read-ahead thread holding the GIL) in the middle of a
    burst; :meth:`Player.run` collects what playing makes in the gaps between items
    instead. Freezing leaves the start-up objects out of every later collection, so a full
    collection then walks only what playing made. Restored afterwards."""
    enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if enabled:
            gc.enable()


GC_GAP_NS = 5_000_000
"""A gap to the next item at least this long is used for a young-generation collection,
when one is due: a collection right after the read-ahead has refilled can take
milliseconds, longer than the gaps of a fast stream, which then collects nothing until it
ends (its garbage is freed by reference counting; only cycles wait);
``FULL_GC_GAP_NS`` for a full one."""
FULL_GC_GAP_NS = 50_000_000


def collect_in_gap(gap_ns: int) -> int | None:
    """Run the collection automatic GC would have run by now, if ``gap_ns`` leaves time
    for it; returns the generation collected, None if none."""
    if gap_ns < GC_GAP_NS:
        return None
    counts, thresholds = gc.get_count(), gc.get_threshold()
    if counts[0] < thresholds[0]:
        return None
    gen = 0
    if counts[1] >= thresholds[1]:
        gen = 1
        if counts[2] >= thresholds[2] and gap_ns >= FULL_GC_GAP_NS:
            gen = 2
    gc.collect(gen)
    return gen


class _Prefetch:
    """Items read ahead by a daemon thread into a bounded deque, so reading and
    decompressing the next chunk of a recording overlaps the player's waits instead of
    delaying the item after it. Iterating re-raises what the reader raised."""

    _END = object()

    def __init__(self, items: Iterable[Scheduled], depth: int) -> None:
        self._items = iter(items)
        self._depth = depth
        self._buf: deque[Scheduled] = deque()
        self._cond = threading.Condition()
        self._done = False
        self._error: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._fill, name="replay-prefetch", daemon=True)
        self._thread.start()

    def _fill(self) -> None:
        try:
            for item in self._items:
                with self._cond:
                    while len(self._buf) >= self._depth and not self._closed:
                        self._cond.wait(0.1)
                    if self._closed:
                        return
                    self._buf.append(item)
                    if len(self._buf) == 1 or len(self._buf) >= self._depth:
                        self._cond.notify_all()
        except BaseException as err:  # re-raised in the player's thread
            self._error = err
        finally:
            with self._cond:
                self._done = True
                self._cond.notify_all()

    def wait_filled(self, timeout: float = 10.0) -> None:
        """Wait until the read-ahead is full or the items are exhausted (before the clock
        starts, so the first chunks are not read while their items are due)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while len(self._buf) < self._depth and not self._done:
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                self._cond.wait(min(left, 0.1))

    def __iter__(self) -> Iterator[Scheduled]:
        try:
            while True:
                with self._cond:
                    while not self._buf and not self._done:
                        self._cond.wait(0.1)
                    if self._buf:
                        item = self._buf.popleft()
                        if len(self._buf) < self._depth // 2:
                            self._cond.notify_all()
                    elif self._error is not None:
                        raise self._error
                    else:
                        return
                yield item
        finally:
            self.close()

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


class FakeClock:
    """A clock that jumps: ``sleep_until`` sets the time, so a replay runs instantly and its
    timing is exact. ``advance`` moves it by hand; ``sleeps`` records every target."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now = start_ns
        self.sleeps: list[int] = []

    def now_ns(self) -> int:
        return self._now

    def advance(self, dt_ns: int) -> None:
        self._now += dt_ns

    def sleep_until(self, t_ns: int, cancel: threading.Event) -> None:
        self.sleeps.append(t_ns)
        self._now = max(self._now, t_ns)


@dataclass
class ReplayStats:
    """What a replay did and how well it kept time: lateness = publish time - due time,
    where publish time is when the ``publish`` call returned (the message is with the bus),
    for every item but latched values and single steps."""

    published: int = 0
    clock_ticks: int = 0
    loops: int = 0
    per_key: dict[str, int] = field(default_factory=dict)
    lateness_ns: list[int] = field(default_factory=list)
    paused_ns: int = 0
    cancelled: bool = False
    gc_collections: int = 0
    """Garbage collections run in gaps between items (automatic collection is off)."""

    def lateness_percentile_us(self, q: float) -> float:
        if not self.lateness_ns:
            return 0.0
        data = sorted(self.lateness_ns)
        if len(data) == 1:
            return data[0] / 1e3
        idx = min(len(data) - 1, max(0, round(q / 100 * (len(data) - 1))))
        return data[idx] / 1e3

    def as_dict(self) -> dict[str, object]:
        return {
            "published": self.published,
            "clock_ticks": self.clock_ticks,
            "loops": self.loops,
            "per_key": dict(sorted(self.per_key.items())),
            "timing_error_us": {
                "p50": self.lateness_percentile_us(50),
                "p99": self.lateness_percentile_us(99),
                "max": max(self.lateness_ns, default=0) / 1e3,
                "mean": statistics.fmean(self.lateness_ns) / 1e3 if self.lateness_ns else 0.0,
            },
            "paused_s": self.paused_ns / NS,
            "cancelled": self.cancelled,
            "gc_collections": self.gc_collections,
        }


Publish = Callable[[str, bytes, str], None]


class Player:
    """Send scheduled items on time. Thread-safe controls: :meth:`pause`, :meth:`resume`,
    :meth:`toggle`, :meth:`step` (while paused: send the next item now), :meth:`stop`."""

    def __init__(
        self,
        publish: Publish,
        clock: ReplayClock | None = None,
        *,
        rate: float = 1.0,
        paused: bool = False,
        on_pause: Callable[[bool, int], None] | None = None,
        prefetch: int | None = None,
        realtime: bool = False,
        quiet: bool | None = None,
    ) -> None:
        self._publish = publish
        self.clock: ReplayClock = clock if clock is not None else MonotonicClock()
        self.quiet = quiet if quiet is not None else isinstance(self.clock, MonotonicClock)
        """While playing: automatic GC off (:func:`quiet_gc`, collections in the gaps
        instead) and a 1 ns timer slack for the publishing thread (:func:`timer_slack`).
        Default: on with the real clock, off with a fake one (tests keep their GC)."""
        self._prefetch = (
            prefetch if prefetch is not None
            else (4096 if isinstance(self.clock, MonotonicClock) else 0)
        )
        """Items read ahead by a helper thread (default: 4096 on the real clock, 0 on a
        fake one); publishing stays on the thread that calls :meth:`run`."""
        self.realtime = realtime
        """Run the publishing thread as SCHED_FIFO (priority 1) while playing, if the OS
        allows it: under CPU load a normal thread wakes up many ms late."""
        self.realtime_granted = False
        self.rate = rate
        self._cond = threading.Condition()
        self._paused = paused
        self._steps = 0
        self._cancel = threading.Event()
        self._wake = threading.Event()
        self._on_pause = on_pause
        self._last_sim_ns = 0

    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self) -> None:
        self._set_paused(True)

    def resume(self) -> None:
        self._set_paused(False)

    def toggle(self) -> None:
        self._set_paused(not self._paused)

    def _set_paused(self, paused: bool) -> None:
        with self._cond:
            changed = self._paused != paused
            self._paused = paused
            self._cond.notify_all()
        self._wake.set()
        if changed and self._on_pause is not None:
            self._on_pause(paused, self._last_sim_ns)

    def step(self) -> None:
        with self._cond:
            self._steps += 1
            self._cond.notify_all()

    def stop(self) -> None:
        self._cancel.set()
        self._wake.set()
        with self._cond:
            self._cond.notify_all()

    def _hold(self) -> tuple[int, bool]:
        """Wait while paused; returns (ns spent paused, whether this item is a single step)."""
        with self._cond:
            if not self._paused:
                return 0, False
            t0 = self.clock.now_ns()
            while self._paused and self._steps == 0 and not self._cancel.is_set():
                self._cond.wait(0.1)
            stepping = self._paused and self._steps > 0 and not self._cancel.is_set()
            if stepping:
                self._steps -= 1
            return self.clock.now_ns() - t0, stepping

    def _wait_for(self, due_ns: int, start: list[int], stats: ReplayStats) -> tuple[int, bool]:
        """Wait until the item due at ``due_ns`` may go; returns (target, stepped). A pause
        during the wait holds the item; ``start[0]`` moves by the time spent paused."""
        while True:
            held, stepping = self._hold()
            stats.paused_ns += held
            start[0] += held
            if stepping:
                now = self.clock.now_ns()
                start[0] = now - due_ns  # resume from this item
                return now, True
            if self._cancel.is_set():
                return 0, False
            self._wake.clear()
            if self._paused:
                continue
            target = start[0] + due_ns
            self.clock.sleep_until(target, self._wake)
            if self._cancel.is_set():
                return 0, False
            if self._paused and self.clock.now_ns() < target:
                continue
            return target, False

    def run(self, items: Iterable[Scheduled]) -> ReplayStats:
        """Send every item at ``start + due_ns`` (shifted by the time spent paused)."""
        with contextlib.ExitStack() as stack:
            stack.enter_context(self._realtime())
            if self.quiet:
                stack.enter_context(timer_slack())
            return self._run_ahead(items)

    @contextlib.contextmanager
    def _realtime(self) -> Iterator[None]:
        if not self.realtime or not hasattr(os, "sched_setscheduler"):
            yield
            return
        try:
            policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except OSError:
            yield  # not permitted: play with normal priority
            return
        self.realtime_granted = True
        clock = self.clock if isinstance(self.clock, MonotonicClock) else None
        yielding = clock.yield_spin if clock is not None else True
        if clock is not None:
            clock.yield_spin = False
        try:
            yield
        finally:
            if clock is not None:
                clock.yield_spin = yielding
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, policy, param)

    def _run_ahead(self, items: Iterable[Scheduled]) -> ReplayStats:
        if self._prefetch <= 0:
            with quiet_gc() if self.quiet else contextlib.nullcontext():
                return self._run(items)
        # the reader thread must not keep the GIL for a whole default 5 ms switch interval
        # while the player wakes up for its next item
        interval = sys.getswitchinterval()
        sys.setswitchinterval(min(interval, 0.0002))
        ahead = _Prefetch(items, self._prefetch)
        ahead.wait_filled()
        try:
            with quiet_gc() if self.quiet else contextlib.nullcontext():
                return self._run(ahead)
        finally:
            ahead.close()
            sys.setswitchinterval(interval)

    def _run(self, items: Iterable[Scheduled]) -> ReplayStats:
        stats = ReplayStats()
        clock = self.clock
        start = [clock.now_ns()]
        collect = self.quiet and not gc.isenabled()
        for item in items:
            # everything an item needs is ready before its due time: the clock payload is
            # encoded with the wall time it is due at, garbage collected in the gap
            now = clock.now_ns()
            ahead_ns = start[0] + item.due_ns - now
            if collect and collect_in_gap(ahead_ns) is not None:
                stats.gc_collections += 1
            payload, planned = item.payload, start[0]
            if item.is_clock:
                payload = clock_payload(item.log_time_ns, self.rate,
                                        stamp_ns=time.time_ns() + max(ahead_ns, 0))
            target, stepping = self._wait_for(item.due_ns, start, stats)
            if self._cancel.is_set():
                stats.cancelled = True
                break
            if item.is_clock:
                if stepping or start[0] != planned:  # paused or stepped: due another time
                    payload = clock_payload(item.log_time_ns, self.rate)
                stats.clock_ticks += 1
            else:
                stats.published += 1
                stats.per_key[item.key] = stats.per_key.get(item.key, 0) + 1
            self._publish(item.key, payload, item.encoding)
            if not stepping and not item.latched:
                stats.lateness_ns.append(clock.now_ns() - target)
            self._last_sim_ns = item.log_time_ns
            stats.loops = max(stats.loops, item.loop + 1)
        return stats


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecordingSpan:
    first_ns: int
    last_ns: int
    latched_topics: frozenset[str]
    topics: frozenset[str]


def recording_span(paths: Sequence[str | Path]) -> RecordingSpan:
    """First and last log time of several files (from their summaries), the topics their
    recorder marked latched and every topic. NeedsRecovery for a file without a footer."""
    first: int | None = None
    last: int | None = None
    latched: set[str] = set()
    topics: set[str] = set()
    for raw in paths:
        path = Path(raw)
        try:
            with path.open("rb") as stream:
                _check_readable(path, stream)
                summary = open_reader(stream).get_summary()
        except OSError as err:
            raise RecordingFileError(path, f"cannot open: {err.strerror or err}") from err
        except RecordingError:
            raise
        except Exception as err:
            raise NeedsRecovery(
                path, f"unreadable summary ({err}); run `antfield recover`"
            ) from err
        if summary is None or summary.statistics is None:
            msgs = list(iter_messages(path))
            if not msgs:
                continue
            lo, hi = msgs[0].log_time_ns, msgs[-1].log_time_ns
        else:
            if summary.statistics.message_count == 0:
                continue
            lo, hi = summary.statistics.message_start_time, summary.statistics.message_end_time
        first = lo if first is None else min(first, lo)
        last = hi if last is None else max(last, hi)
        if summary is not None:
            for c in summary.channels.values():
                topics.add(channel_key(c))
                if c.metadata.get(LATCHED_CHANNEL_KEY) == "true":
                    latched.add(channel_key(c))
    if first is None or last is None:
        raise RecordingError(f"{', '.join(str(p) for p in paths)}: no messages to replay")
    return RecordingSpan(first, last, frozenset(latched), frozenset(topics))


def latched_before(
    paths: Sequence[str | Path], topics: Iterable[str], at_ns: int
) -> list[RecordedMessage]:
    """The last message of each latched topic logged before ``at_ns`` (what a node starting
    there would have been answered), in log-time order."""
    wanted = sorted(topics)
    if not wanted:
        return []
    last: dict[str, RecordedMessage] = {}
    for m in iter_messages(list(paths), topics=wanted, end_time=at_ns):
        last[m.topic] = m
    return sorted(last.values(), key=lambda m: m.log_time_ns)


def plan_replay(
    paths: Sequence[str | Path],
    options: ReplayOptions,
    selector: TopicSelector | None = None,
) -> tuple[Window, Iterator[Scheduled]]:
    """The window and scheduled items of replaying ``paths`` (merged by log time)."""
    if not paths:
        raise ConfigError("replay: no recording given")
    sel = selector or TopicSelector()
    span = recording_span(paths)
    window = Window.of(span.first_ns, span.last_ns, options)
    chosen = sorted(t for t in span.topics if sel.matches(t))
    if not chosen:
        raise RecordingError(
            f"no recorded topic matches the selection; recorded: {', '.join(sorted(span.topics))}"
        )
    path_list = list(paths)

    def source() -> Iterator[RecordedMessage]:
        return iter_messages(path_list, topics=chosen, start_time=window.start_ns,
                             end_time=window.end_ns)

    latched: list[RecordedMessage] = []
    if window.start_ns > span.first_ns:
        latched = latched_before(path_list, span.latched_topics & set(chosen), window.start_ns)
    return window, schedule(source, window, options, latched=latched)


def replayed_keys(
    paths: Sequence[str | Path],
    options: ReplayOptions,
    selector: TopicSelector | None = None,
) -> list[str]:
    """The keys a replay of ``paths`` publishes on (after remaps; the clock key with
    ``options.clock``, whose recorded clocks are then left out), sorted."""
    sel = selector or TopicSelector()
    out = set()
    for topic in recording_span(paths).topics:
        if not sel.matches(topic):
            continue
        if options.clock and topic.endswith("/" + CLOCK_TOPIC):
            continue
        out.add(remap_key(topic, options.remaps))
    if options.clock:
        out.add(key_for(options.clock_namespace, CLOCK_TOPIC))
    return sorted(out)
