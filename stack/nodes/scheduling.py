"""When a node ticks: the schedulers its loop asks.

:meth:`stack.nodes.base.Node.spin` owns what is the node's (stopping, the bus's pending
work, a paused clock, node/status in the slack between ticks, the wait); when to tick
is its scheduler's decision, as rclpy keeps timers apart from the executor that runs
them. A node picks its scheduler with :meth:`~stack.nodes.base.Node.make_scheduler`.

A scheduler runs a grid of slots one period apart in node time. The loop calls
:meth:`Scheduler.reset` when it ticks at once to start a grid (its first pass, after a
paused clock, when node time went back), :meth:`Scheduler.on_trigger` for each
:meth:`~stack.nodes.base.Node.trigger` (a subscription callback asking for a tick),
ticks at :meth:`Scheduler.next_due` otherwise, and books every tick with
:meth:`Scheduler.after_tick`. The schedulers differ in what a trigger does:

* :class:`FixedRate`, every node's default: a trigger ticks at once and the period
  starts again from it. An event-driven node (the planner, on a new map, goal or
  blocked path) answers each event when it comes, and its timer ticks keep it going
  between events.
* :class:`PhaseLocked`, the controller's: its grid locks onto a periodic trigger (the
  scans), so each scan is answered within one compute time of its arrival while the
  commands still go out at a regular period. Ticking at once on every trigger would
  not give that: each scan's jitter would move the grid, and a scan a little late
  would tick just after the timer tick that did not wait for it.

Counters (in the node's, so node/status carries them): ``overruns`` (a tick ran past
the next slot, which then moves to one period after it), and for :class:`PhaseLocked`
``triggers_deferred`` (a trigger left to the next slot) and ``rephased`` (the grid
moved to a trigger that was off its slot).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque

import numpy as np

__all__ = ["FixedRate", "PhaseLocked", "Scheduler"]


class Scheduler(ABC):
    """The tick timing of one node's loop: slots ``period_ns`` apart in node time, and
    what a trigger does to them. ``counters`` is the dict the counts go to (the node's
    own, so they appear in its node/status); a new one by default."""

    def __init__(self, period_ns: int, counters: dict[str, int] | None = None) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be positive, got {period_ns}")
        self.period_ns = period_ns
        self.counters: dict[str, int] = {} if counters is None else counters
        self.last_ns = 0
        """Node time of the last tick (the loop starts a new grid if time goes back)."""
        self.next_ns = period_ns
        """The next slot."""

    def count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def reset(self, now_ns: int) -> None:
        """Start a new grid with a tick at ``now_ns`` (the loop runs it): its first pass,
        after a paused clock, or when node time went back before the last tick."""
        self.last_ns = now_ns
        self.next_ns = now_ns + self.period_ns

    @abstractmethod
    def on_trigger(self, now_ns: int) -> bool:
        """A trigger at ``now_ns``: True to tick now (then :meth:`after_tick` with
        ``triggered``), False to leave its data to the next slot."""

    def next_due(self) -> int:
        """Node time of the next timer tick: the next slot, or later."""
        return self.next_ns

    def after_tick(self, now_ns: int, triggered: bool) -> None:
        """Book the tick that started at ``now_ns``: one :meth:`on_trigger` asked for
        (``triggered``), or the timer tick of :meth:`next_due`. A timer tick that
        overran the next slot moves the grid to one period after it."""
        self.last_ns = now_ns
        if triggered:
            self.next_ns = self._slot_after_trigger(now_ns)
            return
        self.next_ns += self.period_ns
        if self.next_ns <= now_ns:
            self.count("overruns")
            self.next_ns = now_ns + self.period_ns

    @abstractmethod
    def _slot_after_trigger(self, now_ns: int) -> int:
        """The next slot after a triggered tick at ``now_ns`` (``next_ns`` still holds
        the slot it was in place of)."""


class FixedRate(Scheduler):
    """Ticks every period, and at once on every trigger, after which the period starts
    again: the next timer tick is one period after the last tick of either kind. For a
    node whose triggers are events to answer when they come, not a rhythm to keep."""

    def on_trigger(self, now_ns: int) -> bool:
        return True

    def _slot_after_trigger(self, now_ns: int) -> int:
        return now_ns + self.period_ns


class PhaseLocked(Scheduler):
    """A grid that locks its phase onto a periodic trigger, for a controller answering
    each scan within one compute time while keeping a regular period.

    A trigger at least ``gap`` of a period after the last tick ticks at once, taking the
    nearest slot; one sooner is left to the next slot (``triggers_deferred``), so the
    loop never ticks twice within that gap. A triggered tick moves the grid ``gain`` of
    the way towards the trigger, so a periodic trigger lands on its slots and jitter
    barely moves them. A slot where the next trigger is expected (from the median
    interval of the last triggers) waits up to ``hold`` of a period for it, so a
    slightly late trigger still takes its slot instead of following a timer tick.

    The first trigger of a grid, taken or deferred, gives it its phase at once (the
    grid's start has an arbitrary phase). After that a lost or late trigger leaves the
    grid where it was; it is re-based (``rephased``) only on a trigger more than a
    quarter period off its slot, or on two deferred triggers in a row each just after a
    timer tick (the grid out of phase with the triggers). Triggers at half the node's
    rate take every other slot; timer ticks fill the ones between."""

    def __init__(
        self,
        period_ns: int,
        counters: dict[str, int] | None = None,
        *,
        gap: float = 0.5,
        hold: float = 0.25,
        gain: float = 0.25,
    ) -> None:
        super().__init__(period_ns, counters)
        for name, value in (("gap", gap), ("hold", hold), ("gain", gain)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be within [0, 1] of a period, got {value}")
        self.gap, self.hold, self.gain = gap, hold, gain
        self.locked = False
        """Whether a trigger has given the grid its phase since the last reset."""
        self._trigger_ns: deque[int] = deque(maxlen=9)
        self._interval_ns = 0
        self._last_triggered = True
        self._out_of_phase = 0

    def reset(self, now_ns: int) -> None:
        """A new grid, without a phase until its first trigger (the trigger history
        stays: the triggers' rhythm has not changed)."""
        super().reset(now_ns)
        self.locked = False
        self._last_triggered = True

    def on_trigger(self, now_ns: int) -> bool:
        self._note_trigger(now_ns)
        if now_ns - self.last_ns >= self.period_ns * self.gap:
            return True
        # Too soon after a tick: the next slot reads its data. Twice in a row just after a
        # timer tick (not one late trigger), the grid is out of phase with the triggers:
        # move it so the next slot is one period after this trigger.
        self.count("triggers_deferred")
        if not self.locked:
            self.next_ns = now_ns + self.period_ns  # no phase yet: the next slot is this one's
        elif not self._last_triggered:
            self._out_of_phase += 1
            if self._out_of_phase >= 2:
                self.count("rephased")
                self.next_ns, self._out_of_phase = now_ns + self.period_ns, 0
            self._last_triggered = True
        return False

    def next_due(self) -> int:
        """The next slot, or ``hold`` of a period after it if the next trigger is
        expected within that of it and none came since the last tick."""
        slot = self.next_ns
        times = self._trigger_ns
        if len(times) < 3 or times[-1] >= self.last_ns:
            return slot
        hold = round(self.period_ns * self.hold)
        if abs(times[-1] + self._interval_ns - slot) <= hold:
            return slot + hold
        return slot

    def after_tick(self, now_ns: int, triggered: bool) -> None:
        super().after_tick(now_ns, triggered)
        self._last_triggered = triggered
        if triggered:
            self._out_of_phase = 0

    def _note_trigger(self, now_ns: int) -> None:
        """Keep the trigger's time and the median interval of the last ones."""
        times = self._trigger_ns
        times.append(now_ns)
        if len(times) >= 3:
            self._interval_ns = int(np.median(np.diff(np.fromiter(times, np.int64))))

    def _slot_after_trigger(self, now_ns: int) -> int:
        """One period on from the slot the trigger took, pulled ``gain`` of the way
        towards the trigger; re-based on the grid's first trigger and on a trigger more
        than a quarter period off its slot."""
        offset = now_ns - self.next_ns
        quarter = self.period_ns // 4
        if not self.locked or abs(offset) > quarter:
            if self.locked:
                self.count("rephased")
            self.locked = True
            return now_ns + self.period_ns
        return self.next_ns + self.period_ns + round(offset * self.gain)
