"""The Driver: progress and goal checks at the pose the last command reached, then the
command; every outcome typed (no exception for control flow)."""

from __future__ import annotations

import numpy as np
import pytest

from stack.errors import NoValidCommand
from stack.nav.controllers.checkers import (
    ControllerState,
    GoalCheckerParams,
    ProgressCheckerParams,
)
from stack.nav.controllers.drive import Driver
from stack.nav.controllers.outcomes import NoProgress
from stack.nav.interfaces import Pose2D, ScanData, Velocity

SCAN = ScanData(ranges=np.full(8, np.inf, dtype=np.float32), angle_min=-np.pi,
                angle_increment=np.pi / 4, range_max=8.0, range_min=0.05)


class Scripted:
    """A controller that answers with fixed commands and counts its calls."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.calls = 0
        self.fail_after = fail_after
        self.state = ControllerState()
        self.path: np.ndarray | None = None

    def set_path(self, path: np.ndarray) -> None:
        self.path = path

    def reset(self) -> None:
        self.calls = 0

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        self.calls += 1
        if self.fail_after is not None and self.calls > self.fail_after:
            raise NoValidCommand("no admissible command")
        return Velocity(0.3)


ROUTE = np.array([[0.0, 0.0], [5.0, 0.0]])


def test_the_driver_hands_the_route_to_a_reset_controller() -> None:
    c = Scripted()
    c.calls = 5
    d = Driver(c, ROUTE)  # type: ignore[arg-type]
    assert c.calls == 0 and c.path is not None and np.array_equal(c.path, ROUTE)
    assert d.goal_xy == (5.0, 0.0)


def test_a_tick_inside_the_goal_tolerance_is_reached_with_a_zero_command() -> None:
    c = Scripted()
    d = Driver(c, ROUTE, goal=GoalCheckerParams(tolerance_m=0.3))  # type: ignore[arg-type]
    assert d.tick(Pose2D(1.0, 0.0, 0.0), Velocity(), SCAN, 0.0).driving
    done = d.tick(Pose2D(4.8, 0.0, 0.0), Velocity(), SCAN, 0.1)
    assert done.outcome == "reached" and done.command == Velocity() and done.failure is None
    assert c.calls == 1


def test_no_valid_command_is_a_typed_failed_tick() -> None:
    d = Driver(Scripted(fail_after=1), ROUTE)  # type: ignore[arg-type]
    assert d.tick(Pose2D(0.0, 0.0, 0.0), Velocity(), SCAN, 0.0).driving
    done = d.tick(Pose2D(0.1, 0.0, 0.0), Velocity(), SCAN, 0.1)
    assert done.outcome == "failed" and isinstance(done.failure, NoValidCommand)


def test_progress_is_checked_from_the_second_tick_and_before_the_goal() -> None:
    progress = ProgressCheckerParams(required_movement_m=0.5, time_allowance_s=1.0)
    d = Driver(Scripted(), ROUTE, progress=progress)  # type: ignore[arg-type]
    # the first tick never fails on progress, however late its clock
    assert d.check(Pose2D(0.0, 0.0, 0.0), 100.0) is None
    assert d.command(Pose2D(0.0, 0.0, 0.0), Velocity(), SCAN).driving
    outcome = None
    for k in range(1, 30):
        done = d.tick(Pose2D(0.0, 0.0, 0.0), Velocity(), SCAN, 100.0 + 0.1 * k)
        if not done.driving:
            outcome = done
            break
    assert outcome is not None and isinstance(outcome.failure, NoProgress)
    assert outcome.failure.when == pytest.approx(101.0, abs=0.11)


def test_an_empty_route_is_refused() -> None:
    with pytest.raises(ValueError, match="at least"):
        Driver(Scripted(), np.empty((0, 2)))  # type: ignore[arg-type]
