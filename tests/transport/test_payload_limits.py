"""Payload limits per topic, bounded decoding of bad payloads, and where their warnings go.

Each topic's ``max_payload_bytes`` is written in the registry as a reason (a 4,096-beam
scan, a 16,384-point path, the largest map...); here each reason's largest message is
built, every float at its longest JSON form, and must fit. A payload over the limit is
dropped before parsing and counted as ``too_large``; one under it costs time bounded by
its size however wrong it is, and its error text is bounded.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from stack.messages import Message, convert
from stack.messages import antfield as af
from stack.messages import foxglove as fg
from stack.messages import topics as tp
from stack.nav.interfaces import Pose2D, ScanData
from stack.transport.memory import InMemoryBus
from stack.transport.ratelimit import RateLimiter, flush_warnings, on_realtime_thread

LONG = -2.2250738585072014e-308
"""A float at its longest JSON form (24 characters)."""
BIG = 2**63 - 1
NAME = "n" * 64
T0 = 1_700_000_000_000_000_000


def _pose() -> fg.Pose:
    return fg.Pose(position=fg.Vector3(x=LONG, y=LONG, z=LONG),
                   orientation=fg.Quaternion(x=LONG, y=LONG, z=LONG, w=LONG))


def _time() -> fg.Time:
    return fg.Time(sec=2**32 - 1, nsec=999_999_999)


def _odom() -> af.Odometry:
    return af.Odometry(stamp_ns=BIG, frame_id=NAME, child_frame_id=NAME,
                       pose=af.Pose2DMsg(x=LONG, y=LONG, yaw=LONG),
                       twist=af.Twist2D(vx=LONG, vy=LONG, wz=LONG))


def _path_points() -> tuple[tuple[float, float], ...]:
    return ((LONG, LONG),) * tp.MAX_PATH_POINTS


def _path() -> af.GlobalPath:
    return af.GlobalPath(stamp_ns=BIG, frame_id=NAME, points=_path_points(), planner=NAME,
                         length_m=abs(LONG), seed=BIG, plan_id=BIG, goal_id=BIG,
                         elapsed_s=abs(LONG))


def _map() -> fg.Grid:
    side = 4096
    assert side * side == tp.MAX_GRID_CELLS
    return fg.Grid(timestamp=_time(), frame_id=NAME, pose=_pose(), column_count=side,
                   cell_size=fg.Vector2(x=LONG, y=LONG), row_stride=side, cell_stride=1,
                   fields=(fg.PackedElementField(name="occupancy", offset=0,
                                                 type=fg.NumericType.UINT8),),
                   data=bytes(side * side))


def _scan() -> fg.LaserScan:
    beams = (LONG,) * tp.MAX_SCAN_BEAMS
    return fg.LaserScan(timestamp=_time(), frame_id=NAME, pose=_pose(), start_angle=LONG,
                        end_angle=LONG, ranges=beams, intensities=beams)


def _scene() -> fg.SceneUpdate:
    path = af.GlobalPath(stamp_ns=T0, points=_path_points(), planner="p", length_m=1.0)
    obstacles = [(f"{i}{NAME}"[:64], LONG, LONG, abs(LONG))
                 for i in range(tp.MAX_SCENE_OBSTACLES)]
    return convert.scene_from(BIG, path=path, robot=Pose2D(LONG, LONG, LONG),
                              obstacles=obstacles, frame_id=NAME)


def _text(n: int) -> str:
    return ("a line of a reason or a traceback, eighty characters long, give or take. " * 2)[
        :79] * (n // 80) + "\n" * (n // 80)


LARGEST: dict[str, Callable[[], Message]] = {
    "map": _map,
    "scan": _scan,
    "odom": _odom,
    "cmd_vel": lambda: af.VelocityCommand(stamp_ns=BIG, frame_id=NAME, vx=LONG, vy=LONG,
                                          wz=LONG, odom_stamp_ns=BIG, scan_stamp_ns=BIG),
    "path": _path,
    "goal": lambda: af.Goal(stamp_ns=BIG, frame_id=NAME, x=LONG, y=LONG, yaw=LONG,
                            tolerance_m=abs(LONG), goal_id=BIG),
    # a reason of a few lines: 50 of 80 characters
    "mission/status": lambda: af.MissionStatus(
        stamp_ns=BIG, frame_id=NAME, state="failed", distance_remaining_m=abs(LONG),
        outcome="failed", reason=_text(4000), goal_id=BIG, elapsed_s=abs(LONG)),
    # 1,000 counters, named as the bus names them, and every topic published and subscribed
    "node/status": lambda: af.NodeStatus(
        stamp_ns=BIG, frame_id=NAME, node=NAME, state="degraded", message=_text(1000),
        pid=BIG, publishes=tuple(tp.TOPICS), subscribes=tuple(tp.TOPICS),
        counters={f"vehicle/status.callback_errors.{i:04d}": BIG for i in range(1000)}),
    # 500 resolved parameters, names of 32 characters
    "node/params": lambda: af.NodeParameters(
        stamp_ns=BIG, frame_id=NAME, node=NAME, node_type=NAME,
        params={f"{i:03d}{NAME}"[:32]: LONG for i in range(500)}),
    "clock": lambda: af.Clock(stamp_ns=BIG, frame_id=NAME, sim_time_ns=BIG, rate=abs(LONG),
                              paused=False),
    "clock/control": lambda: af.ClockControl(stamp_ns=BIG, frame_id=NAME, action="speed",
                                             speed=999.9999999999999),
    "sim/collision": lambda: af.CollisionEvent(stamp_ns=BIG, frame_id=NAME, x=LONG, y=LONG,
                                               obstacle=NAME, speed_mps=abs(LONG)),
    "sim/clearance": lambda: af.Clearance(stamp_ns=BIG, frame_id=NAME, min_clearance_m=LONG,
                                          nearest=(LONG, LONG), obstacle=NAME),
    "sim/truth": lambda: fg.PoseInFrame(timestamp=_time(), frame_id=NAME, pose=_pose()),
    "path/blocked": lambda: af.PathBlocked(stamp_ns=BIG, frame_id=NAME, plan_id=BIG,
                                           at=(LONG, LONG), reason=_text(4000)),
    "scene": _scene,
    "tf": lambda: fg.FrameTransform(
        timestamp=_time(), parent_frame_id=NAME, child_frame_id=NAME,
        translation=fg.Vector3(x=LONG, y=LONG, z=LONG),
        rotation=fg.Quaternion(x=LONG, y=LONG, z=LONG, w=LONG)),
    # a traceback of 60 frames, two lines of 80 characters each
    "log": lambda: fg.Log(timestamp=_time(), level=fg.LogLevel.ERROR, message=_text(9600),
                          name=NAME, file=NAME * 4, line=BIG),
    # the 20 latest refusals with their reasons, 100 link counters
    "vehicle/status": lambda: af.VehicleStatus(
        stamp_ns=BIG, frame_id=NAME, connected=True, armed=True, mode=NAME,
        system_status=NAME, battery_v=LONG, heartbeat_age_s=abs(LONG), link="ok",
        last_statustext=_text(200),
        rejected_commands=tuple(af.RejectedCommand(operation=NAME, command=NAME, result=NAME,
                                                   reason=_text(400), stamp_ns=BIG)
                                for _ in range(20)),
        counters={f"{i:03d}{NAME}"[:40]: BIG for i in range(100)},
        odom_rate_hz=abs(LONG), odom_rate_granted_hz=abs(LONG)),
    # every parameter of an ArduPilot Rover (about 1,300; names of at most 16 characters)
    "vehicle/limits": lambda: af.VehicleLimits(
        stamp_ns=BIG, frame_id=NAME, steering="ackermann", can_pivot=False,
        max_speed_m_s=abs(LONG), cruise_speed_m_s=abs(LONG), max_accel_m_s2=abs(LONG),
        max_yaw_rate_rad_s=abs(LONG), min_turn_radius_m=abs(LONG), source="vehicle",
        params={f"PARAM_{i:010d}": LONG for i in range(1300)}),
    # one MAVLink 2 frame: 280 B at most (with signature)
    "mavlink/raw": lambda: af.MavlinkRaw(stamp_ns=BIG, frame_id=NAME, direction="to_vehicle",
                                         data=bytes(range(256)) + bytes(24), msg_id=BIG),
    "launch/event": lambda: af.LaunchEvent(stamp_ns=BIG, frame_id=NAME, event="exit",
                                           node=NAME, pid=BIG, returncode=-BIG,
                                           detail=_text(16000)),
    # key, encoding and reason at their longest, every character a control character (the
    # longest JSON escape, 6 bytes), and the head of the payload
    "recorder/rejected": lambda: af.RejectedSample(
        stamp_ns=BIG, frame_id=NAME, key="\x01" * af.REJECTED_TEXT_CHARS,
        encoding="\x01" * af.REJECTED_TEXT_CHARS, size_bytes=BIG, counted_as="too_large",
        reason="\x01" * (2 * af.REJECTED_TEXT_CHARS), head=bytes(af.REJECTED_HEAD_BYTES)),
}


def test_every_topic_has_a_reasoned_limit() -> None:
    assert set(LARGEST) == set(tp.TOPICS), "a new topic needs its largest message here"


@pytest.mark.parametrize("name", sorted(tp.TOPICS))
def test_the_largest_message_of_the_limits_reason_fits(name: str) -> None:
    topic = tp.TOPICS[name]
    payload = tp.encode(LARGEST[name](), topic)
    assert len(payload) <= topic.max_payload_bytes, (len(payload), topic.max_payload_bytes)
    # and the limit is not far above it (a limit nobody can explain is no limit); the
    # small ones keep room for longer names: refusing 4 KiB costs microseconds
    assert len(payload) > topic.max_payload_bytes / 32, (len(payload), topic.max_payload_bytes)
    tp.decode(topic, payload)


def test_what_the_demo_sends_is_far_below_the_limits() -> None:
    """A 360-beam scan with noise, a path of a few hundred points."""
    scan = convert.scan_from(
        ScanData(ranges=np.linspace(0.5, 7.9, 360, dtype=np.float32),
                         angle_min=-3.14159, angle_increment=0.0174533, range_max=8.0),
        T0, sensor_pose=Pose2D(12.345678901234, 6.78901234567, 1.2345678901),
    )
    path = convert.path_from([(i * 0.123456789012, i * 0.2345678901234) for i in range(400)],
                             T0, planner="iaco")
    for topic, msg in ((tp.SCAN, scan), (tp.PATH, path)):
        size = len(tp.encode(msg, topic))
        assert size * 20 < topic.max_payload_bytes, (topic.name, size)


def test_a_payload_over_the_limit_is_refused_unparsed() -> None:
    payload = b"[" * (36 * 1024 * 1024)  # 36 MB that would take pydantic long to refuse
    t0 = time.perf_counter()
    with pytest.raises(tp.PayloadTooLarge) as info:
        tp.decode(tp.PATH, payload)
    assert time.perf_counter() - t0 < 0.2  # parsing it takes seconds; refusing, microseconds
    assert info.value.size == len(payload) and info.value.limit == tp.PATH.max_payload_bytes
    assert isinstance(info.value, tp.MessageError)
    assert str(info.value).startswith("path: payload of 37748736 B is over")
    tp.check_payload_size(tp.PATH, tp.PATH.max_payload_bytes)
    with pytest.raises(tp.PayloadTooLarge):
        tp.check_payload_size("path", tp.PATH.max_payload_bytes + 1)


def _bad_points(n: int) -> bytes:
    return ('{"stamp_ns":1,"planner":"x","length_m":1,"points":['
            + ",".join(['["a","b"]'] * n) + "]}").encode()


def test_a_million_bad_points_cost_one_error_not_a_million() -> None:
    """Within the limit, validation stops at a sequence's first bad item: pydantic's own
    validator collects 2 errors a point (200,000 here, and listing them costs ~10 us each)."""
    payload = _bad_points(100_000)
    assert len(payload) < tp.PATH.max_payload_bytes
    with pytest.raises(ValidationError) as own:
        af.GlobalPath.model_validate_json(payload)
    assert own.value.error_count() == 200_000  # the model's own validator is unchanged
    t0 = time.perf_counter()
    with pytest.raises(tp.MessageError) as info:
        tp.decode(tp.PATH, payload)
    took = time.perf_counter() - t0
    text = str(info.value)
    assert text == ("path: invalid antfield.GlobalPath (1 error(s); points.0.0: Input should be "
                    "a valid number, unable to parse string as a number [float_parsing])")
    assert info.value.__cause__ is None  # a traceback would render every error
    assert took < 0.25, took  # ~20 ms of parsing; generous for a loaded machine


def test_models_stay_complete_after_the_fail_fast_validators_are_built() -> None:
    for model in tp.MODELS.values():
        assert model.__pydantic_complete__, model
    for model in (fg.Pose, fg.SceneEntity, af.RejectedCommand):
        assert model.__dict__.get("__pydantic_complete__") is True


@pytest.mark.parametrize("name", sorted(set(tp.TOPICS) - {"map"}))  # map: 22 MB, twice
def test_fail_fast_decoding_gives_the_same_message(name: str) -> None:
    topic = tp.TOPICS[name]
    payload = tp.encode(LARGEST[name](), topic)
    assert tp.decode(topic, payload) == topic.model.model_validate_json(payload)


def test_many_errors_are_counted_not_listed_and_text_is_bounded() -> None:
    extra = ",".join(f'"k{i}":1' for i in range(5000))
    payload = f'{{"stamp_ns":1,"planner":"x","length_m":1,"points":[],{extra}}}'.encode()
    with pytest.raises(tp.MessageError, match=r"\(5000 errors, too many to list\)$"):
        tp.decode(tp.PATH, payload)
    huge_key = json.dumps({"stamp_ns": 1, "planner": "x", "length_m": 1, "points": [],
                           "k" * 100_000: 1}).encode()
    with pytest.raises(tp.MessageError) as info:
        tp.decode(tp.PATH, huge_key)
    assert len(str(info.value)) < tp.ERROR_TEXT_MAX + 100
    assert "kkk..." in str(info.value)
    with pytest.raises(ValidationError) as err:
        af.GlobalPath.model_validate_json(huge_key)
    assert len(tp.summarize_validation_error(err.value, limit=50)) == 50


def test_the_bus_counts_too_large_apart_from_invalid_and_warns_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    with InMemoryBus(warn_interval_s=60.0) as bus, caplog.at_level(
        logging.WARNING, logger="stack.transport"
    ):
        seen: list[Any] = []
        bus.subscribe(tp.PATH, seen.append)
        key = bus.key(tp.PATH)
        big = b" " * (tp.PATH.max_payload_bytes + 1)
        for _ in range(3):
            bus.publish_raw(key, big, tp.PATH.encoding)
        bus.publish_raw(key, b"{}", tp.PATH.encoding)
        bus.publish(tp.PATH, convert.path_from([(0, 0), (1, 1)], T0, planner="p"))
        st = bus.stats["path"]
        assert (st.too_large, st.decode_errors, st.decoded, st.received) == (3, 1, 1, 5)
        assert st.last_error.startswith("path: invalid")
        assert bus.stats.snapshot()["path"]["too_large"] == 3
        assert len(seen) == 1
    flush_warnings()
    texts = [r.getMessage() for r in caplog.records]
    assert sum("over the topic's limit of 1048576 B" in t for t in texts) == 1, texts
    assert sum("dropped an invalid payload" in t for t in texts) == 1, texts


def test_get_latched_skips_a_too_large_sample() -> None:
    with InMemoryBus() as bus:
        bus.publish_raw(bus.key(tp.GOAL), b"x" * (tp.GOAL.max_payload_bytes + 1),
                        tp.GOAL.encoding)
        assert bus.get_latched(tp.GOAL, timeout=0.1) is None
        assert bus.stats["goal"].too_large == 1


def test_a_warning_due_on_a_realtime_thread_is_written_by_a_normal_thread(
    caplog: pytest.LogCaptureFixture,
) -> None:
    written_on: list[tuple[str, bool]] = []

    class Where(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            written_on.append((threading.current_thread().name, on_realtime_thread()))

    logger = logging.getLogger("stack.transport.test_deferred")
    handler = Where()
    logger.addHandler(handler)
    try:
        limiter = RateLimiter(60.0, logger, defer=lambda: True)
        with caplog.at_level(logging.WARNING, logger=logger.name):
            limiter.warn("t", "%s: %d B", "key", 5)
            limiter.warn("t", "held back %s", "x")
            assert flush_warnings(5.0)
        assert [r.getMessage() for r in caplog.records] == ["key: 5 B"]
        assert written_on == [("transport-warnings", False)]
    finally:
        logger.removeHandler(handler)


def test_on_realtime_thread_reads_the_calling_threads_policy() -> None:
    if not hasattr(os, "sched_setscheduler"):
        pytest.skip("no POSIX scheduling")
    got: list[bool] = []

    def fifo() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        except OSError:
            got.append(False)
            return
        got.append(on_realtime_thread())
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))

    t = threading.Thread(target=fifo)
    t.start()
    t.join()
    assert not on_realtime_thread()  # this thread was never changed
    if got == [False]:
        pytest.skip("SCHED_FIFO not permitted here")
    assert got == [True]
