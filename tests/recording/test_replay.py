"""Replay scheduling on a fake clock: rate, window, loop, clock ticks, remap, pause and step;
what the player prepares before an item is due, and the replay command's subscriber wait."""

from __future__ import annotations

import gc
import itertools
import json
import sys
import threading
import time
from pathlib import Path

import pytest

from stack.errors import ConfigError, RecordingError
from stack.messages.topics import parse_remaps
from stack.recording.reader import RecordedMessage
from stack.recording.replay import (
    GC_GAP_NS,
    FakeClock,
    Player,
    ReplayOptions,
    Scheduled,
    TopicSelector,
    Window,
    collect_in_gap,
    plan_replay,
    quiet_gc,
    remap_key,
    replayed_keys,
    schedule,
    timer_slack,
)
from tests.helpers.recording import T0_NS, Sent, record, traffic

MS = 1_000_000


def _msgs(times_ms: list[int], topic: str = "antfield/robot/scan") -> list[RecordedMessage]:
    return [RecordedMessage(topic, "foxglove.LaserScan", T0_NS + t * MS, T0_NS + t * MS,
                            b'{"i":%d}' % i) for i, t in enumerate(times_ms)]


def _plan(msgs: list[RecordedMessage], **kw: object) -> list[Scheduled]:
    options = ReplayOptions(**kw)  # type: ignore[arg-type]
    window = Window.of(msgs[0].log_time_ns, msgs[-1].log_time_ns, options)
    return list(schedule(lambda: iter(msgs), window, options))


def test_rate_scales_the_original_gaps_and_zero_sends_at_once() -> None:
    msgs = _msgs([0, 10, 30, 100])
    assert [s.due_ns for s in _plan(msgs)] == [0, 10 * MS, 30 * MS, 100 * MS]
    assert [s.due_ns for s in _plan(msgs, rate=2.0)] == [0, 5 * MS, 15 * MS, 50 * MS]
    assert [s.due_ns for s in _plan(msgs, rate=0.5)] == [0, 20 * MS, 60 * MS, 200 * MS]
    assert [s.due_ns for s in _plan(msgs, rate=0.0)] == [0, 0, 0, 0]
    assert [s.payload for s in _plan(msgs)] == [m.data for m in msgs]
    assert {s.encoding for s in _plan(msgs)} == {"application/json;foxglove.LaserScan"}


def test_start_offset_and_duration_cut_the_window() -> None:
    msgs = _msgs([0, 10, 20, 30, 40, 50])
    items = _plan(msgs, start_offset_s=0.015, duration_s=0.02)
    assert [s.log_time_ns - T0_NS for s in items] == [20 * MS, 30 * MS]
    assert [s.due_ns for s in items] == [5 * MS, 15 * MS]
    with pytest.raises(RecordingError, match="past the end"):
        _plan(msgs, start_offset_s=1.0)


def test_loop_repeats_with_the_window_as_period() -> None:
    msgs = _msgs([0, 10, 20])
    items = _plan(msgs, loop=True, max_loops=3)
    period = 20 * MS + 1
    assert [s.loop for s in items] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [s.due_ns for s in items[3:6]] == [period, period + 10 * MS, period + 20 * MS]
    assert all(a.due_ns <= b.due_ns for a, b in itertools.pairwise(items))


def test_clock_ticks_follow_the_recording_time_and_replace_the_recorded_clock() -> None:
    msgs = sorted(_msgs([0, 25, 50]) + _msgs([5], "antfield/robot/clock"),
                  key=lambda m: m.log_time_ns)
    items = _plan(msgs, clock=True, clock_hz=100.0)
    ticks = [s for s in items if s.is_clock]
    assert [t.log_time_ns - T0_NS for t in ticks] == [0, 10 * MS, 20 * MS, 30 * MS, 40 * MS,
                                                      50 * MS]
    assert all(t.key == "antfield/default/clock" for t in ticks)
    assert not any(s.key == "antfield/robot/clock" for s in items)
    # at rate 2 a tick every 10 ms of wall time is 20 ms of recording
    fast = [s for s in _plan(msgs, clock=True, clock_hz=100.0, rate=2.0) if s.is_clock]
    assert [t.log_time_ns - T0_NS for t in fast] == [0, 20 * MS, 40 * MS]
    assert [t.due_ns for t in fast] == [0, 10 * MS, 20 * MS]


def test_remap_names_and_keys() -> None:
    remaps = parse_remaps(["scan:=scan_replayed", "antfield/a/odom:=antfield/b/odom"])
    assert remap_key("antfield/robot/scan", remaps) == "antfield/robot/scan_replayed"
    assert remap_key("antfield/a/odom", remaps) == "antfield/b/odom"
    assert remap_key("antfield/c/odom", remaps) == "antfield/c/odom"
    items = _plan(_msgs([0, 1]), remaps=remaps)
    assert {s.key for s in items} == {"antfield/robot/scan_replayed"}
    for bad in ("scan", "scan:=", ":=x", "a:=/b"):
        with pytest.raises(ConfigError, match="--remap"):
            parse_remaps([bad])


def test_selector_names_keys_regex_and_exclusions() -> None:
    sel = TopicSelector.of(["scan", "antfield/x/odom"], ["sim/.*"], ["sim/truth"])
    assert sel.matches("antfield/robot/scan") and sel.matches("antfield/x/odom")
    assert not sel.matches("antfield/y/odom") and not sel.matches("antfield/robot/scan_raw")
    assert sel.matches("antfield/robot/sim/clearance")
    assert not sel.matches("antfield/robot/sim/truth")
    assert sel.key_exprs() == ["antfield/**"]
    assert TopicSelector.of(["scan"], namespace="r").key_exprs() == ["antfield/r/scan"]
    with pytest.raises(ConfigError, match="--regex"):
        TopicSelector.of(regex=["("])


def test_player_keeps_time_exactly_on_a_fake_clock() -> None:
    clock = FakeClock(start_ns=1_000)
    sent: list[tuple[str, bytes]] = []
    player = Player(lambda k, p, e: sent.append((k, p)), clock)
    msgs = _msgs([0, 10, 30])
    stats = player.run(_plan(msgs, rate=1.0))
    assert clock.sleeps == [1_000, 1_000 + 10 * MS, 1_000 + 30 * MS]
    assert [p for _, p in sent] == [m.data for m in msgs]
    assert stats.published == 3 and stats.lateness_ns == [0, 0, 0]
    assert stats.as_dict()["timing_error_us"] == {"p50": 0.0, "p99": 0.0, "max": 0.0,
                                                  "mean": 0.0}


def test_player_starts_paused_steps_one_then_resumes() -> None:
    clock = FakeClock()
    published = threading.Semaphore(0)
    sent: list[bytes] = []

    def publish(key: str, payload: bytes, encoding: str) -> None:
        sent.append(payload)
        published.release()

    player = Player(publish, clock, paused=True)
    items = _plan(_msgs([0, 10, 20]))
    box: dict[str, object] = {}
    thread = threading.Thread(target=lambda: box.setdefault("stats", player.run(items)))
    thread.start()
    assert not published.acquire(timeout=0.2)  # paused: nothing goes
    player.step()
    assert published.acquire(timeout=5)
    assert len(sent) == 1
    player.resume()
    thread.join(timeout=5)
    assert not thread.is_alive() and len(sent) == 3


def test_stop_ends_a_long_replay() -> None:
    player = Player(lambda k, p, e: None, FakeClock())
    player.stop()
    stats = player.run(_plan(_msgs([0, 10])))
    assert stats.cancelled and stats.published == 0


def test_plan_replay_merges_files_and_publishes_latched_values_before_a_late_start(
    tmp_path: Path,
) -> None:
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    msgs = traffic(40, seed=3, topics=["antfield/robot/scan", "antfield/robot/odom"])
    record(a, msgs[::2])
    record(b, msgs[1::2])
    window, items = plan_replay([a, b], ReplayOptions(rate=0.0))
    got = list(items)
    assert [s.payload for s in got] == [m.data for m in msgs]
    assert window.start_ns == msgs[0].log_time_ns

    c = tmp_path / "c.mcap"
    the_map = Sent("antfield/robot/map", "foxglove.Grid", b'{"m":1}', T0_NS, T0_NS)
    record(c, [the_map, *msgs], latched_topics=["antfield/robot/map"])
    _, late = plan_replay([c], ReplayOptions(start_offset_s=0.01))
    first = next(late)
    assert first.latched and first.key == "antfield/robot/map" and first.due_ns == 0
    _, only_odom = plan_replay([c], ReplayOptions(), TopicSelector.of(["odom"]))
    assert {s.key for s in only_odom} == {"antfield/robot/odom"}
    with pytest.raises(RecordingError, match="no recorded topic matches"):
        plan_replay([c], ReplayOptions(), TopicSelector.of(["nothing"]))
    assert json.loads(first.payload) == {"m": 1}


class _CostlyPublish:
    """A publish call that takes ``cost_ns`` of the fake clock's time."""

    def __init__(self, clock: FakeClock, cost_ns: int) -> None:
        self.clock, self.cost_ns = clock, cost_ns
        self.sent: list[tuple[str, bytes]] = []

    def __call__(self, key: str, payload: bytes, encoding: str) -> None:
        self.clock.advance(self.cost_ns)
        self.sent.append((key, payload))


def test_timing_error_is_taken_when_the_publish_call_returns() -> None:
    """Regression: the error was taken before publishing, so the put's own cost (and any
    stall inside it) was left out of the figure the goal is about."""
    clock = FakeClock()
    publish = _CostlyPublish(clock, 7_000)
    stats = Player(publish, clock).run(_plan(_msgs([0, 10, 30])))
    assert stats.lateness_ns == [7_000, 7_000, 7_000]


def test_clock_ticks_are_encoded_before_they_are_due_with_the_time_they_are_due_at() -> None:
    clock = FakeClock()
    publish = _CostlyPublish(clock, 0)
    items = _plan(_msgs([0, 40]), clock=True, clock_hz=50.0)
    wall0 = time.time_ns()
    Player(publish, clock).run(items)
    ticks = [(s, json.loads(p)) for s, (k, p) in zip(items, publish.sent, strict=True)
             if s.is_clock]
    assert [t["sim_time_ns"] - T0_NS for _, t in ticks] == [0, 20 * MS, 40 * MS]
    # the 20 ms tick was encoded at fake time 0 (before its wait), stamped 20 ms ahead
    assert ticks[1][0].due_ns == 20 * MS and ticks[1][1]["stamp_ns"] >= wall0 + 20 * MS


def test_quiet_gc_freezes_and_disables_collection_while_playing_and_restores_it() -> None:
    assert gc.isenabled()
    with quiet_gc():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        gc.set_threshold(*gc.get_threshold())
        junk = [[i] for i in range(gc.get_threshold()[0] + 10)]
        assert collect_in_gap(GC_GAP_NS - 1) is None  # no time for it
        assert collect_in_gap(GC_GAP_NS) in (0, 1)
        del junk
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_real_clock_player_plays_quietly_and_a_fake_one_leaves_gc_alone() -> None:
    seen: list[bool] = []
    player = Player(lambda k, p, e: seen.append(gc.isenabled()), prefetch=0)
    assert player.quiet
    player.run(_plan(_msgs([0, 1])))
    assert seen == [False, False] and gc.isenabled()
    fake = Player(lambda k, p, e: seen.append(gc.isenabled()), FakeClock())
    assert not fake.quiet
    fake.run(_plan(_msgs([0])))
    assert seen[-1]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl timer slack")
def test_timer_slack_is_set_for_the_thread_and_restored() -> None:
    before = Path("/proc/thread-self/timerslack_ns")
    old = int(before.read_text()) if before.exists() else None
    with timer_slack(1) as applied:
        assert applied
        if old is not None:
            assert int(before.read_text()) == 1
    if old is not None:
        assert int(before.read_text()) == old


def test_replayed_keys_after_remap_and_with_the_clock(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    tick = Sent("antfield/robot/clock", "antfield.Clock", b"{}", T0_NS + 99 * MS, T0_NS + 99 * MS)
    record(path, [*traffic(10, seed=1, topics=["antfield/robot/scan", "antfield/robot/odom"]),
                  tick])
    opts = ReplayOptions(remaps=parse_remaps(["scan:=scan_replayed"]))
    assert replayed_keys([path], opts) == ["antfield/robot/clock", "antfield/robot/odom",
                                           "antfield/robot/scan_replayed"]
    clocked = ReplayOptions(clock=True, clock_namespace="robot")
    assert replayed_keys([path], clocked, TopicSelector.of(["odom", "clock"])) == [
        "antfield/robot/clock", "antfield/robot/odom"]


def test_the_replay_command_waits_for_a_subscriber_of_a_replayed_key() -> None:
    from stack.transport.memory import InMemoryBus
    from tools.commands.replay import _wait_for_subscriber

    bus = InMemoryBus("robot")
    keys = ["antfield/robot/odom", "antfield/robot/scan", "antfield/other/scan"]
    assert not _wait_for_subscriber(bus, keys, 0.05)  # nobody: bounded, then False
    listener = InMemoryBus("robot", network=bus.network)
    listener.subscribe("scan")
    assert _wait_for_subscriber(bus, keys, 5.0)
    assert not _wait_for_subscriber(bus, ["antfield/other/scan"], 5.0)  # cannot check: at once
    assert not _wait_for_subscriber(bus, keys, 0.0)
