"""The bridge node on an in-memory bus, its ROS 2 side on real Zenoh over loopback, seen
by a stand-in ROS 2 node (tests/ros2/rmw_peer.py, written from rmw_zenoh's design.md)."""

from __future__ import annotations

import queue
import struct
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from stack.messages import antfield as af
from stack.messages.convert import grid_from, path_from, scan_from
from stack.messages.topics import CLOCK, CMD_VEL, GOAL, MAP, ODOM, PATH, SCAN
from stack.nav.grid import GridMap
from stack.nav.interfaces import Pose2D, ScanData
from stack.nodes.ros2_bridge import Ros2BridgeNode, Ros2BridgeParams
from stack.ros2.participant import Participant
from stack.transport.memory import InMemoryBus, MemoryNetwork
from stack.transport.samples import Sample
from tests.helpers.procs import free_port, wait_until
from tests.helpers.ros2 import (
    ENTITY_TOKEN,
    JAZZY_HASHES,
    NODE_TOKEN,
    Received,
    RmwPeer,
    session_config,
)

TS = get_typestore(Stores.ROS2_JAZZY)  # the test's own store: decode as a ROS 2 node would


def h(msgtype: str) -> str:
    return "RIHS01_" + JAZZY_HASHES[msgtype]


class Graph:
    def __init__(self, *, teleop: bool = False, use_sim_time: bool = False) -> None:
        port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{port}"
        net = MemoryNetwork()
        self.test_bus = InMemoryBus("demo", network=net)
        params = Ros2BridgeParams(teleop=teleop, scan_range_max_m=8.0, rate_hz=100.0)
        conf = session_config(listen=self.endpoint)
        self.node = Ros2BridgeNode(
            InMemoryBus("demo", network=net), params, use_sim_time=use_sim_time,
            participant_factory=lambda p: Participant(conf, domain_id=p.domain_id,
                                                      name=p.node_name),
        )
        self.node.start()
        self.thread = threading.Thread(target=self.node.spin, daemon=True)
        self.thread.start()
        self.peer = RmwPeer(self.endpoint)

    def close(self) -> None:
        self.peer.close()
        self.node.request_stop()
        self.thread.join(10.0)
        assert not self.thread.is_alive()
        self.node.close()


@pytest.fixture
def graph() -> Iterator[Graph]:
    g = Graph()
    try:
        yield g
    finally:
        g.close()


@pytest.fixture
def teleop_graph() -> Iterator[Graph]:
    g = Graph(teleop=True)
    try:
        yield g
    finally:
        g.close()


def get(q: queue.Queue[Received], timeout_s: float = 10.0) -> Received:
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"nothing arrived within {timeout_s} s") from None


def test_ros2_graph_introspection_sees_the_node_and_its_endpoints(graph: Graph) -> None:
    def complete(toks: list[str]) -> bool:
        return sum("/antfield_bridge/" in t and "/MP/" in t for t in toks) >= 6

    toks = [t for t in graph.peer.wait_tokens(complete) if graph.peer.zid not in t]
    nodes = [t for t in toks if NODE_TOKEN.match(t)]
    assert nodes == [f"@ros2_lv/0/{graph.node.participant.zid}/0/0/NN/%/%/antfield_bridge"]
    entities = {(m["kind"], m["topic"], m["type"], m["hash"], m["qos"])
                for t in toks if (m := ENTITY_TOKEN.match(t))}
    assert len(entities) == len(toks) - 1  # every other token is of the grammar
    assert ("MP", "%map", "nav_msgs::msg::dds_::OccupancyGrid_", h("nav_msgs/msg/OccupancyGrid"),
            ":1:,1:,:,:,,") in entities
    assert ("MP", "%scan", "sensor_msgs::msg::dds_::LaserScan_", h("sensor_msgs/msg/LaserScan"),
            "2::,5:,:,:,,") in entities
    kinds = {(k, topic) for k, topic, *_ in entities}
    assert {("MP", "%odom"), ("MP", "%tf"), ("MP", "%plan"), ("MP", "%cmd_vel"),
            ("MS", "%goal_pose")} <= kinds
    assert ("MS", "%cmd_vel") not in kinds  # teleop off: no ROS 2 command can come in
    assert ("MP", "%clock") not in kinds  # wall time: no /clock


def test_everything_published_decodes_with_rosbags(graph: Graph) -> None:
    bus, peer = graph.test_bus, graph.peer
    occ = np.zeros((4, 5), dtype=bool)
    occ[1, 2] = True
    bus.publish(MAP, grid_from(GridMap(occ, cell_m=0.25, origin=(0.0, 0.0)), 1_000))
    qs = {
        "/scan": peer.subscribe("/scan", "sensor_msgs::msg::dds_::LaserScan_",
                                h("sensor_msgs/msg/LaserScan")),
        "/odom": peer.subscribe("/odom", "nav_msgs::msg::dds_::Odometry_",
                                h("nav_msgs/msg/Odometry")),
        "/tf": peer.subscribe("/tf", "tf2_msgs::msg::dds_::TFMessage_",
                              h("tf2_msgs/msg/TFMessage")),
        "/plan": peer.subscribe("/plan", "nav_msgs::msg::dds_::Path_", h("nav_msgs/msg/Path")),
        "/cmd_vel": peer.subscribe("/cmd_vel", "geometry_msgs::msg::dds_::TwistStamped_",
                                   h("geometry_msgs/msg/TwistStamped")),
    }
    # joins after the map was published: transient local answers it, as rmw_zenoh does
    map_q = peer.subscribe("/map", "nav_msgs::msg::dds_::OccupancyGrid_",
                           h("nav_msgs/msg/OccupancyGrid"), transient_local=True)
    m = TS.deserialize_cdr(get(map_q).payload, "nav_msgs/msg/OccupancyGrid")
    assert (m.info.width, m.info.height) == (5, 4)
    assert int(np.asarray(m.data).reshape(4, 5)[2, 2]) == 100

    scan = scan_from(ScanData(np.array([1.0, np.inf, 3.0], np.float32), 0.0, 0.1, 8.0), 2_000,
                     sensor_pose=Pose2D(0, 0, 0))
    odom = af.Odometry(stamp_ns=3_000, pose=af.Pose2DMsg(x=1.5, y=2.5, yaw=0.25))
    path = path_from([[0, 0], [1, 1]], 4_000, planner="iaco")
    cmd = af.VelocityCommand(stamp_ns=5_000, vx=0.5, wz=0.25)
    # the first puts may precede the routes to the new subscriptions: repeat until seen
    got: dict[str, Received] = {}

    def all_arrived() -> bool:
        bus.publish(SCAN, scan)
        bus.publish(ODOM, odom)
        bus.publish(PATH, path)
        bus.publish(CMD_VEL, cmd)
        for name, q in qs.items():
            try:
                got.setdefault(name, q.get(timeout=0.05))
            except queue.Empty:
                pass
        return len(got) == len(qs)

    wait_until(all_arrived, 10.0, step_s=0.05)
    assert graph.node.counters.get("/scan.out", 0) > 0
    s = TS.deserialize_cdr(got["/scan"].payload, "sensor_msgs/msg/LaserScan")
    assert list(s.ranges) == [1.0, float("inf"), 3.0] and s.range_max == 8.0
    o = TS.deserialize_cdr(got["/odom"].payload, "nav_msgs/msg/Odometry")
    assert (o.pose.pose.position.x, o.pose.pose.position.y) == (1.5, 2.5)
    t = TS.deserialize_cdr(got["/tf"].payload, "tf2_msgs/msg/TFMessage")
    assert [x.child_frame_id for x in t.transforms] == ["odom", "base_link"]
    p = TS.deserialize_cdr(got["/plan"].payload, "nav_msgs/msg/Path")
    assert [(q.pose.position.x, q.pose.position.y) for q in p.poses] == [(0, 0), (1, 1)]
    c = TS.deserialize_cdr(got["/cmd_vel"].payload, "geometry_msgs/msg/TwistStamped")
    assert (c.twist.linear.x, c.twist.angular.z, c.header.stamp.nanosec) == (0.5, 0.25, 5_000)
    for r in got.values():  # rmw_zenoh's attachment on every sample
        assert r.attachment is not None and len(r.attachment) == 33
        seq, stamp, n, gid = struct.unpack("<qqB16s", r.attachment)
        assert seq >= 1 and stamp > 1_600_000_000 * 10**9 and n == 16 and len(gid) == 16


def _goal_pose(x: float, y: float, frame: str = "map") -> bytes:
    T = TS.types
    msg = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                        frame_id=frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped"))


def _twist(vx: float) -> bytes:
    T = TS.types
    v = T["geometry_msgs/msg/Vector3"]
    msg = T["geometry_msgs/msg/Twist"](linear=v(x=vx, y=0.0, z=0.0), angular=v(x=0.0, y=0.0, z=0.0))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/Twist"))


def _collect(bus: InMemoryBus, topic: Any) -> list[Any]:
    out: list[Any] = []

    def cb(s: Sample[Any]) -> None:
        out.append(s.msg)

    bus.subscribe(topic, cb)
    return out


def _send_until(peer: RmwPeer, pub: Any, cdr: bytes, done: Any, timeout_s: float = 10.0) -> None:
    def again() -> bool:
        peer.put(pub, cdr)
        return bool(done())

    wait_until(again, timeout_s, step_s=0.1)


def test_a_goal_pose_sets_the_mission_goal_and_teleop_off_ignores_cmd_vel(graph: Graph) -> None:
    goals = _collect(graph.test_bus, GOAL)
    cmds = _collect(graph.test_bus, CMD_VEL)
    peer = graph.peer
    cmd_pub = peer.publisher("/cmd_vel", "geometry_msgs::msg::dds_::Twist_",
                             h("geometry_msgs/msg/Twist"))
    goal_pub = peer.publisher("/goal_pose", "geometry_msgs::msg::dds_::PoseStamped_",
                              h("geometry_msgs/msg/PoseStamped"))
    for _ in range(5):
        peer.put(cmd_pub, _twist(1.0))
    # the goal_pose goes after the commands on the same link: once it is in, they were too
    _send_until(peer, goal_pub, _goal_pose(4.0, 3.0), lambda: goals)
    g: af.Goal = goals[0]
    assert (g.x, g.y, g.frame_id, g.goal_id) == (4.0, 3.0, "map", 1)
    peer.put(cmd_pub, _twist(1.0))
    wait_until(lambda: graph.node.counters.get("ticks", 0) > 5, 5.0)
    assert cmds == []  # no ROS 2 command reached the bus
    _send_until(peer, goal_pub, _goal_pose(1.0, 1.0, frame="base_link"),
                lambda: graph.node.counters.get("/goal_pose.rejected", 0) > 0)
    # a goal in another frame is refused, counted, not published (the first one may have
    # been sent more than once until it came)
    assert {(g.x, g.y) for g in goals} == {(4.0, 3.0)}


def test_with_teleop_a_ros2_cmd_vel_drives_and_silence_stops(teleop_graph: Graph) -> None:
    cmds = _collect(teleop_graph.test_bus, CMD_VEL)
    peer = teleop_graph.peer
    pub = peer.publisher("/cmd_vel", "geometry_msgs::msg::dds_::Twist_",
                         h("geometry_msgs/msg/Twist"))
    _send_until(peer, pub, _twist(0.7), lambda: cmds)
    assert cmds[0].vx == 0.7 and cmds[0].frame_id == "base_link"
    wait_until(lambda: cmds[-1].vx == 0.0, 5.0)  # the watchdog's zero after 0.5 s of silence
    toks = peer.tokens()
    assert not any("/MP/" in t and "%cmd_vel" in t and "antfield_bridge" in t for t in toks)


def test_on_sim_time_the_clock_goes_out() -> None:
    g = Graph(use_sim_time=True)
    try:
        q = g.peer.subscribe("/clock", "rosgraph_msgs::msg::dds_::Clock_",
                             h("rosgraph_msgs/msg/Clock"))
        got: list[Received] = []

        def arrived() -> bool:
            g.test_bus.publish(CLOCK, af.Clock(stamp_ns=1, sim_time_ns=2_500_000_000))
            try:
                got.append(q.get(timeout=0.05))
            except queue.Empty:
                return False
            return True

        wait_until(arrived, 10.0)
        c = TS.deserialize_cdr(got[0].payload, "rosgraph_msgs/msg/Clock")
        assert (c.clock.sec, c.clock.nanosec) == (2, 500_000_000)
    finally:
        g.close()


@pytest.mark.parametrize(("params", "match"), [
    ('{"domain_id": 233}', "domain_id"),
    ('{"node_name": "9bridge"}', "ROS 2 name"),
    ('{"ros_namespace": "/a b"}', "ROS 2 name"),
    ('{"teleop": "sometimes"}', "teleop"),
])
def test_bad_parameters_are_one_line_and_exit_2(
    params: str, match: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from stack.nodes.ros2_bridge import main

    assert main(["--params-json", params, "--connect", "tcp/127.0.0.1:1"],
                bus=InMemoryBus("demo")) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1


def test_any_launch_file_can_add_the_bridge_as_it_is(tmp_path: Path) -> None:
    """A teleop-only graph (no planner, no controller): the bridge needs no optional_inputs
    (the simulator's own path input is listed for it)."""
    from tools.cli import main as cli

    root = Path(__file__).resolve().parents[2]
    launch = tmp_path / "teleop.yaml"
    launch.write_text(
        "name: teleop\nnamespace: t\nuse_sim_time: true\nnodes:\n"
        f"  - {{name: sim, type: sensor_sim, params: {{scenario: {root}/scenarios/u_trap.yaml, "
        "publish_goal: false}, optional_inputs: [path]}\n"
        f"  - {{name: rover, type: rover, params: {{scenario: {root}/scenarios/u_trap.yaml}}}}\n"
        "  - {name: ros2, type: ros2_bridge, params: {teleop: true}}\n")
    assert cli(["launch", str(launch), "--check"]) == 0
