"""Sensor simulator node: the world, the LiDAR and the one simulation clock.

Loads a scenario file and publishes its map (latched) and goal (latched, the goal
cell's centre with ``sim.goal_tolerance_m``). Every ``1 / scan_rate_hz`` simulated
seconds it ray-casts a scan (:class:`robot_sim.lidar.Lidar`, seeded as the
one-process run seeds it) from the vehicle's pose in the world at that time
(:class:`robot_sim.world.World`: moving discs and added cells), checks the move since
the last scan for contact (:meth:`~robot_sim.world.World.first_contact`) and
publishes ``sim/collision`` on each entry into contact and ``sim/clearance``;
``scene`` (path line, robot, moving obstacles) follows at ``scene_rate_hz``.

The vehicle's pose is a simulated MAVLink rover's ``sim/truth`` while it is fresh, else
the newest odometry (``pose_source``): collisions are those of the true vehicle, and a
scan names the odometry pose of its time (what the graph believed, as a TF lookup at the
scan's stamp would give), so a controller projects it as a real one would.

It is the graph's clock master: simulated time starts at 0 when the node starts and
runs at ``speed`` x wall time (:class:`stack.nodes.clock.SimClockMaster`); the clock
is published at ``clock_rate_hz`` of wall time, also while paused: 20 Hz, since every
follower extrapolates between messages from the master's wall stamp, so the rate sets
only how soon a pause or a new speed reaches the graph, and every message costs each
follower a decode. The clock never jumps: after a stall longer than
``clock_max_step_s`` of wall time (the process was stopped, the host took the CPU) it
advances one such step and resumes from there, reporting the skipped wall time in
node/status (``clock_stalls``, ``clock_skipped_ms``). ``paused`` starts
it paused; a ``clock/control`` request (``antfield clock pause|resume|speed X``)
pauses, resumes or changes the speed of a running node, as do SIGUSR1 (pause) and
SIGUSR2 (resume). With ``follow_clock`` it is a follower instead, like every node with
``use_sim_time``: another node is the master (the vehicle bridge with ``clock_master``
publishes the vehicle's own time, so the graph runs at the rate of a SITL started with
``--speedup``), and clock requests are ignored.

A collision event carries the vehicle's speed at the contact: the odometry's twist, or,
for a simulated rover's true pose, its change over the last scan period.

The moving obstacles keep their start positions until the first global path is
published (``world_start: path``) and move on the clock from then: the one-process run
plans before its t = 0, so they meet the rover as they do there, however long the graph
takes to start and plan (the planner's first IACO search alone varies by seconds of
simulated time at speed 4). ``world_start: clock`` moves them from the clock's 0.
"""

from __future__ import annotations

import math
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field

from robot_sim.lidar import Lidar
from robot_sim.world import World
from stack.maps.scenario import Scenario, load_scenario
from stack.messages import antfield as af
from stack.messages.convert import goal_from, grid_from, pose_of, scan_from, scene_from
from stack.messages.topics import (
    CLOCK,
    CLOCK_CONTROL,
    GOAL,
    MAP,
    ODOM,
    PATH,
    SCAN,
    SCENE,
    SIM_CLEARANCE,
    SIM_COLLISION,
    SIM_TRUTH,
    encode,
)
from stack.nav.interfaces import Pose2D, ScanData
from stack.nodes.base import Node, NodeParams, log, run_node
from stack.nodes.clock import SimClockMaster
from stack.transport.bus import BaseBus
from stack.transport.samples import Sample


class SensorSimParams(NodeParams):
    """The scenario, the real-time factor and the publication rates."""

    scenario: str = Field(description="scenario YAML (map, goal, world, lidar, rover, sim)")
    speed: float = Field(default=1.0, gt=0.0, le=1000.0, description="real-time factor")
    paused: bool = Field(default=False, description="start with the clock paused")
    scan_rate_hz: float = Field(default=10.0, gt=0.0, le=1000.0, description="simulated Hz")
    clock_rate_hz: float = Field(default=20.0, gt=0.0, le=2000.0, description="wall Hz")
    clock_max_step_s: float = Field(
        default=0.25, gt=0.0, le=60.0,
        description="wall seconds the clock advances at most between two reads: after a "
        "stall (a stopped process, a loaded host) simulated time resumes where it stopped; "
        "the skipped wall time is counted (clock_skipped_ms, clock_stalls)",
    )
    scene_rate_hz: float = Field(default=5.0, ge=0.0, description="simulated Hz, 0: none")
    seed: int | None = Field(default=None, ge=0, description="default: the scenario's sim.seed")
    pose_source: Literal["auto", "truth", "odom"] = Field(
        default="auto",
        description="where the vehicle is: sim/truth while it is fresh, else odom (auto)",
    )
    truth_timeout_s: float = Field(default=0.5, gt=0.0, description="sim/truth older: stale")
    publish_goal: bool = True
    world_start: Literal["path", "clock"] = Field(
        default="path",
        description="moving obstacles start on the first global path (path) or at 0 (clock)",
    )
    follow_clock: bool = Field(
        default=False,
        description="follow the clock topic instead of being the clock master (another node "
        "is the master: the vehicle bridge on the vehicle's time with clock_master)",
    )


class SensorSimNode(Node[SensorSimParams]):
    """World, LiDAR and clock: map, goal, scan, collisions, clearance, scene, clock."""

    TYPE = "sensor_sim"
    PARAMS = SensorSimParams
    PUBLISHES = ("map", "goal", "scan", "clock", "sim/collision", "sim/clearance", "scene",
                 "node/status")
    SUBSCRIBES = ("odom", "path", "clock/control", "sim/truth")

    def __init__(
        self,
        bus: BaseBus,
        params: SensorSimParams,
        *,
        clock: SimClockMaster | None = None,
        **kw: Any,
    ) -> None:
        kw.pop("use_sim_time", None)
        master = None if params.follow_clock else clock or SimClockMaster(
            params.speed, paused=params.paused, max_step_s=params.clock_max_step_s)
        super().__init__(bus, params, clock=master, use_sim_time=params.follow_clock, **kw)
        self.master: SimClockMaster | None = master
        """The graph's clock; None when the node follows another master's clock."""
        self.scenario: Scenario = load_scenario(params.scenario)
        spec = self.scenario.spec
        assert spec is not None
        self.seed = spec.sim.seed if params.seed is None else params.seed
        self.world = World(self.scenario.grid, spec.world.to_world_spec(self.seed))
        self.lidar: Lidar = spec.lidar.build(self.seed)
        self.radius_m = spec.rover.radius_m
        self.goal_xy = self.scenario.grid.centre(self.scenario.goal)
        self.goal_tolerance_m = spec.sim.goal_tolerance_m
        self._prev: tuple[Pose2D, float] | None = None
        self._prev_pose: tuple[Pose2D, int] | None = None
        self._in_contact = False
        self._ticks = 0
        self.collisions: list[af.CollisionEvent] = []
        self.min_clearance_m = math.inf
        self._clock_thread: threading.Thread | None = None
        self.pause_request: bool | None = None
        """Set from a signal handler: True pauses, False resumes (the clock thread acts)."""
        self.speed_request: float | None = None
        """A new real-time factor from ``clock/control`` (the clock thread acts)."""
        self._clock_kick = threading.Event()
        self.world_epoch_ns: int | None = 0 if params.world_start == "clock" else None
        """Node time at which the moving obstacles start; None until the first path."""

    @property
    def rate_hz(self) -> float:
        return self.params.scan_rate_hz

    def warm_up(self) -> None:
        """One noiseless ray cast (loads the compiled kernel) and one scan message from the
        start, without touching the LiDAR's noise generator."""
        x, y = self.scenario.grid.centre(self.scenario.start)
        pose = Pose2D(x, y, 0.0)
        ranges = self.lidar.true_ranges(self.world, pose, 0.0)
        data = ScanData(
            ranges=np.minimum(ranges, self.lidar.range_max_m).astype(np.float32),
            angle_min=self.lidar.angle_min,
            angle_increment=self.lidar.angle_increment,
            range_max=self.lidar.range_max_m,
            range_min=self.lidar.range_min_m,
        )
        encode(scan_from(data, 0, sensor_pose=pose), SCAN)
        self.world.first_contact(pose, pose, 0.0, 0.0, self.radius_m)
        self.world.nearest(pose, self.radius_m, 0.0)

    def setup(self) -> None:
        self.odom = self.keep_latest(ODOM)
        self.truth = self.keep_latest(SIM_TRUTH)
        self.path = self.keep_latest(PATH, on_sample=self._on_path)
        self.publish(MAP, grid_from(self.scenario.grid, 0))
        if self.params.publish_goal:
            self.publish(
                GOAL, goal_from(self.goal_xy, 0, tolerance_m=self.goal_tolerance_m, goal_id=1)
            )
        self.publish_clock()
        self.bus.subscribe(CLOCK_CONTROL, self._on_control)
        if self.world_epoch_ns is None and self.world.spec.moving:
            log.info("%s: the moving obstacles wait for the first global path "
                     "(world_start: path; clock starts them at 0)", self.name)

    def _on_path(self, sample: Sample[af.GlobalPath]) -> None:
        if self.world_epoch_ns is None:
            self.world_epoch_ns = self.clock.now_ns()
            log.info("%s: the moving obstacles start at %.2f s (the first path)",
                     self.name, self.world_epoch_ns / 1e9)

    def world_time_s(self, now_ns: int) -> float:
        """The moving obstacles' time at node time ``now_ns``: 0 until they start."""
        epoch = self.world_epoch_ns
        return 0.0 if epoch is None else max(now_ns - epoch, 0) / 1e9

    def _on_control(self, sample: Sample[af.ClockControl]) -> None:
        msg = sample.msg
        self.count(f"clock_control_{msg.action}")
        if self.master is None:
            log.warning("%s: clock %s ignored: this node follows the clock, it is not the "
                        "master", self.name, msg.action)
            return
        if msg.action == "speed":
            self.request_clock(speed=msg.speed)
        else:
            self.request_clock(pause=msg.action == "pause")

    def request_clock(self, *, pause: bool | None = None, speed: float | None = None) -> None:
        """Pause, resume or re-speed the clock from any thread or a signal handler; the
        clock thread acts at once and publishes the new clock."""
        if speed is not None:
            self.speed_request = speed
        if pause is not None:
            self.pause_request = pause
        self._clock_kick.set()

    def start_clock_thread(self) -> None:
        """Publish the clock at ``clock_rate_hz`` of wall time until the node stops."""

        master = self.master
        if master is None:  # another node is the clock master
            return

        def loop() -> None:
            period = 1.0 / self.params.clock_rate_hz
            while not self._stop.is_set():
                self._clock_kick.wait(period)
                self._clock_kick.clear()
                if self._stop.is_set():
                    break
                speed, self.speed_request = self.speed_request, None
                if speed is not None:
                    master.set_speed(speed)
                    log.info("%s: clock speed %g", self.name, speed)
                request, self.pause_request = self.pause_request, None
                if request is True:
                    self.pause()
                elif request is False:
                    self.resume()
                if not self.bus.closed:
                    self.publish_clock()

        self._clock_thread = threading.Thread(target=loop, name="clock", daemon=True)
        self._clock_thread.start()

    def status(self) -> af.NodeStatus:
        if self.master is not None:
            self.counters["clock_stalls"] = self.master.stalls
            self.counters["clock_skipped_ms"] = self.master.skipped_wall_ns // 1_000_000
        return super().status()

    def publish_clock(self) -> None:
        if self.master is not None:
            self.publish(CLOCK, self.master.message())

    def pause(self) -> None:
        if self.master is None:
            return
        self.master.pause()
        self.publish_clock()
        self.set_state("running", "paused")

    def resume(self) -> None:
        if self.master is None:
            return
        self.master.resume()
        self.publish_clock()
        self.set_state("running", "")
        self._wake.set()

    def vehicle_poses(self, now_ns: int) -> tuple[Pose2D, Pose2D] | None:
        """(where the vehicle is, where it believes it is): a simulated MAVLink rover's
        ``sim/truth`` while fresh (``pose_source``) and the odometry the graph drives on,
        each standing in for the other when it is all there is; None before either."""
        odom = self.odom.msg
        truth = self.truth.msg
        if truth is not None and self.params.pose_source != "odom":
            age_ns = now_ns - self.truth.received_ns
            if self.params.pose_source == "auto" and age_ns > self.params.truth_timeout_s * 1e9:
                truth = None
        else:
            truth = None
        if self.params.pose_source == "truth" and truth is None:
            return None
        if truth is None and odom is None:
            return None
        if odom is not None:
            believed = pose_of(odom)
        else:
            assert truth is not None
            believed = pose_of(truth)
        return (pose_of(truth) if truth is not None else believed), believed

    def tick(self, now_ns: int) -> None:
        poses = self.vehicle_poses(now_ns)
        if poses is None:
            return
        pose, believed = poses
        self.count("truth_ticks" if pose is not believed else "odom_ticks")
        t = self.world_time_s(now_ns)
        scan = self.lidar.scan(self.world, pose, t)
        # cast from the true pose; the message names the pose the graph had for the
        # vehicle then (odometry at the scan's time), as a TF lookup at its stamp would
        self.publish(SCAN, scan_from(scan, now_ns, sensor_pose=believed))
        self._check_contact(pose, t, now_ns, self.vehicle_speed(pose, pose is not believed, now_ns))
        self._ticks += 1
        rate = self.params.scene_rate_hz
        if rate > 0 and self._ticks % max(1, round(self.params.scan_rate_hz / rate)) == 0:
            self.publish_scene(pose, t, now_ns)

    def vehicle_speed(self, pose: Pose2D, true_pose: bool, now_ns: int) -> float:
        """The vehicle's speed now (m/s): the odometry's twist when the pose is the
        odometry's, else (a simulated rover's ``sim/truth``, which has no twist) the
        distance the true pose moved since the last tick over the node time between."""
        prev, self._prev_pose = self._prev_pose, (pose, now_ns)
        odom = self.odom.msg
        if not true_pose and odom is not None:
            return math.hypot(odom.twist.vx, odom.twist.vy)
        if prev is None or now_ns <= prev[1]:
            return 0.0
        return math.hypot(pose.x - prev[0].x, pose.y - prev[0].y) / ((now_ns - prev[1]) / 1e9)

    def _check_contact(self, pose: Pose2D, t: float, now_ns: int, speed_mps: float = 0.0) -> None:
        prev = self._prev if self._prev is not None else (pose, t)
        hit = self.world.first_contact(prev[0], pose, min(prev[1], t), t, self.radius_m)
        clearance, what = self.world.nearest(pose, self.radius_m, t)
        self._prev = (pose, t)
        self.min_clearance_m = min(self.min_clearance_m, clearance)
        if hit is not None and not self._in_contact:
            event = af.CollisionEvent(
                stamp_ns=now_ns - round((t - hit.t) * 1e9), x=hit.x, y=hit.y, obstacle=hit.what,
                speed_mps=speed_mps,
            )
            self.collisions.append(event)
            self.count("collisions")
            self.publish(SIM_COLLISION, event)
        self._in_contact = hit is not None or clearance <= 0.0
        self.publish(
            SIM_CLEARANCE,
            af.Clearance(stamp_ns=now_ns, min_clearance_m=clearance, obstacle=what),
        )

    def publish_scene(self, pose: Pose2D, t: float, now_ns: int) -> None:
        ids = [m.id for m in self.world.spec.moving]
        discs = self.world.obstacles_at(t)
        obstacles = [
            (oid, float(x), float(y), float(r)) for oid, (x, y, r) in zip(ids, discs, strict=True)
        ]
        self.publish(
            SCENE,
            scene_from(
                now_ns, path=self.path.msg, robot=pose, robot_radius_m=self.radius_m,
                obstacles=obstacles,
            ),
        )


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """Run the node (``python -m`` and ``antfield node``); 2 on a configuration error."""

    def ready(node: Node[Any]) -> None:
        assert isinstance(node, SensorSimNode)
        node.start_clock_thread()
        if threading.current_thread() is threading.main_thread():
            def on_signal(signum: int, frame: object) -> None:
                node.request_clock(pause=signum == signal.SIGUSR1)

            signal.signal(signal.SIGUSR1, on_signal)
            signal.signal(signal.SIGUSR2, on_signal)

    return run_node(SensorSimNode, argv, bus=bus, on_ready=ready)


if __name__ == "__main__":
    sys.exit(main())
