"""``antfield bench sim``: LiDAR, controller-step and whole-run speed, medians.

Each timing is printed beside its goal (issue 3) and beside a baseline measured in
the same run, so a slower or faster machine moves both:

- scan: one 360-beam scan of map1 with the five moving discs of
  ``scenarios/dynamic.yaml`` (goal < 0.5 ms); baseline: a plain numpy ray march
  (all beams at once, 0.02 m steps) of the same scene.
- controller steps: ``compute_command`` of IAPF, APF (goal < 0.2 ms) and DWA
  (goal < 5 ms) on real scans taken along the A* path of map1 in the dynamic world;
  baseline: the APF step.
- a whole ``static_0`` run (IACO-IAPF, the scenario's defaults; goal < 1 s wall and
  >= 60x real time): simulation wall time (the global plan is timed apart), the
  real-time factor simulated / wall; baseline: the same run with A*-DWA.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from robot_sim.lidar import Lidar
from robot_sim.run import run_scenario
from robot_sim.world import World
from stack.maps.scenario import load_scenario
from stack.nav.controllers import make_controller
from stack.nav.interfaces import Pose2D, ScanData, Velocity
from stack.nav.planners import run_planner
from tools.bench import _report as report

DYNAMIC = "scenarios/dynamic.yaml"
STATIC_0 = "scenarios/static_0.yaml"


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "sim",
        help="time LiDAR scans, controller steps and a whole static_0 run",
        description="Medians of a 360-beam scan, one IAPF/APF/DWA step on real scans and a "
        "whole static_0 run, each beside its goal and a baseline measured in the same run.",
    )
    p.add_argument("--repeats", type=int, default=300, help="timed calls per case (default 300)")
    p.add_argument("--runs", type=int, default=3, help="timed whole runs (default 3)")
    p.add_argument("--json", action="store_true", help="one JSON object")
    report.add_markdown_option(p, "sim")
    p.set_defaults(func=run)


def _median_s(fn: Callable[[], object], repeats: int) -> float:
    for _ in range(min(10, repeats)):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def numpy_ray_march(world: World, pose: Pose2D, t: float, angles: np.ndarray,
                    range_max: float, step: float = 0.02) -> np.ndarray:
    """Baseline scan: march every beam in fixed steps, first blocked sample or disc."""
    grid = world.occupancy_at(t)
    s = np.arange(step, range_max + step, step)
    xs = pose.x + np.cos(pose.yaw + angles)[:, None] * s
    ys = pose.y + np.sin(pose.yaw + angles)[:, None] * s
    col = np.floor((xs - grid.origin[0]) / grid.cell_m).astype(np.int64)
    row = grid.rows - 1 - np.floor((ys - grid.origin[1]) / grid.cell_m).astype(np.int64)
    out = (row < 0) | (row >= grid.rows) | (col < 0) | (col >= grid.cols)
    hit = out.copy()
    hit[~out] = grid.occupancy[row[~out], col[~out]]
    for x, y, r in world.obstacles_at(t):
        hit |= (xs - x) ** 2 + (ys - y) ** 2 <= r * r
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    return np.where(first >= 0, s[np.maximum(first, 0)], np.inf)


def _scan_cases(repeats: int) -> list[dict[str, Any]]:
    sc = load_scenario(DYNAMIC)
    assert sc.spec is not None
    world = World(sc.grid, sc.spec.world.to_world_spec(0))
    lidar = Lidar(beams=360, range_max_m=8.0)
    x, y = sc.grid.centre(sc.start)
    pose = Pose2D(x + 4.0, y + 5.0, 0.7)
    exact = _median_s(lambda: lidar.scan(world, pose, 12.0), repeats)
    march = _median_s(
        lambda: numpy_ray_march(world, pose, 12.0, lidar.relative_angles, 8.0), repeats // 3 + 1
    )
    return [{"case": "scan 360 beams, map1 + 5 moving", "median_ms": exact * 1e3,
             "goal_ms": 0.5, "baseline": "numpy ray march", "baseline_ms": march * 1e3}]


def _real_scans(count: int) -> list[tuple[Pose2D, ScanData]]:
    sc = load_scenario(DYNAMIC)
    assert sc.spec is not None
    world = World(sc.grid, sc.spec.world.to_world_spec(0))
    lidar = Lidar(beams=360, range_max_m=8.0)
    path = run_planner("astar", sc.grid, sc.start, sc.goal).path_m
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    out = []
    for k, s in enumerate(np.linspace(0.5, arc[-1] - 0.5, count)):
        px, py = np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])
        qx, qy = np.interp(s + 0.3, arc, path[:, 0]), np.interp(s + 0.3, arc, path[:, 1])
        pose = Pose2D(float(px), float(py), float(np.arctan2(qy - py, qx - px)))
        out.append((pose, lidar.scan(world, pose, 2.0 * k)))
    return out


def _controller_cases(repeats: int) -> list[dict[str, Any]]:
    sc = load_scenario(DYNAMIC)
    path = run_planner("astar", sc.grid, sc.start, sc.goal).path_m
    scans = _real_scans(25)
    medians = {}
    for name in ("apf", "iapf", "dwa"):
        ctl = make_controller(name, {"mode": "subgoals"})
        ctl.set_path(path)
        i = 0

        def step(ctl: Any = ctl) -> None:
            nonlocal i
            pose, scan = scans[i % len(scans)]
            i += 1
            ctl.compute_command(pose, Velocity(0.4, 0.0, 0.0), scan)

        medians[name] = _median_s(step, repeats if name != "dwa" else max(repeats // 3, 10))
    goals = {"apf": 0.2, "iapf": 0.2, "dwa": 5.0}
    return [{"case": f"{name} step, real 360-beam scans", "median_ms": medians[name] * 1e3,
             "goal_ms": goals[name], "baseline": "apf step",
             "baseline_ms": medians["apf"] * 1e3} for name in ("iapf", "apf", "dwa")]


def _run_cases(runs: int) -> list[dict[str, Any]]:
    sc = load_scenario(STATIC_0)
    rows = []
    baseline = run_scenario(sc, global_planner="astar", local_planner="dwa")
    for g, loc in (("iaco", "iapf"),):
        done = [run_scenario(sc, global_planner=g, local_planner=loc) for _ in range(runs)]
        wall = statistics.median(r.result.elapsed_s for r in done)
        r = done[0].result
        rows.append({
            "case": f"static_0 whole run {g}-{loc} ({r.outcome}, {r.travel_time_s:.1f} s sim)",
            "median_ms": wall * 1e3, "goal_ms": 1000.0,
            "real_time_factor": r.travel_time_s / wall, "goal_real_time_factor": 60.0,
            "global_plan_ms": statistics.median(x.plan.elapsed_s for x in done if x.plan) * 1e3,
            "baseline": f"astar-dwa ({baseline.result.outcome}, "
                        f"{baseline.result.travel_time_s:.1f} s sim, "
                        f"{baseline.result.travel_time_s / baseline.result.elapsed_s:.0f}x)",
            "baseline_ms": baseline.result.elapsed_s * 1e3,
        })
    return rows


def run(args: argparse.Namespace) -> int:
    repeats = max(args.repeats, 1)
    cases = _scan_cases(repeats) + _controller_cases(repeats) + _run_cases(max(args.runs, 1))
    for c in cases:
        c["meets_goal"] = c["median_ms"] <= c["goal_ms"] and (
            c.get("real_time_factor", 1e9) >= c.get("goal_real_time_factor", 0.0)
        )
    table = report.Table(["case", "median ms", "goal ms", "ok", "baseline", "baseline ms",
                          "ratio", "notes"], [-50, 10, 8, 4, -38, 11, 8, -1])
    for c in cases:
        notes = ""
        if "real_time_factor" in c:
            notes = (f"real time x{c['real_time_factor']:.0f} (goal x"
                     f"{c['goal_real_time_factor']:.0f}), plan {c['global_plan_ms']:.0f} ms")
        ratio = c["median_ms"] / c["baseline_ms"] if c["baseline_ms"] else float("nan")
        table.add(c["case"], f"{c['median_ms']:.4f}", f"{c['goal_ms']:g}",
                  "yes" if c["meets_goal"] else "NO", c["baseline"], f"{c['baseline_ms']:.4f}",
                  f"x{ratio:.3g}", notes)
    if args.json:
        print(json.dumps({"cases": cases}))
    else:
        print(table.text())
    sc = load_scenario(STATIC_0)
    assert sc.spec is not None
    report.write(args, f"Medians of {repeats} timed calls per scan and controller case (after "
                 f"up to 10 warm-up calls; DWA and the ray march take a third as many) and of "
                 f"{max(args.runs, 1)} whole runs, each beside its goal and a baseline measured "
                 "in the same run.\n\n" + table.markdown(),
                 seeds=f"the moving obstacles of `{DYNAMIC}` with world seed 0; whole runs with "
                 f"`{STATIC_0}`'s sim seed {sc.spec.sim.seed}.")
    return 0
