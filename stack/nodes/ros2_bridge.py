"""ROS 2 bridge node: the graph as a ROS 2 node on rmw_zenoh, on the same Zenoh network.

A ROS 2 node started with ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` on this machine joins the
graph unchanged when the hub is at ``tcp/127.0.0.1:7447`` (where rmw_zenoh's router
listens): it sees this bridge as the ROS 2 node ``/antfield_bridge`` and its topics
with the standard types, names and QoS (:data:`stack.ros2.convert.OUTBOUND`), on
rmw_zenoh's key expressions with its liveliness tokens and attachments (see
:mod:`stack.ros2.participant`, after ros2/rmw_zenoh ``docs/design.md``).

Outbound (bus -> ROS 2), converted as each message arrives: ``map`` -> ``/map``
(transient local: a late ``ros2 topic echo`` or rviz2 gets it), ``scan`` -> ``/scan``,
``odom`` -> ``/odom`` and ``/tf`` (``map`` -> ``odom`` -> ``base_link``, REP 105),
``path`` -> ``/plan``, ``cmd_vel`` -> ``/cmd_vel`` (TwistStamped, or Twist with
``cmd_vel_stamped: false``), and ``clock`` -> ``/clock`` when the node runs on sim time.

Inbound (ROS 2 -> bus), on the node thread: ``/goal_pose`` (PoseStamped, rviz2's
"2D Goal Pose") becomes the mission goal, with the next ``goal_id``; with ``teleop:
true`` only, ``/cmd_vel`` (Twist or TwistStamped, from teleop_twist_keyboard or any
ROS 2 node) becomes the rover's ``cmd_vel``, and a zero command follows once teleop
has been silent for ``teleop_timeout_s``. Without ``teleop`` the bridge has no
``/cmd_vel`` subscription at all, so no ROS 2 command can reach the rover. With teleop,
the bridge does not mirror ``cmd_vel`` back to ROS 2 (the teleop node's own topic is it).

The ROS 2 side is its own Zenoh session (one rmw context), opened with the node's
transport flags; samples from this bridge's own publishers are ignored by their GID.
"""

from __future__ import annotations

import argparse
import collections
import logging
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from pydantic import Field

from stack.errors import AntfieldError, ConfigError
from stack.maps.scenario import load_scenario
from stack.messages import antfield as af
from stack.messages.topics import CLOCK, CMD_VEL, GOAL, MAP, ODOM, PATH, SCAN, Topic
from stack.nodes.base import Node, NodeParams, run_node
from stack.ros2 import convert as rc
from stack.ros2.attachment import decode_attachment
from stack.ros2.names import MAX_DOMAIN_ID, fully_qualified
from stack.ros2.participant import Participant, RosPublisher
from stack.transport.bus import BaseBus
from stack.transport.config import transport_config_from_args
from stack.transport.samples import Sample

log = logging.getLogger("stack.nodes.ros2_bridge")

INBOX_DEPTH = 64
"""Inbound ROS 2 samples held for the node thread; older ones are dropped and counted."""


class Ros2BridgeParams(NodeParams):
    """Domain, node name, frames and what the ROS 2 side may do."""

    domain_id: int = Field(default=0, ge=0, le=MAX_DOMAIN_ID, description="ROS_DOMAIN_ID")
    node_name: str = Field(default="antfield_bridge", description="ROS 2 node name")
    ros_namespace: str = Field(default="/", description="ROS 2 namespace of node and topics")
    teleop: bool = Field(default=False, description="let ROS 2 /cmd_vel drive the rover")
    teleop_timeout_s: float = Field(default=0.5, gt=0.0, description="zero command after")
    cmd_vel_stamped: bool = Field(default=True, description="/cmd_vel out as TwistStamped")
    goal_tolerance_m: float = Field(default=0.5, gt=0.0, description="of a /goal_pose goal")
    scenario: str | None = Field(default=None, description="scenario YAML: the LiDAR's range")
    scan_range_max_m: float = Field(default=30.0, gt=0.0, description="without a scenario")
    map_frame: str = "map"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    laser_frame: str = "base_link"
    rate_hz: float = Field(default=50.0, gt=0.0, le=1000.0, description="teleop watchdog")


ParticipantFactory = Callable[[Ros2BridgeParams], Participant]


class Ros2BridgeNode(Node[Ros2BridgeParams]):
    """map, scan, odom, path, cmd_vel, clock -> ROS 2; /goal_pose (and teleop) -> bus."""

    TYPE = "ros2_bridge"
    PARAMS = Ros2BridgeParams
    PUBLISHES = ("goal", "cmd_vel")
    SUBSCRIBES = ()
    """None that needs a producer: as the Foxglove bridge and the recorder, it mirrors
    whichever of map, scan, odom, path, cmd_vel and clock the graph has (and reads goal
    for the next goal_id), so any launch file can add it as it is."""

    def __init__(
        self, bus: BaseBus, params: Ros2BridgeParams, *,
        participant_factory: ParticipantFactory | None = None, **kw: Any,
    ) -> None:
        super().__init__(bus, params, **kw)
        p = params
        try:
            fully_qualified(p.node_name, p.ros_namespace)
        except ConfigError as err:
            raise ConfigError(f"node {self.name}: {err}") from None
        self.frames = rc.Frames(p.map_frame, p.odom_frame, p.base_frame, p.laser_frame)
        self.range_max_m = p.scan_range_max_m
        if p.scenario is not None:
            spec = load_scenario(p.scenario).spec
            if spec is not None:
                self.range_max_m = float(spec.lidar.range_max_m)
        self._factory = participant_factory
        self.participant: Participant | None = None
        self._pubs: dict[str, RosPublisher] = {}
        self._inbox: collections.deque[tuple[rc.RosTopic, bytes, bytes | None]] = (
            collections.deque(maxlen=INBOX_DEPTH)
        )
        self._inbox_lock = threading.Lock()
        self._own: frozenset[bytes] = frozenset()
        self._goal_id = 0
        self._teleop_last_ns: int | None = None

    def configure(self, args: argparse.Namespace) -> None:
        if self._factory is None:
            zconf = transport_config_from_args(args).to_zenoh()
            self._factory = lambda p: Participant(
                zconf, domain_id=p.domain_id, name=p.node_name, namespace=p.ros_namespace
            )

    @property
    def rate_hz(self) -> float:
        return self.params.rate_hz

    # --- set-up -----------------------------------------------------------------------------
    def _topic(self, t: rc.RosTopic) -> rc.RosTopic:
        """The topic under the bridge's ROS 2 namespace."""
        name = fully_qualified(t.name.lstrip("/"), self.params.ros_namespace)
        return rc.RosTopic(name, t.msgtype, t.qos, t.antfield)

    def setup(self) -> None:
        if self._factory is None:
            raise ConfigError(f"node {self.name}: no ROS 2 participant (run it with run_node)")
        part = self.participant = self._factory(self.params)
        p = self.params
        for t in rc.OUTBOUND:
            if t.name == "/clock" and not self.use_sim_time:
                continue
            if t.name == "/cmd_vel":
                if p.teleop:
                    continue
                if not p.cmd_vel_stamped:
                    t = rc.RosTopic(t.name, rc.TWIST, t.qos, t.antfield)
            self._pubs[t.name] = part.publisher(self._topic(t))
        self._own = part.own_gids
        inbound = [rc.GOAL_POSE]
        if p.teleop:
            inbound += [rc.TELEOP_TWIST, rc.TELEOP_TWIST_STAMPED]
        for t in inbound:
            rt = self._topic(t)
            part.subscribe(rt, self._on_ros(rt))
        self._out(MAP, "/map", lambda m: rc.grid_to_ros(m))
        self._out(SCAN, "/scan", lambda m: rc.scan_to_ros(
            m, frame_id=self.frames.laser, range_max_m=self.range_max_m))
        self.bus.subscribe(ODOM, self._on_odom)
        self._out(PATH, "/plan", rc.path_to_ros)
        if not p.teleop:
            self._out(CMD_VEL, "/cmd_vel",
                      lambda m: rc.cmd_to_ros(m, stamped=p.cmd_vel_stamped))
        if self.use_sim_time:
            self._out(CLOCK, "/clock", rc.clock_to_ros)
        self.last_goal = self.keep_latest(GOAL)

    def _out(self, topic: Topic[Any], ros_name: str, make: Callable[[Any], Any]) -> None:
        pub = self._pubs[ros_name]

        def on_sample(sample: Sample[Any]) -> None:
            self._put(pub, lambda: make(sample.msg))

        self.bus.subscribe(topic, on_sample)

    def _put(self, pub: RosPublisher, make: Callable[[], Any]) -> None:
        try:
            pub.put(rc.serialize(make()))
        except AntfieldError as err:
            self.count(f"{pub.topic.name}.convert_errors")
            log.warning("%s: %s", pub.topic.name, err)
        else:
            self.count(f"{pub.topic.name}.out")

    def _on_odom(self, sample: Sample[af.Odometry]) -> None:
        msg = sample.msg
        self._put(self._pubs["/odom"], lambda: rc.odom_to_ros(msg, self.frames))
        self._put(self._pubs["/tf"], lambda: rc.tf_of_odom(msg, self.frames))

    def _on_ros(self, topic: rc.RosTopic) -> Callable[[bytes, bytes | None], None]:
        def on_sample(payload: bytes, attachment: bytes | None) -> None:  # a Zenoh thread
            with self._inbox_lock:
                if len(self._inbox) == self._inbox.maxlen:
                    self.count("ros2_in.dropped")
                self._inbox.append((topic, payload, attachment))
            self.trigger()

        return on_sample

    # --- the node thread --------------------------------------------------------------------
    def tick(self, now_ns: int) -> None:
        while True:
            with self._inbox_lock:
                if not self._inbox:
                    break
                topic, payload, attachment = self._inbox.popleft()
            self._take(topic, payload, attachment, now_ns)
        self._teleop_watchdog(now_ns)

    def _take(self, topic: rc.RosTopic, payload: bytes, attachment: bytes | None,
              now_ns: int) -> None:
        """One inbound ROS 2 sample: checked, decoded and published on the bus; anything
        wrong with it is counted and logged in one line, never raised."""
        name = topic.name
        try:
            att = decode_attachment(attachment)
            if att.source_gid in self._own:
                return
            ros = rc.deserialize(payload, topic.msgtype)
            if topic.antfield == "goal":
                self.publish_goal(ros, now_ns)
            else:
                self.publish(CMD_VEL, rc.command_of_ros(ros, stamp_ns=max(now_ns, 0),
                                                        frames=self.frames))
                self._teleop_last_ns = now_ns
                self.count("teleop.in")
        except (AntfieldError, ValueError) as err:  # pydantic's ValidationError is a ValueError
            self.count(f"{name}.rejected")
            log.warning("%s: %s", name, str(err).splitlines()[0])

    def publish_goal(self, ros: Any, now_ns: int) -> None:
        latest = self.last_goal.msg
        self._goal_id = max(self._goal_id, latest.goal_id if latest is not None else 0) + 1
        goal = rc.goal_of_ros(ros, goal_id=self._goal_id,
                              tolerance_m=self.params.goal_tolerance_m,
                              frames=self.frames, stamp_ns=max(now_ns, 0))
        self.publish(GOAL, goal)
        self.count("goal_pose.in")
        log.info("goal %d from ROS 2: (%.2f, %.2f)", goal.goal_id, goal.x, goal.y)

    def _teleop_watchdog(self, now_ns: int) -> None:
        last = self._teleop_last_ns
        if last is None or now_ns - last < round(self.params.teleop_timeout_s * 1e9):
            return
        self._teleop_last_ns = None
        self.publish(CMD_VEL, af.VelocityCommand(stamp_ns=max(now_ns, 0),
                                                 frame_id=self.frames.base))
        self.count("teleop.timeouts")

    def on_stop(self) -> None:
        if self.participant is not None:
            self.participant.close()


def main(argv: Sequence[str] | None = None, *, bus: BaseBus | None = None) -> int:
    """Run the node (``python -m`` and ``antfield node``); 2 on a configuration error."""
    return run_node(Ros2BridgeNode, argv, bus=bus)


if __name__ == "__main__":
    sys.exit(main())
