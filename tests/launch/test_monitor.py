"""The launcher's RunMonitor: the driven length over every odometry pose, and a drawn
track that stays bounded however long the graph runs."""

from __future__ import annotations

import math
from typing import Any

import pytest

from stack.launch import monitor
from stack.launch.monitor import RunMonitor
from stack.messages.convert import odometry_from
from stack.nav.interfaces import Pose2D, Velocity


class _Bus:
    def subscribe_raw(self, *_: Any, **__: Any) -> None:
        return None

    def subscribe(self, *_: Any, **__: Any) -> None:
        return None


def _monitor() -> RunMonitor:
    return RunMonitor(_Bus(), "t", 0.0)  # type: ignore[arg-type]


def test_length_counts_every_pose_and_the_track_is_thinned() -> None:
    m = _monitor()
    for k in range(1001):  # 10 m along x in 1 cm steps, then 1,000 poses parked
        m._on_odom(odometry_from(Pose2D(0.01 * k, 0.0, 0.0), Velocity(), k))
    for k in range(1000):
        m._on_odom(odometry_from(Pose2D(10.0, 0.0, 0.0), Velocity(), 2000 + k))
    assert m.driven_length() == pytest.approx(10.0)
    assert 330 <= len(m.track) <= 501  # a point per 2-3 cm moved, none while parked
    assert all(math.dist(a, b) >= monitor.TRACK_STEP_M - 1e-9
               for a, b in zip(m.track, m.track[1:], strict=False))


def test_the_track_stays_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(monitor, "TRACK_MAX_POINTS", 100)
    m = _monitor()
    for k in range(5000):  # 250 m on a circle of 5 m radius, forever round
        a = 0.01 * k
        m._on_odom(odometry_from(Pose2D(5 * math.cos(a), 5 * math.sin(a), 0.0), Velocity(), k))
    assert len(m.track) <= 100
    assert m.driven_length() == pytest.approx(5 * 0.01 * 4999, rel=1e-3)
