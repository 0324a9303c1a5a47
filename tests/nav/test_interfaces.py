"""stack.nav.interfaces: the time of a scan (ScanClock)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.interfaces import ScanClock, ScanData


def test_scan_clock_counts_unstamped_scans_and_follows_stamps() -> None:
    r = np.full(8, np.inf, dtype=np.float32)
    clock = ScanClock(0.1)
    unstamped = ScanData(r, -math.pi, math.pi / 4, 8.0)
    assert [clock.tick(unstamped) for _ in range(3)] == pytest.approx([0.0, 0.1, 0.2])
    assert clock.new
    clock.reset()
    times, new = [], []
    for stamp in (12.0, 12.0, 12.1, 12.1, 12.25):
        times.append(clock.tick(ScanData(r, -math.pi, math.pi / 4, 8.0, stamp_s=stamp)))
        new.append(clock.new)
    assert times == pytest.approx([0.0, 0.0, 0.1, 0.1, 0.25])
    assert new == [True, False, True, False, True]
