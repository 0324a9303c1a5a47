"""Launch file parsing: substitutions, overrides, includes and precise errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from stack.errors import ConfigError
from stack.launch.spec import Respawn, load_launch, parse_overrides

BASE = """
name: t
args:
  speed: {default: 2, description: real-time factor}
  planner: {default: iaco, choices: [iaco, astar]}
speed: $(arg speed)
nodes:
  - name: planner
    type: planner
    params: {planner: $(arg planner), note: "at $(arg speed)x in $(dirname)"}
"""


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_arguments_substitute_with_types_and_overrides(tmp_path: Path) -> None:
    p = _write(tmp_path, "a.yaml", BASE)
    r = load_launch(p)
    assert r.spec.speed == 2.0
    assert r.spec.nodes[0].params["planner"] == "iaco"
    assert r.spec.nodes[0].params["note"] == f"at 2x in {tmp_path}"
    r2 = load_launch(p, parse_overrides(["speed:=4", "planner:=astar"]))
    assert r2.spec.speed == 4.0 and r2.args["speed"] == 4
    assert r2.spec.nodes[0].params["planner"] == "astar"


def test_bad_override_and_choice_and_unknown_argument(tmp_path: Path) -> None:
    p = _write(tmp_path, "a.yaml", BASE)
    with pytest.raises(ConfigError, match=r"unknown argument.*nope"):
        load_launch(p, {"nope": "1"})
    with pytest.raises(ConfigError, match=r"planner='dijkstra' is not one of"):
        load_launch(p, {"planner": "dijkstra"})
    with pytest.raises(ConfigError, match="expected name:=value"):
        parse_overrides(["speed=4"])


def test_errors_name_file_and_field(tmp_path: Path) -> None:
    p = _write(tmp_path, "b.yaml", "nodes:\n  - name: x\n    type: planner\n    colour: red\n")
    with pytest.raises(ConfigError, match=r"b.yaml: nodes\[0\].colour: unknown key"):
        load_launch(p)
    p = _write(tmp_path, "c.yaml", "nodes:\n  - name: x\n    type: a\n    module: b\n")
    with pytest.raises(ConfigError, match=r"nodes\[0\]: .*exactly one of 'type'"):
        load_launch(p)
    p = _write(tmp_path, "d.yaml", "nodes:\n  - name: x\n    type: a\n"
               "    respawn: {policy: sometimes}\n")
    with pytest.raises(ConfigError, match=r"nodes\[0\].respawn.policy"):
        load_launch(p)
    p = _write(tmp_path, "e.yaml", "nodes: [\n")
    with pytest.raises(ConfigError, match=r"e.yaml:\d+: not valid YAML"):
        load_launch(p)
    p = _write(tmp_path, "f.yaml", "nodes:\n  - name: x\n    type: $(arg missing)\n")
    with pytest.raises(ConfigError, match=r"nodes\[0\].type: \$\(arg missing\) is not a declared"):
        load_launch(p)
    with pytest.raises(ConfigError, match="no such launch file"):
        load_launch(tmp_path / "absent.yaml")


def test_includes_merge_nodes_pass_args_and_refuse_duplicates(tmp_path: Path) -> None:
    _write(tmp_path, "inc.yaml", "args: {who: {default: a}}\nnodes:\n"
           "  - {name: $(arg who), type: controller}\n")
    p = _write(tmp_path, "top.yaml", "include:\n  - {file: inc.yaml, args: {who: ctl}}\n"
               "nodes:\n  - {name: planner, type: planner}\n")
    r = load_launch(p)
    assert [n.name for n in r.spec.nodes] == ["planner", "ctl"]
    assert r.node_sources["ctl"].name == "inc.yaml"
    dup = _write(tmp_path, "dup.yaml", "include:\n  - {file: inc.yaml, args: {who: planner}}\n"
                 "nodes:\n  - {name: planner, type: planner}\n")
    with pytest.raises(ConfigError, match="used twice: planner"):
        load_launch(dup)
    loop = _write(tmp_path, "loop.yaml", "include:\n  - {file: loop.yaml}\n")
    with pytest.raises(ConfigError, match="nested deeper"):
        load_launch(loop)


def test_respawn_backoff_is_capped() -> None:
    r = Respawn(policy="on-failure", delay_s=0.5, backoff=2.0, max_delay_s=3.0)
    assert [r.delay_for(i) for i in range(4)] == [0.5, 1.0, 2.0, 3.0]


def test_the_recorder_restarts_by_default_and_required_or_respawn_are_checked(
    tmp_path: Path,
) -> None:
    record = load_launch(_write(tmp_path, "r.yaml", BASE + "record: {path: r.mcap}\n")).spec.record
    assert record is not None and not record.required
    assert record.respawn.policy == "on-failure" and record.respawn.max_restarts == 5
    assert record.respawn.delay_for(0) == 0.0
    strict = _write(tmp_path, "s.yaml",
                    BASE + "record: {required: true, respawn: {policy: never}}\n")
    record = load_launch(strict).spec.record
    assert record is not None and record.required and record.respawn.policy == "never"
    bad = _write(tmp_path, "b.yaml", BASE + "record: {respawn: {policy: sometimes}}\n")
    with pytest.raises(ConfigError, match=r"b\.yaml: record\.respawn\.policy: "):
        load_launch(bad)


def test_realtime_priority_out_of_range_names_the_node_and_field(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nnodes:\n  - {name: planner, type: planner, realtime: 99}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: nodes\[0\]\.realtime: .*or equal to 98"):
        load_launch(p)


def test_niceness_out_of_range_names_the_node_and_field(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\nnodes:\n  - {name: planner, type: planner, nice: 40}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: nodes\[0\]\.nice: .*or equal to 19"):
        load_launch(p)


@pytest.mark.parametrize("name", ["demo.yaml", "demo_mavlink.yaml"])
def test_the_demos_schedule_the_controller_then_the_sensor_ahead_of_the_rest(name: str) -> None:
    """The controller under SCHED_FIFO 50, the sensor simulator whose scans trigger its
    ticks at 40, every other node at normal priority; ``*_priority:=0`` turns them off."""
    path = Path(__file__).resolve().parents[2] / "scenarios" / "launch" / name
    prio = {n.name: n.realtime for n in load_launch(path).spec.nodes}
    assert prio.pop("controller") == 50 and prio.pop("sensor_sim") == 40
    assert set(prio.values()) == {0}, prio
    off = load_launch(path, {"controller_priority": "0", "sim_priority": "0"})
    assert {n.realtime for n in off.spec.nodes} == {0}


def test_args_that_are_not_a_mapping_are_one_clear_line(tmp_path: Path) -> None:
    """Found by `antfield bench fuzz`: ``args:`` as a list was an AttributeError."""
    p = _write(tmp_path, "l.yaml", "args:\n  - speed\nnodes:\n  - {name: p, type: planner}\n")
    with pytest.raises(ConfigError, match=r"l\.yaml: args: expected a mapping .*got a list"):
        load_launch(p)


def test_an_include_path_with_a_nul_byte_is_one_clear_line(tmp_path: Path) -> None:
    p = _write(tmp_path, "l.yaml", 'include:\n  - {file: "a\\0.yaml"}\n')
    with pytest.raises(ConfigError, match=r"l\.yaml: include\[0\]: .*embedded null byte"):
        load_launch(p)
