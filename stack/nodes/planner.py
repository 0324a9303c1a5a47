"""Global planner node: map (latched) + odometry + goal -> path (latched).

Plans with any registered global planner by name (``none``: the straight line from
the robot to the goal) on the received map, from the robot's cell to the goal's cell,
when a new goal arrives or the controller publishes ``path/blocked``. Planning
failures (StartOccupied, GoalOccupied, OutOfBounds, NoPathFound, PlannerTimedOut)
are reported in ``node/status`` (state ``degraded``, message naming the failure,
counter ``plan_failures``), never as an empty path and never by crashing. With a
``scenario``, the planner's name, parameters and seed default to the file's; plan n
of a run (0, 1, ...) uses ``seed + n`` so replans differ yet a run reproduces.
"""

from __future__ import annotations

import logging
import math
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from pydantic import Field, field_validator

from robot_sim.sections import NO_PLANNER
from stack.errors import AntfieldError, ConfigError, PlanningError
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages.convert import grid_map_of, path_from, path_from_plan
from stack.messages.topics import GOAL, MAP, ODOM, PATH, PATH_BLOCKED
from stack.nav.grid import GridMap
from stack.nav.interfaces import Deadline
from stack.nav.planners import get_planner, make_params, run_planner
from stack.nodes.base import Node, NodeParams, run_node
from stack.transport.bus import BaseBus

log = logging.getLogger("stack.nodes")


class PlannerNodeParams(NodeParams):
    """Which planner, its parameters and seed; or a scenario file to take them from."""

    planner: str = Field(default="iaco", description="registered global planner, or 'none'")
    params: dict[str, Any] = Field(default_factory=dict, description="the planner's parameters")
    seed: int | None = Field(default=0, ge=0, description="seed of stochastic planners")
    scenario: str | None = Field(
        default=None, description="scenario YAML: planner, params and seed default to its own"
    )
    timeout_s: float = Field(default=30.0, gt=0.0, description="planning budget (wall s)")
    rate_hz: float = Field(
        default=1.0, gt=0.0,
        description="timer ticks per second; map, goal, path/blocked and the first odometry "
                    "tick it at once",
    )
    replan_on_blocked: bool = True

    @field_validator("planner")
    @classmethod
    def _known(cls, v: str) -> str:
        if v != NO_PLANNER:
            try:
                get_planner(v)
            except AntfieldError as err:
                raise ValueError(f"{err} (or {NO_PLANNER!r})") from None
        return v


def resolve_planner_params(p: PlannerNodeParams) -> tuple[str, dict[str, Any], int | None]:
    """(name, params, seed): explicit parameters first, then the scenario's."""
    name, params, seed = p.planner, dict(p.params), p.seed
    if p.scenario is not None:
        spec = load_scenario(p.scenario).spec
        if spec is not None:
            given = p.model_fields_set
            if "planner" not in given:
                name = spec.planner.name
                if "params" not in given:
                    params = dict(spec.planner.params)
            if "seed" not in given:
                seed = spec.sim.seed
    if name != NO_PLANNER:
        make_params(name, params)
    elif params:
        raise ConfigError(f"planner {NO_PLANNER!r} takes no parameters")
    return name, params, seed


class PlannerNode(Node[PlannerNodeParams]):
    """map + odometry + goal -> global path, with any registered planner (see module doc)."""

    TYPE = "planner"
    PARAMS = PlannerNodeParams
    PUBLISHES = ("path", "node/status")
    SUBSCRIBES = ("map", "odom", "goal", "path/blocked", "clock")

    def __init__(self, bus: BaseBus, params: PlannerNodeParams, **kw: Any) -> None:
        super().__init__(bus, params, **kw)
        self.planner, self.planner_params, self.seed = resolve_planner_params(params)
        self.grid: GridMap | None = None
        self._map_stamp: int | None = None
        self._planned_goal: tuple[int, float, float] | None = None
        self._blocked_seen = 0
        self.plan_id = 0
        self.last_path: af.GlobalPath | None = None
        self.last_error: PlanningError | None = None

    @property
    def rate_hz(self) -> float:
        return self.params.rate_hz

    def warm_up(self) -> None:
        """Plan once on a small free grid: a planner's first call loads its compiled
        kernels (about 0.4 s for IACO), which would otherwise delay the first path."""
        if self.planner == NO_PLANNER:
            return
        grid = GridMap(np.zeros((6, 6), dtype=bool), cell_m=1.0, name="warm-up")
        try:
            run_planner(self.planner, grid, (0, 0), (5, 5), params=self.planner_params,
                        seed=0, cancel=Deadline(2.0))
        except PlanningError as err:  # a warm-up that fails costs nothing but its time
            log.debug("planner warm-up: %s", err)

    def setup(self) -> None:
        self.map = self.keep_latest(MAP, on_sample=lambda s: self.trigger())
        self.odom = self.keep_latest(ODOM, on_sample=self._on_odom)
        self.goal = self.keep_latest(GOAL, on_sample=lambda s: self.trigger())
        self.blocked = self.keep_latest(PATH_BLOCKED, on_sample=lambda s: self.trigger())
        self.set_state("running", "waiting for map, odometry and goal")

    def _on_odom(self, sample: Any) -> None:
        if self.odom.count == 1:  # a goal that came first waits for it
            self.trigger()

    def _update_grid(self) -> None:
        sample = self.map.sample
        if sample is None or sample.msg.stamp_ns == self._map_stamp:
            return
        self._map_stamp = sample.msg.stamp_ns
        try:
            self.grid = grid_map_of(sample.msg)
        except ConfigError as err:
            self.count("bad_maps")
            self.set_state("degraded", f"unusable map: {err}")

    def tick(self, now_ns: int) -> None:
        self._update_grid()
        goal, odom = self.goal.msg, self.odom.msg
        if goal is None or odom is None or (self.grid is None and self.planner != NO_PLANNER):
            return
        key = (goal.goal_id, goal.x, goal.y)
        blocked = (
            self.params.replan_on_blocked
            and self.blocked.count > self._blocked_seen
            and self.blocked.msg is not None
            and self.blocked.msg.plan_id == self.plan_id
            and self.last_path is not None
        )
        self._blocked_seen = self.blocked.count
        if key == self._planned_goal and not blocked:
            return
        if blocked:
            self.count("replans")
        self._planned_goal = key
        self.plan(goal, odom, now_ns)

    def plan(self, goal: af.Goal, odom: af.Odometry, now_ns: int) -> af.GlobalPath | None:
        """Plan from the odometry pose to the goal and publish the path; a typed failure
        is reported in the node status and returned as None."""
        plan_id = self.plan_id + 1 if self.last_path is not None else self.plan_id
        seed = None if self.seed is None else self.seed + plan_id
        try:
            if self.planner == NO_PLANNER:
                pts = np.array([[odom.pose.x, odom.pose.y], [goal.x, goal.y]])
                msg = path_from(pts, now_ns, planner=NO_PLANNER, plan_id=plan_id,
                                goal_id=goal.goal_id)
            else:
                assert self.grid is not None
                start = self.grid.cell_at(odom.pose.x, odom.pose.y)
                target = self.grid.cell_at(goal.x, goal.y)
                result = run_planner(
                    self.planner, self.grid, start, target, params=self.planner_params,
                    seed=seed, cancel=Deadline(self.params.timeout_s),
                )
                msg = path_from_plan(result, now_ns, plan_id=plan_id, goal_id=goal.goal_id)
        except PlanningError as err:
            self.last_error = err
            self.count("plan_failures")
            self.set_state("degraded", f"{type(err).__name__}: {err}")
            return None
        self.last_error = None
        self.plan_id = plan_id
        self.last_path = msg
        self.publish(PATH, msg)
        self.count("plans")
        length = "" if not math.isfinite(msg.length_m) else f", {msg.length_m:.2f} m"
        self.set_state(
            "running",
            f"plan {plan_id} for goal {goal.goal_id}: {len(msg.points)} points{length} "
            f"in {msg.elapsed_s * 1e3:.0f} ms ({msg.planner})",
        )
        return msg


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """Run the node (``python -m`` and ``antfield node``); 2 on a configuration error."""
    return run_node(PlannerNode, argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
