"""The shipped Foxglove layout names topics the demo publishes, with the Foxglove schemas
its panels draw, and message paths that exist in those messages' JSON schemas."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from stack.errors import TransportError
from stack.messages.topics import TOPICS, json_schema_bytes
from stack.nodes.foxglove_bridge import LAYOUT_FILE, layout_file_for, layout_for

ROOT = Path(__file__).resolve().parents[2]
LAYOUT = json.loads((ROOT / LAYOUT_FILE).read_text(encoding="utf-8"))
PATH_RE = re.compile(r'^"antfield/demo/(?P<topic>[^"]+)"\.(?P<field>[\w.]+)$')


def _schema_has(schema: dict[str, Any], dotted: str) -> bool:
    defs = schema.get("$defs", {})
    node: dict[str, Any] = schema
    for part in dotted.split("."):
        while "$ref" in node or "allOf" in node or "anyOf" in node:
            if "$ref" in node:
                node = defs[node["$ref"].rsplit("/", 1)[1]]
            else:
                node = next(n for n in node.get("allOf", node.get("anyOf", []))
                            if n.get("type") != "null")
        props = node.get("properties", {})
        if part not in props:
            return False
        node = props[part]
    return True


def test_the_3d_panel_draws_demo_topics_with_foxglove_schemas() -> None:
    topics = LAYOUT["configById"]["3D!antfield"]["topics"]
    want = {"map": "foxglove.Grid", "scan": "foxglove.LaserScan", "scene": "foxglove.SceneUpdate",
            "tf": "foxglove.FrameTransform", "sim/truth": "foxglove.PoseInFrame"}
    names = {key.removeprefix("antfield/demo/") for key in topics}
    assert all(key.startswith("antfield/demo/") for key in topics), topics
    assert names == set(want)
    for name, schema in want.items():
        assert TOPICS[name].schema_name == schema, name


def test_every_plot_path_is_a_field_of_its_topic() -> None:
    paths = [p["value"] for cfg in LAYOUT["configById"].values() for p in cfg.get("paths", [])]
    assert len(paths) >= 4
    for value in paths:
        m = PATH_RE.match(value)
        assert m, f"{value}: not a quoted antfield/demo topic and a field path"
        topic = TOPICS[m["topic"]]
        schema = json.loads(json_schema_bytes(topic.name))
        assert _schema_has(schema, m["field"]), f"{value}: no {m['field']} in {topic.schema_name}"
    log = LAYOUT["configById"]["RosOut!log"]["topicToRender"]
    assert TOPICS[log.removeprefix("antfield/demo/")].schema_name == "foxglove.Log"


def test_a_schema_path_that_does_not_exist_is_caught() -> None:
    schema = json.loads(json_schema_bytes("odom"))
    assert _schema_has(schema, "twist.vx")
    assert not _schema_has(schema, "twist.nope")


def test_the_layout_moves_to_another_namespace(tmp_path: Path) -> None:
    text = layout_for("vehicle")
    assert "antfield/demo/" not in text
    assert text.count("antfield/vehicle/") == json.dumps(LAYOUT).count("antfield/demo/")
    path = layout_file_for("vehicle", tmp_path)
    assert json.loads(path.read_text()) == json.loads(text)
    assert layout_file_for("demo", tmp_path) == Path(LAYOUT_FILE)
    with pytest.raises(TransportError, match="namespace"):
        layout_for("a/b")
