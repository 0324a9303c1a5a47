"""stack.nav.controllers.checkers: the progress window (stalls, waits) and the goal
tolerance."""

from __future__ import annotations

import pytest

from stack.nav.controllers.checkers import (
    GoalChecker,
    GoalCheckerParams,
    ProgressChecker,
    ProgressCheckerParams,
)
from stack.nav.controllers.outcomes import (
    LocalMinimum,
    NoProgress,
)


def test_progress_checker_triggers_after_time_allowance() -> None:
    pc = ProgressChecker(ProgressCheckerParams(required_movement_m=0.5, time_allowance_s=5.0))
    for k in range(50):
        pc.check(0.01 * (k % 2), 0.0, 0.1 * k)
    with pytest.raises(NoProgress) as err:
        pc.check(0.0, 0.0, 5.0)
    assert err.value.where == (0.0, 0.0) and err.value.when == 5.0


def test_progress_checker_reports_local_minimum_when_the_controller_stalled() -> None:
    pc = ProgressChecker(ProgressCheckerParams(time_allowance_s=2.0))
    with pytest.raises(LocalMinimum, match="local minimum"):
        for k in range(100):
            pc.check(1.0, 2.0, 0.1 * k, stalled=True)


def test_progress_checker_never_triggers_while_moving() -> None:
    pc = ProgressChecker(ProgressCheckerParams(required_movement_m=0.5, time_allowance_s=2.0))
    for k in range(1000):
        pc.check(0.06 * k, 0.0, 0.1 * k, stalled=True)


def test_goal_checker_tolerance() -> None:
    gc = GoalChecker(GoalCheckerParams(tolerance_m=0.25))
    assert gc.reached(1.0, 1.2, (1.0, 1.0))
    assert not gc.reached(1.0, 1.3, (1.0, 1.0))


def test_progress_window_pauses_while_waiting_but_every_wait_is_bounded() -> None:
    chk = ProgressChecker(ProgressCheckerParams(time_allowance_s=10.0, max_wait_s=5.0))
    for k in range(150):
        chk.check(0.0, 0.0, 0.1 * k, waiting=True)  # 5 s of the 15 s are credited
    with pytest.raises(NoProgress):
        for k in range(150, 170):
            chk.check(0.0, 0.0, 0.1 * k, waiting=True)
    plain = ProgressChecker(ProgressCheckerParams(time_allowance_s=10.0))
    with pytest.raises(NoProgress):
        for k in range(102):
            plain.check(0.0, 0.0, 0.1 * k)
