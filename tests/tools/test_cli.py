"""The command line: JSON output, one-line errors with exit code 2, MovingAI optimal lengths."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from stack.maps.movingai import load_scen
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
MAP1 = str(ROOT / "scenarios/maps/map1.yaml")


def test_plan_json_has_every_field_and_a_consistent_path(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["plan", MAP1, "--planner", "iaco", "--seed", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"planner", "map", "start", "goal", "seed", "length_m", "turning_points",
                        "iterations", "elapsed_s", "path_cells", "path_m"}
    assert out["seed"] == 5
    assert out["path_cells"][0] == out["start"] and out["path_cells"][-1] == out["goal"]
    assert len(out["path_m"]) == len(out["path_cells"])
    seg = [((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5
           for a, b in zip(out["path_m"][:-1], out["path_m"][1:], strict=True)]
    assert sum(seg) == pytest.approx(out["length_m"], rel=1e-6)


def test_plan_plot_writes_a_png(tmp_path: Path) -> None:
    png = tmp_path / "p.png"
    assert main(["plan", MAP1, "--planner", "astar", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--start", "999,0"], "outside the 20x20"),
        (["--planner", "nope"], "unknown planner 'nope'"),
        (["--set", "bogus=1"], "bogus"),
        (["--start", "a,b"], "expected COL,ROW"),
    ],
)
def test_user_mistakes_are_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", MAP1, *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_occupied_start_and_malformed_map_are_clear(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n..\n")
    assert main(["plan", str(bad), "--start", "0,0", "--goal", "2,0"]) == 2
    assert "bad.map:6" in capsys.readouterr().err
    ok = tmp_path / "ok.map"
    ok.write_text("type octile\nheight 2\nwidth 3\nmap\n@..\n...\n")
    assert main(["plan", str(ok), "--start", "0,0", "--goal", "2,0"]) == 2
    assert "start 0,0 (COL,ROW) is inside an obstacle" in capsys.readouterr().err


def test_bench_movingai_astar_and_dijkstra_match_optimal(
    capsys: pytest.CaptureFixture[str],
) -> None:
    scen = ROOT / "scenarios/maps/movingai/arena.map.scen"
    problems = load_scen(scen)
    assert main(["bench", "movingai", str(scen), "--planner", "astar,dijkstra", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(rows) == 2 * len(problems) > 2
    for row in rows:
        assert row["length_m"] == pytest.approx(problems[row["index"]].optimal, abs=1e-6)


def test_launch_on_a_port_in_use_is_refused_before_anything_starts(tmp_path: Path) -> None:
    import socket
    import subprocess
    import sys

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        out = subprocess.run(
            [sys.executable, "-m", "tools.cli", "launch", "scenarios/launch/demo.yaml",
             "--port", str(port), "--out", str(tmp_path)],
            cwd=Path(__file__).resolve().parents[2], capture_output=True, text=True, timeout=60,
        )
    assert out.returncode == 2, out.stdout + out.stderr
    assert f"--port {port}: 127.0.0.1:{port} is in use" in out.stderr
    assert "recording to" not in out.stdout
    assert not list(tmp_path.iterdir()), "nothing was started or written"


def test_top_level_help_lists_every_command_with_its_own_help_without_importing_it() -> None:
    import argparse
    import importlib
    import subprocess
    import sys

    from tools.discovery import command_summary, discover

    for name in discover("tools.commands"):
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(f"tools.commands.{name}").register(sub)
        (action,) = sub._choices_actions
        assert command_summary(name) == action.help, name
    probe = ("import sys; from tools.cli import main\n"
             "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in sys.modules if m.startswith(('tools.commands.', 'zenoh', "
             "'numba'))))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[2], timeout=60)
    assert "clock     show, pause, resume" in out.stdout
    assert out.stdout.strip().splitlines()[-1] == "[]", "no command module, zenoh or numba"


def test_launch_overrides_may_follow_options_and_unknown_ones_are_still_refused(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``launch FILE --show-args speed:=2`` takes the override, as ``ros2 launch`` does
    after its options; a stray word that is no override is still an error."""
    demo = str(ROOT / "scenarios/launch/demo.yaml")
    assert main(["launch", demo, "--show-args", "speed:=2", "controller_priority:=0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(ln.split() == ["speed:=2", "real-time", "factor", "of", "the", "simulation",
                              "clock"] for ln in lines), lines
    assert any(ln.strip().startswith("controller_priority:=0 ") for ln in lines), lines
    columns = {len(re.match(r"\s*\S+\s+", ln).group()) for ln in lines[1:]}  # type: ignore[union-attr]
    assert len(columns) == 1, "descriptions start in one column"
    assert main(["launch", demo, "--show-args", "bogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert "unrecognized arguments: bogus" in err and len(err.splitlines()) == 1


def test_sigterm_to_a_bench_stops_the_graph_it_launched() -> None:
    """A bench stopped by SIGTERM (as a CI timeout or ``kill`` stops it) unwinds like
    Ctrl-C: the launcher it started and every node below it are gone, not orphaned."""
    import os
    import signal
    import subprocess
    import sys

    from tests.helpers.procs import alive, wait_until
    from tools.bench.bus import _children

    bench = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "bench", "bus", "--only", "graph", "--pings", "20",
         "--graph-s", "60"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, process_group=0,
    )
    seen: set[int] = set()

    def cmdline(pid: int) -> bytes:
        try:
            return Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return b""

    def nodes_up() -> bool:
        seen.update(_children(bench.pid))
        return any(b"stack.nodes.controller" in cmdline(p) for p in seen)

    try:
        wait_until(nodes_up, 60.0, step_s=0.1)
        os.kill(bench.pid, signal.SIGTERM)
        assert bench.wait(20) == 128 + signal.SIGTERM
        try:
            wait_until(lambda: not any(alive(p) for p in seen), 10.0)
        except AssertionError:
            raise AssertionError(
                f"left running: {[cmdline(p)[:80] for p in seen if alive(p)]}") from None
        assert len(seen) >= 5, seen  # launcher, template and the nodes, as it saw them
    finally:
        for pid in [bench.pid, *seen]:
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
        bench.wait(5)
