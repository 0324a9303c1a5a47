"""Improved artificial potential field with sub-goals (paper, "Our IAPF"; docs/method.md#iapf).

For robot position P, current sub-goal P_stp (a node of the global path, see
:mod:`stack.nav.controllers.subgoals`), and every scan point P_obs with
d = d(P, P_obs) <= d0:

    U_rep'(P) = 1/2 omega (1/d - 1/d0)^2 d^m(P, P_stp)
    F_rep1    = omega (1/d - 1/d0) (1/d^2) d^m(P, P_stp)        away from P_obs
    F_rep2    = m/2 omega (1/d - 1/d0)^2 d^(m-1)(P, P_stp)       toward P_stp
    F_att     = eta d(P, P_stp)                                  toward P_stp

F_rep1 + F_rep2 = -grad U_rep'. Because F_rep1 vanishes as d(P, P_stp) -> 0 while
F_att does not, attraction dominates near the goal even with an obstacle beside it
(target inaccessibility). Defaults: d0 = 1.2 m, L = 0.1 m, eta = 5, omega = 15,
m = 2 (docs/method.md#iapf-parameters). The controller is the potential-field controller of
:mod:`stack.nav.controllers.apf` with this repulsion; mode ``subgoals`` (default)
with escape sub-goals on, ``final_goal`` uses the goal as the only sub-goal.

Which point is P_stp (``subgoal_point``, a documented deviation):

- ``node``: the path node itself, as the paper writes. IACO's optimised legs span
  many metres, and F_rep1 grows with d_stp^m while F_att grows only with d_stp, so
  far from a node the repulsion of a narrow gap's edges outweighs the attraction
  and the rover stalls in front of any narrow passage.
- ``lookahead`` (default): the look-ahead point on the segment toward the current
  node, ``lookahead_m`` ahead of the robot's projection
  (:meth:`~stack.nav.controllers.subgoals.SubgoalManager.lookahead`), so d_stp <=
  about lookahead_m and the paper's balance between F_att, F_rep1 and F_rep2 holds
  on every leg, as it does near a node. On the last leg the point reaches the goal
  itself, so F_rep1 -> 0 as d_stp -> 0 there exactly as in the paper.

Default ``lookahead_m`` = 0.5 m (5 L): with it F_rep2 outweighs F_rep1's backward
push from the two edges of a 1 m gap (whose lateral parts cancel), so the rover
passes gaps the global plan leads through. Scan points enter per obstacle
(``repulsion_points``, see the apf module; ``predict_s`` there shifts approaching
points nearer, off by default: it does worse on the dynamic scenario, whose moving
obstacles are the ``yield`` step's below).

Moving obstacles (``moving_obstacles``, this project's "force to command" step; the
paper leaves it open):

- ``yield`` (default): the controller tracks discs across scans and chooses the
  command's speed among candidates along the force direction (and, only when none of
  those is predicted safe, a lane exit or an evasion) by rolling them out against the
  discs' predicted motion (:mod:`stack.nav.controllers.tracking`, settings in
  ``tracking``; the route rollouts follow the look-ahead point and at most
  ``route_nodes`` path nodes). While it yields it reports ``state.waiting``: the
  sub-goal manager's stall clock and the progress checker's window then stand still,
  each for a bounded time (``subgoals.max_hold_s``, ``ProgressCheckerParams.max_wait_s``).
  A unicycle only (``holonomic`` sends the field's command unchanged).
- ``ignore``: the field's command as it is (moving discs are scan points like any).

``yield`` changes a command only while a track is moving, so a run among static
obstacles drives as with ``ignore``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from pydantic import Field

from stack.nav.controllers import ControllerSpec, register
from stack.nav.controllers.apf import (
    FieldParams,
    Mode,
    Points,
    PotentialFieldController,
    _obstacle_terms,
)
from stack.nav.controllers.tracking import ObstacleTracker, SpeedChooser, TrackingParams
from stack.nav.interfaces import Pose2D, ScanData, Velocity, wrap_angle


def improved_repulsive_forces(
    p: Points, obstacles: Points, target: Points, omega: float, d0: float, m: float
) -> tuple[Points, Points]:
    """(F_rep1, F_rep2) summed over the points within d0, per the paper's U_rep'."""
    if obstacles.shape[0] == 0:
        return np.zeros(2), np.zeros(2)
    away, d, k = _obstacle_terms(p, obstacles, d0)
    if d.size == 0:
        return np.zeros(2), np.zeros(2)
    to_goal = target - p
    d_stp = math.hypot(float(to_goal[0]), float(to_goal[1]))
    rep1 = (omega * d_stp**m) * ((k / (d * d)) @ away)
    if d_stp == 0.0:
        return np.asarray(rep1, dtype=np.float64), np.zeros(2)
    rep2 = 0.5 * m * omega * d_stp ** (m - 1.0) * float((k * k).sum()) * (to_goal / d_stp)
    return np.asarray(rep1, dtype=np.float64), np.asarray(rep2, dtype=np.float64)


class IapfParams(FieldParams):
    """IAPF parameters: the shared field settings plus the goal-distance exponent m."""

    mode: Mode = "subgoals"
    goal_distance_exponent: float = Field(default=2.0, ge=0.0)
    subgoal_point: Literal["lookahead", "node"] = "lookahead"
    lookahead_m: float = Field(default=0.5, gt=0.0)
    moving_obstacles: Literal["yield", "ignore"] = "yield"
    tracking: TrackingParams = Field(default_factory=TrackingParams)
    route_nodes: int = Field(default=4, ge=1, le=100)


class IapfController(PotentialFieldController):
    """IAPF: F_att + F_rep1 + F_rep2 toward the current sub-goal."""

    name = "iapf"
    params: IapfParams

    def __init__(self, params: IapfParams | None = None) -> None:
        pr = params or IapfParams()
        self.tracker = ObstacleTracker(pr.tracking)
        self._choose = SpeedChooser(pr.tracking)
        self._route_buf = np.zeros((2 + pr.route_nodes, 2))
        super().__init__(pr)

    def reset(self) -> None:
        super().reset()
        self.tracker.reset()
        self._choose.reset()
        self._v0 = 0.0

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        """One command (apf module); the measured forward speed seeds the yield rollouts."""
        self._v0 = float(velocity.vx)
        return super().compute_command(pose, velocity, scan)

    def _use_tracks(self) -> bool:
        return self.params.moving_obstacles == "yield" and not self.params.holonomic

    def _observe(self, pose: Pose2D, scan: ScanData, t: float, obstacles: Points) -> None:
        if self._use_tracks() and self.clock.new:
            self.tracker.update(scan, pose, t, obstacles)

    def _route(self, pose: Pose2D) -> Points:
        """The polyline the field leads along: robot, escape sub-goal or look-ahead
        point, then the path from the current node on (``route_nodes`` nodes at most)."""
        sg = self.subgoals
        nodes = sg.path[sg.index : sg.index + self.params.route_nodes]
        n = 2 + len(nodes)
        buf = self._route_buf
        buf[0, 0], buf[0, 1] = pose.x, pose.y
        buf[1] = sg.escape_point if sg.escape_point is not None else self.last_field_target
        buf[2:n] = nodes
        return buf[:n]

    def _adjust(self, pose: Pose2D, cmd: Velocity, force: Points, obstacles: Points) -> Velocity:
        """Velocity-obstacle speed choice along the force direction (tracking module, 3)."""
        if not self._use_tracks() or not (force[0] or force[1]):
            return cmd
        tracks = self.tracker.moving()
        if tracks.shape[0] == 0:
            return cmd
        pr = self.params
        err = wrap_angle(math.atan2(float(force[1]), float(force[0])) - pose.yaw)
        choice = self._choose(
            pose, cmd.vx, err, cmd.wz, pr.max_speed_mps, pr.max_yaw_rate_rps, tracks,
            obstacles, pr.robot_radius_m, self._route(pose), self._v0,
        )
        same = choice.offset_rad == 0.0 and abs(choice.speed_mps - cmd.vx) <= 1e-9
        if same and choice.safe:
            return cmd
        self.state = dataclasses.replace(self.state, waiting=True)
        if same:
            return cmd
        if choice.offset_rad == 0.0:
            return Velocity(vx=choice.speed_mps, vy=0.0, wz=cmd.wz)
        e = wrap_angle(err + choice.offset_rad)
        wz = max(-pr.max_yaw_rate_rps, min(pr.max_yaw_rate_rps, pr.heading_gain * e))
        return Velocity(vx=choice.speed_mps, vy=0.0, wz=wz)

    def field_target(self, p: Points, target: Points) -> Points:
        """P_stp: the look-ahead point toward the sub-goal, or the node (``subgoal_point``)."""
        if self.params.subgoal_point == "node":
            return target
        return self.subgoals.lookahead(p, self.params.lookahead_m)

    def repulsion(self, p: Points, target: Points, obstacles: Points) -> Points:
        pr = self.params
        rep1, rep2 = improved_repulsive_forces(
            p,
            obstacles,
            target,
            pr.repulsive_gain,
            pr.influence_range_m,
            pr.goal_distance_exponent,
        )
        return rep1 + rep2


register(
    ControllerSpec(
        name="iapf",
        params=IapfParams,
        factory=IapfController,
        summary="the paper's improved potential field along global-path sub-goals",
    )
)
