"""Replay scheduling on a fake clock: rate, window, loop, clock ticks, remap, pause and step."""

from __future__ import annotations

import itertools
import json
import threading
from pathlib import Path

import pytest

from stack.errors import ConfigError, RecordingError
from stack.recording.reader import RecordedMessage
from stack.recording.replay import (
    FakeClock,
    Player,
    ReplayOptions,
    Scheduled,
    TopicSelector,
    Window,
    parse_remaps,
    plan_replay,
    remap_key,
    schedule,
)
from tests.recording import T0_NS, Sent, record, traffic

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
