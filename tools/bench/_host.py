"""What the host did to a benchmark: CPU time the hypervisor took from this VM.

On a virtual machine the host can run other guests on our CPUs; the guest sees it as
``steal`` in ``/proc/stat`` (USER_HZ ticks, summed over CPUs). Every latency and
jitter figure moves with it, so the suites print how much was stolen while they
measured."""

from __future__ import annotations

import os
import time
from pathlib import Path


def steal_s() -> float:
    """CPU seconds stolen by the hypervisor so far, all CPUs (Linux /proc; 0 elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    except OSError:
        return 0.0
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


class StealMeter:
    """Stolen share of all CPUs between its creation and :attr:`percent`."""

    def __init__(self) -> None:
        self._steal0, self._wall0 = steal_s(), time.perf_counter()

    @property
    def percent(self) -> float:
        wall = (time.perf_counter() - self._wall0) * (os.cpu_count() or 1)
        return 100.0 * (steal_s() - self._steal0) / wall if wall > 0 else 0.0
