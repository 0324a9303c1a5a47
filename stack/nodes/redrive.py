"""Offline re-drive: feed a recording's inputs into fresh planner and controller objects.

``antfield replay FILE --through planner,controller --json``: no bus, no process. The
recorded map, odometry, goal and scan go into :func:`stack.nav.planners.run_planner` and a
fresh controller from :func:`stack.nav.controllers.make_controller`, in log-time order, and
what they compute is compared with the recorded ``path`` and ``cmd_vel``. With the same seed
and parameters the result is identical; otherwise the report names the first divergence
(index, time, recorded and computed values, and the inputs used).

Conventions assumed of the nodes (stated here because the node modules may still change;
each is one place below):

- planner: a ``path`` answers the latest ``goal`` or ``path/blocked`` before it; the start is
  the latest ``odom`` received before that trigger (else before the path), the goal the
  latest ``goal``, both turned into cells with ``GridMap.cell_at`` of the latest ``map``
  (inflated by ``inflate_m``). The planner name and seed are the path's ``planner`` and
  ``seed`` fields; parameters come from :class:`RedriveConfig`.
- controller: built and stepped by the node's own :func:`stack.nodes.controller.build_driver`
  and :func:`~stack.nodes.controller.drive_tick` from the parameters the node put in its
  ``node/params`` message (``config`` only overrides; recordings without them fall back to
  ``config`` and the node's defaults). A new path of the current goal builds a fresh
  controller, as the node's tick does, with the latest ``vehicle/limits`` before it (the
  heading lead of the vehicle's turning lag; for a vehicle that cannot pivot, the
  planner's limits and the node's shaping of every command,
  :func:`~stack.nodes.controller.feasible_command`); goal reached, NoValidCommand and
  NoProgress mean a zero command and end the drive (or wait for a replan). Each
  ``cmd_vel`` was computed from the newest ``odom`` and ``scan`` stamped at or before its
  stamp: the messages do not carry the node's input stamps, so a sample the node had not
  yet received at the tick can be picked (a divergence whose ``inputs`` stamps lie just
  before ``stamp_ns``). Commands while the node was not driving are not compared.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from stack.errors import AntfieldError, ConfigError, PlanningError
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.convert import (
    grid_map_of,
    path_points,
    velocity_of,
)
from stack.messages.topics import NODE_PARAMS, MessageError, decode
from stack.nav.controllers.drive import Driver
from stack.nav.controllers.feasible import SteeringLimits
from stack.nav.grid import GridMap
from stack.nav.interfaces import Velocity
from stack.nav.planners import run_planner
from stack.nodes.controller import (
    ControllerNode,
    ControllerNodeParams,
    build_driver,
    drive_tick,
    feasible_command,
    steering_limits,
    takes_vehicle_limits,
)
from stack.recording.reader import RecordedMessage, iter_messages

STAGES = ("planner", "controller")
FALLBACK_CONTROLLER = "iapf"
"""The controller re-driven when neither the recording nor the caller names one."""
_TOPICS = ("map", "odom", "goal", "scan", "path", "path/blocked", "cmd_vel", "mission/status",
           "vehicle/limits")


@dataclass(frozen=True)
class RedriveConfig:
    controller: str | None = None
    """None: the controller the recording's controller node named in its ``node/params``
    (with its parameters), :data:`FALLBACK_CONTROLLER` when the recording names none. A
    name replaces a recorded controller of another name together with its parameters (the
    recorded ones are for a different algorithm); naming the recorded one keeps them."""
    controller_params: Mapping[str, Any] = field(default_factory=dict)
    """Overrides of the local planner's parameters (on top of the recorded ones)."""
    node_params: Mapping[str, Any] = field(default_factory=dict)
    """Overrides of the controller node's parameters (:class:`ControllerNodeParams`)."""
    planner_params: Mapping[str, Any] = field(default_factory=dict)
    """Parameters of the planner named in the recorded paths."""
    range_max_m: float = math.inf
    """The LiDAR's range limit (Foxglove scans do not carry it)."""
    range_min_m: float = 0.0
    inflate_m: float = 0.0
    """Inflation the planner node applies to the map before planning."""
    atol: float = 0.0
    """Largest difference still called identical (0: bit-identical floats)."""
    namespace: str | None = None
    """Namespace whose topics to use (None: the only one recorded)."""


@dataclass(frozen=True)
class Divergence:
    index: int
    log_time_ns: int
    recorded: dict[str, Any]
    computed: dict[str, Any]
    max_abs_diff: float
    inputs: dict[str, Any]


@dataclass
class StageReport:
    stage: str
    compared: int = 0
    matching: int = 0
    skipped: int = 0
    first_divergence: Divergence | None = None
    divergences: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def identical(self) -> bool:
        return self.compared > 0 and self.divergences == 0

    def as_dict(self) -> dict[str, Any]:
        d = self.first_divergence
        return {
            "stage": self.stage,
            "identical": self.identical,
            "compared": self.compared,
            "matching": self.matching,
            "divergences": self.divergences,
            "skipped": self.skipped,
            "first_divergence": None if d is None else {
                "index": d.index, "log_time_ns": d.log_time_ns, "recorded": d.recorded,
                "computed": d.computed, "max_abs_diff": d.max_abs_diff, "inputs": d.inputs,
            },
            "notes": self.notes,
        }


@dataclass
class RedriveReport:
    files: list[str]
    namespace: str
    stages: dict[str, StageReport]

    @property
    def identical(self) -> bool:
        return all(s.identical for s in self.stages.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "files": self.files,
            "namespace": self.namespace,
            "identical": self.identical,
            "stages": {k: v.as_dict() for k, v in self.stages.items()},
        }

    def lines(self) -> list[str]:
        out = [f"re-drive of {', '.join(self.files)} (namespace {self.namespace}): "
               f"{'IDENTICAL' if self.identical else 'DIVERGED'}"]
        for s in self.stages.values():
            verdict = "identical" if s.identical else (
                "nothing compared" if s.compared == 0 else "diverged")
            out.append(f"  {s.stage}: {verdict}; {s.matching}/{s.compared} matching, "
                       f"{s.skipped} skipped")
            d = s.first_divergence
            if d is not None:
                out.append(f"    first divergence #{d.index} at {d.log_time_ns}: recorded "
                           f"{d.recorded}, computed {d.computed} (max |diff| {d.max_abs_diff:g})")
            out.extend(f"    note: {n}" for n in s.notes)
        return out


def parse_stages(text: str) -> tuple[str, ...]:
    stages = tuple(s.strip() for s in text.split(",") if s.strip())
    bad = [s for s in stages if s not in STAGES]
    if not stages or bad:
        raise ConfigError(f"--through {text!r}: expected a comma list of {', '.join(STAGES)}")
    return stages


# --- reading ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _In:
    """A decoded recorded message."""

    name: str
    msg: Any
    rec: RecordedMessage


def _namespace_of(paths: Sequence[Path], wanted: str | None) -> str:
    from stack.recording.replay import recording_span

    namespaces = sorted({t.split("/")[1] for t in recording_span(paths).topics
                         if t.startswith("antfield/") and t.count("/") >= 2
                         and t.split("/", 2)[2] in _TOPICS})
    if wanted is not None:
        if wanted not in namespaces:
            raise ConfigError(f"namespace {wanted!r} has no navigation topics in the recording; "
                              f"recorded: {', '.join(namespaces) or 'none'}")
        return wanted
    if len(namespaces) != 1:
        raise ConfigError("the recording has navigation topics in "
                          f"{len(namespaces)} namespaces ({', '.join(namespaces) or 'none'}); "
                          "choose one with --namespace")
    return namespaces[0]


def _inputs(paths: Sequence[Path], namespace: str, report: list[str]) -> Iterable[_In]:
    keys = [f"antfield/{namespace}/{t}" for t in _TOPICS]
    bad = 0
    for rec in iter_messages(paths, topics=keys):
        name = rec.topic.split("/", 2)[2]
        try:
            msg = decode(name, rec.data)
        except MessageError:
            bad += 1
            continue
        yield _In(name, msg, rec)
    if bad:
        report.append(f"{bad} recorded payloads failed validation and were left out")


# --- comparison ----------------------------------------------------------------------------


def _vel(v: Velocity) -> dict[str, float]:
    return {"vx": v.vx, "vy": v.vy, "wz": v.wz}


def _diff(a: Sequence[float], b: Sequence[float]) -> float:
    if len(a) != len(b):
        return math.inf
    return max((abs(x - y) for x, y in zip(a, b, strict=True)), default=0.0)


def _route(path: af.GlobalPath, goal: af.Goal | None) -> npt.NDArray[np.float64]:
    pts = path_points(path)
    if goal is not None and (len(pts) == 0 or not np.allclose(pts[-1], (goal.x, goal.y),
                                                              atol=1e-9)):
        pts = np.vstack([pts, [[goal.x, goal.y]]])
    return pts


# --- stages -------------------------------------------------------------------------------


def controller_node_params(
    paths: Sequence[Path], namespace: str, config: RedriveConfig, notes: list[str]
) -> ControllerNodeParams:
    """The controller node's resolved parameters as it published them on ``node/params``,
    with ``config.node_params`` and ``config.controller_params`` on top; without recorded
    parameters, the node's defaults with ``config``'s controller, parameters and LiDAR
    range."""
    recorded: ControllerNodeParams | None = None
    for rec in iter_messages(paths, topics=[f"antfield/{namespace}/{NODE_PARAMS.name}"]):
        try:
            msg = decode(NODE_PARAMS, rec.data)
            if msg.node_type == ControllerNode.TYPE:
                recorded = ControllerNodeParams.model_validate(msg.params)
        except (MessageError, ValueError):
            continue
        if recorded is not None:
            break
    if recorded is None:
        name = config.controller or FALLBACK_CONTROLLER
        notes.append("the controller node's parameters are not in the recording; re-driving "
                     f"{name} with the given parameters and the node's defaults")
        base: dict[str, Any] = {"controller": name,
                                "scan_range_min_m": config.range_min_m}
        if math.isfinite(config.range_max_m):
            base["scan_range_max_m"] = config.range_max_m
    else:
        base = recorded.model_dump(exclude_unset=False)
        notes.append(f"controller node parameters from the recording ({recorded.controller}, "
                     f"{recorded.rate_hz:g} Hz)")
        if config.controller is not None and config.controller != recorded.controller:
            base["controller"] = config.controller
            base["params"] = {}
            notes.append(f"controller {config.controller} instead of the recorded "
                         f"{recorded.controller}, without the recorded controller parameters")
    base.update(config.node_params)
    base["params"] = {**base.get("params", {}), **config.controller_params}
    base["scenario"] = None  # resolved already; the re-drive reads no scenario file
    return ControllerNodeParams.model_validate(base)


def redrive_controller(
    inputs: Iterable[_In], config: RedriveConfig, params: ControllerNodeParams | None = None
) -> StageReport:
    """Re-run the controller on the recorded inputs; see the module doc for the rules."""
    report = StageReport("controller")
    p = params if params is not None else ControllerNodeParams(
        controller=config.controller or FALLBACK_CONTROLLER,
        params=dict(config.controller_params))
    timeout_ns = round(p.input_timeout_s * 1e9)
    driver: Driver | None = None
    start_ns: int | None = None
    path: af.GlobalPath | None = None
    goal: af.Goal | None = None
    scans: deque[_In] = deque(maxlen=64)
    odoms: deque[_In] = deque(maxlen=256)
    goal_key: tuple[int, float, float] | None = None
    path_key: tuple[int, int, int] | None = None
    mission = "idle"
    replans = 0
    index = 0
    vehicle: SteeringLimits | None = None  # the latest vehicle/limits, as the node keeps
    steering: SteeringLimits | None = None  # the same, when it cannot pivot (shaped)
    planner_shapes, last_vx = False, 0.0
    # A command names the odometry and scan it was computed from, but the recorder can
    # receive the command before one of them (other links, other latencies): look them up
    # by stamp in the whole recording, not only in what was received before.
    items = list(inputs)
    by_stamp: dict[str, dict[int, _In]] = {"scan": {}, "odom": {}}
    for it in items:
        if it.name in by_stamp:
            by_stamp[it.name].setdefault(_stamp(it), it)
    for item in items:
        msg = item.msg
        if item.name == "goal":
            goal = msg
        elif item.name == "path":
            path = msg
        elif item.name == "scan":
            scans.append(item)
        elif item.name == "odom":
            odoms.append(item)
        elif item.name == "vehicle/limits":
            vehicle = steering_limits(p, msg)
            steering = vehicle if vehicle.shapes else None
        elif item.name == "cmd_vel":
            index += 1
            scan = _used(scans, msg.scan_stamp_ns, msg.stamp_ns, by_stamp["scan"])
            odom = _used(odoms, msg.odom_stamp_ns, msg.stamp_ns, by_stamp["odom"])
            # the node's _new_inputs, at the tick
            if goal is not None and (goal.goal_id, goal.x, goal.y) != goal_key:
                goal_key = (goal.goal_id, goal.x, goal.y)
                replans, driver, path_key, mission = 0, None, None, "planning"
            if (path is not None and goal is not None and path.goal_id == goal.goal_id
                    and (path.goal_id, path.plan_id, path.stamp_ns) != path_key
                    and mission != "reached"):
                path_key = (path.goal_id, path.plan_id, path.stamp_ns)
                driver = build_driver(p, path, goal, vehicle=vehicle)
                planner_shapes = steering is not None and takes_vehicle_limits(p)
                mission = "driving"
            if mission != "driving" or driver is None:
                report.skipped += 1  # stop commands, and any before the node drove
                continue
            now_ns = msg.stamp_ns
            if (scan is None or odom is None or now_ns - _stamp(odom) > timeout_ns
                    or now_ns - _stamp(scan) > timeout_ns):
                computed = Velocity()  # the node's stale-input zero
            else:
                if start_ns is None:
                    start_ns = now_ns
                done = drive_tick(p, driver, odom.msg, scan.msg, (now_ns - start_ns) / 1e9)
                computed, _, last_vx = feasible_command(
                    done.command, steering, driver.controller, planner_shapes=planner_shapes,
                    last_vx=last_vx)
                if done.outcome == "reached":
                    mission = "reached"
                elif done.failure is not None:
                    if replans < p.max_replans:
                        replans, driver, mission = replans + 1, None, "planning"
                    else:
                        mission = "failed"
            recorded = velocity_of(msg)
            diff = _diff((recorded.vx, recorded.vy, recorded.wz),
                         (computed.vx, computed.vy, computed.wz))
            report.compared += 1
            if diff <= config.atol:
                report.matching += 1
                continue
            report.divergences += 1
            if report.first_divergence is None:
                report.first_divergence = Divergence(
                    index, item.rec.log_time_ns, _vel(recorded), _vel(computed), diff,
                    {"stamp_ns": now_ns,
                     "odom_stamp_ns": None if odom is None else _stamp(odom),
                     "scan_stamp_ns": None if scan is None else _stamp(scan),
                     "odom_log_time_ns": None if odom is None else odom.rec.log_time_ns,
                     "scan_log_time_ns": None if scan is None else scan.rec.log_time_ns,
                     "path_plan_id": None if path is None else path.plan_id,
                     "goal_id": goal.goal_id if goal is not None else None},
                )
    if report.compared == 0:
        report.notes.append("no cmd_vel while the node was driving was recorded")
    return report


def _used(items: Sequence[_In], stamp_ns: int | None, now_ns: int,
          by_stamp: dict[int, _In] | None = None) -> _In | None:
    """The input a command names by its stamp (``odom_stamp_ns``/``scan_stamp_ns``),
    anywhere in the recording (``by_stamp``) or among ``items``; for a recording made
    before commands carried them, the newest of ``items`` before the command."""
    if stamp_ns is not None:
        if by_stamp is not None and stamp_ns in by_stamp:
            return by_stamp[stamp_ns]
        for item in reversed(items):
            if _stamp(item) == stamp_ns:
                return item
    return _latest(items, now_ns)


def _latest(items: Sequence[_In], now_ns: int) -> _In | None:
    """The newest of ``items`` (in receive order) stamped at or before ``now_ns``: what the
    node held at the tick, as a recorder can receive a sample sooner than the node."""
    for item in reversed(items):
        if _stamp(item) <= now_ns:
            return item
    return None


def _stamp(item: _In) -> int:
    msg = item.msg
    if isinstance(msg, fg.LaserScan):
        return msg.timestamp.sec * 1_000_000_000 + msg.timestamp.nsec
    return int(msg.stamp_ns)


def redrive_planner(inputs: Iterable[_In], config: RedriveConfig) -> StageReport:
    """Re-plan every recorded path from the recorded map, start and goal."""
    report = StageReport("planner")
    grid: GridMap | None = None
    odom: af.Odometry | None = None
    goal: af.Goal | None = None
    start_odom: af.Odometry | None = None
    index = 0
    for item in inputs:
        msg = item.msg
        if item.name == "map":
            grid = grid_map_of(msg).inflated(config.inflate_m)
        elif item.name == "odom":
            odom = msg
        elif item.name in ("goal", "path/blocked"):
            if item.name == "goal":
                goal = msg
            start_odom = odom
        elif item.name == "path":
            index += 1
            origin = start_odom or odom
            if grid is None or goal is None or origin is None:
                report.skipped += 1
                continue
            recorded = path_points(msg)
            start = grid.cell_at(origin.pose.x, origin.pose.y)
            target = grid.cell_at(goal.x, goal.y)
            inputs_used = {"planner": msg.planner, "seed": msg.seed,
                           "start_cell": list(start), "goal_cell": list(target),
                           "odom_stamp_ns": origin.stamp_ns, "goal_id": goal.goal_id}
            try:
                result = run_planner(msg.planner, grid, start, target,
                                     params=dict(config.planner_params), seed=msg.seed)
                computed = result.path_m
                computed_d: dict[str, Any] = {"points": len(computed),
                                              "length_m": result.length_m}
            except PlanningError as err:
                computed = np.zeros((0, 2))
                computed_d = {"error": str(err)}
            report.compared += 1
            diff = (_diff(recorded.ravel().tolist(), computed.ravel().tolist())
                    if recorded.shape == computed.shape else math.inf)
            if diff <= config.atol:
                report.matching += 1
                continue
            report.divergences += 1
            if report.first_divergence is None:
                report.first_divergence = Divergence(
                    index, item.rec.log_time_ns,
                    {"points": len(recorded), "length_m": msg.length_m, "plan_id": msg.plan_id},
                    computed_d, diff, inputs_used,
                )
    if report.compared == 0:
        report.notes.append("no path with map, odom and goal before it was recorded")
    return report


def redrive(
    paths: Sequence[str | Path],
    stages: Sequence[str] = STAGES,
    config: RedriveConfig | None = None,
) -> RedriveReport:
    """Re-drive ``stages`` over the recordings (merged by log time) and compare."""
    cfg = config or RedriveConfig()
    files = [Path(p) for p in paths]
    if not files:
        raise ConfigError("re-drive: no recording given")
    for s in stages:
        if s not in STAGES:
            raise ConfigError(f"unknown re-drive stage {s!r}; known: {', '.join(STAGES)}")
    namespace = _namespace_of(files, cfg.namespace)
    out: dict[str, StageReport] = {}
    for stage in stages:
        notes: list[str] = []
        stream = _inputs(files, namespace, notes)
        try:
            if stage == "planner":
                report = redrive_planner(stream, cfg)
            else:
                params = controller_node_params(files, namespace, cfg, notes)
                report = redrive_controller(stream, cfg, params)
        except AntfieldError:
            raise
        except (ValueError, TypeError) as err:
            raise ConfigError(f"re-drive {stage}: {err}") from err
        report.notes.extend(notes)
        out[stage] = report
    return RedriveReport([str(f) for f in files], namespace, out)
