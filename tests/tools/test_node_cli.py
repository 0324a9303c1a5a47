"""``antfield node TYPE --help`` for every registered node type: exit 0, the node's own
usage line, its topics and every one of its parameters (the help once died with
``AttributeError: 'list' object has no attribute 'TYPE'``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from stack.launch.registry import NODE_TYPES

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(NODE_TYPES))
def test_node_help_prints_the_parameters_of_every_registered_type(name: str) -> None:
    kind = NODE_TYPES[name]
    out = subprocess.run(
        [sys.executable, "-m", "tools.cli", "node", name, "--help"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert f"python -m {kind.module}" in out.stdout
    for field in kind.params_model().model_fields:
        assert field in out.stdout, f"{name} --help does not list parameter {field}"
    for topic in (*kind.publishes, *kind.subscribes):
        assert topic in out.stdout


def test_every_registered_class_declares_its_registry_name() -> None:
    for name, kind in NODE_TYPES.items():
        assert name == kind.node_class.TYPE
        assert callable(kind.entry_point())
