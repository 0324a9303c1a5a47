"""Launch graph checks before anything starts: node types, parameters, topic producers.

Every refusal is a ConfigError naming the launch file and the field; optional inputs
and remaps make an otherwise missing producer legal.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.launch.graph import PlannedNode, plan_graph, process_specs
from stack.launch.spec import load_launch

ROOT = Path(__file__).resolve().parents[2]
SENSOR = ("  - {name: sensor_sim, type: sensor_sim, params: {scenario: "
          + str(ROOT / "scenarios/static_0.yaml") + "}%s}\n")
ROVER = "  - {name: rover, type: rover%s}\n"
PLANNER = "  - {name: planner, type: planner%s}\n"
CONTROLLER = "  - {name: controller, type: controller%s}\n"


def _launch(tmp_path: Path, *nodes: str, speed: float = 2.0) -> Path:
    p = tmp_path / "g.yaml"
    p.write_text(f"name: g\nspeed: {speed}\nnodes:\n" + "".join(nodes))
    return p


def _plan(path: Path) -> list[PlannedNode]:
    return plan_graph(load_launch(path))


def _demo(**extra: str) -> tuple[str, ...]:
    """The four demo nodes, each with ``extra[name]`` appended to its mapping."""
    return (
        SENSOR % extra.get("sensor_sim", ""),
        ROVER % extra.get("rover", ""),
        PLANNER % extra.get("planner", ""),
        CONTROLLER % extra.get("controller", ""),
    )


def test_the_demo_graph_is_legal_and_the_speed_reaches_the_clock_master(tmp_path: Path) -> None:
    planned = _plan(_launch(tmp_path, *_demo(), speed=3.0))
    assert [n.spec.name for n in planned] == ["sensor_sim", "rover", "planner", "controller"]
    assert planned[0].params["speed"] == 3.0
    assert planned[3].params["rate_hz"] == 20.0  # defaults filled by the node's model
    launch = load_launch(tmp_path / "g.yaml")
    specs = process_specs(launch, planned, ["--connect", "tcp/127.0.0.1:7447"])
    argv = list(specs[3].argv)
    assert argv[1:3] == ["-m", "stack.nodes.controller"]
    assert argv[-2:] == ["--connect", "tcp/127.0.0.1:7447"]


def test_unknown_node_type_names_the_file_and_field(tmp_path: Path) -> None:
    p = _launch(tmp_path, "  - {name: planner, type: plannr}\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(p))}: nodes\[0\]\.type: .*plannr"):
        _plan(p)


def test_unknown_parameter_names_the_file_node_and_field(tmp_path: Path) -> None:
    p = _launch(tmp_path, *_demo(planner=", params: {plannr: iaco}"))
    with pytest.raises(
        ConfigError,
        match=rf"^{re.escape(str(p))}: nodes\[2\] \(planner\)\.params\.plannr: unknown parameter",
    ):
        _plan(p)


def test_unknown_nested_parameter_and_bad_value(tmp_path: Path) -> None:
    p = _launch(tmp_path, *_demo(controller=", params: {progress: {bogus: 1}}"))
    with pytest.raises(ConfigError, match=r"nodes\[3\] \(controller\)\.params\.progress\.bogus"):
        _plan(p)
    p = _launch(tmp_path, *_demo(controller=", params: {rate_hz: -5}"))
    with pytest.raises(ConfigError, match=r"g\.yaml: nodes\[3\] \(controller\)\.params\.rate_hz"):
        _plan(p)


def test_missing_params_file_names_the_field(tmp_path: Path) -> None:
    p = _launch(tmp_path, *_demo(planner=", params_file: nowhere.yaml"))
    with pytest.raises(ConfigError, match=r"g\.yaml: nodes\[2\]\.params_file: .*no such file"):
        _plan(p)


def test_a_subscription_without_producer_is_refused(tmp_path: Path) -> None:
    p = _launch(tmp_path, SENSOR % "", PLANNER % "", CONTROLLER % "")  # no rover: no odom
    with pytest.raises(
        ConfigError,
        match=rf"^{re.escape(str(p))}: nodes\[0\] \(sensor_sim\) subscribes to 'odom' but no node",
    ):
        _plan(p)


def test_optional_inputs_make_a_missing_producer_legal(tmp_path: Path) -> None:
    opt = ", optional_inputs: [odom]"
    p = _launch(tmp_path, SENSOR % opt, PLANNER % opt, CONTROLLER % "")
    with pytest.raises(ConfigError, match=r"nodes\[2\] \(controller\) subscribes to 'odom'"):
        _plan(p)  # every subscriber must say so, not only the first
    p = _launch(tmp_path, SENSOR % opt, PLANNER % opt, CONTROLLER % opt)
    assert len(_plan(p)) == 3


def test_a_remap_moves_the_topic_and_both_ends_must_agree(tmp_path: Path) -> None:
    p = _launch(tmp_path, *_demo(sensor_sim=", remap: {scan: lidar}"))
    with pytest.raises(ConfigError, match=r"nodes\[3\] \(controller\) subscribes to 'scan'"):
        _plan(p)
    p = _launch(tmp_path, *_demo(sensor_sim=", remap: {scan: lidar}",
                                 controller=", remap: {scan: lidar}"))
    planned = _plan(p)
    assert "lidar" in planned[0].topics("publishes")
    assert "lidar" in planned[3].topics("subscribes")
    argv = process_specs(load_launch(p), planned, [])[3].argv
    assert "scan:=lidar" in argv


def test_algorithm_parameters_are_checked_against_the_chosen_algorithm(tmp_path: Path) -> None:
    ok = _demo(controller=", params: {controller: iapf, params: {reverse: false}}")
    assert _plan(_launch(tmp_path, *ok))[3].params["params"] == {"reverse": False}
    dwa = ", params: {controller: dwa, params: {reverse: false}}"
    p = _launch(tmp_path, *_demo(controller=dwa))
    with pytest.raises(ConfigError, match=r"nodes\[3\] \(controller\)\.params\.params: "
                       r"controller 'dwa' parameters: reverse"):
        _plan(p)
    p = _launch(tmp_path, *_demo(planner=", params: {planner: astar, params: {ants: 5}}"))
    with pytest.raises(ConfigError, match=r"planner 'astar' parameters: ants"):
        _plan(p)


def test_a_params_file_that_is_no_text_file_is_one_clear_line(tmp_path: Path) -> None:
    """A params_file naming a folder or a binary file was an IsADirectoryError or a
    UnicodeDecodeError traceback."""
    (tmp_path / "binary.yaml").write_bytes(b"\xff\xfe\x00")
    for name in (".", "binary.yaml"):
        p = _launch(tmp_path, *_demo(planner=f", params_file: {name}"))
        with pytest.raises(ConfigError, match=r"g\.yaml: nodes\[2\]\.params_file: .*cannot read"):
            _plan(p)
