"""Table 2 of the paper: DWA, APF and IAPF in the U trap, no global planner.

``scenarios/u_trap.yaml``: the U opens toward the start and the goal sits behind its
closed back. With no global planner every controller is given ``[start, goal]``, so
its only sub-goal is the goal (IAPF keeps its escape sub-goals, the classic baselines
have none: that is their published form, not a tuning). Each controller runs once
with the scenario's seed (the run is deterministic: no LiDAR noise, nothing moves).
The paper: DWA and APF fail (local minimum), IAPF reaches in 26.69 m and 58.69 s.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from robot_sim.run import SimRun, run_scenario
from stack.maps.scenario import load_scenario
from tools.experiments.output import public, write_experiment

SCENARIO = "scenarios/u_trap.yaml"
CONTROLLERS = ("dwa", "apf", "iapf")
# The paper's Table 2: controller -> (path length m, time s), None = "Failed".
PAPER_TABLE: dict[str, tuple[float, float] | None] = {
    "dwa": None,
    "apf": None,
    "iapf": (26.69, 58.69),
}
FAILURE_OUTCOMES = ("LocalMinimum", "NoProgress")


def run_table2(
    scenario: str = SCENARIO,
    seed: int = 0,
    controllers: tuple[str, ...] = CONTROLLERS,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run each controller once; JSON-ready results plus the runs under ``_runs``."""
    sc = load_scenario(scenario)
    rows: dict[str, Any] = {}
    runs: dict[str, SimRun] = {}
    for name in controllers:
        run = run_scenario(sc, global_planner="none", local_planner=name, seed=seed)
        runs[name] = run
        rows[name] = {**run.summary(), "paper": PAPER_TABLE.get(name),
                      "verdict": _verdict(name, run)}
        if progress:
            progress(name)
    return {"scenario": scenario, "seed": seed, "rows": rows, "_runs": runs}


def _verdict(name: str, run: SimRun) -> str:
    """Agreement with the paper, and the reason where it differs."""
    r = run.result
    paper = PAPER_TABLE.get(name)
    if paper is None:
        if r.outcome in FAILURE_OUTCOMES:
            return f"agrees: fails with {r.outcome}, as the paper reports"
        if r.reached:
            return ("differs: the paper reports a failure, this run reaches the goal "
                    f"({r.path_length_m:.2f} m)")
        return f"fails, but as {r.outcome}, not a local minimum: {r.message}"
    if r.reached:
        dl = 100.0 * (r.path_length_m - paper[0]) / paper[0]
        dt = 100.0 * (r.travel_time_s - paper[1]) / paper[1]
        return (f"agrees: reaches the goal; length {dl:+.1f}% and time {dt:+.1f}% against the "
                "paper (its U and map are not published: this project's U trap is its own)")
    return (f"differs: the paper's IAPF reaches the goal, this run ends in {r.outcome} "
            f"after {r.path_length_m:.2f} m ({r.message}). With no global planner its sub-goal "
            "is the goal itself, so F_rep2 cannot pull it round the U, and the escape "
            "sub-goals are offsets of the straight start-goal line, which stay inside the U")


def to_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Table 2: local planners in the U trap",
        "",
        f"Scenario `{results['scenario']}`, seed {results['seed']}, no global planner. "
        "Lengths in metres, times simulated seconds.",
        "",
        "| Algorithm | Outcome | Path length (m) | Time (s) | Min clearance (m) | Collisions "
        "| Paper length / time | Versus the paper |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in results["rows"].items():
        reached = row["reached"]
        length = f"{row['path_length_m']:.2f}" if reached else "Failed"
        time = f"{row['travel_time_s']:.2f}" if reached else "Failed"
        if not reached and row["failure_point"]:
            fx, fy = row["failure_point"]
            length += f" ({row['path_length_m']:.2f} driven)"
            time += f" (at t={row['failure_time_s']:.1f} s, ({fx:.1f}, {fy:.1f}))"
        paper = row["paper"]
        ptxt = "Failed / Failed" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}"
        lines.append(
            f"| {name.upper()} | {row['outcome']} | {length} | {time} | "
            f"{row['min_clearance_m']:.3f} | {row['collisions']} | {ptxt} | {row['verdict']} |"
        )
    return "\n".join(lines) + "\n"


def write_outputs(results: dict[str, Any], out_dir: Path) -> list[Path]:
    """table2.md, table2.json, table2.png."""
    return write_experiment(out_dir, "table2", to_markdown(results), public(results),
                            list(results["_runs"].values()))
