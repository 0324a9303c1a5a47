"""Node types by name: what each runs, publishes and subscribes to (for launch checks).

A node type is a module run as ``python -m MODULE`` with the common node flags
(``--name``, ``--namespace``, ``--params-json``, ``--use-sim-time``, ``--remap a:=b``
and the transport flags). Topic names are the registry's (stack.messages.topics),
before remapping. ``params`` names the node's pydantic parameter model as
``module:Class``, imported only when a launch file is checked.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from pydantic import BaseModel

from stack.errors import UnknownName


@dataclass(frozen=True)
class NodeType:
    name: str
    module: str
    summary: str
    publishes: tuple[str, ...]
    subscribes: tuple[str, ...]
    params: str

    def params_model(self) -> type[BaseModel]:
        """The node's parameter model (imported on first use)."""
        mod, _, cls = self.params.partition(":")
        model = getattr(importlib.import_module(mod), cls)
        assert isinstance(model, type) and issubclass(model, BaseModel)
        return model


NODE_TYPES: dict[str, NodeType] = {
    t.name: t
    for t in (
        NodeType(
            "planner",
            "stack.nodes.planner",
            "map + odometry + goal -> global path (any registered global planner)",
            publishes=("path", "node/status"),
            subscribes=("map", "odom", "goal", "path/blocked", "clock"),
            params="stack.nodes.planner:PlannerNodeParams",
        ),
        NodeType(
            "controller",
            "stack.nodes.controller",
            "path + scan + odometry -> velocity command at a fixed rate; mission status",
            publishes=("cmd_vel", "mission/status", "path/blocked", "node/status"),
            subscribes=("path", "scan", "odom", "goal", "clock"),
            params="stack.nodes.controller:ControllerNodeParams",
        ),
        NodeType(
            "rover",
            "stack.nodes.rover",
            "direct-mode rover kinematics: velocity command -> odometry",
            publishes=("odom", "tf", "node/status"),
            subscribes=("cmd_vel", "clock"),
            params="stack.nodes.rover:RoverNodeParams",
        ),
        NodeType(
            "sensor_sim",
            "robot_sim.nodes.sensor_sim",
            "world, LiDAR and the clock master: map and goal (latched), scan, collisions, "
            "clearance, scene, clock",
            publishes=("map", "goal", "scan", "clock", "sim/collision", "sim/clearance",
                       "scene", "node/status"),
            subscribes=("odom", "path", "clock/control", "sim/truth"),
            params="robot_sim.nodes.sensor_sim:SensorSimParams",
        ),
        NodeType(
            "vehicle_bridge",
            "stack.nodes.vehicle_bridge",
            "MAVLink vehicle: velocity command -> setpoints, telemetry -> odometry; vehicle "
            "status, raw MAVLink; optional mission (AUTO) mode",
            publishes=("odom", "vehicle/status", "mavlink/raw", "log", "node/status"),
            subscribes=("cmd_vel", "goal", "path", "mission/status", "clock"),
            params="stack.nodes.vehicle_bridge:VehicleBridgeParams",
        ),
        NodeType(
            "mavlink_rover",
            "robot_sim.nodes.mavlink_rover",
            "simulated ArduPilot-like rover on a MAVLink URL; true pose on sim/truth",
            publishes=("sim/truth", "node/status"),
            subscribes=(),
            params="robot_sim.nodes.mavlink_rover:MavlinkRoverParams",
        ),
        NodeType(
            "foxglove_bridge",
            "stack.nodes.foxglove_bridge",
            "live view: every key of the namespace relayed to a Foxglove WebSocket server on "
            "127.0.0.1 (raw subscription, so it needs no producer)",
            publishes=(),
            subscribes=(),
            params="stack.nodes.foxglove_bridge:FoxgloveBridgeParams",
        ),
    )
}


def get_node_type(name: str) -> NodeType:
    try:
        return NODE_TYPES[name]
    except KeyError:
        raise UnknownName("node type", name, list(NODE_TYPES)) from None
