"""Check a resolved launch file against the node and topic registries and turn it into
processes to start.

Checks before anything starts: every node type is registered, every parameter is
known to the node's parameter model and valid, and every topic a node subscribes to
(after its remaps) has a producer in the graph, is optional in the topic registry or
is listed in the node's ``optional_inputs``. Every error names the file and field.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from stack.errors import AntfieldError, ConfigError, UnknownName
from stack.launch.registry import NodeType, get_node_type
from stack.launch.spec import NAME_RE, NodeSpec, ResolvedLaunch
from stack.launch.supervisor import ProcessSpec
from stack.maps._validate import safe_load as safe_load_yaml
from stack.maps.scenario import load_scenario
from stack.messages.topics import TOPICS


@dataclass(frozen=True)
class PlannedNode:
    """A node ready to start: its spec, type (None for a plain module) and parameters."""

    spec: NodeSpec
    node_type: NodeType | None
    params: dict[str, Any]
    source: Path
    index: int

    @property
    def module(self) -> str:
        if self.node_type is not None:
            return self.node_type.module
        assert self.spec.module is not None
        return self.spec.module

    def topics(self, which: str) -> set[str]:
        """Published or subscribed topic names after this node's remaps."""
        if self.node_type is None:
            return set()
        names = self.node_type.publishes if which == "publishes" else self.node_type.subscribes
        return {self.spec.remap.get(n, n) for n in names}




def with_namespace(launch: ResolvedLaunch, namespace: str | None,
                   where: str = "--namespace") -> ResolvedLaunch:
    """``launch`` moved into ``namespace`` (None: as the file says), without editing the
    file: every node, the recorder, the launcher's own topics and its hub file follow the
    graph's namespace. A node's own ``namespace:`` stays, it was asked for by name."""
    if namespace is None or namespace == launch.spec.namespace:
        return launch
    if not NAME_RE.match(namespace):
        raise ConfigError(f"{where} {namespace!r}: a graph's namespace is letters, digits and "
                          "underscores, not starting with a digit (e.g. robot1)")
    spec = launch.spec.model_copy(update={"namespace": namespace})
    return launch.model_copy(update={"spec": spec})


def graph_namespaces(launch: ResolvedLaunch) -> list[str]:
    """Every namespace the graph's nodes are in: the graph's, then the nodes' own."""
    out = [launch.spec.namespace]
    out += sorted({n.namespace for n in launch.spec.nodes if n.namespace} - set(out))
    return out


def _load_params_file(spec: NodeSpec, source: Path, i: int) -> dict[str, Any]:
    if spec.params_file is None:
        return {}
    p = Path(spec.params_file)
    if not p.is_absolute() and not p.exists():
        p = source.parent / p
    try:
        data = safe_load_yaml(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{source}: nodes[{i}].params_file: {p}: no such file") from None
    except (OSError, ValueError) as err:  # ValueError: undecodable, or a NUL in the path
        raise ConfigError(f"{source}: nodes[{i}].params_file: {p}: cannot read: {err}; "
                          "name a YAML file of parameters") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: nodes[{i}].params_file: {p}: not valid YAML: {err}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: nodes[{i}].params_file: {p}: expected a mapping of parameters"
        )
    return data


def plan_graph(launch: ResolvedLaunch, *, speed: float | None = None) -> list[PlannedNode]:
    """Validate every node of the launch file; raises ConfigError naming file and field."""
    planned: list[PlannedNode] = []
    checked: set[str] = set()
    for i, spec in enumerate(launch.spec.nodes):
        source = launch.node_sources.get(spec.name, launch.source)
        node_type: NodeType | None = None
        if spec.type is not None:
            try:
                node_type = get_node_type(spec.type)
            except UnknownName as err:
                raise ConfigError(f"{source}: nodes[{i}].type: {err}") from None
        params = {**_load_params_file(spec, source, i), **spec.params}
        if node_type is not None:
            model = node_type.params_model()
            if speed is not None and "speed" in model.model_fields and "speed" not in spec.params:
                params["speed"] = speed
            elif "speed" in model.model_fields and "speed" not in params:
                params["speed"] = launch.spec.speed
            try:
                params = model.model_validate(params).model_dump(mode="json")
            except ValidationError as err:
                first = err.errors()[0]
                field = ".".join(str(p) for p in first["loc"])
                msg = "unknown parameter" if first["type"] == "extra_forbidden" else first["msg"]
                raise ConfigError(
                    f"{source}: nodes[{i}] ({spec.name}).params.{field}: {msg} "
                    f"(node type {node_type.name} takes: {', '.join(model.model_fields)})"
                ) from None
            _check_algorithm_params(node_type.name, params, source, i, spec.name)
            _check_scenario(params, source, i, spec.name, checked)
        planned.append(PlannedNode(spec, node_type, params, source, i))
    _check_topics(planned)
    return planned


def _check_scenario(params: dict[str, Any], source: Path, i: int, name: str,
                    checked: set[str]) -> None:
    """A node's ``scenario`` file exists and is a valid scenario (with its map), checked
    once per file: a mistyped path fails the check, not the node after it started."""
    scenario = params.get("scenario")
    if not scenario or str(scenario) in checked:
        return
    try:
        load_scenario(str(scenario))
    except AntfieldError as err:
        raise ConfigError(f"{source}: nodes[{i}] ({name}).params.scenario: {err}") from None
    checked.add(str(scenario))


def _check_algorithm_params(
    node_type: str, params: dict[str, Any], source: Path, i: int, name: str
) -> None:
    """A planner or controller node's ``params`` against its algorithm's own model, so a
    parameter the chosen algorithm does not take fails here, not in a respawn loop."""
    if node_type == "planner":
        from stack.nav.planners import make_params
    elif node_type == "controller":
        from stack.nav.controllers import make_params
    else:
        return
    algorithm = params.get(node_type)
    if not isinstance(algorithm, str):
        return
    try:
        make_params(algorithm, params.get("params") or {})
    except ConfigError as err:
        raise ConfigError(f"{source}: nodes[{i}] ({name}).params.params: {err}") from None


def _check_topics(planned: list[PlannedNode]) -> None:
    produced: set[str] = set()
    for node in planned:
        produced |= node.topics("publishes")
    for node in planned:
        for topic in sorted(node.topics("subscribes")):
            registered = TOPICS.get(topic)
            if topic in produced or topic in node.spec.optional_inputs:
                continue
            if registered is not None and registered.optional:
                continue
            raise ConfigError(
                f"{node.source}: nodes[{node.index}] ({node.spec.name}) subscribes to "
                f"{topic!r} but no node in the graph publishes it; add a producer, remap it, or "
                f"list it in optional_inputs"
            )


def node_argv(
    node: PlannedNode, namespace: str, use_sim_time: bool, transport: list[str]
) -> list[str]:
    """The command line of one node process (the common node flags)."""
    argv = [sys.executable, "-m", node.module, "--name", node.spec.name,
            "--namespace", node.spec.namespace or namespace,
            "--params-json", json.dumps(node.params, separators=(",", ":"))]
    if use_sim_time:
        argv.append("--use-sim-time")
    for src, dst in node.spec.remap.items():
        argv += ["--remap", f"{src}:={dst}"]
    return argv + transport + list(node.spec.args)


def process_specs(
    launch: ResolvedLaunch, planned: list[PlannedNode], transport: list[str]
) -> list[ProcessSpec]:
    """One ProcessSpec per planned node, in launch file order."""
    return [
        ProcessSpec(
            name=n.spec.name,
            argv=node_argv(n, launch.spec.namespace, launch.spec.use_sim_time, transport),
            env=dict(n.spec.env),
            respawn=n.spec.respawn,
            required=n.spec.required,
            nice=n.spec.nice,
            realtime=n.spec.realtime,
        )
        for n in planned
    ]
