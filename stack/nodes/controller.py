"""Controller node: path + scan + odometry -> velocity command at a fixed rate.

Hosts any registered local planner (:func:`stack.nav.controllers.make_controller`),
built fresh for every new path as :func:`robot_sim.sim.simulate` builds one per run:
``control_period_s`` is the node's period, the speed and acceleration limits come
from ``rover`` and ``mode`` is ``subgoals`` unless the path is the planner-less
straight line. Each tick is one tick of the same
:class:`~stack.nav.controllers.drive.Driver` the one-process loop drives with: the
progress check on the pose the last command reached, the goal check (the goal message's
tolerance unless ``goal_tolerance_m`` is set), then ``compute_command`` on the newest
scan and odometry; times are seconds since the mission started driving. With ``sync_to_scan`` a new
scan ticks at once, taking the nearest slot of the node's fixed-rate grid, which locks
onto the scans' phase, and a slot where a scan is expected waits up to a quarter
period for it (:meth:`stack.nodes.base.Node.spin`). So a command answers a scan within one
compute time and the period stays regular. Inputs are handled on the node thread
(``direct_inputs``): the scan goes from the Zenoh callback to the tick in one hand-off.

``vehicle/limits`` (latched, optional: the vehicle bridge publishes it from the
vehicle's parameters; the direct rover graph has none and drives exactly as without
it): when the vehicle cannot pivot (a car-like rover), every command is shaped into one
it can follow (:mod:`stack.nav.controllers.feasible`, docs/method.md#feasible-commands):
a turn gets at least the creep speed, a goal inside the turning circle a three-point
turn, and with ``yaw_rate_cap: radius`` the yaw rate is capped at ``|v| / R_min``. The
default, ``asked``, leaves the yaw rate as the planner asked: against ArduPilot Rover's
stock SITL car the cap made its low-speed rate controller steer far less than full lock
(wide turns, collisions), the asked rate drove the dynamic scenario without.
A local planner whose parameters take the limits (``vehicle``: APF, IAPF) is built with
them and shapes its own commands before braking; any other (DWA), or one built before
the limits arrived, has its commands shaped by the node. ``cmd_shaped`` in node/status
counts the commands the rule changed.

``mission/status`` carries the state (idle, planning, driving, reached, failed), the
distance remaining along the path and the outcome. On reached or failure the node
commands zero at its rate. A stall (LocalMinimum, NoProgress) or NoValidCommand first
asks the planner for a new path on ``path/blocked``, up to ``max_replans`` times per
goal; then the mission fails. Inputs older than ``input_timeout_s`` of node time make
it command zero until they come back.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator

from robot_sim.rover import RoverLimits
from robot_sim.sections import NO_PLANNER, local_planner_params
from stack.errors import AntfieldError, MapFormatError
from stack.maps.scenario import parse_scenario_spec
from stack.messages import antfield as af
from stack.messages.convert import command_from, path_points, pose_of, scan_data_of, velocity_of
from stack.messages.topics import (
    CMD_VEL,
    GOAL,
    MISSION_STATUS,
    ODOM,
    PATH,
    PATH_BLOCKED,
    SCAN,
    VEHICLE_LIMITS,
)
from stack.nav.controllers import Controller, get_controller, make_controller
from stack.nav.controllers.apf import MAX_HEADING_LEAD_S
from stack.nav.controllers.checkers import GoalCheckerParams, ProgressCheckerParams
from stack.nav.controllers.drive import Driver, DriveTick
from stack.nav.controllers.feasible import (
    SteeringLimits,
    cap_yaw_rate,
    heading_lead_s,
    shape_command,
)
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from stack.nodes.base import Node, NodeParams, log, run_node
from stack.nodes.scheduling import PhaseLocked, Scheduler
from stack.transport.bus import BaseBus

ZERO = Velocity()


class Timings:
    """The last ``keep`` values of named wall-time measurements (microseconds)."""

    def __init__(self, keep: int = 2000) -> None:
        self.keep = keep
        self._values: dict[str, deque[float]] = {}

    def add(self, name: str, value_us: float) -> None:
        values = self._values.get(name)
        if values is None:
            values = self._values[name] = deque(maxlen=self.keep)
        values.append(value_us)

    def values(self, name: str) -> list[float]:
        return list(self._values.get(name, ()))

    def counters(self) -> dict[str, int]:
        """``NAME_us.p50``, ``.p99`` and ``.max`` of every measurement."""
        out: dict[str, int] = {}
        for name, values in list(self._values.items()):
            if values:
                arr = np.fromiter(values, dtype=np.float64)
                p50, p99 = np.percentile(arr, (50, 99))
                out[f"{name}_us.p50"] = round(p50)
                out[f"{name}_us.p99"] = round(p99)
                out[f"{name}_us.max"] = round(arr.max())
        return out


class ControllerNodeParams(NodeParams):
    """Which local planner, its parameters, the rate and the checks."""

    controller: str = Field(default="iapf", description="registered local planner")
    params: dict[str, Any] = Field(default_factory=dict, description="its parameters")
    rate_hz: float = Field(default=20.0, gt=0.0, le=1000.0, description="command rate")
    sync_to_scan: bool = Field(default=True, description="tick at once on every new scan")
    rover: RoverLimits | None = Field(default=None, description="limits passed to the planner")
    goal_tolerance_m: float | None = Field(default=None, gt=0.0)
    progress: ProgressCheckerParams = Field(default_factory=ProgressCheckerParams)
    scan_range_max_m: float = Field(default=8.0, gt=0.0, description="the LiDAR's range_max")
    scan_range_min_m: float = Field(default=0.05, ge=0.0)
    input_timeout_s: float = Field(default=0.5, gt=0.0, description="stale scan/odom (node s)")
    max_replans: int = Field(default=0, ge=0, description="path/blocked requests per goal")
    status_rate_hz: float = Field(default=5.0, gt=0.0, description="mission/status rate")
    creep_speed_m_s: float = Field(
        default=0.2, gt=0.0, description="a vehicle that cannot pivot drives a turn asked "
        "with less speed at this speed (vehicle/limits)")
    three_point_turns: bool = Field(
        default=True, description="a vehicle that cannot pivot backs up from a goal inside "
        "its turning circle (vehicle/limits)")
    yaw_rate_cap: Literal["radius", "asked"] = Field(
        default="asked", description="a vehicle that cannot pivot: asked = the creep and "
        "three-point rules, the yaw rate as the planner asked (ArduPilot Rover under-steers "
        "a car at low speed: stack/nav/controllers/feasible.py); radius = also |w| <= |v| / "
        "R_min (the bicycle model)")
    scenario: str | None = Field(
        default=None,
        description="scenario YAML: controller, params, rover, LiDAR range and goal tolerance "
        "default to its own",
    )

    @field_validator("controller")
    @classmethod
    def _known(cls, v: str) -> str:
        try:
            get_controller(v)
        except AntfieldError as err:
            raise ValueError(str(err)) from None
        return v


def resolve_params(p: ControllerNodeParams) -> ControllerNodeParams:
    """Fill what was not given explicitly from the scenario file."""
    if p.scenario is None:
        return p
    path = Path(p.scenario)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFormatError(path, "no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise MapFormatError(path, f"cannot read: {err}") from err
    spec = parse_scenario_spec(text, path)  # the spec only: the node never needs the grid
    given = p.model_fields_set
    update: dict[str, Any] = {}
    if "controller" not in given:
        update["controller"] = spec.controller.name
        if "params" not in given:
            update["params"] = {
                k: v for k, v in spec.controller.params.items() if k != "control_period_s"
            }
    if "rover" not in given:
        update["rover"] = spec.rover
    if "goal_tolerance_m" not in given:
        update["goal_tolerance_m"] = spec.sim.goal_tolerance_m
    if "scan_range_max_m" not in given:
        update["scan_range_max_m"] = spec.lidar.range_max_m
    if "scan_range_min_m" not in given:
        update["scan_range_min_m"] = spec.lidar.range_min_m
    return p.model_copy(update=update)


def steering_limits(params: ControllerNodeParams, msg: af.VehicleLimits) -> SteeringLimits:
    """What the feasibility rule needs of a ``vehicle/limits`` message, with the node's
    creep speed and three-point-turn setting."""
    return SteeringLimits(
        steering=msg.steering,
        can_pivot=msg.can_pivot,
        min_turn_radius_m=msg.min_turn_radius_m or 0.0,
        max_speed_mps=msg.max_speed_m_s,
        max_yaw_rate_rps=msg.max_yaw_rate_rad_s,
        creep_speed_mps=params.creep_speed_m_s,
        three_point_turns=params.three_point_turns,
        yaw_rate_cap=params.yaw_rate_cap,
        max_yaw_accel_rps2=msg.max_yaw_accel_rad_s2,
        latency_s=msg.latency_s or 0.0,
    )


def takes_vehicle_limits(params: ControllerNodeParams) -> bool:
    """Whether the local planner shapes its own commands (its parameters take
    ``vehicle``) and none were given explicitly."""
    fields = get_controller(params.controller).params.model_fields
    return "vehicle" in fields and "vehicle" not in params.params


def build_controller(
    params: ControllerNodeParams, *, straight: bool = False,
    vehicle: SteeringLimits | None = None,
) -> Controller:
    """The node's local planner for one path, from resolved params (:func:`resolve_params`):
    ``control_period_s`` is ``1 / rate_hz``, the speed and acceleration limits come from
    ``rover``, ``mode`` is ``subgoals`` unless the path is the planner-less straight line
    (``straight``); explicit ``params`` win. ``vehicle``: the limits of a vehicle that
    cannot pivot, for a planner that takes them (:func:`takes_vehicle_limits`), and the
    lag of any vehicle's turning, as the planner's heading lead unless ``params`` set it
    (:func:`~stack.nav.controllers.feasible.heading_lead_s`). Pure: the node and the
    offline re-drive build theirs with this one function."""
    given = params.params
    if vehicle is not None and vehicle.shapes and takes_vehicle_limits(params):
        given = {**given, "vehicle": vehicle}
    local = local_planner_params(
        params.controller, given, period_s=1.0 / params.rate_hz, rover=params.rover,
        subgoals=not straight,
    )
    if vehicle is not None and "heading_lead_s" not in given:
        local = with_heading_lead(local, vehicle)
    return make_controller(params.controller, local)


def with_heading_lead(local: Any, vehicle: SteeringLimits) -> Any:
    """``local`` (a local planner's parameters) with the heading lead of ``vehicle``'s
    turning lag, when the planner has a heading lead (APF, IAPF); else ``local``."""
    if "heading_lead_s" not in type(local).model_fields:
        return local
    lead = heading_lead_s(vehicle, local.max_yaw_rate_rps)
    return local.model_copy(update={"heading_lead_s": min(lead, MAX_HEADING_LEAD_S)})


def build_driver(params: ControllerNodeParams, path: af.GlobalPath, goal: af.Goal, *,
                 vehicle: SteeringLimits | None = None) -> Driver:
    """The :class:`~stack.nav.controllers.drive.Driver` of one path: a fresh controller
    (:func:`build_controller`, with ``vehicle``'s limits) on the path's points with the goal
    appended, the goal's tolerance unless ``goal_tolerance_m`` is set, the node's progress
    checker."""
    tolerance = params.goal_tolerance_m or goal.tolerance_m
    if vehicle is not None:  # a forward arc passing within the tolerance reaches the goal
        vehicle = vehicle.model_copy(update={"reach_margin_m": tolerance})
    return Driver(
        build_controller(params, straight=path.planner == NO_PLANNER, vehicle=vehicle),
        route_of(path, goal),
        goal=GoalCheckerParams(tolerance_m=tolerance),
        progress=params.progress,
    )


def route_of(path: af.GlobalPath, goal: af.Goal) -> npt.NDArray[np.float64]:
    """The path's points with the goal appended when the path does not end there."""
    pts = path_points(path)
    goal_xy = np.array([goal.x, goal.y])
    if len(pts) == 0 or not np.allclose(pts[-1], goal_xy, atol=1e-9):
        pts = np.vstack([pts.reshape(-1, 2), goal_xy])
    return pts


def feasible_command(cmd: Velocity, steering: SteeringLimits | None, controller: Any, *,
                     planner_shapes: bool, last_vx: float) -> tuple[Velocity, bool, float]:
    """(``cmd`` as a vehicle that cannot pivot can follow it, whether the rule changed it,
    the speed the next call takes as ``last_vx``) (module doc): the local planner
    ``controller`` shaped it already when it was built with the limits
    (``planner_shapes``), else it is shaped here. A vehicle that pivots (``steering``
    None) and the zero command pass unchanged. What the node and the re-drive run."""
    if steering is None or cmd is ZERO:
        return cmd, False, last_vx
    if planner_shapes:
        out = cap_yaw_rate(cmd, steering)  # a no-op on the planner's own shaping
        shaped = out is not cmd or bool(getattr(controller, "last_shaped", False))
        return out, shaped, out.vx
    out = shape_command(cmd, steering, last_vx=last_vx)
    return out, out is not cmd, out.vx


def drive_tick(params: ControllerNodeParams, driver: Driver, odom: af.Odometry, scan: Any,
               mission_t_s: float) -> DriveTick:
    """One tick of ``driver`` on the newest odometry and scan messages at ``mission_t_s``
    (seconds since the mission started driving): what the node and the re-drive run."""
    data = scan_data_of(
        scan, range_max=params.scan_range_max_m, range_min=params.scan_range_min_m
    )
    return driver.tick(pose_of(odom), velocity_of(odom), data, mission_t_s)


class ControllerNode(Node[ControllerNodeParams]):
    """path + scan + odometry -> velocity command at a fixed rate; mission status."""

    TYPE = "controller"
    PARAMS = ControllerNodeParams
    PUBLISHES = ("cmd_vel", "mission/status", "path/blocked", "node/status")
    SUBSCRIBES = ("path", "scan", "odom", "goal", "vehicle/limits", "clock")
    direct_inputs = True

    def make_scheduler(self, period_ns: int) -> Scheduler:
        """A grid locked onto the scans: each scan ticks within one compute time of its
        arrival, and the commands keep a regular period."""
        return PhaseLocked(period_ns, self.counters, gap=0.5, hold=0.25, gain=0.25)

    def __init__(self, bus: BaseBus, params: ControllerNodeParams, **kw: Any) -> None:
        super().__init__(bus, resolve_params(params), **kw)
        self.period_s = 1.0 / self.params.rate_hz
        self.make_local_planner(straight=False)  # fail at start on bad parameters
        self.controller: Controller | None = None
        self.route: npt.NDArray[np.float64] | None = None
        self.path_key: tuple[int, int, int] | None = None
        self.mission: af.MissionState = "idle"
        self._yielding = False
        self.outcome: str | None = None
        self.reason = ""
        self.goal_key: tuple[int, float, float] | None = None
        self.replans = 0
        self.driver: Driver | None = None
        self.vehicle: SteeringLimits | None = None
        """The vehicle's limits from ``vehicle/limits`` (its turning lag, and its turn
        radius when it cannot pivot)."""
        self.steering: SteeringLimits | None = None
        """:attr:`vehicle` when it cannot pivot: the commands are shaped."""
        self._driver_shapes = False
        """Whether the current driver's local planner was built with :attr:`steering`."""
        self._last_vx = 0.0
        self._status_due = 0
        self._mission_start_ns: int | None = None
        self._last_tick_wall: float | None = None
        self._last_tick_ns: int | None = None
        self._scan_wall: float | None = None
        self.timings = Timings()
        """Wall microseconds, reported in node/status as ``NAME_us.p50/p99/max``: ``period``
        between ticks, ``jitter_node`` and ``jitter_wall`` (a period's deviation from
        ``1 / rate_hz`` in node time, and in wall time times the clock's rate),
        ``scan_to_cmd`` (scan handed to the node -> command published), ``scan_queue``
        (Zenoh callback -> node callback: the hand-off and the decode), ``wake`` (node
        callback -> tick start) and ``tick`` (one tick's work)."""

    @property
    def rate_hz(self) -> float:
        return self.params.rate_hz

    def make_local_planner(self, *, straight: bool) -> Controller:
        """A fresh local planner with the node's period and the rover's limits."""
        return build_controller(self.params, straight=straight)

    def warm_up(self) -> None:
        """Two commands of a throwaway local planner on a made-up path and scan: its
        compiled kernels load (or compile) now, not on the mission's first tick."""
        try:
            c = self.make_local_planner(straight=False)
            c.set_path(np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 1.0]]))
            c.reset()
            beams = 360
            ranges = np.full(beams, np.inf, dtype=np.float32)
            ranges[40:60] = 1.5
            ranges[200:230] = 3.0
            ranges.setflags(write=False)
            scan = ScanData(ranges=ranges, angle_min=-math.pi, angle_increment=2 * math.pi / beams,
                            range_max=self.params.scan_range_max_m,
                            range_min=self.params.scan_range_min_m)
            c.compute_command(Pose2D(0.0, 0.0, 0.0), ZERO, scan)
            c.compute_command(Pose2D(0.05, 0.0, 0.0), Velocity(0.2), scan)
        except Exception as err:  # a warm-up that fails costs nothing but its time
            log.debug("controller warm-up: %s", err)

    def setup(self) -> None:
        self.path = self.keep_latest(PATH)
        self.goal = self.keep_latest(GOAL)
        self.odom = self.keep_latest(ODOM)
        self.scan = self.keep_latest(SCAN, on_sample=self._on_scan)
        self.limits = self.keep_latest(VEHICLE_LIMITS, on_sample=self._on_limits)

    def _on_limits(self, sample: Any) -> None:
        msg: af.VehicleLimits = sample.msg
        self.count("vehicle_limits")
        steering = steering_limits(self.params, msg)
        self.vehicle = steering
        self.steering = steering if steering.shapes else None
        lag = heading_lead_s(steering, 1.0)
        if self.steering is None:
            log.info("vehicle limits (%s): %s, pivots: commands as the planner gives them; "
                     "turning lag %.2f s at 1 rad/s", msg.source, msg.steering, lag)
        else:
            log.info("vehicle limits (%s): %s, cannot pivot, turn radius %.2f m: commands "
                     "shaped; turning lag %.2f s at 1 rad/s", msg.source, msg.steering,
                     steering.min_turn_radius_m, lag)

    def _on_scan(self, sample: Any) -> None:
        if self.params.sync_to_scan:
            self.timings.add("scan_queue", (time.time_ns() - sample.received_ns) / 1e3)
            self._scan_wall = time.perf_counter()
            self.trigger()

    # --- mission bookkeeping ----------------------------------------------------------------
    def _new_inputs(self) -> None:
        goal = self.goal.msg
        if goal is not None:
            key = (goal.goal_id, goal.x, goal.y)
            if key != self.goal_key:
                self.goal_key = key
                self.replans = 0
                self.controller, self.path_key = None, None
                self._set_mission("planning")
        path = self.path.msg
        if path is None or goal is None or path.goal_id != goal.goal_id:
            return
        pkey = (path.goal_id, path.plan_id, path.stamp_ns)
        if pkey == self.path_key or self.mission == "reached":
            return
        self.path_key = pkey
        self.driver = build_driver(self.params, path, goal, vehicle=self.vehicle)
        self._driver_shapes = self.steering is not None and takes_vehicle_limits(self.params)
        self.route = self.driver.route
        self.controller = self.driver.controller
        self.outcome, self.reason = None, ""
        self._set_mission("driving")

    def _set_mission(self, state: af.MissionState, reason: str = "") -> None:
        if state != self.mission or reason != self.reason:
            self.mission, self.reason = state, reason
            if state in ("reached", "failed", "aborted"):
                self.outcome = state
            self._status_due = 0

    def _fail_or_replan(self, err: AntfieldError, x: float, y: float, now_ns: int) -> None:
        self.count("stalls")
        if self.replans < self.params.max_replans and self.path.msg is not None:
            self.replans += 1
            self.publish(
                PATH_BLOCKED,
                af.PathBlocked(stamp_ns=now_ns, plan_id=self.path.msg.plan_id, at=(x, y),
                               reason=f"{type(err).__name__}: {err}"),
            )
            self.controller = self.driver = None
            self._set_mission("planning", f"replan {self.replans}: {type(err).__name__}")
            return
        self._set_mission("failed", f"{type(err).__name__}: {err}")

    def distance_remaining(self, x: float, y: float) -> float | None:
        """Straight to the current target, then along the path to its end."""
        if self.route is None:
            return None
        pts = self.route
        i = -1
        if self.controller is not None:
            i = self.controller.state.target_index
        if not 0 <= i < len(pts):
            i = int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))
        rest = float(np.hypot(*np.diff(pts[i:], axis=0).T).sum()) if i < len(pts) - 1 else 0.0
        return math.hypot(pts[i, 0] - x, pts[i, 1] - y) + rest

    # --- the tick ---------------------------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        t0 = self._measure(now_ns)
        self._tick(now_ns)
        self.timings.add("tick", (time.perf_counter() - t0) * 1e6)

    def _tick(self, now_ns: int) -> None:
        self._new_inputs()
        odom, scan = self.odom.sample, self.scan.sample
        timeout_ns = round(self.params.input_timeout_s * 1e9)
        fresh = (
            odom is not None
            and scan is not None
            and now_ns - self.odom.received_ns <= timeout_ns
            and now_ns - self.scan.received_ns <= timeout_ns
        )
        cmd: Velocity | None = None
        if self.mission in ("reached", "failed"):
            cmd = ZERO
        elif self.mission == "driving" and self.controller is not None and self.route is not None:
            if not fresh or odom is None or scan is None:
                cmd = ZERO
                self.count("stale_inputs")
            else:
                cmd = self._drive(odom.msg, scan.msg, now_ns)
        if cmd is not None:
            used = cmd is not ZERO and odom is not None and scan is not None
            self.publish(CMD_VEL, command_from(
                cmd, now_ns,
                odom_stamp_ns=odom.msg.stamp_ns if used and odom is not None else None,
                scan_stamp_ns=scan.msg.stamp_ns if used and scan is not None else None,
            ))
            if self._scan_wall is not None:
                self.timings.add("scan_to_cmd", (time.perf_counter() - self._scan_wall) * 1e6)
                self._scan_wall = None
        yielding = self.mission == "driving" and self.controller is not None and \
            self.controller.state.waiting
        if yielding != self._yielding:  # said at once: a vehicle in AUTO stops on it
            self._yielding = yielding
            self._status_due = 0
        self._status_due -= 1
        if self._status_due <= 0:
            self._publish_mission(now_ns)

    def _drive(self, odom: af.Odometry, scan: Any, now_ns: int) -> Velocity:
        assert self.controller is not None and self.route is not None
        if self._mission_start_ns is None:
            self._mission_start_ns = now_ns
        assert self.driver is not None
        done = drive_tick(self.params, self.driver, odom, scan,
                          (now_ns - self._mission_start_ns) / 1e9)
        if done.outcome == "reached":
            self._set_mission("reached", "within the goal tolerance")
        elif done.failure is not None:
            pose = pose_of(odom)
            self._fail_or_replan(done.failure, pose.x, pose.y, now_ns)
        return self._feasible(done.command)

    def _feasible(self, cmd: Velocity) -> Velocity:
        """``cmd`` as the vehicle can follow it (:func:`feasible_command`)."""
        out, shaped, self._last_vx = feasible_command(
            cmd, self.steering, self.controller, planner_shapes=self._driver_shapes,
            last_vx=self._last_vx)
        if shaped:
            self.count("cmd_shaped")
        return out

    def _publish_mission(self, now_ns: int) -> None:
        self._status_due = max(1, round(self.params.rate_hz / self.params.status_rate_hz))
        odom = self.odom.msg
        remaining = None if odom is None else self.distance_remaining(odom.pose.x, odom.pose.y)
        if self.mission == "reached":
            remaining = 0.0
        start = self._mission_start_ns
        goal = self.goal.msg
        outcome: Any = self.outcome if self.mission in ("reached", "failed", "aborted") else None
        self.publish(
            MISSION_STATUS,
            af.MissionStatus(
                stamp_ns=now_ns,
                state=self.mission,
                distance_remaining_m=remaining,
                outcome=outcome,
                reason=self.reason,
                goal_id=0 if goal is None else goal.goal_id,
                elapsed_s=0.0 if start is None else max(now_ns - start, 0) / 1e9,
                yielding=self._yielding,
            ),
        )

    def _measure(self, now_ns: int) -> float:
        wall = time.perf_counter()
        period_us = self.period_s * 1e6
        if self._last_tick_wall is not None and self._last_tick_ns is not None:
            dt_wall = wall - self._last_tick_wall
            self.timings.add("period", dt_wall * 1e6)
            rate = self.sim_clock.rate if self.sim_clock is not None else 1.0
            if dt_wall * rate < 3 * self.period_s:  # not across a pause or a stall
                self.timings.add("jitter_wall", abs(dt_wall * rate * 1e6 - period_us))
                self.timings.add(
                    "jitter_node", abs((now_ns - self._last_tick_ns) / 1e3 - period_us)
                )
        if self._scan_wall is not None:
            self.timings.add("wake", (wall - self._scan_wall) * 1e6)
        self._last_tick_wall = wall
        self._last_tick_ns = now_ns
        return wall

    def status(self) -> af.NodeStatus:
        self.counters.update(self.timings.counters())
        return super().status()

    def on_stop(self) -> None:
        if self.mission == "driving":
            self.publish(CMD_VEL, command_from(ZERO, max(self.now_ns(), 0)))


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """Run the node (``python -m`` and ``antfield node``); 2 on a configuration error."""
    return run_node(ControllerNode, argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
