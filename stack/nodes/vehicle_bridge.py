"""The vehicle bridge: the bus on one side, a MAVLink vehicle on the other.

``python -m stack.nodes.vehicle_bridge --params-json '{"url": "udpin:127.0.0.1:14550"}'``

- ``cmd_vel`` -> velocity + yaw rate setpoints (SET_POSITION_TARGET_LOCAL_NED in
  MAV_FRAME_BODY_NED: vx = forward speed, negative to reverse; yaw rate clockwise) through
  a :class:`~stack.vehicle.session.VehicleSession`: each new command goes out at once, and
  the session's streamer re-sends the last one at ``setpoint_rate_hz`` (zero once it is
  older than ``command_timeout_s``).
- LOCAL_POSITION_NED + ATTITUDE -> ``odom`` in the map frame, the vehicle's local origin
  placed at ``origin`` (default: the start cell of ``scenario``, yaw 0, which is where
  the simulated rover puts its EKF origin). Frames are converted in
  :mod:`stack.vehicle.convert` only. Odometry has its own thread, woken by each
  LOCAL_POSITION_NED, that publishes the newest one: waiting for a slot of the node loop
  halved the rate (a 20 Hz stream into a 20 Hz loop gave 10 Hz odometry) and aged every
  pose by up to a period, and a backlog the receive thread works through after the
  process was starved collapses into one publication of the newest pose. The rate is
  ``telemetry_rate_hz`` (SET_MESSAGE_INTERVAL, in the vehicle's time), or the fastest
  below it the vehicle grants; the rate received is measured on the vehicle's clock,
  reported in ``vehicle/status`` (``odom_rate_hz``, ``odom_rate_granted_hz``) and logged
  when it is far below what was asked.
- ``clock_master: true``: the node runs on the vehicle's own time (the ``time_boot_ms``
  of its messages, :class:`~stack.nodes.clock.VehicleClock`) and publishes it on
  ``clock``, so a graph with ``use_sim_time`` (and the sensor simulator's
  ``follow_clock``) runs at the rate of a SITL started with ``--speedup``.
- ``vehicle/status``: link, session state, mode, armed, heartbeat age, battery; every
  STATUSTEXT and every rejected command (with the vehicle's reason) also goes to ``log``
  and the node status message; raw frames in both directions go to ``mavlink/raw``.
- Link health: after ``link_timeout_s`` without HEARTBEAT the session stops sending and
  the status says ``link_lost``; when heartbeats return it says ``link_recovered`` and
  the vehicle stays unarmed-by-us until the mission is re-armed explicitly: a new goal
  on ``goal`` (a new ``goal_id`` or stamp) re-runs mode and arming.
- Trust (docs/mavlink.md#trust): the link takes messages only from the target system
  and component (``target_system`` 0: the first autopilot HEARTBEAT's) and, with a key
  (``signing_key_file``, made by ``antfield keys init DIR``), only frames signed with
  it; the rest are counted (``foreign_messages``, ``unsigned_dropped``,
  ``bad_signature_dropped`` in ``vehicle/status`` and ``node/status``) and dropped,
  and logged at most every ``drop_log_interval_s`` with the sources they claimed. An
  unsigned link to a URL that reaches beyond this machine (a wildcard or remote host, a
  serial radio) is refused unless ``insecure`` (``--insecure``) is given.
- ``mission: true``: instead of streaming setpoints, uploads the global path as
  MISSION_ITEM_INT waypoints and runs it in AUTO.
- Mission end (``mission/status`` with an outcome, or the vehicle's mission complete)
  and node shutdown: HOLD, then disarm.

Everything that can block (start-up, arming, missions, shutdown) runs on one worker
thread, so the node loop keeps publishing odometry and status meanwhile. A vehicle
that keeps refusing to arm ends the node with the vehicle's reason (exit code 1).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

from pydantic import Field, field_validator

from stack.errors import AntfieldError, ConfigError, VehicleError
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages.convert import odometry_from, scan_data_of, scan_pose, velocity_of
from stack.messages.topics import (
    CLOCK,
    CMD_VEL,
    GOAL,
    LOG,
    MAVLINK_RAW,
    MISSION_STATUS,
    ODOM,
    PATH,
    SCAN,
    VEHICLE_LIMITS,
    VEHICLE_STATUS,
)
from stack.nav.interfaces import Pose2D
from stack.nodes.base import Node, NodeParams, parse_params, run_node
from stack.nodes.clock import NodeClock, VehicleClock
from stack.transport.bus import BaseBus
from stack.transport.samples import Sample
from stack.vehicle import convert
from stack.vehicle.limits import PARAM_NAMES, describe, limits_from_params
from stack.vehicle.mavlink_link import (
    LinkConfig,
    LinkStats,
    LinkTimeout,
    MavlinkLink,
    MissionItem,
    ParamsMissing,
    RejectedCommand,
    is_loopback_url,
)
from stack.vehicle.proximity import obstacle_distance
from stack.vehicle.session import ArmingFailed, SessionConfig, SessionState, VehicleSession
from stack.vehicle.signing import key_from_params

log = logging.getLogger("stack.nodes.vehicle_bridge")

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MISSION_STATE_COMPLETE = 5
MISSION_COMPLETE_TEXT = "mission complete"


def parse_pose(value: Any) -> Any:
    """``"X,Y,YAW"`` (as launch arguments give it) -> a 3-tuple; "" or "none" -> None."""
    if isinstance(value, str):
        text = value.strip()
        if text.lower() in ("", "none", "null", "default"):
            return None
        try:
            parts = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise ValueError(f"expected X,Y,YAW, got {value!r}") from None
        if len(parts) != 3:
            raise ValueError(f"expected X,Y,YAW (3 numbers), got {value!r}")
        return parts
    return value


def scenario_start(path: str) -> Pose2D:
    """The map position of a scenario's start cell (yaw 0)."""
    sc = load_scenario(path)
    x, y = sc.grid.centre(sc.start)
    return Pose2D(float(x), float(y), 0.0)


class VehicleBridgeParams(NodeParams):
    """Parameters of the vehicle bridge."""

    url: str = Field("udpin:127.0.0.1:14550", description="pymavlink connection URL")
    baud: int = Field(115200, gt=0, description="serial baud rate")
    target_system: int = Field(1, ge=0, le=255, description="0: the first vehicle heard")
    target_component: int = Field(1, ge=0, le=255)
    signing_key: str | None = Field(None, description="MAVLink 2 key: 64 hex digits or "
                                    "passphrase (prefer signing_key_file)")
    signing_key_file: str | None = Field(
        None, description="MAVLink 2 key file (antfield keys init DIR writes DIR/mavlink.key)")
    run_key_dir: str | None = Field(
        None, description="no key given: sign with DIR/mavlink.key, made (mode 0600) if "
        "missing, a run-local key the simulated rover reads too")
    allow_unsigned: bool = Field(False, description="with a key, take unsigned frames too")
    insecure: bool = Field(
        False, description="allow an unsigned link to a vehicle URL that reaches beyond "
        "this machine (--insecure)")
    drop_log_interval_s: float = Field(5.0, gt=0, description="log dropped (foreign, "
                                       "unsigned, wrongly signed) messages at most this often")
    origin: tuple[float, float, float] | None = Field(
        None, description="map pose X,Y,YAW of the vehicle's local origin (default: scenario start)"
    )
    scenario: str | None = Field(None, description="scenario file whose start is the origin")
    mission: bool = Field(False, description="upload the global path and run it in AUTO")
    mission_speed_m_s: float | None = Field(None, gt=0)
    mission_wp_radius_m: float | None = Field(
        0.5, gt=0, description="AUTO: set the vehicle's WP_RADIUS to this before the "
        "upload (the stock 2-3 m cuts a grid path's corners through obstacles; the vehicle "
        "keeps the value); null: leave it")
    mission_yield: bool = Field(
        True, description="in AUTO, HOLD while the controller yields to a moving obstacle "
        "(mission/status yielding), AUTO again when it drives on: AUTO itself does not see "
        "antfield's moving obstacles")
    mission_resume_after_s: float = Field(
        0.5, ge=0, description="AUTO again once the controller has not yielded for this "
        "long (node time): a yield that flickers does not toggle the vehicle's mode")
    odom_rate_hz: float = Field(20.0, gt=0, description="node loop rate: status, raw frames, "
                                "STATUSTEXT (odometry goes out as each LOCAL_POSITION_NED "
                                "arrives)")
    telemetry_rate_hz: float = Field(
        20.0, gt=0, le=200.0, description="LOCAL_POSITION_NED and ATTITUDE rate asked of the "
        "vehicle (its own time: ArduPilot Rover streams up to its 50 Hz loop rate)")
    status_rate_hz: float = Field(2.0, gt=0)
    setpoint_rate_hz: float = Field(10.0, gt=0)
    command_timeout_s: float = Field(0.5, gt=0, description="zero setpoints once the last "
                                     "command is this old (node time; wall time as a backstop)")
    link_timeout_s: float = Field(3.0, gt=0, description="no HEARTBEAT for this long: link lost")
    connect_timeout_s: float = Field(10.0, gt=0)
    params_timeout_s: float = Field(3.0, gt=0, description="bound on reading the vehicle's "
                                    "parameters for vehicle/limits")
    estimate_timeout_s: float = Field(30.0, gt=0)
    arm_timeout_s: float = Field(
        90.0, gt=0, description="retry arming this long (the vehicle's time when it runs "
        "faster than wall time): ArduPilot arms only once its EKF uses GPS, ~41 s after boot")
    clock_master: bool = Field(
        False, description="publish the vehicle's own time (time_boot_ms) on clock and run "
        "on it: the graph (use_sim_time, sensor_sim follow_clock) then runs at the rate of "
        "a SITL started with --speedup")
    clock_rate_hz: float = Field(20.0, gt=0, description="clock messages per wall second "
                                 "(clock_master)")
    odom_rate_warn_ratio: float = Field(
        0.5, ge=0, le=1, description="log when odometry arrives at less than this part of "
        "the rate asked (vehicle time)")
    publish_raw: bool = Field(True, description="raw frames on mavlink/raw")
    obstacle_distance: bool = Field(
        True, description="send the scan to the vehicle as OBSTACLE_DISTANCE, so its own "
        "proximity avoidance can act (PRX1_TYPE 2; docs/mavlink.md#obstacle-distance)")
    obstacle_distance_rate_hz: float = Field(10.0, gt=0, le=50.0, description="at most "
                                             "this many OBSTACLE_DISTANCE a second (node time)")
    obstacle_distance_max_m: float = Field(8.0, gt=0, le=600.0, description="the LiDAR's "
                                           "range_max: its OBSTACLE_DISTANCE max_distance")
    obstacle_distance_min_m: float = Field(0.05, ge=0, description="the LiDAR's range_min")
    hold_on_mission_end: bool = True
    odom_before_armed: bool = Field(
        False, description="publish odometry before the vehicle is first armed (default: "
        "the graph sees the vehicle once it can drive, so no mission starts on a parked one)")
    shutdown_timeout_s: float = Field(
        0.8, gt=0, description="bound on HOLD + disarm at exit (inside the launcher's 1 s "
        "SIGINT window)")
    shutdown_ack_timeout_s: float = Field(0.3, gt=0, description="ACK wait of HOLD / disarm")
    status_rejected_max: int = Field(8, ge=0, description="rejected commands kept in status")

    @field_validator("origin", mode="before")
    @classmethod
    def _origin(cls, v: Any) -> Any:
        return parse_pose(v)

    def resolve_origin(self) -> Pose2D:
        """The origin in force: ``origin``, else the scenario's start, else (0, 0, 0)."""
        if self.origin is not None:
            return Pose2D(*self.origin)
        if self.scenario:
            return scenario_start(self.scenario)
        return convert.MAP_ORIGIN

    def key(self) -> bytes | None:
        """The signing key in force (:func:`~stack.vehicle.signing.key_from_params`)."""
        return key_from_params("vehicle_bridge", self.signing_key, self.signing_key_file,
                               self.run_key_dir)

    def link_config(self) -> LinkConfig:
        """The link to the vehicle; ConfigError for an unsigned link that reaches beyond
        this machine without ``insecure``."""
        key = self.key()
        if key is None and not self.insecure and not is_loopback_url(self.url):
            raise ConfigError(
                f"node vehicle_bridge: url {self.url!r} reaches beyond this machine and the "
                f"link is unsigned: give signing_key_file (antfield keys init DIR; the "
                f"vehicle needs the same key, SETUP_SIGNING), or --insecure to accept "
                f"anyone's messages as the vehicle's")
        return LinkConfig(
            url=self.url, baud=self.baud, target_system=self.target_system,
            target_component=self.target_component, signing_key=key,
            allow_unsigned=self.allow_unsigned, heartbeat_timeout_s=self.link_timeout_s,
        )

    def session_config(self) -> SessionConfig:
        rates = dict(SessionConfig().telemetry_rates_hz)
        rates.update(LOCAL_POSITION_NED=self.telemetry_rate_hz, ATTITUDE=self.telemetry_rate_hz)
        return SessionConfig(
            telemetry_rates_hz=rates,
            heartbeat_timeout_s=self.connect_timeout_s,
            estimate_timeout_s=self.estimate_timeout_s,
            arm_timeout_s=self.arm_timeout_s,
            mode="HOLD" if self.mission else "GUIDED",
            setpoint_rate_hz=self.setpoint_rate_hz,
            command_timeout_s=self.command_timeout_s,
            shutdown_ack_timeout_s=self.shutdown_ack_timeout_s,
            shutdown_budget_s=self.shutdown_timeout_s,
        )


_SEVERITY = {0: fg.LogLevel.FATAL, 1: fg.LogLevel.FATAL, 2: fg.LogLevel.ERROR,
             3: fg.LogLevel.ERROR, 4: fg.LogLevel.WARNING, 5: fg.LogLevel.INFO,
             6: fg.LogLevel.INFO, 7: fg.LogLevel.DEBUG}


def frame_msg_id(data: bytes) -> int | None:
    """The message id of the first MAVLink frame in ``data`` (v2 ``0xFD`` or v1 ``0xFE``)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | (data[8] << 8) | (data[9] << 16)
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return None


def mission_items(
    points: Sequence[tuple[float, float]],
    origin: Pose2D,
    lat0_deg: float,
    lon0_deg: float,
    speed_m_s: float | None = None,
) -> list[MissionItem]:
    """A global path (map metres) as a mission: home, an optional speed change, then one
    NAV_WAYPOINT per path point after the start (GLOBAL_RELATIVE_ALT_INT, altitude 0)."""

    def item(x: float, y: float) -> MissionItem:
        north, east = convert.map_to_ned(x, y, origin)
        lat, lon = convert.ned_to_global(lat0_deg, lon0_deg, north, east)
        return MissionItem(MAV_CMD_NAV_WAYPOINT, lat, lon, 0.0, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

    if not points:
        raise VehicleError("mission upload: the global path has no points")
    items = [item(*points[0])]
    if speed_m_s is not None:
        items.append(MissionItem(MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                 params=(1.0, speed_m_s, -1.0, 0.0)))
    items += [item(x, y) for x, y in points[1:]]
    return items


class VehicleBridgeNode(Node[VehicleBridgeParams]):
    """MAVLink vehicle bridge: cmd_vel -> setpoints, telemetry -> odom (see module doc)."""

    TYPE: ClassVar[str] = "vehicle_bridge"
    PARAMS: ClassVar[type[NodeParams]] = VehicleBridgeParams
    PUBLISHES = ("odom", "vehicle/status", "vehicle/limits", "mavlink/raw", "log",
                 "node/status", "clock")
    SUBSCRIBES = ("cmd_vel", "goal", "path", "mission/status", "scan", "clock")

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--insecure", action="store_true",
                            help="allow an unsigned link to a vehicle URL that reaches "
                            "beyond this machine (parameter insecure)")
        parser.add_argument("--signing-key-file", default=None, metavar="FILE",
                            help="MAVLink 2 key file (parameter signing_key_file)")

    @classmethod
    def params_from_args(cls, args: argparse.Namespace) -> NodeParams:
        params = parse_params(VehicleBridgeParams, args.params_json, args.name)
        update: dict[str, Any] = {}
        if getattr(args, "insecure", False):
            update["insecure"] = True
        if getattr(args, "signing_key_file", None):
            update["signing_key_file"] = args.signing_key_file
        if not update:
            return params
        return parse_params(VehicleBridgeParams, json.dumps(
            {**params.model_dump(mode="json", exclude_unset=True), **update}), args.name)

    def __init__(
        self,
        bus: BaseBus,
        params: VehicleBridgeParams,
        *,
        name: str | None = None,
        use_sim_time: bool = False,
        clock: NodeClock | None = None,
    ) -> None:
        self.vehicle_clock: VehicleClock | None = None
        """With ``clock_master``: the node's clock, the vehicle's time, published on clock."""
        if params.clock_master and clock is None:
            self.vehicle_clock = clock = VehicleClock()
        super().__init__(bus, params, name=name, use_sim_time=use_sim_time, clock=clock)
        self.origin = params.resolve_origin()
        self.counters["odom"] = 0  # counted on the receive thread: the key exists up front
        self.link = MavlinkLink(params.link_config())
        # the command timeout counts in node time (simulated at a real-time factor)
        self.session = VehicleSession(
            self.link, params.session_config(), on_state=self._on_session_state,
            command_clock=self._node_seconds,
        )
        self.fatal: VehicleError | None = None
        """The error that ended the node (a vehicle that refused to arm), if any."""
        self.last_error = ""
        self.mission_uploads = 0
        self._jobs: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._worker: threading.Thread | None = None
        self._raw: deque[tuple[str, bytes, int]] = deque(maxlen=10_000)
        self._raw_dropped = 0
        self._odom_lock = threading.Lock()
        self._new_position = threading.Event()
        self._odom_thread: threading.Thread | None = None
        self._status_due = True
        self._last_status_t = -float("inf")
        self._seen_texts = 0
        self._last_text_t = -float("inf")
        self._seen_rejected_t = -float("inf")
        self._last_odom_msg: Any = None
        self._last_heartbeat: tuple[int, int] | None = None
        self._goal_key: tuple[int, int] | None = None
        self._awaiting_rearm = False
        self._engaged_once = False
        self._mission_over = False
        self._path: af.GlobalPath | None = None
        self._path_event = threading.Event()
        self._uploaded_plan: tuple[int, int] | None = None
        self._seen_warnings = 0
        self._odom_rate_low = False
        self._clock_thread: threading.Thread | None = None
        self._last_proximity_t = -float("inf")
        self._held = False
        """mission: HOLD set because the controller yields (AUTO again when it stops)."""
        self._clear_since: float | None = None
        self._drops_logged: tuple[int, int, int] = (0, 0, 0)
        self._drops_logged_t = -float("inf")

    @property
    def rate_hz(self) -> float:
        return self.params.odom_rate_hz

    def _node_seconds(self) -> float:
        return self.clock.now_ns() / 1e9

    # --- setup ------------------------------------------------------------------------------
    def setup(self) -> None:
        p = self.params
        if p.publish_raw:
            self.link.add_raw_hook(self._on_raw)
        self.link.add_listener(self._on_mavlink)
        self.link.add_link_listener(lambda ok: self._poke())
        self.bus.subscribe(CMD_VEL, self._on_cmd)
        self.keep_latest(GOAL, on_sample=self._on_goal)
        self.keep_latest(PATH, on_sample=self._on_path)
        self.keep_latest(MISSION_STATUS, on_sample=self._on_mission_status)
        if p.obstacle_distance:
            self.bus.subscribe(SCAN, self._on_scan)
        try:
            self.link.start()
        except VehicleError as err:
            raise ConfigError(f"node {self.name}: {err}") from err
        self._worker = threading.Thread(target=self._work, name="vehicle-worker", daemon=True)
        self._worker.start()
        self._odom_thread = threading.Thread(target=self._odom_loop, name="odom", daemon=True)
        self._odom_thread.start()
        if self.vehicle_clock is not None:
            self._clock_thread = threading.Thread(target=self._clock_loop, name="clock",
                                                  daemon=True)
            self._clock_thread.start()
        self._jobs.put(("start", None))
        threading.Thread(target=self._publish_limits, name="vehicle-params", daemon=True).start()
        self.set_state("starting", f"connecting to {p.url}")

    def _publish_limits(self) -> None:
        """The vehicle's parameters (PARAM_REQUEST_READ, answered before it can arm) as
        ``vehicle/limits``, latched, once; the default limits when it does not answer."""
        values: dict[str, float] = {}
        with contextlib.suppress(VehicleError):  # never heard: the session says so
            self.link.wait_heartbeat(self.params.connect_timeout_s)
            try:
                values = self.link.read_params(PARAM_NAMES, self.params.params_timeout_s)
            except ParamsMissing as err:
                values = err.values
                if values:
                    self._log(fg.LogLevel.INFO, f"vehicle parameters not reported: "
                              f"{', '.join(err.missing)}")
        limits = limits_from_params(values, max(self.clock.now_ns(), 0))
        self._log(fg.LogLevel.INFO if values else fg.LogLevel.WARNING, "vehicle limits: "
                  f"{describe(limits)}" + ("" if values else ": no parameters answered"))
        with contextlib.suppress(AntfieldError):
            self.publish(VEHICLE_LIMITS, limits)

    # --- callbacks (other threads: never block) ---------------------------------------------
    def _poke(self) -> None:
        self._status_due = True
        self.trigger()

    def _on_session_state(self, state: SessionState) -> None:
        log.info("session %s", state.value)
        self._poke()

    def _on_raw(self, direction: str, data: bytes, wall: float) -> None:
        if len(self._raw) == self._raw.maxlen:
            self._raw_dropped += 1
        self._raw.append((direction, data, max(self.clock.now_ns(), 0)))

    def _on_mavlink(self, msg: Any) -> None:
        t = msg.get_type()
        if self.vehicle_clock is not None and (boot_ms := getattr(msg, "time_boot_ms", None)):
            self.vehicle_clock.observe(int(boot_ms))
        if t == "LOCAL_POSITION_NED":
            self._new_position.set()
        elif t == "HEARTBEAT":
            seen = (int(msg.custom_mode), int(msg.base_mode) & 128)
            if seen != self._last_heartbeat:  # mode or armed changed: publish at once
                self._last_heartbeat = seen
                self._poke()
        elif t == "STATUSTEXT":
            self._poke()
            if MISSION_COMPLETE_TEXT in _lower(msg.text):
                self._vehicle_mission_complete()
        elif t == "MISSION_CURRENT" and int(getattr(msg, "mission_state", 0)) == \
                MISSION_STATE_COMPLETE:
            self._vehicle_mission_complete()

    def _vehicle_mission_complete(self) -> None:
        if self.params.mission and self.session.state == SessionState.ACTIVE \
                and not self._mission_over:
            self._mission_over = True
            self._jobs.put(("mission_end", "vehicle: mission complete"))

    def _on_cmd(self, sample: Sample[af.VelocityCommand]) -> None:
        if self.params.mission:
            return
        self.count("commands")
        self.session.set_command(velocity_of(sample.msg), send_now=True)

    def _on_scan(self, sample: Sample[fg.LaserScan]) -> None:
        """The scan as OBSTACLE_DISTANCE, at most ``obstacle_distance_rate_hz`` (node
        time), once the link is up."""
        t = self._node_seconds()
        if t - self._last_proximity_t < 1.0 / self.params.obstacle_distance_rate_hz:
            return
        p = self.params
        scan = scan_data_of(sample.msg, range_max=p.obstacle_distance_max_m,
                            range_min=p.obstacle_distance_min_m)
        # a scan in the body frame may name a mounting yaw; one in the map frame is taken
        # from a sensor facing the vehicle's nose
        mount = 0.0 if sample.msg.frame_id == "map" else scan_pose(sample.msg).yaw
        od = obstacle_distance(scan.ranges.tolist(), scan.angle_min + mount, scan.angle_increment,
                               scan.range_min, scan.range_max)
        with contextlib.suppress(OSError, VehicleError):
            self.link.send_obstacle_distance(od, int(t * 1e6))
            self._last_proximity_t = t
            self.count("obstacle_distances")

    def _on_goal(self, sample: Sample[af.Goal]) -> None:
        g = sample.msg
        key = (g.goal_id, g.stamp_ns)
        previous, self._goal_key = self._goal_key, key
        if previous is not None and key != previous and self._awaiting_rearm:
            self._awaiting_rearm = False
            self._jobs.put(("rearm", f"new goal {g.goal_id}"))

    def _on_path(self, sample: Sample[af.GlobalPath]) -> None:
        self._path = sample.msg
        self._path_event.set()
        if self.params.mission and self.session.state == SessionState.ACTIVE:
            self._jobs.put(("upload", None))

    def _on_mission_status(self, sample: Sample[af.MissionStatus]) -> None:
        ms = sample.msg
        if ms.outcome is not None and not self._mission_over and \
                self.session.state == SessionState.ACTIVE and self.params.hold_on_mission_end:
            self._mission_over = True
            self._jobs.put(("mission_end", f"mission {ms.outcome}"))
            return
        p = self.params
        if not (p.mission and p.mission_yield and not self._mission_over
                and self._uploaded_plan is not None
                and self.session.state == SessionState.ACTIVE):
            return
        t = self._node_seconds()
        if ms.yielding:
            self._clear_since = None
            if not self._held:
                self._held = True
                self._jobs.put(("yield", None))
        elif self._held:  # on again once the way has stayed clear for a while
            self._clear_since = t if self._clear_since is None else self._clear_since
            if t - self._clear_since >= p.mission_resume_after_s:
                self._held = False
                self._clear_since = None
                self._jobs.put(("resume", None))

    # --- the worker: everything that blocks ---------------------------------------------------
    def _work(self) -> None:
        while not self.stopping:
            try:
                job, arg = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            if job == "quit":
                return
            try:
                self._run_job(job, arg)
            except ArmingFailed as err:
                self._fail(err, fatal=not self._engaged_once)
            except VehicleError as err:
                self._fail(err, fatal=False)
            self._poke()

    def _run_job(self, job: str, arg: Any) -> None:
        s = self.session
        if job == "start":
            s.start()
            self._after_engage()
        elif job == "rearm":
            self._log(fg.LogLevel.INFO, f"re-arming ({arg})")
            s.rearm()
            self._after_engage()
        elif job == "upload":
            self._upload_and_run()
        elif job in ("yield", "resume"):
            if self._mission_over:
                return
            mode = "HOLD" if job == "yield" else "AUTO"
            why = "a moving obstacle crosses the way" if job == "yield" else "the way is clear"
            self._log(fg.LogLevel.INFO, f"{why}: {mode}")
            self.link.set_mode(mode)
            self.count("mission_yields" if job == "yield" else "mission_resumes")
        elif job == "mission_end":
            self._log(fg.LogLevel.INFO, f"{arg}: HOLD, then disarm")
            for err in s.shutdown():
                self._log(fg.LogLevel.WARNING, str(err))
            self._awaiting_rearm = True

    def _after_engage(self) -> None:
        self._engaged_once = True
        self._mission_over = False
        self.set_state("running", "")
        if self.params.mission:
            self.session.stop_streaming()
            self._upload_and_run()

    def _upload_and_run(self) -> None:
        while self._path is None:
            if self.stopping:
                return
            self._path_event.wait(0.2)
        path = self._path
        key = (path.plan_id, path.stamp_ns)
        if key == self._uploaded_plan:
            return
        lat0, lon0 = self._global_origin()
        radius = self.params.mission_wp_radius_m
        if radius is not None and self.mission_uploads == 0:
            try:
                got = self.link.set_param("WP_RADIUS", radius)
                self._log(fg.LogLevel.INFO, f"WP_RADIUS set to {got:g} m for the mission")
            except LinkTimeout as err:  # a vehicle without the parameter: fly as it is
                self._log(fg.LogLevel.WARNING, f"WP_RADIUS left as it is: {err}")
        items = mission_items(
            [(float(x), float(y)) for x, y in path.points], self.origin, lat0, lon0,
            self.params.mission_speed_m_s,
        )
        self.link.upload_mission(items)
        self._uploaded_plan = key
        self.mission_uploads += 1
        self._log(fg.LogLevel.INFO, f"uploaded {len(items)} mission items (plan {path.plan_id})")
        self.link.set_mode("AUTO")

    def _global_origin(self, attempts: int = 3) -> tuple[float, float]:
        """The vehicle's EKF origin (GPS_GLOBAL_ORIGIN): the one it sent, else asked for
        up to ``attempts`` times (the answer can pass before a wait starts, or be lost)."""
        err: VehicleError | None = None
        for _ in range(attempts):
            m = self.link.latest("GPS_GLOBAL_ORIGIN")
            if m is None:
                with contextlib.suppress(VehicleError):
                    self.link.request_message("GPS_GLOBAL_ORIGIN")
                try:
                    m = self.link.wait_message({"GPS_GLOBAL_ORIGIN"}, 2.0)
                except VehicleError as e:
                    err, m = e, self.link.latest("GPS_GLOBAL_ORIGIN")
            if m is not None:
                return float(m.latitude) / 1e7, float(m.longitude) / 1e7
        raise err or VehicleError(f"{self.params.url}: no GPS_GLOBAL_ORIGIN")

    def _fail(self, err: VehicleError, *, fatal: bool) -> None:
        self.last_error = str(err)
        self._log(fg.LogLevel.ERROR, str(err))
        if fatal:
            self.fatal = err
            self.set_state("error", str(err))
            self.request_stop()
        else:
            self._awaiting_rearm = True
            self.set_state("degraded", str(err))

    # --- the node loop ------------------------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        self._publish_raw()
        self._publish_texts(now_ns)
        st = self.session.state
        if st == SessionState.LINK_RECOVERED:
            self._awaiting_rearm = True
        period = 1.0 / self.params.status_rate_hz
        if self._status_due or time.monotonic() - self._last_status_t >= period:
            self._status_due = False
            self._last_status_t = time.monotonic()
            self.publish(VEHICLE_STATUS, self.vehicle_status(now_ns))
        self._update_counters()
        self._check_odom_rate()

    def _clock_loop(self) -> None:
        """``clock_master``: the vehicle's time on ``clock`` at ``clock_rate_hz`` of wall
        time, while the vehicle speaks (its ``time_boot_ms``, see VehicleClock)."""
        assert self.vehicle_clock is not None
        period = 1.0 / self.params.clock_rate_hz
        while not self._stop.wait(period):
            msg = self.vehicle_clock.message()
            if msg is not None and not self.bus.closed:
                with contextlib.suppress(AntfieldError):
                    self.publish(CLOCK, msg)

    def _check_odom_rate(self) -> None:
        """Log once when odometry comes far slower than asked, measured on the vehicle's
        clock over a few seconds (a refused rate leaves ArduPilot's stream at 1 Hz)."""
        s = self.session
        asked = self.params.telemetry_rate_hz
        rate = s.odom_rate_hz()
        if rate is None or s.odom_meter.span_s() < 0.8 * s.odom_meter.window_s or \
                s.state in (SessionState.IDLE, SessionState.CONNECTING,
                            SessionState.CONFIGURING):
            return
        low = rate < self.params.odom_rate_warn_ratio * asked
        if low and not self._odom_rate_low:
            granted = s.granted_rates.get("LOCAL_POSITION_NED")
            said = "none granted" if granted is None else f"{granted:g} Hz granted"
            self._log(fg.LogLevel.WARNING, f"odometry at {rate:.1f} Hz of vehicle time, far "
                      f"below the {asked:g} Hz asked ({said})")
        self._odom_rate_low = low

    def _odom_loop(self) -> None:
        while not self.stopping:
            if self._new_position.wait(0.2):
                self._new_position.clear()
                self._publish_odometry(self.clock.now_ns())

    def _publish_odometry(self, now_ns: int) -> None:
        """The newest LOCAL_POSITION_NED + ATTITUDE as ``odom`` (on the odometry thread)."""
        if not (self._engaged_once or self.params.odom_before_armed or self.params.mission):
            return
        with self._odom_lock:
            lp = self.link.latest("LOCAL_POSITION_NED")
            if lp is None or lp is self._last_odom_msg or self.bus.closed:
                return
            odo = self.session.odometry(self.origin)
            if odo is None:
                return
            self._last_odom_msg = lp
            with contextlib.suppress(AntfieldError):
                self.publish(ODOM, odometry_from(odo.pose, odo.velocity, max(now_ns, 0)))
                self.count("odom")

    def _publish_raw(self) -> None:
        while self._raw:
            direction, data, stamp = self._raw.popleft()
            self.publish(MAVLINK_RAW, af.MavlinkRaw(
                stamp_ns=stamp,
                direction="from_vehicle" if direction == "rx" else "to_vehicle",
                data=data, msg_id=frame_msg_id(data),
            ))

    def _publish_texts(self, now_ns: int) -> None:
        # the link keeps the last 32 STATUSTEXTs: take those newer than the last one logged
        for st in self.link.statustexts():
            if st.t > self._last_text_t:
                self._last_text_t = st.t
                self._seen_texts += 1
                level = _SEVERITY.get(st.severity, fg.LogLevel.INFO)
                self._log(level, f"vehicle: {st.text}", now_ns)
        for rc in self.link.snapshot().rejected_commands:
            if rc.t > self._seen_rejected_t:
                self._seen_rejected_t = rc.t
                self.count("rejected_commands")
                self._log(fg.LogLevel.WARNING, describe_rejected(rc), now_ns)
        warnings = self.session.warnings  # e.g. a refused rate and the one granted instead
        for text in warnings[self._seen_warnings:]:
            self._log(fg.LogLevel.WARNING, text, now_ns)
        self._seen_warnings = len(warnings)

    def _update_counters(self) -> None:
        s = self.link.stats()
        self.counters.update(
            bad_frames=s.bad_frames, unknown_messages=s.unknown_messages,
            rx_messages=s.rx_messages, tx_messages=s.tx_messages,
            setpoints_sent=s.setpoints_sent, link_losses=s.link_losses,
            raw_dropped=self._raw_dropped, statustexts=self._seen_texts,
            mission_uploads=self.mission_uploads, foreign_messages=s.foreign_messages,
            unsigned_dropped=s.unsigned_dropped, bad_signature_dropped=s.bad_signature_dropped,
        )
        self._log_drops(s)

    def _log_drops(self, s: LinkStats) -> None:
        """One line per ``drop_log_interval_s`` while messages are being dropped: how
        many, of which kind, and the (system, component) the foreign ones claimed; a
        WARNING when some failed the signature check, else INFO."""
        now = time.monotonic()
        drops = (s.foreign_messages, s.unsigned_dropped, s.bad_signature_dropped)
        if drops == self._drops_logged or now - self._drops_logged_t < \
                self.params.drop_log_interval_s:
            return
        new = [d - o for d, o in zip(drops, self._drops_logged, strict=True)]
        self._drops_logged, self._drops_logged_t = drops, now
        parts = []
        if new[0]:
            sources = ", ".join(f"{sy}/{co}: {n}" for (sy, co), n in
                                sorted(self.link.foreign_sources().items()))
            parts.append(f"{new[0]} not from system {self.link.target_system} component "
                         f"{self.link.target_component} (by source so far: {sources})")
        if new[1]:
            parts.append(f"{new[1]} unsigned")
        if new[2]:
            parts.append(f"{new[2]} with a bad signature or timestamp")
        # frames that fail the signature check are forgeries or a wrong key; messages of
        # other systems may be a ground station's beside the bridge (a router's HEARTBEAT)
        level = fg.LogLevel.WARNING if new[1] or new[2] else fg.LogLevel.INFO
        self._log(level, "dropped MAVLink messages: " + "; ".join(parts))

    def vehicle_status(self, now_ns: int) -> af.VehicleStatus:
        """The vehicle state as published on ``vehicle/status``. ``system_status`` is the
        bridge's session state (``active``, ``link_lost``, ``link_recovered``, ...)."""
        snap = self.link.snapshot()
        sys_status = self.link.latest("SYS_STATUS")
        battery = None
        if sys_status is not None and int(sys_status.voltage_battery) not in (0, 0xFFFF):
            battery = int(sys_status.voltage_battery) / 1000.0
        age = snap.heartbeat_age_s
        link: af.VehicleLink = "connecting" if age is None else "ok" if snap.link_ok else "lost"
        stamp = max(now_ns, 0)
        mono = time.monotonic()
        keep = self.params.status_rejected_max
        rejected = tuple(
            af.RejectedCommand(
                operation=rc.operation, command=rc.command, result=rc.result,
                reason=rc.reason or "", stamp_ns=max(stamp - int((mono - rc.t) * 1e9), 0),
            )
            for rc in (snap.rejected_commands[-keep:] if keep else ())
        )
        s = snap.stats
        return af.VehicleStatus(
            stamp_ns=stamp,
            connected=snap.link_ok,
            armed=snap.armed,
            mode=snap.mode_name or "",
            system_status=self.session.state.value,
            battery_v=battery,
            heartbeat_age_s=None if age is None else max(age, 0.0),
            link=link,
            last_statustext="" if snap.last_statustext is None else snap.last_statustext.text,
            rejected_commands=rejected,
            odom_rate_hz=self.session.odom_rate_hz(),
            odom_rate_granted_hz=self.session.granted_rates.get("LOCAL_POSITION_NED"),
            counters={
                "rx_messages": s.rx_messages, "tx_messages": s.tx_messages,
                "bad_frames": s.bad_frames, "unknown_messages": s.unknown_messages,
                "setpoints_sent": s.setpoints_sent, "link_losses": s.link_losses,
                "obstacle_distances_sent": s.obstacle_distances_sent,
                "raw_dropped": self._raw_dropped,
                "foreign_messages": s.foreign_messages,
                "unsigned_dropped": s.unsigned_dropped,
                "bad_signature_dropped": s.bad_signature_dropped,
                "signed": int(self.link.signed),
            },
        )

    def _log(self, level: fg.LogLevel, text: str, now_ns: int | None = None) -> None:
        stamp = max(self.clock.now_ns() if now_ns is None else now_ns, 0)
        log.log({fg.LogLevel.DEBUG: logging.DEBUG, fg.LogLevel.INFO: logging.INFO,
                 fg.LogLevel.WARNING: logging.WARNING}.get(level, logging.ERROR), "%s", text)
        if level >= fg.LogLevel.WARNING:
            self.message = text[:200]
        with contextlib.suppress(AntfieldError):
            if not self.bus.closed:
                self.publish(LOG, fg.Log(timestamp=fg.Time.from_ns(stamp), level=level,
                                         message=text, name=self.name))

    # --- shutdown -----------------------------------------------------------------------------
    def on_stop(self) -> None:
        t0 = time.monotonic()
        self.session.cancel()
        self._jobs.put(("quit", None))
        if self._worker is not None:
            # an idle worker takes the quit at once; a busy one (start-up, an upload) is
            # cancelled at its next wait and must not hold up HOLD + disarm
            self._worker.join(timeout=0.1)
        if self.session.state not in (SessionState.IDLE, SessionState.STOPPED):
            # HOLD, then disarm; bounded, since a vehicle that is gone answers nothing
            done = threading.Thread(target=self._shutdown_vehicle, daemon=True)
            done.start()
            done.join(timeout=self.params.shutdown_timeout_s + 0.1)
            log.info("HOLD + disarm took %.3f s", time.monotonic() - t0)
        with contextlib.suppress(AntfieldError):
            self._publish_raw()
            self.publish(VEHICLE_STATUS, self.vehicle_status(max(self.clock.now_ns(), 0)))
        self.link.close()


    def _shutdown_vehicle(self) -> None:
        for err in self.session.shutdown():
            self._log(fg.LogLevel.WARNING, str(err))


def describe_rejected(rc: RejectedCommand) -> str:
    said = f": {rc.reason}" if rc.reason else ""
    return f"vehicle rejected {rc.operation} ({rc.command} -> {rc.result}){said}"


def _lower(text: Any) -> str:
    if isinstance(text, bytes | bytearray):
        return bytes(text).split(b"\x00", 1)[0].decode("utf-8", "replace").lower()
    return str(text).lower()


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None,
         on_ready: Callable[[Node[Any]], None] | None = None) -> int:
    """Run the bridge; exit 1 with the vehicle's reason when it refused to arm."""
    nodes: list[VehicleBridgeNode] = []

    def ready(node: Node[Any]) -> None:
        assert isinstance(node, VehicleBridgeNode)
        nodes.append(node)
        if on_ready is not None:
            on_ready(node)

    code = run_node(VehicleBridgeNode, argv, bus=bus, on_ready=ready)
    if code == 0 and nodes and nodes[0].fatal is not None:
        print(f"vehicle_bridge: error: {nodes[0].fatal}", file=sys.stderr)
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
