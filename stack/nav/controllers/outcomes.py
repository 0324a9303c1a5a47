"""Typed outcomes of a local-planning run that did not reach its goal.

Each carries where the run ended (world x, y in metres) and when (simulated or
node time t in seconds), so a benchmark can plot and tabulate failures. They are
:class:`stack.errors.ControlError` subclasses, raised by the checkers or the
simulation loop, never by a controller's ``compute_command``.
"""

from __future__ import annotations

from stack.errors import ControlError


class RunFailure(ControlError):
    """A run ended without reaching the goal, at ``where`` and time ``when``."""

    def __init__(self, message: str, where: tuple[float, float], when: float) -> None:
        self.where = (float(where[0]), float(where[1]))
        self.when = float(when)
        super().__init__(
            f"{message} at ({self.where[0]:.2f}, {self.where[1]:.2f}) m, t={self.when:.1f} s"
        )


class LocalMinimum(RunFailure):
    """No progress while the controller reported a vanishing or oscillating field."""


class NoProgress(RunFailure):
    """The robot did not move the required distance within the time allowance."""


class Collision(RunFailure):
    """The robot's footprint overlapped an obstacle."""


class Timeout(RunFailure):
    """The run used its whole time budget without reaching the goal."""


OUTCOMES: tuple[type[RunFailure], ...] = (LocalMinimum, NoProgress, Collision, Timeout)
