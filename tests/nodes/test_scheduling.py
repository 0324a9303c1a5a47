"""The tick schedulers (stack.nodes.scheduling) driven with synthetic node times, and
which one each node picks."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from stack.nodes.base import Node, NodeParams
from stack.nodes.controller import ControllerNode, ControllerNodeParams
from stack.nodes.planner import PlannerNode, PlannerNodeParams
from stack.nodes.scheduling import FixedRate, PhaseLocked, Scheduler
from stack.transport.memory import InMemoryBus

PERIOD_NS = 50_000_000  # a 20 Hz grid
SCAN_NS = 2 * PERIOD_NS  # 10 Hz triggers


def drive(
    sched: Scheduler, triggers_ns: list[int], end_ns: int, costs: dict[int, int] | None = None
) -> list[tuple[int, bool]]:
    """The decisions Node.spin takes, without a node: a grid started at 0, then each
    trigger when it comes and each timer tick when due, until ``end_ns``. Returns the
    ticks as (node time, triggered); ``costs`` makes the n-th tick (1-based) take that
    long, so the time the loop looks again is later."""
    costs = costs or {}
    pending = sorted(triggers_ns)
    now = 0
    sched.reset(now)
    ticks = [(now, False)]
    now += costs.get(1, 0)
    while now < end_ns:
        if pending and pending[0] <= sched.next_due():
            now = max(now, pending.pop(0))
            if not sched.on_trigger(now):
                continue
            tick = (now, True)
        else:
            now = max(now, sched.next_due())
            tick = (now, False)
        ticks.append(tick)
        sched.after_tick(now, triggered=tick[1])
        now += costs.get(len(ticks), 0)
    return ticks


def scans_at(phase: float, n: int = 30) -> list[int]:
    return [round((k + phase) * SCAN_NS) for k in range(n)]


# --- PhaseLocked: the controller's grid -------------------------------------------------


@pytest.mark.parametrize("phase", [0.03, 0.1, 0.2, 0.3, 0.45, 0.7, 0.9])
def test_a_10hz_trigger_stream_locks_a_20hz_grid_within_a_few_triggers(phase: float) -> None:
    sched = PhaseLocked(PERIOD_NS)
    scans = scans_at(phase)
    ticks = drive(sched, scans, scans[-1])
    triggered = {t for t, by_trigger in ticks if by_trigger}
    assert all(s in triggered for s in scans[2:]), "from the third scan on, each ticks at once"
    times = [t for t, _ in ticks]
    assert min(np.diff(times)) >= PERIOD_NS // 2
    after = [t for t in times if t >= scans[2]]
    assert np.all(np.abs(np.diff(after) - PERIOD_NS) <= 1), "a regular period between"
    assert sched.locked and sched.counters.get("rephased", 0) == 0


def test_a_trigger_too_soon_after_a_tick_is_left_to_the_next_slot() -> None:
    sched = PhaseLocked(PERIOD_NS)
    sched.reset(0)
    assert not sched.on_trigger(PERIOD_NS // 5)  # within half a period of the tick at 0
    assert sched.counters == {"triggers_deferred": 1}
    # no phase yet: the deferred trigger gives it, its data goes to the slot a period on
    assert sched.next_due() == PERIOD_NS // 5 + PERIOD_NS
    assert sched.on_trigger(PERIOD_NS // 2), "half a period after the tick: at once"


def _locked_on_scans(n: int = 8) -> tuple[PhaseLocked, list[tuple[int, bool]]]:
    """A grid locked onto n scans at 10 Hz, on its slots, the last one ticked."""
    sched = PhaseLocked(PERIOD_NS)
    scans = [k * SCAN_NS for k in range(1, n + 1)]
    return sched, drive(sched, scans, scans[-1])


def test_a_late_trigger_takes_its_slot_within_the_hold() -> None:
    sched, ticks = _locked_on_scans()
    last_scan = ticks[-1][0]
    assert ticks[-1][1] and sched.locked
    # the timer slot between scans expects no scan: it runs on time
    between = last_scan + PERIOD_NS
    assert sched.next_due() == between
    sched.after_tick(between, triggered=False)
    # the next scan's slot waits up to a quarter period for it
    slot = last_scan + SCAN_NS
    assert sched.next_due() == slot + PERIOD_NS // 4
    late = slot + PERIOD_NS // 5
    assert sched.on_trigger(late), "the late scan ticks at once, in place of its slot"
    sched.after_tick(late, triggered=True)
    # the grid moves a quarter of the scan's offset and stays locked
    assert sched.next_due() == slot + PERIOD_NS + round(0.25 * (late - slot))
    assert sched.counters.get("rephased", 0) == 0


def test_a_missing_trigger_leaves_a_timer_tick_a_hold_late_and_the_grid_in_place() -> None:
    sched, ticks = _locked_on_scans()
    last_scan = ticks[-1][0]
    sched.after_tick(last_scan + PERIOD_NS, triggered=False)
    slot = last_scan + SCAN_NS
    held = sched.next_due()
    assert held == slot + PERIOD_NS // 4
    sched.after_tick(held, triggered=False)  # no scan came: the slot's timer tick
    assert sched.next_due() == slot + PERIOD_NS, "the grid is where the scans put it"
    assert sched.on_trigger(slot + SCAN_NS)
    assert sched.counters.get("rephased", 0) == 0


def test_a_trigger_far_from_its_slot_rephases_the_grid() -> None:
    sched, ticks = _locked_on_scans()
    last_scan = ticks[-1][0]
    sched.after_tick(last_scan + PERIOD_NS, triggered=False)
    off = last_scan + SCAN_NS - PERIOD_NS * 4 // 10  # 0.4 periods early, 0.6 after a tick
    assert sched.on_trigger(off)
    sched.after_tick(off, triggered=True)
    assert sched.counters["rephased"] == 1
    assert sched.next_due() == off + PERIOD_NS


def test_two_deferred_triggers_after_timer_ticks_rephase_the_grid() -> None:
    """Scans that keep landing just after the timer ticks between them: the grid is out of
    phase with them, and moves to one period after the second."""
    sched, ticks = _locked_on_scans()
    t = ticks[-1][0]
    for _ in range(2):
        timer = t + PERIOD_NS
        sched.after_tick(timer, triggered=False)
        assert not sched.on_trigger(timer + PERIOD_NS // 10)
        t = timer
    assert sched.counters == {"triggers_deferred": 2, "rephased": 1}
    assert sched.next_due() == t + PERIOD_NS // 10 + PERIOD_NS


def test_a_reset_forgets_the_phase() -> None:
    sched, ticks = _locked_on_scans()
    sched.reset(ticks[-1][0] + 10 * PERIOD_NS)
    assert not sched.locked
    start = ticks[-1][0] + 10 * PERIOD_NS
    assert sched.next_due() == start + PERIOD_NS
    assert sched.on_trigger(start + PERIOD_NS * 7 // 10)
    sched.after_tick(start + PERIOD_NS * 7 // 10, triggered=True)
    assert sched.locked and sched.counters.get("rephased", 0) == 0, "a new lock, no re-phase"


@pytest.mark.parametrize("kind", [FixedRate, PhaseLocked])
def test_a_tick_past_the_next_slot_is_an_overrun_and_moves_the_grid(
    kind: type[Scheduler],
) -> None:
    sched = kind(PERIOD_NS)
    ticks = drive(sched, [], 10 * PERIOD_NS, costs={2: 5 * PERIOD_NS // 2})
    ms = [t // 1_000_000 for t, _ in ticks]
    assert ms == [0, 50, 175, 225, 275, 325, 375, 425, 475, 525], "the slot at 100 and 150 lost"
    assert sched.counters == {"overruns": 1}


# --- FixedRate: every other node's ------------------------------------------------------


def test_fixed_rate_ticks_on_its_period_without_triggers() -> None:
    ticks = drive(FixedRate(PERIOD_NS), [], 10 * PERIOD_NS)
    assert ticks == [(k * PERIOD_NS, False) for k in range(11)]


@pytest.mark.parametrize("phase", [0.03, 0.3, 0.7])
def test_fixed_rate_ticks_every_trigger_at_once(phase: float) -> None:
    sched = FixedRate(PERIOD_NS)
    rng = np.random.default_rng(3)
    events = sorted({round(x) for x in rng.uniform(0, 3e9, 40)} | set(scans_at(phase)))
    ticks = drive(sched, events, events[-1])
    triggered = [t for t, by_trigger in ticks if by_trigger]
    assert triggered == events, "every trigger, however soon after a tick, ticks at once"
    times = [t for t, _ in ticks]
    assert max(np.diff(times)) <= PERIOD_NS, "timer ticks between triggers"
    assert sched.counters == {}


def test_fixed_rate_starts_the_period_again_from_a_trigger() -> None:
    sched = FixedRate(PERIOD_NS)
    sched.reset(0)
    assert sched.on_trigger(PERIOD_NS // 10)
    sched.after_tick(PERIOD_NS // 10, triggered=True)
    assert sched.next_due() == PERIOD_NS // 10 + PERIOD_NS


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="period_ns"):
        FixedRate(0)
    with pytest.raises(ValueError, match="hold"):
        PhaseLocked(PERIOD_NS, hold=1.5)


# --- which node gets which --------------------------------------------------------------


class _Plain(Node[NodeParams]):
    TYPE = "plain"
    PARAMS = NodeParams

    @property
    def rate_hz(self) -> float:
        return 20.0

    def setup(self) -> None:
        pass

    def tick(self, now_ns: int) -> None:
        pass


def test_nodes_pick_their_scheduler_and_share_their_counters() -> None:
    plain = _Plain(InMemoryBus(), NodeParams())
    planner = PlannerNode(InMemoryBus(), PlannerNodeParams())
    controller = ControllerNode(InMemoryBus(), ControllerNodeParams())
    for node in (plain, planner):
        sched = node.make_scheduler(PERIOD_NS)
        assert type(sched) is FixedRate and sched.counters is node.counters
    locked = controller.make_scheduler(PERIOD_NS)
    assert isinstance(locked, PhaseLocked) and locked.counters is controller.counters
    assert (locked.gap, locked.hold, locked.gain) == (0.5, 0.25, 0.25)


class _ScriptedClock:
    """Node time that jumps to wherever the loop would sleep until, or to the next
    scripted trigger (which then fires)."""

    running = True

    def __init__(self, triggers_ns: list[int], node_ref: list[Node[Any]]) -> None:
        self.t = 0
        self.triggers = sorted(triggers_ns)
        self.node_ref = node_ref

    def now_ns(self) -> int:
        return self.t

    def wall_s_until(self, t_ns: int) -> float:
        if self.triggers and self.triggers[0] <= t_ns:
            self.t = max(self.t, self.triggers.pop(0))
            self.node_ref[0].trigger()
        else:
            self.t = max(self.t, t_ns)
        return 0.0


class _Recording(_Plain):
    def __init__(self, clock: _ScriptedClock, end_ns: int) -> None:
        super().__init__(InMemoryBus(), NodeParams(), clock=clock)
        self.ticks: list[int] = []
        self.end_ns = end_ns

    def tick(self, now_ns: int) -> None:
        self.ticks.append(now_ns)
        if now_ns >= self.end_ns:
            self.request_stop()


def test_a_node_spins_on_its_scheduler() -> None:
    """Node.spin with the default scheduler: scans well inside the controller's gap
    still tick at once, and the loop's ticks are the scheduler's."""
    scans = [round(k * SCAN_NS + PERIOD_NS // 10) for k in range(20)]
    ref: list[Node[Any]] = []
    node = _Recording(_ScriptedClock(scans, ref), scans[-1])
    ref.append(node)
    node.start()
    node.spin(max_wall_s=10.0)
    assert set(scans) <= set(node.ticks)
    expected = drive(FixedRate(PERIOD_NS), scans, scans[-1])
    assert node.ticks == [t for t, _ in expected]
    assert node.status().counters["ticks"] == len(node.ticks)
