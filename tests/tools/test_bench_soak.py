"""``antfield bench soak``, short: one mission through the recorded demo graph, then the
report's structure, nothing lost, and no process of the graph left behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.helpers.procs import alive
from tools.bench.soak import analyse

ROOT = Path(__file__).resolve().parents[2]


def test_one_mission_soak_reports_every_process_and_loses_nothing(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "tools.cli", "bench", "soak", "--minutes", "0.5",
            "--max-missions", "1", "--sample-s", "1", "--arg", "speed:=8", "--json",
            "--markdown", str(tmp_path / "bench.md")]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120,
                          check=False)
    assert done.stdout.strip(), done.stderr[-3000:]
    r = json.loads(done.stdout.strip().splitlines()[-1])
    a = r["analysis"]
    assert [m["outcome"] for m in r["missions"]] == ["reached"], r["missions"]
    assert r["missions"][0]["paths"] >= 1
    # every process of the graph was sampled, over time, with RSS and descriptors
    expected = {"sensor_sim", "rover", "planner", "controller", "recorder", "launcher"}
    assert expected <= set(a["processes"]), sorted(a["processes"])
    for name in expected:
        samples = r["series"][name]["samples"]
        assert len(samples) >= 3, (name, samples)
        assert all(rss > 1024 and fds > 0 for _t, rss, fds in samples), (name, samples)
    # nothing lost: every message the launcher counted is in the recording
    assert a["messages_lost"] == 0, a["topics"]
    assert a["recorder_dropped"] == 0
    for topic in ("scan", "odom", "cmd_vel", "path", "goal", "mission/status"):
        assert a["topics"][topic]["published"] > 0, topic
        assert a["topics"][topic]["recorded"] >= a["topics"][topic]["published"], topic
    verdicts = {v["what"]: v["pass"] for v in a["verdicts"]}
    assert verdicts["nothing lost (published = recorded, recorder dropped 0)"]
    assert len(verdicts) == 4
    # every process it started is gone
    pids = [p for s in r["series"].values() for p in s["pids"] if p != r["series"]["launcher"]
            ["pids"][0]]
    assert pids and not [p for p in pids if alive(p)], pids
    assert not Path(r["record_dir"]).exists()  # the temporary recording is removed
    text = (tmp_path / "bench.md").read_text()
    assert "<!-- bench:soak -->" in text and "### Verdicts" in text
    assert done.returncode in (0, 1), done.stderr[-3000:]


def test_analysis_flags_growth_and_loss() -> None:
    """The verdicts on made-up samples: 20% RSS growth and a descriptor more fail."""
    samples = [(float(t), 100_000 + (20_000 if t >= 50 else 0), 10 + (t >= 50))
               for t in range(0, 100, 1)]
    r = {"missions": [{"wall_s": 5.0, "outcome": "reached", "sim_s": 20.0}],
         "series": {"node": {"pids": [1], "samples": samples}}, "namespace": "demo",
         "published": {"scan": 10}, "recorded": {"antfield/demo/scan": 9},
         "recorder_stats": {}, "recording": {"failed": None}}
    a = analyse(r)
    assert a["processes"]["node"]["rss_growth"] > 0.19
    assert a["processes"]["node"]["fd_growth"] == 1
    assert a["messages_lost"] == 1
    assert [v["pass"] for v in a["verdicts"]] == [False, False, False, True]
