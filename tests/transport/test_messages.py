"""Messages, the topic registry and the conversions to the pure navigation types."""

from __future__ import annotations

import base64
import json
import logging
import math
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from stack.errors import ConfigError, TransportError, UnknownName
from stack.messages import Message, convert
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.nav.grid import GridMap
from stack.nav.interfaces import PlanResult, Pose2D, ScanData, Velocity

T0 = 1_700_000_000_123_456_789
RED = fg.Color(r=1.0, g=0.0, b=0.0, a=1.0)


def _grid() -> GridMap:
    occ = np.zeros((3, 5), dtype=bool)
    occ[0, 0] = True  # top-left
    occ[2, 4] = True  # bottom-right
    occ[1, 2] = True
    return GridMap(occ, cell_m=0.5, origin=(-1.0, 2.0), name="t")


def _scan() -> ScanData:
    r = np.array([1.0, 2.5, np.inf, 12.0, 0.3], dtype=np.float32)
    return ScanData(ranges=r, angle_min=-1.0, angle_increment=0.5, range_max=10.0)


def _full_scene() -> fg.SceneUpdate:
    """A scene using every primitive, so the schema check covers them all."""
    t = fg.Time.from_ns(T0)
    pose = fg.Pose.planar(1.0, 2.0, 0.3)
    v = fg.Vector3(x=1.0, y=1.0, z=1.0)
    entity = fg.SceneEntity(
        timestamp=t,
        frame_id="map",
        id="all",
        lifetime=fg.Duration.from_ns(1_500_000_000),
        metadata=(fg.KeyValuePair(key="k", value="v"),),
        arrows=(
            fg.ArrowPrimitive(
                pose=pose, shaft_length=1, shaft_diameter=0.1, head_length=0.2,
                head_diameter=0.2, color=RED,
            ),
        ),
        cubes=(fg.CubePrimitive(pose=pose, size=v, color=RED),),
        spheres=(fg.SpherePrimitive(pose=pose, size=v, color=RED),),
        cylinders=(fg.CylinderPrimitive(pose=pose, size=v, color=RED),),
        lines=(
            fg.LinePrimitive(
                thickness=0.1, points=(fg.Point3(), fg.Point3(x=1)), color=RED,
                colors=(RED, RED), indices=(0, 1),
            ),
        ),
        triangles=(
            fg.TriangleListPrimitive(
                points=(fg.Point3(), fg.Point3(x=1), fg.Point3(y=1)), color=RED
            ),
        ),
        texts=(fg.TextPrimitive(pose=pose, font_size=12, color=RED, text="hi"),),
        models=(fg.ModelPrimitive(pose=pose, scale=v, color=RED, data=b"\xfb\xff"),),
    )
    deletion = fg.SceneEntityDeletion(timestamp=t, type=fg.SceneEntityDeletionType.ALL)
    return fg.SceneUpdate(deletions=(deletion,), entities=(entity,))


def _samples() -> dict[str, Message]:
    """One valid message for every registered topic."""
    path = convert.path_from([(0, 0), (3, 4), (3, 5)], T0, planner="iaco", seed=7, plan_id=2)
    return {
        "map": convert.grid_from(_grid(), T0),
        "scan": convert.scan_from(_scan(), T0, sensor_pose=Pose2D(1, 2, 0.5)),
        "odom": convert.odometry_from(Pose2D(1, 2, 0.1), Velocity(0.5, 0, 0.2), T0),
        "cmd_vel": convert.command_from(Velocity(0.4, 0.0, -0.3), T0),
        "path": path,
        "goal": convert.goal_from((9.5, 3.5), T0, goal_id=1),
        "mission/status": af.MissionStatus(
            stamp_ns=T0, state="driving", distance_remaining_m=4.2, goal_id=1
        ),
        "node/status": af.NodeStatus(
            stamp_ns=T0, node="planner", state="running", pid=42, publishes=("path",),
            subscribes=("map", "odom", "goal"), counters={"decode_errors": 0},
        ),
        "vehicle/limits": af.VehicleLimits(
            stamp_ns=T0, steering="ackermann", can_pivot=False, max_speed_m_s=2.0,
            min_turn_radius_m=0.9, source="vehicle", params={"FRAME_CLASS": 1.0},
        ),
        "node/params": af.NodeParameters(
            stamp_ns=T0, node="controller", node_type="controller",
            params={"rate_hz": 20.0, "controller": "iapf", "params": {"d0_m": 1.0}},
        ),
        "clock": af.Clock(stamp_ns=T0, sim_time_ns=5_000_000_000, rate=4.0),
        "clock/control": af.ClockControl(stamp_ns=T0, action="speed", speed=2.0),
        "sim/collision": af.CollisionEvent(stamp_ns=T0, x=1, y=2, obstacle="moving:3"),
        "sim/clearance": af.Clearance(stamp_ns=T0, min_clearance_m=0.4, nearest=(1.5, 2.0)),
        "sim/truth": convert.pose_in_frame(Pose2D(1, 2, -2.0), T0),
        "path/blocked": af.PathBlocked(stamp_ns=T0, plan_id=2, at=(3.0, 4.0), reason="scan"),
        "scene": _full_scene(),
        "tf": convert.frame_transform(Pose2D(1, 2, 1.0), T0),
        "log": fg.Log(
            timestamp=fg.Time.from_ns(T0), level=fg.LogLevel.WARNING, message="m", name="n",
            file="f.py", line=3,
        ),
        "vehicle/status": af.VehicleStatus(
            stamp_ns=T0, connected=True, armed=True, mode="GUIDED", battery_v=12.1, link="ok",
            last_statustext="ArmingMotors", counters={"bad_frames": 2},
            rejected_commands=(af.RejectedCommand(
                operation="arm", command="MAV_CMD_COMPONENT_ARM_DISARM",
                result="MAV_RESULT_FAILED", reason="PreArm:AHRS",
                stamp_ns=T0),),
        ),
        "mavlink/raw": af.MavlinkRaw(
            stamp_ns=T0, direction="from_vehicle", data=b"\xfd\x09\x00\xff\xfe", msg_id=0
        ),
        "launch/event": af.LaunchEvent(stamp_ns=T0, event="restart", node="controller", pid=7),
        "recorder/rejected": af.RejectedSample(
            stamp_ns=T0, key="antfield/default/odom", encoding="application/octet-stream",
            size_bytes=9, counted_as="invalid", reason="odom:not-json",
            head=b"\x00junk{\xff",
        ),
    }


SAMPLES = _samples()


def test_every_topic_has_a_sample() -> None:
    assert set(SAMPLES) == set(tp.TOPICS)


@pytest.mark.parametrize("name", sorted(tp.TOPICS))
def test_round_trip(name: str) -> None:
    msg = SAMPLES[name]
    payload = tp.encode(msg, name)
    assert b" " not in payload.replace(b'"hi"', b"")  # compact JSON
    back = tp.decode(name, payload)
    assert back == msg
    assert type(back) is tp.TOPICS[name].model
    assert tp.encode(back) == payload
    assert back.stamp_ns == T0  # type: ignore[attr-defined]


# --- Foxglove shapes ---------------------------------------------------------------------------


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    """A small JSON-schema check: types, exact property names, required, oneOf consts."""
    if "oneOf" in schema:
        consts = [c["const"] for c in schema["oneOf"]]
        assert value in consts, f"{where}: {value!r} not in {consts}"
        return
    kind = schema["type"]
    if kind == "object":
        assert isinstance(value, dict), where
        props = schema["properties"]
        assert set(value) <= set(props), f"{where}: unknown keys {set(value) - set(props)}"
        missing = set(schema.get("required", ())) - set(value)
        assert not missing, f"{where}: missing {missing}"
        for k, v in value.items():
            _check(v, props[k], f"{where}.{k}")
    elif kind == "array":
        assert isinstance(value, list), where
        for i, v in enumerate(value):
            _check(v, schema["items"], f"{where}[{i}]")
    elif kind == "number":
        assert value is None or isinstance(value, int | float), where  # null = no return
    elif kind == "integer":
        assert isinstance(value, int) and not isinstance(value, bool), where
        assert value >= schema.get("minimum", value), where
        assert value <= schema.get("maximum", value), where
    elif kind == "string":
        assert isinstance(value, str), where
        if schema.get("contentEncoding") == "base64":
            base64.b64decode(value, validate=True)
    elif kind == "boolean":
        assert isinstance(value, bool), where
    else:  # pragma: no cover
        raise AssertionError(f"{where}: schema type {kind}")


FOXGLOVE_FIELDS = {
    # The required properties of Foxglove's published schemas, verbatim.
    "foxglove.Grid": {
        "timestamp", "frame_id", "pose", "column_count", "cell_size", "row_stride",
        "cell_stride", "fields", "data",
    },
    "foxglove.LaserScan": {
        "timestamp", "frame_id", "pose", "start_angle", "end_angle", "ranges", "intensities",
    },
    "foxglove.PoseInFrame": {"timestamp", "frame_id", "pose"},
    "foxglove.FrameTransform": {
        "timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation",
    },
    "foxglove.Log": {"timestamp", "level", "message", "name", "file", "line"},
    "foxglove.SceneUpdate": {"deletions", "entities"},
}


def _family(prefix: str) -> list[str]:
    return sorted(n for n, t in tp.TOPICS.items() if t.schema_name.startswith(prefix))


@pytest.mark.parametrize("name", _family("foxglove."))
def test_foxglove_json_matches_schema(name: str) -> None:
    topic = tp.TOPICS[name]
    schema = tp.json_schema(topic)
    assert schema["title"] == topic.schema_name
    assert set(schema["properties"]) == FOXGLOVE_FIELDS[topic.schema_name]
    doc = json.loads(tp.encode(SAMPLES[name]))
    assert set(doc) == FOXGLOVE_FIELDS[topic.schema_name]
    _check(doc, schema, topic.schema_name)


def test_scene_entity_has_every_foxglove_field() -> None:
    entity = json.loads(tp.encode(SAMPLES["scene"]))["entities"][0]
    assert set(entity) == {
        "timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows",
        "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models",
    }


def test_grid_data_is_standard_base64() -> None:
    raw = bytes([0xFB, 0xFF, 0x00, 0x64])
    g = SAMPLES["map"].model_copy(update={"data": raw})
    doc = json.loads(tp.encode(g))
    assert doc["data"] == base64.b64encode(raw).decode() == "+/8AZA=="


def test_no_return_is_null_in_json_and_inf_back() -> None:
    doc = json.loads(tp.encode(SAMPLES["scan"]))
    assert doc["ranges"] == [1.0, 2.5, None, None, pytest.approx(0.3)]
    back = tp.decode(tp.SCAN, json.dumps(doc).encode())
    assert back.ranges[2] == math.inf


def test_time_split_and_bounds() -> None:
    t = fg.Time.from_ns(T0)
    assert (t.sec, t.nsec) == (1_700_000_000, 123_456_789) and t.to_ns() == T0
    with pytest.raises(ValueError, match="negative"):
        fg.Time.from_ns(-1)
    with pytest.raises(ValidationError):
        fg.Time(sec=1, nsec=1_000_000_000)


# --- own schemas, strictness ------------------------------------------------------------------


@pytest.mark.parametrize("name", _family("antfield."))
def test_own_schema_is_pydantic(name: str) -> None:
    topic = tp.TOPICS[name]
    schema = tp.json_schema(name)
    assert schema["title"] == topic.schema_name
    assert schema["additionalProperties"] is False
    assert {"stamp_ns", "frame_id"} <= set(schema["properties"])
    assert json.loads(tp.json_schema_bytes(topic)) == schema


@pytest.mark.parametrize("name", sorted(tp.TOPICS))
def test_unknown_fields_rejected(name: str) -> None:
    doc = json.loads(tp.encode(SAMPLES[name]))
    doc["surprise"] = 1
    with pytest.raises(tp.MessageError, match=f"^{name}: invalid .*surprise"):
        tp.decode(name, json.dumps(doc).encode())


def test_nested_unknown_field_rejected() -> None:
    doc = json.loads(tp.encode(SAMPLES["odom"]))
    doc["pose"]["z"] = 1.0
    with pytest.raises(tp.MessageError, match=r"pose\.z"):
        tp.decode("odom", json.dumps(doc).encode())


@pytest.mark.parametrize("payload", [b"", b"\xff\xfe garbage", b"[1,2]", b'{"stamp_ns": -1}'])
def test_garbage_is_a_message_error(payload: bytes) -> None:
    with pytest.raises(tp.MessageError) as info:
        tp.decode("cmd_vel", payload)
    assert isinstance(info.value, TransportError) and info.value.topic == "cmd_vel"


def test_messages_are_frozen() -> None:
    msg = SAMPLES["cmd_vel"]
    with pytest.raises(ValidationError):
        msg.vx = 3.0  # type: ignore[attr-defined]


def test_encode_checks_the_topic_model() -> None:
    with pytest.raises(tp.MessageError, match="expected Odometry"):
        tp.encode(SAMPLES["cmd_vel"], "odom")


# --- registry -------------------------------------------------------------------------------


def test_keys_and_encodings() -> None:
    assert tp.key_for("rover1", "mission/status") == "antfield/rover1/mission/status"
    assert tp.key_for("default", tp.SCAN) == "antfield/default/scan"
    assert tp.encoding_for("scan") == "application/json;foxglove.LaserScan"
    assert tp.encoding_for(tp.ODOM) == "application/json;antfield.Odometry"
    assert tp.schema_name_of_encoding("application/json;foxglove.Grid") == "foxglove.Grid"
    assert tp.schema_name_of_encoding("zenoh/bytes") is None
    ns, topic = tp.topic_for_key("antfield/r1/sim/clearance")
    assert ns == "r1" and topic is tp.SIM_CLEARANCE
    assert tp.node_key("r1", "planner") == "antfield/r1/@node/planner"
    for name, t in tp.TOPICS.items():
        assert t.name == name
        assert tp.topic_for_key(tp.key_for("x", t)).topic is t
        assert tp.MODELS[t.schema_name] is t.model


@pytest.mark.parametrize("bad", ["", "a/b", "*", "a b", "@x"])
def test_bad_namespace(bad: str) -> None:
    with pytest.raises(TransportError, match="namespace"):
        tp.key_for(bad, "scan")


def test_unknown_topic_and_bad_keys() -> None:
    with pytest.raises(UnknownName, match=r"unknown topic 'nope'; known: .*cmd_vel"):
        tp.get_topic("nope")
    with pytest.raises(UnknownName):
        tp.topic_for_key("antfield/x/nope")
    with pytest.raises(TransportError, match="not of the form"):
        tp.topic_for_key("other/x/scan")
    with pytest.raises(UnknownName, match="schema"):
        tp.json_schema("foxglove.Nope")


def test_quality_of_service_choices() -> None:
    block = {"map", "path", "goal", "cmd_vel", "mission/status", "node/status", "clock"}
    for name in block:
        assert tp.TOPICS[name].congestion is tp.Congestion.BLOCK, name
    for name in ("scan", "odom", "sim/truth", "scene", "tf"):
        assert tp.TOPICS[name].congestion is tp.Congestion.DROP, name
    assert {n for n, t in tp.TOPICS.items() if t.latched} >= {"map", "path", "goal"}
    assert not any(tp.TOPICS[n].optional for n in ("map", "scan", "odom", "cmd_vel", "path"))


# --- conversions ----------------------------------------------------------------------------


def test_grid_round_trip_and_orientation() -> None:
    g = _grid()
    msg = convert.grid_from(g, T0)
    assert msg.column_count == 5 and msg.row_stride == 5 and msg.cell_stride == 1
    assert (msg.pose.position.x, msg.pose.position.y) == (-1.0, 2.0)
    cells = np.frombuffer(msg.data, dtype=np.uint8).reshape(3, 5)
    assert cells[0, 4] == convert.OCCUPIED  # Foxglove row 0 is the bottom row
    assert cells[2, 0] == convert.OCCUPIED  # the top-left cell is the last row's first
    back = convert.grid_map_of(tp.decode(tp.MAP, tp.encode(msg)))
    assert np.array_equal(back.occupancy, g.occupancy)
    assert back.cell_m == g.cell_m and back.origin == g.origin
    # A cell centre lands in the same Foxglove cell.
    r, c = 0, 0
    x, y = g.centre((r, c))
    fx = int((x - msg.pose.position.x) // msg.cell_size.x)
    fy = int((y - msg.pose.position.y) // msg.cell_size.y)
    assert cells[fy, fx] == convert.OCCUPIED


def test_grid_refusals() -> None:
    msg = convert.grid_from(_grid(), T0)
    with pytest.raises(ConfigError, match="square"):
        convert.grid_map_of(msg.model_copy(update={"cell_size": fg.Vector2(x=1, y=2)}))
    with pytest.raises(ConfigError, match="rotated"):
        convert.grid_map_of(msg.model_copy(update={"pose": fg.Pose.planar(0, 0, 0.5)}))
    with pytest.raises(ConfigError, match="no cell data"):
        convert.grid_map_of(msg.model_copy(update={"data": b""}))


def test_scan_round_trip() -> None:
    s = _scan()
    msg = convert.scan_from(s, T0, sensor_pose=Pose2D(1.0, 2.0, 0.5))
    assert msg.start_angle == -1.0 and msg.end_angle == pytest.approx(1.0)
    back = convert.scan_data_of(tp.decode(tp.SCAN, tp.encode(msg)), range_max=10.0)
    assert back.angle_min == -1.0 and back.angle_increment == pytest.approx(0.5)
    assert back.ranges.dtype == np.float32
    assert np.isinf(back.ranges[2]) and np.isinf(back.ranges[3])  # beyond range_max
    pose = convert.scan_pose(msg)
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((1.0, 2.0, 0.5))
    assert np.allclose(back.points(pose), s.points(pose))


def test_odometry_command_goal_pose() -> None:
    odom = tp.decode(tp.ODOM, tp.encode(SAMPLES["odom"]))
    assert convert.pose_of(odom) == Pose2D(1, 2, 0.1)
    assert convert.velocity_of(odom) == Velocity(0.5, 0, 0.2)
    assert convert.velocity_of(SAMPLES["cmd_vel"]) == Velocity(0.4, 0.0, -0.3)  # type: ignore[arg-type]
    assert convert.pose_of(SAMPLES["goal"]) == Pose2D(9.5, 3.5, 0.0)  # type: ignore[arg-type]
    truth = convert.pose_of(SAMPLES["sim/truth"])  # type: ignore[arg-type]
    assert (truth.x, truth.y, truth.yaw) == pytest.approx((1, 2, -2.0))


@pytest.mark.parametrize("yaw", [0.0, 0.5, -3.0, math.pi - 1e-9, 2.5])
def test_quaternion_yaw(yaw: float) -> None:
    assert fg.Quaternion.from_yaw(yaw).yaw() == pytest.approx(yaw)


def test_path_from_plan() -> None:
    g = _grid()
    result = PlanResult(
        planner="astar", cells=((2, 0), (2, 1)), path_m=g.centres([(2, 0), (2, 1)]),
        length_m=0.5, turning_points=0, elapsed_s=0.01, corner_rule="strict", seed=3,
    )
    msg = convert.path_from_plan(result, T0, plan_id=4)
    assert msg.planner == "astar" and msg.length_m == 0.5 and msg.seed == 3 and msg.plan_id == 4
    assert np.allclose(convert.path_points(msg), result.path_m)
    computed = convert.path_from([(0, 0), (3, 4)], T0, planner="x")
    assert computed.length_m == 5.0


def test_log_from_record() -> None:
    rec = logging.LogRecord("stack.x", logging.WARNING, "/a/b.py", 12, "hi %s", ("there",), None)
    log = convert.log_from_record(rec, name="planner")
    assert log.level is fg.LogLevel.WARNING and log.message == "hi there"
    assert log.name == "planner" and log.file == "/a/b.py" and log.line == 12


def test_scene_from() -> None:
    scene = convert.scene_from(
        T0, path=SAMPLES["path"], robot=Pose2D(1, 2, 0.3),  # type: ignore[arg-type]
        obstacles=[("a", 3.0, 3.0, 0.4)],
    )
    assert [e.id for e in scene.entities] == ["path", "robot", "obstacle/a"]
    assert len(scene.entities[0].lines[0].points) == 3
    assert scene.stamp_ns == T0 and scene.frame_id == "map"
    _check(json.loads(tp.encode(scene)), tp.json_schema(tp.SCENE), "scene")
