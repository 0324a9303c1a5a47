"""Rover node (direct mode): velocity commands -> rover kinematics -> odometry (+ tf).

Steps :func:`robot_sim.rover.step_state` at a fixed step of ``1 / rate_hz`` node
seconds (several steps when a tick came late, at most ``max_catch_up_steps``) under
the newest command, and publishes ``odom`` and ``tf`` after each tick. When no
command has arrived for ``cmd_timeout_s`` of node time the rover stops: its velocity
is set to zero at once (a failsafe brake, not a deceleration), and it stays stopped
until the next command. The start pose is ``start`` or the scenario's start cell,
facing ``start_yaw_rad`` (default: the goal).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from typing import Any

from pydantic import Field

from robot_sim.rover import RoverLimits, RoverState, step_state
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages.convert import frame_transform, odometry_from, velocity_of
from stack.messages.topics import CMD_VEL, ODOM, TF
from stack.nav.interfaces import Pose2D, Velocity
from stack.nodes.base import Node, NodeParams, run_node
from stack.transport.bus import BaseBus


class RoverNodeParams(NodeParams):
    """Limits, rate, command timeout and start pose."""

    limits: RoverLimits | None = Field(default=None, description="default: the scenario's")
    rate_hz: float = Field(default=50.0, gt=0.0, le=2000.0, description="integration rate")
    cmd_timeout_s: float = Field(default=0.5, gt=0.0, description="stop without commands")
    start: tuple[float, float] | None = Field(default=None, description="start [x, y] (m)")
    start_yaw_rad: float | None = Field(default=None, description="default: face the goal")
    scenario: str | None = Field(default=None, description="scenario YAML for start and limits")
    publish_tf: bool = True
    max_catch_up_steps: int = Field(default=10, ge=1)
    frame_id: str = "map"
    child_frame_id: str = "base_link"


def start_state(p: RoverNodeParams) -> tuple[RoverState, RoverLimits]:
    """The initial state and limits: explicit parameters first, then the scenario's."""
    limits = p.limits
    x, y, yaw = 0.0, 0.0, p.start_yaw_rad
    if p.scenario is not None:
        sc = load_scenario(p.scenario)
        x, y = sc.grid.centre(sc.start)
        gx, gy = sc.grid.centre(sc.goal)
        if sc.spec is not None:
            limits = limits or sc.spec.rover
            if yaw is None:
                yaw = sc.spec.sim.start_yaw_rad
        if yaw is None:
            yaw = math.atan2(gy - y, gx - x)
    if p.start is not None:
        x, y = p.start
    return RoverState(Pose2D(x, y, yaw or 0.0), Velocity(), 0.0), limits or RoverLimits()


class RoverNode(Node[RoverNodeParams]):
    """Direct-mode rover: cmd_vel -> kinematics -> odom and tf; stops without commands."""

    TYPE = "rover"
    PARAMS = RoverNodeParams
    PUBLISHES = ("odom", "tf", "node/status")
    SUBSCRIBES = ("cmd_vel", "clock")

    def __init__(self, bus: BaseBus, params: RoverNodeParams, **kw: Any) -> None:
        super().__init__(bus, params, **kw)
        self.rover, self.limits = start_state(params)
        self.dt = 1.0 / params.rate_hz
        self._last_ns: int | None = None
        self.timed_out = True

    @property
    def rate_hz(self) -> float:
        return self.params.rate_hz

    def setup(self) -> None:
        self.cmd = self.keep_latest(CMD_VEL)

    def command(self, now_ns: int) -> Velocity:
        """The newest command, or zero (and a stop) once it is older than the timeout."""
        sample = self.cmd.sample
        timeout_ns = round(self.params.cmd_timeout_s * 1e9)
        if sample is None or now_ns - self.cmd.received_ns > timeout_ns:
            if not self.timed_out:
                self.timed_out = True
                self.count("cmd_timeouts")
                self.set_state("running", "stopped: no command")
            if self.rover.velocity != Velocity():
                self.rover = RoverState(self.rover.pose, Velocity(), self.rover.t)
            return Velocity()
        if self.timed_out:
            self.timed_out = False
            self.set_state("running", "driving")
        return velocity_of(sample.msg)

    def tick(self, now_ns: int) -> None:
        cmd = self.command(now_ns)
        dt_ns = round(self.dt * 1e9)
        if self._last_ns is None:
            self._last_ns = now_ns - dt_ns
        steps = max(0, (now_ns - self._last_ns + dt_ns // 10) // dt_ns)
        if steps > self.params.max_catch_up_steps:
            self.count("skipped_steps", steps - self.params.max_catch_up_steps)
            self._last_ns = now_ns - self.params.max_catch_up_steps * dt_ns
            steps = self.params.max_catch_up_steps
        self._last_ns += steps * dt_ns
        for _ in range(steps):
            if self.timed_out:
                self.rover = RoverState(self.rover.pose, Velocity(), self.rover.t + self.dt)
            else:
                self.rover = step_state(self.rover, cmd, self.dt, self.limits)
        self.publish_odometry(now_ns)

    def publish_odometry(self, now_ns: int) -> None:
        p = self.params
        pose, vel = self.rover.pose, self.rover.velocity
        self.publish(
            ODOM,
            odometry_from(pose, vel, now_ns, frame_id=p.frame_id, child_frame_id=p.child_frame_id),
        )
        if p.publish_tf:
            self.publish(
                TF, frame_transform(pose, now_ns, parent=p.frame_id, child=p.child_frame_id)
            )

    def odometry(self) -> af.Odometry:
        return odometry_from(self.rover.pose, self.rover.velocity, max(self.now_ns(), 0))


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """Run the node (``python -m`` and ``antfield node``); 2 on a configuration error."""
    return run_node(RoverNode, argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
