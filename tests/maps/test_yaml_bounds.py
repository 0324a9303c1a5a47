"""Every YAML file antfield reads goes through one bounded loader
(``stack.maps._validate.safe_load``): nesting, aliases and unreadable scalars are one
clear line naming the file and line, in time bounded by the file's size. Each case was
found by ``antfield bench fuzz`` (a traceback, or seconds of CPU for a few kilobytes)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml

from stack.errors import ConfigError, MapFormatError
from stack.launch.spec import load_launch
from stack.maps._validate import MAX_YAML_DEPTH, MAX_YAML_NODES, safe_load
from stack.maps.ros import parse_ros_yaml
from stack.maps.scenario import parse_scenario_spec

DEEP_FLOW = "x: " + "[" * 1000 + "]" * 1000
"""PyYAML took 6.6 s to scan this, then raised RecursionError."""
LAUGHS = "a: &a [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n" + "".join(
    f"{b}: &{b} [{', '.join([f'*{a}'] * 10)}]\n" for a, b in zip("abcde", "bcdef", strict=True))
"""Ten to the sixth nodes in 250 bytes: aliases of aliases."""


def test_nesting_is_bounded_as_it_is_scanned() -> None:
    t0 = time.process_time()
    with pytest.raises(yaml.YAMLError, match=f"nested deeper than {MAX_YAML_DEPTH} levels"):
        safe_load(DEEP_FLOW)
    assert time.process_time() - t0 < 0.5
    block = "\n".join("  " * i + "a:" for i in range(MAX_YAML_DEPTH + 2)) + " 1\n"
    with pytest.raises(yaml.YAMLError, match="nested deeper"):
        safe_load(block)
    ok = "x: " + "[" * (MAX_YAML_DEPTH - 1) + "]" * (MAX_YAML_DEPTH - 1)
    assert safe_load(ok) is not None


def test_aliases_are_bounded_by_the_expanded_size_and_never_contain_themselves() -> None:
    assert MAX_YAML_NODES < 10**6 * 1.2
    with pytest.raises(yaml.YAMLError, match="nodes once its aliases are expanded"):
        safe_load(LAUGHS)
    with pytest.raises(yaml.YAMLError, match="alias names a node that contains it"):
        safe_load("a: &a [1, *a]\n")
    shared = safe_load("base: &p {speed: 2}\nnodes: [{params: *p}, {params: *p}]\n")
    assert shared["nodes"][1]["params"] == {"speed": 2}


@pytest.mark.parametrize("text, what", [
    ("a: " + "1" * 5000, "Exceeds the limit"),
    ("a: 2024-13-45", "month must be in 1..12"),
])
def test_an_unreadable_scalar_is_a_yaml_error(text: str, what: str) -> None:
    with pytest.raises(yaml.YAMLError, match="line 1, column 4") as info:
        safe_load(text)
    assert what in str(info.value)


def test_each_reader_says_it_in_one_line(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match=r"^s\.yaml:1: invalid YAML: collections nested"):
        parse_scenario_spec(DEEP_FLOW, "s.yaml")
    with pytest.raises(MapFormatError, match=r"^s\.yaml:1: invalid YAML: cannot read the value"):
        parse_scenario_spec("name: " + "9" * 5000, "s.yaml")
    with pytest.raises(MapFormatError, match=r"^m\.yaml:6: invalid YAML: more than 1,000,000"):
        parse_ros_yaml(LAUGHS, "m.yaml")
    launch = tmp_path / "l.yaml"
    launch.write_text("nodes: " + "[" * 100 + "]" * 100)
    with pytest.raises(ConfigError, match=r"l\.yaml:1: not valid YAML: collections nested"):
        load_launch(launch)
