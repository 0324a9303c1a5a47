"""``antfield record/info/cat/replay``: a record -> replay round trip over real Zenoh sessions,
info fields, cat JSON lines, and one-line errors for user mistakes."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from stack.recording import iter_messages
from tests.helpers.recorder import (
    RecorderProcess,
    StatusWatch,
    publish_traffic,
    warm_up,
)
from tests.helpers.recording import T0_NS, record, traffic
from tools.cli import main


def test_record_then_replay_is_byte_identical_per_topic(tmp_path: Path) -> None:
    first = RecorderProcess(tmp_path / "a.mcap")
    bus = first.bus("robot")
    try:
        status = StatusWatch(bus)
        warm_up(bus, status)
        sent = publish_traffic(bus, status, 60)
    finally:
        bus.close()
    assert first.stop(signal.SIGINT) == 0

    second = RecorderProcess(tmp_path / "b.mcap", "--regex", "antfield/robot/.*")
    watch_bus = second.bus("watch")
    try:
        status = StatusWatch(watch_bus)
        warm_up(watch_bus, status, "antfield/robot/log")
        assert main(["replay", str(first.out), "--regex", "antfield/robot/.*", "--rate", "4",
                     "--remap", "odom:=odom_replayed", "--connect", second.endpoint,
                     "--json"]) == 0
        status.wait("antfield/robot/scan", len(sent["antfield/robot/scan"]))
        status.wait("antfield/robot/odom_replayed", len(sent["antfield/robot/odom"]))
        status.wait("antfield/robot/cmd_vel", len(sent["antfield/robot/cmd_vel"]))
    finally:
        watch_bus.close()
    assert second.stop(signal.SIGINT) == 0
    got: dict[str, list[bytes]] = {}
    schemas: dict[str, str] = {}
    for m in iter_messages(second.out):
        got.setdefault(m.topic, []).append(m.data)
        schemas[m.topic] = m.schema_name
    assert got["antfield/robot/scan"] == sent["antfield/robot/scan"]
    assert got["antfield/robot/cmd_vel"] == sent["antfield/robot/cmd_vel"]
    assert got["antfield/robot/odom_replayed"] == sent["antfield/robot/odom"]
    assert schemas["antfield/robot/odom_replayed"] == "antfield.Odometry"
    assert "antfield/robot/odom" not in got


def test_info_prints_every_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.mcap"
    msgs = traffic(50, seed=1)
    record(path, msgs)
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    for field in ("status:      complete", "duration:", "start:", "end:", "compression:",
                  "channels:    4", "antfield/robot/scan", "Hz", "foxglove.LaserScan",
                  "metadata:", "attachments:"):
        assert field in out
    assert main(["info", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["status"] == "complete" and data["message_count"] == 50
    assert data["start_ns"] == msgs[0].log_time_ns


def test_cat_json_lines(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.mcap"
    msgs = traffic(30, seed=2)
    record(path, msgs)
    assert main(["cat", str(path), "--json", "--topics", "scan"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    want = [m for m in msgs if m.topic == "antfield/robot/scan"]
    assert [ln["message"] for ln in lines] == [json.loads(m.data) for m in want]
    assert {ln["schema"] for ln in lines} == {"foxglove.LaserScan"}
    assert [ln["log_time_ns"] for ln in lines] == [m.log_time_ns for m in want]
    assert main(["cat", str(path), "--limit", "3"]) == 0
    plain = capsys.readouterr().out.splitlines()
    assert len(plain) == 3 and plain[0].startswith(str(T0_NS)[:5])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["info", "missing.mcap"], "cannot read"),
        (["replay", "{file}", "--rate", "-1"], "--rate"),
        (["replay", "{file}", "--remap", "scan"], "expected old:=new"),
        (["replay", "{file}", "--start-offset", "99"], "past the end"),
        (["cat", "{file}", "--regex", "("], "not a regular expression"),
        (["replay", "{file}", "--through", "nope"], "--through"),
        (["recover", "{file}", "-o", "{file}"], "must differ"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(
    argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "r.mcap"
    record(path, traffic(10, seed=4))
    assert main([a.replace("{file}", str(path)) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err
