"""One tick of driving a route: progress check, goal check, command (pure).

The one-process simulation (:func:`robot_sim.sim.simulate`), the controller node and the
offline re-drive all drive through one :class:`Driver`, so a run through the process
graph takes the same decisions in the same order as the simulation of the same
scenario. A tick at the pose the previous command reached:

1. **progress**: from the second tick on, the pose and time go to the
   :class:`~stack.nav.controllers.checkers.ProgressChecker` with the controller's
   ``stalled`` and ``waiting`` flags of the previous command (LocalMinimum,
   NoProgress: Nav2's progress checker);
2. **goal**: within the goal tolerance of the route's last point: reached, command
   zero (Nav2's goal checker);
3. **command**: ``compute_command`` on the pose, velocity and scan; NoValidCommand ends
   the drive.

:meth:`Driver.check` (steps 1-2) and :meth:`Driver.command` (step 3) are separate so the
simulation can test for collisions and its time limit in between, and scan only when a
command is needed. Every outcome is a typed :class:`DriveTick`; none is an exception
used for control flow.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from stack.errors import NoValidCommand
from stack.nav.controllers import Controller
from stack.nav.controllers.checkers import (
    GoalChecker,
    GoalCheckerParams,
    ProgressChecker,
    ProgressCheckerParams,
)
from stack.nav.controllers.outcomes import RunFailure
from stack.nav.interfaces import Pose2D, ScanData, Velocity

ZERO = Velocity()

DriveOutcome = Literal["driving", "reached", "failed"]


@dataclass(frozen=True)
class DriveTick:
    """What one tick decided: the command to send, and how the drive stands.

    ``failure`` is the reason of a ``failed`` tick: a
    :class:`~stack.nav.controllers.outcomes.RunFailure` from the progress check or the
    controller's :class:`~stack.errors.NoValidCommand`."""

    command: Velocity
    outcome: DriveOutcome
    failure: RunFailure | NoValidCommand | None = None

    @property
    def driving(self) -> bool:
        return self.outcome == "driving"


class Driver:
    """Drives one route with one controller: builds nothing, decides each tick (module
    doc). A new route (a new plan) gets a new Driver, as it gets a fresh controller."""

    def __init__(
        self,
        controller: Controller,
        route: npt.NDArray[np.float64],
        *,
        goal: GoalCheckerParams | None = None,
        progress: ProgressCheckerParams | None = None,
    ) -> None:
        pts = np.asarray(route, dtype=np.float64).reshape(-1, 2)
        if len(pts) == 0:
            raise ValueError("a route needs at least its goal point")
        self.controller = controller
        self.route = pts
        self.goal_xy = (float(pts[-1, 0]), float(pts[-1, 1]))
        self._goal = GoalChecker(goal)
        self._progress = ProgressChecker(progress)
        self._commands = 0
        controller.set_path(pts)
        controller.reset()

    def check(self, pose: Pose2D, t_s: float) -> DriveTick | None:
        """Steps 1-2 at ``pose``, time ``t_s``: the final tick, or None to go on driving."""
        if self._commands:
            st = self.controller.state
            try:
                self._progress.check(pose.x, pose.y, t_s, st.stalled, st.waiting)
            except RunFailure as err:
                return DriveTick(ZERO, "failed", err)
        if self._goal.reached(pose.x, pose.y, self.goal_xy):
            return DriveTick(ZERO, "reached")
        return None

    def command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> DriveTick:
        """Step 3: the controller's command, or the failed tick of NoValidCommand."""
        self._commands += 1
        try:
            return DriveTick(self.controller.compute_command(pose, velocity, scan), "driving")
        except NoValidCommand as err:
            return DriveTick(ZERO, "failed", err)

    def tick(self, pose: Pose2D, velocity: Velocity, scan: ScanData, t_s: float) -> DriveTick:
        """Steps 1-3, as the controller node and the re-drive run them."""
        return self.check(pose, t_s) or self.command(pose, velocity, scan)
