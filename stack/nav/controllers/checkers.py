"""Goal and progress checks, kept apart from the controllers (Nav2's split).

A controller only reports its :class:`ControllerState`; the checkers decide how a
run ends. :class:`ProgressChecker` follows Nav2's simple progress checker: the
robot must move at least ``required_movement_m`` away from an anchor pose within
``time_allowance_s``, otherwise the run fails. The failure is a
:class:`~stack.nav.controllers.outcomes.LocalMinimum` when the controller flagged
a stall (vanishing or oscillating field, or only turning in place) for at least
``local_minimum_fraction`` of the window, else a
:class:`~stack.nav.controllers.outcomes.NoProgress`.

Waiting for a moving obstacle is not a failure to progress: while the controller
reports ``waiting`` the window's clock stands still (the anchor time moves forward
by the time spent waiting), for at most ``max_wait_s`` of waiting per anchor, so
every wait is bounded: after that the window runs on as usual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pydantic import Field

from stack.nav.controllers.outcomes import LocalMinimum, NoProgress
from stack.nav.interfaces import Params


@dataclass(frozen=True)
class ControllerState:
    """What a controller reports after each command.

    ``target`` is the point it steers to (current sub-goal or final goal),
    ``target_index`` its index in the path (-1 for an escape sub-goal),
    ``force_norm`` the field magnitude (potential fields; 0 for DWA),
    ``stalled`` the controller's own local-minimum hint, ``escapes`` how many
    escape sub-goals were inserted so far, ``waiting`` true while the controller
    deliberately slows, stops or backs off for a tracked moving obstacle.
    """

    target: tuple[float, float] = (math.nan, math.nan)
    target_index: int = 0
    force_norm: float = 0.0
    stalled: bool = False
    escapes: int = 0
    waiting: bool = False


class GoalCheckerParams(Params):
    """Goal tolerance in metres (position only: the paper has no final heading)."""

    tolerance_m: float = Field(default=0.25, gt=0.0)


class GoalChecker:
    """True once the robot is within ``tolerance_m`` of the goal."""

    def __init__(self, params: GoalCheckerParams | None = None) -> None:
        self.params = params or GoalCheckerParams()

    def reached(self, x: float, y: float, goal: tuple[float, float]) -> bool:
        return math.hypot(goal[0] - x, goal[1] - y) <= self.params.tolerance_m


class ProgressCheckerParams(Params):
    """Movement of at least ``required_movement_m`` within ``time_allowance_s``."""

    required_movement_m: float = Field(default=0.5, gt=0.0)
    time_allowance_s: float = Field(default=10.0, gt=0.0)
    local_minimum_fraction: float = Field(default=0.5, ge=0.0, le=1.0)
    max_wait_s: float = Field(default=30.0, ge=0.0)


class ProgressChecker:
    """Raises NoProgress or LocalMinimum when the robot stays near one anchor too long."""

    def __init__(self, params: ProgressCheckerParams | None = None) -> None:
        self.params = params or ProgressCheckerParams()
        self.reset()

    def reset(self) -> None:
        self._anchor: tuple[float, float, float] | None = None
        self._samples = 0
        self._stalled = 0
        self._waited = 0.0
        self._last_t = -math.inf

    def check(
        self, x: float, y: float, t: float, stalled: bool = False, waiting: bool = False
    ) -> None:
        """Record the pose at time t; raise when the time allowance ran out.

        ``waiting``: the controller is yielding to a moving obstacle (module doc)."""
        p = self.params
        last, self._last_t = self._last_t, t
        if self._anchor is None or math.hypot(x - self._anchor[0], y - self._anchor[1]) >= (
            p.required_movement_m
        ):
            self._anchor = (x, y, t)
            self._samples = 0
            self._stalled = 0
            self._waited = 0.0
            return
        if waiting and math.isfinite(last) and self._waited < p.max_wait_s:
            credit = min(max(t - last, 0.0), p.max_wait_s - self._waited)
            self._waited += credit
            self._anchor = (self._anchor[0], self._anchor[1], self._anchor[2] + credit)
        self._samples += 1
        self._stalled += int(stalled)
        if t - self._anchor[2] < p.time_allowance_s:
            return
        fraction = self._stalled / self._samples
        what = (
            f"moved less than {p.required_movement_m:g} m in {p.time_allowance_s:g} s"
            f" (stalled {fraction:.0%} of the window)"
        )
        if fraction >= p.local_minimum_fraction and self._stalled > 0:
            raise LocalMinimum(f"local minimum: {what}", (x, y), t)
        raise NoProgress(f"no progress: {what}", (x, y), t)
