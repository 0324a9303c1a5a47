"""antfield sim: JSON fields and their consistency, seeded determinism, pictures, and bad
scenario input as one line naming file and field with exit code 2."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from stack.maps.scenario import load_scenario
from stack.nav.planners import run_planner
from tools.cli import main

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"
FIELDS = {"outcome", "path_length_m", "travel_time_s", "min_clearance_m", "collisions", "steps",
          "wall_time_s", "seed"}
OPEN = """\
name: open
map:
  cells: {rows: 10, cols: 10}
start: [1, 8]
goal: [8, 1]
planner: {name: none}
controller: {name: iapf}
sim: {dt_s: 0.1, max_time_s: 60, seed: 4}
"""


def _sim(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    assert main(["sim", *argv, "--json"]) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    assert set(out) >= FIELDS
    return out


def test_reached_run_ends_at_the_goal_and_its_numbers_agree(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "open.yaml"
    f.write_text(OPEN)
    out = _sim(capsys, str(f))
    assert out["outcome"] == "reached" and out["seed"] == 4 and out["collisions"] == 0
    assert out["failure_point"] is None
    assert float(out["final_distance_m"]) <= 0.25
    assert out["travel_time_s"] == pytest.approx(0.1 * int(out["steps"]))
    # start (1.5, 1.5) to goal (8.5, 8.5), 1.5 m from the border walls (beyond d0):
    # never shorter than the straight line less the tolerance, and nearly straight
    straight = math.hypot(7.0, 7.0) - 0.25
    assert straight - 1e-9 <= float(out["path_length_m"]) <= 1.1 * straight
    assert float(out["min_clearance_m"]) > 0


def test_astar_dwa_reaches_on_static_0_without_collision(
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = _sim(capsys, str(SCEN / "static_0.yaml"), "--global", "astar", "--local", "dwa")
    assert out["outcome"] == "reached" and out["collisions"] == 0
    assert float(out["final_distance_m"]) <= 0.25
    # the driven path is at least the any-angle shortest path less the goal tolerance
    # (following a look-ahead point, DWA cuts the 8-neighbour plan's zigzag)
    sc = load_scenario(SCEN / "static_0.yaml")
    shortest = run_planner("visibility", sc.grid, sc.start, sc.goal).length_m
    assert float(out["path_length_m"]) >= shortest - 0.25


def test_u_trap_apf_fails_as_a_typed_local_minimum_and_is_seeded(
    capsys: pytest.CaptureFixture[str],
) -> None:
    a = _sim(capsys, str(SCEN / "u_trap.yaml"), "--local", "apf", "--seed", "3")
    b = _sim(capsys, str(SCEN / "u_trap.yaml"), "--local", "apf", "--seed", "3")
    assert a["outcome"] == "LocalMinimum" and a["global"] == "none" and a["seed"] == 3
    fx, fy = a["failure_point"]
    assert 6.0 <= fx <= 13.0 and 4.0 <= fy <= 16.0  # stuck inside the U, before its back
    assert a["failure_time_s"] == pytest.approx(a["travel_time_s"])
    drop = {"wall_time_s", "real_time_factor", "global_planner_s"}
    assert {k: v for k, v in a.items() if k not in drop} == {
        k: v for k, v in b.items() if k not in drop
    }


def test_plot_and_bounded_gif(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png, gif = tmp_path / "r.png", tmp_path / "r.gif"
    assert main(["sim", str(SCEN / "u_trap.yaml"), "--local", "apf", "--plot", str(png),
                 "--gif", str(gif), "--gif-frames", "15"]) == 0
    assert f"wrote {png}" in capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(gif) as im:
        # every Nth of ~290 steps: at most 15 frames plus the last
        assert 10 <= getattr(im, "n_frames", 1) <= 16


@pytest.mark.parametrize(
    ("section", "field"),
    [
        ("controller: {name: iapf, params: {omega: 15}}", "controller.params: omega: unknown"),
        ("controller: {name: vfh}", "controller.name: unknown controller 'vfh'"),
        ("planner: {name: rrt}", "planner.name: unknown planner 'rrt'"),
        ("world: {moving: [{id: m, radius_m: 0.3, waypoints: [[1, 1], [2, 2]], "
         "speed_m_s: -1}]}", "world.moving.0.speed_m_s"),
        ("world: {moving: [{id: m, radius_m: 0.3, waypoints: [], speed_m_s: 1}]}",
         "world.moving.0.waypoints"),
        ("world: {added: [{cells: [[8, 1]]}]}", "world.added.0.cells.0: [8, 1] (COL,ROW) covers "
         "the goal"),
        ("sim: {dt: 0.1}", "sim.dt: unknown key"),
    ],
)
def test_bad_scenario_is_one_line_with_file_and_field_exit_2(
    tmp_path: Path, section: str, field: str, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(OPEN.replace("planner: {name: none}\ncontroller: {name: iapf}\n", "") + section
                 + "\n")
    assert main(["sim", str(f), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"{f}: " in err and field in err


def test_start_inside_an_obstacle_and_unknown_names_on_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = tmp_path / "occ.yaml"
    f.write_text(OPEN.replace("cells: {rows: 10, cols: 10}",
                              "cells: {rows: 10, cols: 10, obstacles: [[1, 8]]}"))
    assert main(["sim", str(f)]) == 2
    assert f"{f}: start: [1, 8] (COL,ROW) is an obstacle" in capsys.readouterr().err
    for argv, message in ((["--local", "vfh"], "unknown controller 'vfh'"),
                          (["--global", "rrt"], "unknown planner 'rrt'"),
                          (["--set", "bogus=1"], "bogus")):
        assert main(["sim", str(SCEN / "u_trap.yaml"), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
