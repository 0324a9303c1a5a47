"""What the launcher keeps from the bus while a graph runs: the mission status, message
counts, the driven track, collisions, clearance and the first velocity command.

The high-rate topics (odometry, clearance) come out of the one raw subscription that
counts every message: a second subscription to them would cross into Python twice per
sample. A payload that fails validation is counted per topic, never raised.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from typing import Any

from stack.errors import TransportError
from stack.messages import antfield as af
from stack.messages.topics import ODOM, SIM_CLEARANCE, MessageError, decode, split_key
from stack.transport.zenoh_bus import ZenohBus

TRACK_STEP_M = 0.02
"""The drawn track keeps a pose once the rover has moved this far from the last one kept."""
TRACK_MAX_POINTS = 50_000
"""Past this many points the drawn track keeps every other one: bounded for any run."""


class RunMonitor:
    """What the launcher keeps from the bus: mission status, counts, the driven track.

    The driven length sums every odometry step as it arrives; the track kept for the
    run's picture is thinned (:data:`TRACK_STEP_M`, :data:`TRACK_MAX_POINTS`), so a
    launcher that runs for hours does not grow with its odometry."""

    def __init__(self, bus: ZenohBus, namespace: str, t0: float) -> None:
        self.counts: Counter[str] = Counter()
        self.status: af.MissionStatus | None = None
        self.final = threading.Event()
        self.track: list[tuple[float, float]] = []
        self._length = 0.0
        self._last: tuple[float, float] | None = None
        self.path: list[tuple[float, float]] = []
        self.plans: set[tuple[int, int]] = set()
        """(goal_id, plan_id) of every global path seen: more than one is a replan."""
        self.collisions = 0
        self.min_clearance: float | None = None
        self.first_cmd_s: float | None = None
        self._t0 = t0
        self.invalid: Counter[str] = Counter()
        """Payloads of odom and sim/clearance that failed validation, per topic."""
        self._raw = bus.subscribe_raw(f"antfield/{namespace}/**", self._on_raw, queue_size=65536)
        bus.subscribe("mission/status", self._on_status)
        bus.subscribe("path", self._on_path)
        bus.subscribe("sim/collision", lambda s: self._count_collision())

    def _on_raw(self, raw: Any) -> None:
        try:
            name = split_key(raw.key)[1]
        except TransportError:
            name = raw.key
        self.counts[name] += 1
        if name == "cmd_vel" and self.first_cmd_s is None:
            self.first_cmd_s = time.monotonic() - self._t0
        try:
            if name == ODOM.name:
                self._on_odom(decode(ODOM, raw.payload))
            elif name == SIM_CLEARANCE.name:
                self._on_clearance(decode(SIM_CLEARANCE, raw.payload))
        except MessageError:
            self.invalid[name] += 1

    def _on_status(self, sample: Any) -> None:
        self.status = sample.msg
        if sample.msg.outcome is not None:
            self.final.set()

    def _on_odom(self, msg: af.Odometry) -> None:
        p = (msg.pose.x, msg.pose.y)
        if self._last is not None:
            self._length += math.hypot(p[0] - self._last[0], p[1] - self._last[1])
        self._last = p
        kept = self.track[-1] if self.track else None
        if kept is None or math.hypot(p[0] - kept[0], p[1] - kept[1]) >= TRACK_STEP_M:
            self.track.append(p)
            if len(self.track) > TRACK_MAX_POINTS:
                self.track = self.track[::2]

    def _on_path(self, sample: Any) -> None:
        msg = sample.msg
        self.plans.add((msg.goal_id, msg.plan_id))
        self.path = [(float(x), float(y)) for x, y in msg.points]

    def _count_collision(self) -> None:
        self.collisions += 1

    def _on_clearance(self, msg: af.Clearance) -> None:
        c = float(msg.min_clearance_m)
        self.min_clearance = c if self.min_clearance is None else min(self.min_clearance, c)

    def driven_length(self) -> float:
        """Metres between consecutive odometry poses, summed over the whole run."""
        return self._length

    def status_line(self) -> str:
        s = self.status
        if s is None:
            return "waiting for mission status..."
        rem = f"{s.distance_remaining_m:6.2f} m to go" if s.distance_remaining_m is not None else ""
        return (f"mission {s.state} {rem}  t={s.elapsed_s:6.1f} s  "
                f"driven {self.driven_length():6.2f} m")
