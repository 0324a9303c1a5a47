"""A node's first messages reach a recorder that was subscribed before the node started.

The launcher's topology on loopback: a hub session listens, a recorder-like session joins
it and subscribes to ``antfield/**`` (and to the presence key expression, as the recorder
does), then a fresh session opens and publishes at once. Zenoh 1.x tells the new session
about the recorder's subscriptions some milliseconds after it opens, and what it publishes
before goes nowhere; with ``wait_for_recorder_s`` the first publication waits for them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator

import pytest

from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.transport.config import TransportConfig, transport_config_from_argv
from stack.transport.memory import key_matches
from stack.transport.presence import RECORDER_PRESENCE_EXPR, recorder_presence_key
from stack.transport.subscriptions import RawSubscription
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port

N = 1000
WALL = 1_700_000_000_000_000_000


@pytest.fixture
def hub() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with ZenohBus(TransportConfig(listen=(ep,), connect=()), "first"):
        yield ep


def _log(i: int) -> fg.Log:
    return fg.Log(timestamp=fg.Time.from_ns(WALL + i), level=fg.LogLevel.INFO,
                  message=str(i), name="node")


def _collect(sub: RawSubscription, key: str, n: int, timeout: float) -> list[bytes]:
    """Payloads on ``key`` until ``n`` came or nothing more came for ``timeout`` s."""
    got: list[bytes] = []
    while len(got) < n:
        raw = sub.get(timeout)
        if raw is None:
            break
        if raw.key == key:
            got.append(raw.payload)
    return got


def test_presence_key_is_matched_by_the_recorder_alone() -> None:
    key = recorder_presence_key("demo", "0123abcd")
    assert key == "antfield/demo/@recorder/0123abcd"
    assert key_matches(RECORDER_PRESENCE_EXPR, key)
    for other in ("antfield/**", "antfield/demo/**", "antfield/*/*/*", "**"):
        assert not key_matches(other, key), other


def test_every_first_message_arrives_when_the_node_waits_for_the_recorder(hub: str) -> None:
    with ZenohBus(TransportConfig(connect=(hub,)), "first") as recorder:
        everything = recorder.subscribe_raw("antfield/**")
        recorder.subscribe_raw(RECORDER_PRESENCE_EXPR, queue_size=1)
        for trial in range(5):
            # Without the wait, 0 of the 1000 arrived in most trials (zenoh 1.10, loopback).
            with ZenohBus(TransportConfig(connect=(hub,), wait_for_recorder_s=2.0),
                          "first") as node:
                sent = []
                for i in range(N):
                    node.publish(tp.LOG, _log(i))
                    sent.append(tp.encode(_log(i)))
                assert node.recorder_wait_s is not None and node.recorder_wait_s < 1.0
                got = _collect(everything, node.key(tp.LOG), N, timeout=2.0)
                assert len(got) == N, f"trial {trial}: {len(got)} of {N} arrived"
                assert got == sent  # reliable, in order


def test_without_a_recorder_the_wait_is_bounded_and_warned_about(
    hub: str, caplog: pytest.LogCaptureFixture
) -> None:
    """A wildcard subscriber that is not a recorder (a bridge, ``antfield topic echo``)
    does not end the wait; the deadline does, with one warning, and publishing goes on."""
    with ZenohBus(TransportConfig(connect=(hub,)), "first") as bridge:
        everything = bridge.subscribe_raw("antfield/**")
        with caplog.at_level(logging.WARNING, logger="stack.transport"), ZenohBus(
            TransportConfig(connect=(hub,), wait_for_recorder_s=0.3), "first"
        ) as node:
            t0 = time.monotonic()
            node.publish(tp.LOG, _log(0))
            waited = time.monotonic() - t0
            assert 0.1 < waited < 1.0
            assert node.recorder_wait_s is not None and node.recorder_wait_s > 0.1
            t1 = time.monotonic()
            for i in range(1, 10):
                node.publish(tp.LOG, _log(i))
            assert time.monotonic() - t1 < 0.1  # only the first publication waits
            got = _collect(everything, node.key(tp.LOG), 10, timeout=2.0)
            assert got[-9:] == [tp.encode(_log(i)) for i in range(1, 10)]
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 1 and "no recorder reached this session" in warnings[0]


def test_no_wait_unless_asked(hub: str) -> None:
    with ZenohBus(TransportConfig(connect=(hub,)), "first") as node:
        t0 = time.monotonic()
        node.publish(tp.LOG, _log(0))
        assert time.monotonic() - t0 < 0.2 and node.recorder_wait_s is None


def test_flag() -> None:
    assert transport_config_from_argv([]).wait_for_recorder_s == 0.0
    tc = transport_config_from_argv(["--wait-for-recorder", "2"])
    assert tc.wait_for_recorder_s == 2.0
    for bad in ("-1", "soon", "nan"):
        with pytest.raises(SystemExit):
            transport_config_from_argv(["--wait-for-recorder", bad])
