"""Node types by name: the launcher's catalogue of what it can start.

A node type names a node class as ``module:Class`` and a one-line summary. The class
itself declares what it is (``TYPE``, ``PARAMS``, ``PUBLISHES``, ``SUBSCRIBES``: see
:class:`stack.nodes.base.Node`); the entry imports it only when a launch file is
checked or the node is run, so ``antfield --help`` stays fast. Topic names are the
topic registry's (:mod:`stack.messages.topics`), before remapping. Each module also
runs as ``python -m MODULE`` through its ``main(argv)``, with the common node flags
(``--name``, ``--namespace``, ``--params-json``, ``--use-sim-time``, ``--remap a:=b``
and the transport flags).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol, cast

from pydantic import BaseModel

from stack.errors import UnknownName


class NodeClass(Protocol):
    """What a registered class declares (every :class:`stack.nodes.base.Node` does)."""

    TYPE: str
    PARAMS: type[BaseModel]
    PUBLISHES: tuple[str, ...]
    SUBSCRIBES: tuple[str, ...]


@dataclass(frozen=True)
class NodeType:
    """One entry: the registry name, the class as ``module:Class`` and a summary."""

    name: str
    target: str
    summary: str

    @property
    def module(self) -> str:
        return self.target.partition(":")[0]

    @cached_property
    def node_class(self) -> NodeClass:
        """The class (imported on first use); its ``TYPE`` must be this entry's name."""
        mod, _, cls = self.target.partition(":")
        node_cls = cast(NodeClass, getattr(importlib.import_module(mod), cls))
        if self.name != node_cls.TYPE:
            raise TypeError(f"{self.target}.TYPE is {node_cls.TYPE!r}, registered {self.name!r}")
        return node_cls

    @property
    def publishes(self) -> tuple[str, ...]:
        return self.node_class.PUBLISHES

    @property
    def subscribes(self) -> tuple[str, ...]:
        return self.node_class.SUBSCRIBES

    def params_model(self) -> type[BaseModel]:
        """The node's parameter model."""
        return self.node_class.PARAMS

    def entry_point(self) -> Callable[[Sequence[str]], int]:
        """The module's ``main(argv) -> exit code``, what ``python -m MODULE`` runs."""
        main = getattr(importlib.import_module(self.module), "main", None)
        if not callable(main):
            raise TypeError(f"{self.module} has no main(argv)")
        return cast(Callable[[Sequence[str]], int], main)


NODE_TYPES: dict[str, NodeType] = {
    t.name: t
    for t in (
        NodeType(
            "planner", "stack.nodes.planner:PlannerNode",
            "map + odometry + goal -> global path (any registered global planner)",
        ),
        NodeType(
            "controller", "stack.nodes.controller:ControllerNode",
            "path + scan + odometry -> velocity command at a fixed rate; mission status",
        ),
        NodeType(
            "rover", "stack.nodes.rover:RoverNode",
            "direct-mode rover kinematics: velocity command -> odometry",
        ),
        NodeType(
            "sensor_sim", "robot_sim.nodes.sensor_sim:SensorSimNode",
            "world, LiDAR and the clock master: map and goal (latched), scan, collisions, "
            "clearance, scene, clock",
        ),
        NodeType(
            "vehicle_bridge", "stack.nodes.vehicle_bridge:VehicleBridgeNode",
            "MAVLink vehicle: velocity command -> setpoints, telemetry -> odometry; vehicle "
            "status, raw MAVLink; optional mission (AUTO) mode",
        ),
        NodeType(
            "mavlink_rover", "robot_sim.nodes.mavlink_rover:MavlinkRoverNode",
            "simulated ArduPilot-like rover on a MAVLink URL; true pose on sim/truth",
        ),
        NodeType(
            "foxglove_bridge", "stack.nodes.foxglove_bridge:FoxgloveBridgeNode",
            "live view: every key of the namespace relayed to a Foxglove WebSocket server on "
            "127.0.0.1 (raw subscription, so it needs no producer)",
        ),
        NodeType(
            "ros2_bridge", "stack.nodes.ros2_bridge:Ros2BridgeNode",
            "ROS 2 on rmw_zenoh: map, scan, odom, tf, plan, cmd_vel, clock out with standard "
            "types; /goal_pose in (and /cmd_vel with teleop)",
        ),
    )
}


def get_node_type(name: str) -> NodeType:
    try:
        return NODE_TYPES[name]
    except KeyError:
        raise UnknownName("node type", name, list(NODE_TYPES)) from None


def run_node_type(name: str, argv: Sequence[str]) -> Any:
    """Run node type ``name`` in this process with ``argv``: its exit code."""
    return get_node_type(name).entry_point()(list(argv))
