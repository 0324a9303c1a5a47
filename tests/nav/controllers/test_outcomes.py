"""stack.nav.controllers.outcomes: run failures are control errors with a place and time."""

from __future__ import annotations

from stack.errors import ControlError
from stack.nav.controllers.outcomes import (
    OUTCOMES,
    Collision,
    Timeout,
)


def test_outcomes_are_control_errors_with_place_and_time() -> None:
    for cls in OUTCOMES:
        e = cls("x", (1.0, 2.0), 3.5)
        assert isinstance(e, ControlError) and e.where == (1.0, 2.0) and e.when == 3.5
    assert {c.__name__ for c in OUTCOMES} == {"LocalMinimum", "NoProgress", "Collision", "Timeout"}
    assert len(set(OUTCOMES)) == 4 and Collision in OUTCOMES and Timeout in OUTCOMES
