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

Bypass (``bypass``, not in the paper; docs/method.md#bypass): an obstacle added after
planning that lies across a leg makes a symmetric local minimum in front of it (the
look-ahead point behind the obstacle, the repulsion straight back), which the escapes
below only leave after a stall, by a wide detour. When a static scan point (the returns
of tracked discs are left out: those are the velocity obstacles' business) lies within
``bypass_block_m`` of the segment
from the robot to the leg's point ``bypass_probe_m`` ahead, or to the look-ahead point,
P_stp is turned, ``lookahead_m`` from the robot, to the smallest turn of the probe
direction (``bypass_step_rad`` steps, at most ``bypass_steps``) whose segment of the
probe's length is ``bypass_clearance_m`` clear (or, with none, clear by the robot's
radius and 2 cm): the virtual-target remedy for APF's minima, the gap nearest the goal
direction as the vector field histogram (Borenstein and Koren 1991) picks it. The side
is the one the scan memory's route round the obstacle takes (the trap escapes' search,
which keeps off obstacles and prefers room) and is kept while it has a way. The bypass
ends when both segments are ``bypass_clearance_m`` clear, and gives up after
``bypass_max_s`` (the escapes then take over). Only on a path with interior nodes:
Table 2 and the traps ([start, goal]) are the trap escapes'.

Moving obstacles (``moving_obstacles``, this project's "force to command" step; the
paper leaves it open):

- ``yield`` (default): the controller tracks discs across scans
  (:mod:`stack.nav.controllers.tracking`, settings in ``tracking``) and splits the
  obstacles in two. The returns within ``track_pad_m`` of a tracked disc leave the
  field (its repulsion and the clearance braking): a field pushed by a disc that moves
  past the rover turns it round the disc, which is how the plain field drives loops.
  The discs are avoided instead with velocity obstacles: the command is the sampled
  velocity of least penalty (closeness to the field's own velocity plus a cost of the
  time to collision; Fiorini and Shiller 1998, van den Berg et al. 2008;
  :mod:`stack.nav.controllers.velocity_obstacle`, settings in ``avoidance``). The
  samples are the field's command slower or stopped, headings at most pi/2 off the
  force direction, and backing straight; the route rollouts follow the look-ahead
  point and at most ``route_nodes`` path nodes. Whenever the sent command is not the
  field's own it reports ``state.waiting``: the sub-goal manager's stall clock and
  the progress checker's window then stand still, each for a bounded time
  (``subgoals.max_hold_s``, ``ProgressCheckerParams.max_wait_s``). A unicycle only
  (``holonomic`` sends the field's command unchanged).
- ``ignore``: the field's command as it is (moving discs are scan points like any).

``yield`` changes nothing while no track moves or has moved, so a run among static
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
from stack.nav.controllers.subgoals import segment_clear
from stack.nav.controllers.tracking import ObstacleTracker, TrackingParams, outside_tracks
from stack.nav.controllers.velocity_obstacle import (
    BACK,
    ROUTE,
    VelocityObstacleChooser,
    VelocityObstacleParams,
)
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
    avoidance: VelocityObstacleParams = Field(default_factory=VelocityObstacleParams)
    route_nodes: int = Field(default=4, ge=1, le=100)
    track_pad_m: float = Field(default=0.1, ge=0.0)
    bypass: bool = True
    bypass_probe_m: float = Field(default=1.5, gt=0.0)
    bypass_block_m: float = Field(default=0.1, ge=0.0)
    bypass_clearance_m: float = Field(default=0.3, gt=0.0)
    bypass_step_rad: float = Field(default=math.pi / 36.0, gt=0.0)
    bypass_steps: int = Field(default=18, ge=1, le=72)
    bypass_max_s: float = Field(default=15.0, gt=0.0)


class IapfController(PotentialFieldController):
    """IAPF: F_att + F_rep1 + F_rep2 toward the current sub-goal."""

    name = "iapf"
    params: IapfParams

    def __init__(self, params: IapfParams | None = None) -> None:
        pr = params or IapfParams()
        self.tracker = ObstacleTracker(pr.tracking)
        self._vo = VelocityObstacleChooser(
            pr.avoidance, pr.max_speed_mps, pr.max_yaw_rate_rps, pr.heading_gain,
            pr.robot_radius_m, pr.heading_lead_s,
            pr.vehicle.min_turn_radius_m if pr.vehicle.shapes else 0.0,
        )
        self._route_buf = np.zeros((2 + pr.route_nodes, 2))
        self._no_tracks = np.zeros((0, 5))
        super().__init__(pr)

    def reset(self) -> None:
        super().reset()
        self.tracker.reset()
        self._vo.reset()
        self._v0 = self._w0 = 0.0
        self._tracks: Points = self._no_tracks
        self._seen: Points | None = None
        self._static: Points = np.zeros((0, 2))
        self.bypass_side = 0.0
        """The side (+1 left of the leg, -1 right, 0 none) of the bypass in use."""
        self._bypass_since = 0.0
        self._bypass_off_until = -math.inf

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity:
        """One command (apf module); the measured forward speed seeds the rollouts."""
        self._v0, self._w0 = float(velocity.vx), float(velocity.wz)
        return super().compute_command(pose, velocity, scan)

    def _use_tracks(self) -> bool:
        return self.params.moving_obstacles == "yield" and not self.params.holonomic

    def _observe(self, pose: Pose2D, scan: ScanData, t: float, obstacles: Points) -> None:
        if not self._use_tracks():  # every point is static (the bypass reads them)
            self._seen, self._static = obstacles, obstacles
            return
        if self.clock.new:
            self.tracker.update(scan, pose, t, obstacles)
        self._tracks = self.tracker.moving()
        self._seen = obstacles
        self._static = outside_tracks(obstacles, self._tracks, self.params.track_pad_m)

    def _static_points(self, obstacles: Points) -> Points:
        """The scan's points without the returns of moving tracks (the velocity obstacles
        take care of those)."""
        if obstacles is self._seen:
            return self._static
        if not self._use_tracks():
            return obstacles
        return outside_tracks(obstacles, self._tracks, self.params.track_pad_m)

    def _repulsion_points(self, p: Points, obstacles: Points) -> Points:
        return super()._repulsion_points(p, self._static_points(obstacles))

    def _brake(self, pose: Pose2D, cmd: Velocity, obstacles: Points) -> Velocity:
        return super()._brake(pose, cmd, self._static_points(obstacles))

    def _bypass_start_side(self, p: Points, d: Points) -> float:
        """+1 (left of the probe direction d) or -1: the side of the shortest route on
        the scan memory round what blocks the leg (the trap escapes' search, which keeps
        off obstacles and prefers room: escape module); without one, the side of the
        path's leg the robot is on."""
        sg = self.subgoals
        plan = sg.plan(p) if sg.params.escape and sg.params.trap.enabled else None
        if plan is not None and len(plan.route) > 1:
            rel = plan.route - p
            far = np.flatnonzero(np.hypot(*rel.T) >= self.params.bypass_probe_m)
            q = rel[int(far[0])] if far.size else rel[-1]
            cross = float(d[0] * q[1] - d[1] * q[0])
            if abs(cross) > 1e-9:
                return 1.0 if cross > 0.0 else -1.0
        a, b = sg.path[max(sg.index - 1, 0)], sg.path[sg.index]
        lean = float((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]))
        return 1.0 if lean >= 0.0 else -1.0

    def _first_clear(self, p: Points, base: float, side: float, dist: float, near: Points,
                     clearance: float) -> int | None:
        """The fewest ``bypass_step_rad`` steps to ``side`` of the heading ``base`` whose
        segment of length ``dist`` from p is ``clearance`` clear of ``near``, or None."""
        pr = self.params
        for k in range(1, pr.bypass_steps + 1):
            ang = base + side * k * pr.bypass_step_rad
            end = np.array([p[0] + dist * math.cos(ang), p[1] + dist * math.sin(ang)])
            if segment_clear(p, end, near, clearance):
                return k
        return None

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

    def _field_speed(self, pose: Pose2D) -> float:
        """The speed the field asks for along its force (apf module)."""
        pr = self.params
        speed = min(pr.max_speed_mps, pr.step_m / pr.control_period_s)
        end = self.subgoals.goal
        goal_dist = math.hypot(end[0] - pose.x, end[1] - pose.y)
        if goal_dist < pr.goal_slowdown_m:
            speed = min(speed, pr.goal_slowdown_gain * goal_dist)
        return speed

    def _adjust(self, pose: Pose2D, cmd: Velocity, force: Points, obstacles: Points) -> Velocity:
        """The velocity-obstacle choice among the moving tracks (velocity_obstacle module)."""
        if not self._use_tracks() or not (force[0] or force[1]):
            return cmd
        if self._tracks.shape[0] == 0:
            self._vo.reset()
            return cmd
        pr = self.params
        heading = math.atan2(float(force[1]), float(force[0]))
        v_field = self._field_speed(pose)
        ch = self._vo(pose, self._v0, v_field, heading, self._tracks,
                      self._static_points(obstacles), self._route(pose), self._w0)
        if ch.kind == ROUTE and ch.speed_mps == v_field:
            if not ch.free:
                self.state = dataclasses.replace(self.state, waiting=True)
            return cmd
        self.state = dataclasses.replace(self.state, waiting=True)
        if ch.kind == ROUTE:
            k = ch.speed_mps / v_field if v_field > 0.0 else 0.0
            return Velocity(vx=cmd.vx * k, vy=0.0, wz=cmd.wz)
        if ch.kind == BACK and ch.offset_rad == 0.0:  # straight back
            return Velocity(vx=ch.speed_mps, vy=0.0, wz=0.0)
        e = wrap_angle(heading + ch.offset_rad - pose.yaw - self._w0 * pr.heading_lead_s)
        wz = max(-pr.max_yaw_rate_rps, min(pr.max_yaw_rate_rps, pr.heading_gain * e))
        return Velocity(vx=ch.speed_mps, vy=0.0, wz=wz)

    def field_target(self, p: Points, target: Points) -> Points:
        """P_stp: the look-ahead point toward the sub-goal, or the node (``subgoal_point``),
        turned past an obstacle across the leg (``bypass``, module doc)."""
        pr = self.params
        if pr.subgoal_point == "node":
            return target
        ahead = self.subgoals.lookahead(p, pr.lookahead_m)
        return self._bypass(p, ahead) if pr.bypass else ahead

    def _bypass(self, p: Points, ahead: Points) -> Points:
        """The look-ahead point turned toward the smallest free turn of the probe
        direction when a static obstacle lies across the leg ahead (module doc)."""
        pr, sg = self.params, self.subgoals
        t = self.clock.t
        if sg.escape_point is not None or len(sg.path) <= 2 or t < self._bypass_off_until:
            self.bypass_side = 0.0
            return ahead
        if self.bypass_side != 0.0 and t - self._bypass_since > pr.bypass_max_s:
            # no way round found in time: the stall and escape machinery takes over
            self.bypass_side = 0.0
            self._bypass_off_until = t + pr.bypass_max_s
            return ahead
        pts = self._static
        probe = sg.lookahead(p, pr.bypass_probe_m)
        d = probe - p
        dist = math.hypot(float(d[0]), float(d[1]))
        if pts.shape[0] == 0 or dist < pr.lookahead_m:
            self.bypass_side = 0.0
            return ahead
        near = pts[np.hypot(*(pts - p).T) <= dist + pr.bypass_clearance_m]
        if self.bypass_side == 0.0 and segment_clear(p, probe, near, pr.bypass_block_m) and (
            segment_clear(p, ahead, near, pr.bypass_block_m)
        ):
            return ahead
        if segment_clear(p, probe, near, pr.bypass_clearance_m) and (
            segment_clear(p, ahead, near, pr.bypass_clearance_m)
        ):
            self.bypass_side = 0.0
            return ahead
        base = math.atan2(float(d[1]), float(d[0]))
        tight = min(pr.bypass_clearance_m, pr.robot_radius_m + 0.02)
        for clearance in (pr.bypass_clearance_m, tight):
            turns = {side: self._first_clear(p, base, side, dist, near, clearance)
                     for side in (1.0, -1.0)}
            side = self.bypass_side
            if side == 0.0:  # a new bypass: the side the memory's route takes
                side = self._bypass_start_side(p, d)
            mine, other = turns[side], turns[-side]
            if mine is None and other is not None:  # this side has no way: the other
                side, mine = -side, other
            if mine is not None:
                if self.bypass_side == 0.0:
                    self._bypass_since = t
                self.bypass_side = side
                ang = base + side * mine * pr.bypass_step_rad
                return np.array([p[0] + pr.lookahead_m * math.cos(ang),
                                 p[1] + pr.lookahead_m * math.sin(ang)])
        return ahead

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
