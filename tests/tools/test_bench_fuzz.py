"""``antfield bench fuzz``, short (200 cases a target, as ``make test`` runs it): every
file reader and every topic's decoder raise only the project's typed errors; and the
harness itself reports an untyped error as a failure and a runaway case as a hang."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import strategies as st

from stack.errors import ConfigError
from stack.messages.topics import TOPICS
from tools.bench._fuzz_targets import FILE_TARGETS, Target
from tools.bench.fuzz import _on_prof, run_target

ROOT = Path(__file__).resolve().parents[2]


def test_every_reader_and_decoder_raises_only_typed_errors(tmp_path: Path) -> None:
    argv = [sys.executable, "-m", "tools.cli", "bench", "fuzz", "--cases", "200", "--jobs", "2",
            "--seed", "7", "--json", "--markdown", str(tmp_path / "bench.md")]
    done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=280,
                          check=False)
    assert done.stdout.strip(), done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    failures = [(t["target"], f) for t in out["targets"] for f in t["failures"]]
    assert not failures, failures[:5]
    assert out["pass"] and done.returncode == 0
    assert out["seed"] == 7 and out["cases_per_target"] == 200
    names = [t["target"] for t in out["targets"]]
    assert names == [*FILE_TARGETS, *(f"msg:{n}" for n in TOPICS)]
    for t in out["targets"]:
        assert t["cases"] == 200, t["target"]
        assert t["typed_errors"] > 0 and t["distinct_errors"] >= 2, t["target"]
        assert t["baseline_s"] > 0 and t["p50_s"] > 0 and t["ratio_p50"] is not None
        assert t["slowest_s"] < 2.0 * 20  # wall time of one case, on a loaded machine
        assert t["peak_rss_kib"] > 0 and t["traced_cases"] == 20
    text = (tmp_path / "bench.md").read_text()
    assert "<!-- bench:fuzz -->" in text and "hypothesis seed 7" in text


@pytest.fixture
def cpu_timer() -> Iterator[None]:
    previous = signal.signal(signal.SIGPROF, _on_prof)
    yield
    signal.signal(signal.SIGPROF, previous)


def test_the_harness_reports_untyped_errors_and_hangs(cpu_timer: None) -> None:
    def read(data: bytes) -> object:
        if data.startswith(b"k"):
            raise KeyError("a reader bug")
        if data.startswith(b"h"):
            while True:  # a hang: only the CPU timer ends it
                pass
        if data.startswith(b"c"):
            raise ConfigError("a typed error")
        return len(data)

    target = Target("fake", "a reader with a bug and a hang",
                    st.tuples(st.sampled_from([b"ok", b"c", b"c", b"k", b"h"]),
                              st.integers(0, 10**6)).map(lambda t: [t[0] + b"%d" % t[1]]),
                    read, b"valid", batch=1)
    r = run_target(target, 60, seed=1, timeout_s=0.05, scratch="/nowhere/", baseline_runs=3)
    kinds = {f.kind for f in r.failures}
    assert kinds == {"traceback", "hang"}, r.failures[:3]
    bug = next(f for f in r.failures if f.kind == "traceback")
    assert bug.error.startswith("KeyError") and "test_bench_fuzz.py" in bug.where
    assert set(r.errors) == {"ConfigError: a typed error"}  # numbers taken out: one kind
    assert r.returned > 0 and r.cases == 60
