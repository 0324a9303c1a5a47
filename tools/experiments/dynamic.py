"""The paper's dynamic experiment: APF, ACO-APF and IACO-IAPF among moving obstacles.

``scenarios/dynamic.yaml``: map1 plus five discs crossing the IACO path. Each method
runs ``runs`` times (default 30) with seeds ``base_seed + i``; the seed draws the
obstacles' start-delay jitter (``world.start_delay_jitter_s``), the LiDAR noise and the
ant planners' colony, so the runs differ in timing, sensing and plan. APF is classic
(no global planner, pulled to the goal), ACO-APF follows the classic ACO plan's nodes
with classic APF (no escape sub-goals), IACO-IAPF is the fusion. Success = reached
with no collision (collisions are counted, ``on_collision: continue``).

The paper: APF and ACO-APF fail; IACO-IAPF reaches the goal, 32.46 m in 83.24 s. The
issue's bar: IACO-IAPF without collision in at least 29 of 30 runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stack.maps.scenario import load_scenario
from tools.experiments.output import public, write_experiment
from tools.experiments.table3 import Method, run_methods

SCENARIO = "scenarios/dynamic.yaml"
METHODS: tuple[Method, ...] = (("none", "apf"), ("aco", "apf"), ("iaco_paper", "iapf"))
PAPER: dict[str, tuple[float, float] | None] = {
    "APF": None,
    "ACO-APF": None,
    "IACO-IAPF": (32.46, 83.24),
}
SUCCESS_BAR = 29 / 30


def run_dynamic(
    runs: int = 30,
    base_seed: int = 0,
    scenario: str = SCENARIO,
    methods: Sequence[Method] = METHODS,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    sc = load_scenario(scenario)
    rows, examples = run_methods(sc, methods, runs, base_seed, progress)
    for name, row in rows.items():
        row["paper"] = PAPER.get(name)
        row["verdict"] = _verdict(name, row)
    return {"scenario": scenario, "runs": runs, "base_seed": base_seed, "rows": rows,
            "_examples": examples}


def _verdict(name: str, row: dict[str, Any]) -> str:
    rate = row["success_rate"]
    fails = ", ".join(f"{k} x{v}" for k, v in row["outcomes"].items() if k != "reached")
    coll = row["runs_with_collisions"]
    if PAPER.get(name) is None:
        if rate == 0:
            return f"agrees: never succeeds ({fails or f'{coll} runs with collisions'})"
        return (f"differs: the paper reports a failure, here {row['successes']}/{row['runs']} "
                f"succeed (failures: {fails or 'none'}, {coll} runs with collisions)")
    paper = PAPER[name]
    assert paper is not None
    bar = "meets" if rate >= SUCCESS_BAR else "misses"
    text = f"{bar} the 29/30 bar ({row['successes']}/{row['runs']})"
    if row["mean_length_m"] is not None:
        text += (f"; length {100 * (row['mean_length_m'] - paper[0]) / paper[0]:+.1f}%, time "
                 f"{100 * (row['mean_time_s'] - paper[1]) / paper[1]:+.1f}% vs paper")
    if fails or coll:
        text += f"; failures: {fails or 'none'}, {coll} runs with collisions"
    return text


def _fmt(v: float | None) -> str:
    return "—" if v is None else f"{v:.2f}"


def to_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Dynamic environment: moving obstacles",
        "",
        f"Scenario `{results['scenario']}`, {results['runs']} seeded runs per method (seeds "
        f"{results['base_seed']}..{results['base_seed'] + results['runs'] - 1}: obstacle "
        "timing, LiDAR noise, ant colony). Success = reached with no collision; length and "
        "time are means over successes. A loop is a self-crossing of the driven path around "
        "more than 1.5 m of it (`stack.nav.trajectory`).",
        "",
        "| Algorithm | Success rate | Runs with collisions | Collisions | Runs with loops | Loops "
        "| Length (m) | Time (s) | Min clearance (m) | Paper | Versus the paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in results["rows"].items():
        paper = row["paper"]
        ptxt = "fails" if paper is None else f"{paper[0]:.2f} m / {paper[1]:.2f} s"
        lines.append(
            f"| {name} | {row['successes']}/{row['runs']} ({100 * row['success_rate']:.0f}%) | "
            f"{row['runs_with_collisions']} | {row['collisions']} | {row['runs_with_loops']} | "
            f"{row['loops']} | {_fmt(row['mean_length_m'])} "
            f"| {_fmt(row['mean_time_s'])} | {row['min_clearance_m']:.3f} | {ptxt} | "
            f"{row['verdict']} |"
        )
    return "\n".join(lines) + "\n"


def write_outputs(results: dict[str, Any], out_dir: Path) -> list[Path]:
    """dynamic.md, dynamic.json, dynamic.png (one example run per method)."""
    return write_experiment(out_dir, "dynamic", to_markdown(results), public(results),
                            list(results["_examples"].values()))
