"""Recorder presence is per namespace: a node waits for its own namespace's recorder.

Three graphs on one bus each run a recorder of their namespace; before, every recorder
subscribed to ``antfield/*/@recorder/*``, so a node of one graph stopped waiting as soon
as any graph's recorder was known to its session, and published its first messages (the
map, the goal) before its own recorder could hear them.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from stack.errors import TransportError
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.transport.config import TransportConfig
from stack.transport.memory import key_matches
from stack.transport.presence import (
    RECORDER_PRESENCE_EXPR,
    recorder_presence_expr,
    recorder_presence_key,
)
from stack.transport.zenoh_bus import ZenohBus
from tests.helpers.procs import free_port

WALL = 1_700_000_000_000_000_000


@pytest.fixture
def hub() -> Iterator[str]:
    ep = f"tcp/127.0.0.1:{free_port()}"
    with ZenohBus(TransportConfig(listen=(ep,), connect=()), "hub"):
        yield ep


def _log(i: int) -> fg.Log:
    return fg.Log(timestamp=fg.Time.from_ns(WALL + i), level=fg.LogLevel.INFO,
                  message=str(i), name="node")


def test_a_recorder_answers_its_own_namespace_alone() -> None:
    own, other = recorder_presence_key("r1", "0a1b"), recorder_presence_key("r2", "0a1b")
    assert key_matches(recorder_presence_expr("r1"), own)
    assert not key_matches(recorder_presence_expr("r1"), other)
    assert not key_matches(recorder_presence_expr("r1"), "antfield/r1/scan")
    assert key_matches(RECORDER_PRESENCE_EXPR, other)  # every namespace's key
    with pytest.raises(TransportError, match="namespace"):
        recorder_presence_expr("a/b")


def test_a_node_does_not_take_another_namespaces_recorder_for_its_own(hub: str) -> None:
    """A recorder of r1 is known; a node of r2 waits out its deadline, then one of r2
    appears and the next node of r2 is released by it at once."""
    with ZenohBus(TransportConfig(connect=(hub,)), "r1") as rec1:
        rec1.subscribe_raw("antfield/r1/**")
        rec1.subscribe_raw(recorder_presence_expr("r1"), queue_size=1)
        with ZenohBus(TransportConfig(connect=(hub,), wait_for_recorder_s=0.6), "r2") as node:
            node.publish(tp.LOG, _log(0))
            assert node.recorder_wait_s is not None and node.recorder_wait_s > 0.4
        with ZenohBus(TransportConfig(connect=(hub,), wait_for_recorder_s=3.0), "r1") as node:
            node.publish(tp.LOG, _log(1))  # its own namespace's recorder: released early
            assert node.recorder_wait_s is not None and node.recorder_wait_s < 2.0
        with ZenohBus(TransportConfig(connect=(hub,)), "r2") as rec2:
            everything = rec2.subscribe_raw("antfield/r2/**")
            rec2.subscribe_raw(recorder_presence_expr("r2"), queue_size=1)
            with ZenohBus(TransportConfig(connect=(hub,), wait_for_recorder_s=3.0),
                          "r2") as node:
                for i in range(100):
                    node.publish(tp.LOG, _log(i))
                assert node.recorder_wait_s is not None and node.recorder_wait_s < 2.0
                got = []
                while len(got) < 100 and (raw := everything.get(2.0)) is not None:
                    got.append(raw.payload)
                assert got == [tp.encode(_log(i)) for i in range(100)]
