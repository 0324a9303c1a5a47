"""``antfield bench record-format``: its in-process phases on small inputs, and bad input."""

from __future__ import annotations

from pathlib import Path

import pytest

from stack.errors import ConfigError
from tools.bench import record_format as rf


def test_per_message_figures_cover_every_message_and_protobuf_is_smaller_for_scans() -> None:
    rows = {r["message"]: r for r in rf.per_message(beams=90, repeats=1)}
    assert set(rows) == {"LaserScan (90 beams)", "Log (1 KiB)", "FrameTransform",
                         "SceneUpdate (demo's)"}
    scan = rows["LaserScan (90 beams)"]
    assert scan["protobuf_bytes"] < scan["json_bytes"]
    assert all(v > 0 for r in rows.values() for k, v in r.items() if k.endswith("_us"))


def test_the_engine_writes_every_sample_in_both_profiles(tmp_path: Path) -> None:
    rows = rf.engine_phase(beams=90, n_logs=300, n_scans=50, tmp=tmp_path)
    assert [(r["profile"], r["messages"], r["invalid"]) for r in rows] == [
        ("json", 300, 0), ("foxglove", 300, 0), ("json", 50, 0), ("foxglove", 50, 0)]
    assert all(r["msg_per_cpu_s"] > 0 and r["bytes_per_msg"] > 0 for r in rows)


@pytest.mark.parametrize("rates", ["", "fast", "20000,-1"])
def test_bad_rates_are_a_config_error(rates: str) -> None:
    with pytest.raises(ConfigError, match="--rates"):
        rf._rates(rates)


def test_the_demo_phase_sizes_a_given_recording_in_both_profiles(tmp_path: Path) -> None:
    """``--demo-mcap FILE``: the file's bus messages written again in each profile."""
    from stack.recording.recorder import Recorder
    from stack.recording.writer import McapRecorder

    src = tmp_path / "given.mcap"
    rec = Recorder(McapRecorder(src))
    samples = rf._samples(*rf._messages(90, 1)["LaserScan (90 beams)"], 300, "antfield/d/scan")
    samples += rf._samples(*rf._messages(90, 1)["Log (1 KiB)"], 300, "antfield/d/log")
    rec.record_batch(samples)
    rec.finish()
    out = rf.demo_phase(tmp_path, src)
    assert out["messages"] == 600
    assert out["json"]["messages"] == out["foxglove"]["messages"] == 600
    assert out["foxglove"]["file_bytes"] < out["json"]["file_bytes"]
