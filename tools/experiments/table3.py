"""Table 3 of the paper: IACO-IAPF against A*-DWA on map1 with 0, 1 and 3 added obstacles.

``scenarios/static_0.yaml``, ``static_1.yaml``, ``static_3.yaml``: map1 with 0, 1 or 3
cells that lie on the IACO path (seed 0) and appear at t = 0, unknown to both global
planners. Each method runs with seeds ``base_seed + i``; a method with a
deterministic planner in a world without LiDAR noise or timing jitter runs once (its
runs would be identical). Collisions are counted, not stopped at
(``sim.on_collision: continue``); a run succeeds when it reaches the goal with none.
Lengths and times are means over the successful runs, ``best`` the shortest one
(the paper's "optimal path length"); min clearance is over every run.

The row ``ASTAR-DWA, replanning`` is not in the paper: the same A*-DWA with the remedy
a navigation stack adds to it, a new A* plan on the static map plus the cells the scan
has marked whenever the route ahead crosses one or the drive stalls
(:func:`robot_sim.run.run_scenario`'s ``max_replans``, the one-process side of the
controller node's ``path/blocked``). The paper's claims are checked against the
paper's A*-DWA row, and (``..._than_replanning``) against this row.
"""

from __future__ import annotations

import statistics
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from robot_sim.run import SimRun, run_scenario
from stack.maps.scenario import Scenario, load_scenario
from stack.nav.planners import get_planner
from tools.experiments.output import public, write_experiment

SCENARIOS = {
    0: "scenarios/static_0.yaml",
    1: "scenarios/static_1.yaml",
    3: "scenarios/static_3.yaml",
}
REPLANS = 5
"""The replanning row's budget of new plans per run (each obstacle seen costs one)."""
Method = tuple[str, str] | tuple[str, str, int]
"""(global planner, local planner) or (global, local, max_replans)."""
METHODS: tuple[Method, ...] = (
    ("astar", "dwa"), ("astar", "dwa", REPLANS), ("iaco_paper", "iapf"),
)
# The paper's Table 3: (added obstacles, method) -> (optimal path length m, time s).
PAPER_TABLE: dict[tuple[int, str], tuple[float, float]] = {
    (0, "ASTAR-DWA"): (30.17, 83.34),
    (0, "IACO-IAPF"): (28.89, 61.78),
    (1, "ASTAR-DWA"): (30.49, 85.60),
    (1, "IACO-IAPF"): (29.10, 64.69),
    (3, "ASTAR-DWA"): (31.21, 90.32),
    (3, "IACO-IAPF"): (29.71, 68.19),
}


PAPER_NAMES = {"iaco_paper": "iaco"}
"""Planners shown under the paper's name for them: ``iaco_paper`` is the paper's IACO."""


def label(global_planner: str, local_planner: str, replans: int = 0) -> str:
    """The paper's name of a method (``IACO-IAPF``, ``ASTAR-DWA``, ``APF``), with
    ``, replanning`` for a run that may replan."""
    if global_planner == "none":
        return local_planner.upper()
    name = PAPER_NAMES.get(global_planner, global_planner)
    text = f"{name.upper()}-{local_planner.upper()}"
    return f"{text}, replanning" if replans else text


def _unpack(method: Method) -> tuple[str, str, int]:
    return (method[0], method[1], method[2] if len(method) > 2 else 0)


def deterministic(scenario: Scenario, global_planner: str) -> bool:
    """True when every seed gives the same run: exact planner, no noise, no jitter."""
    spec = scenario.spec
    assert spec is not None
    exact = global_planner == "none" or not get_planner(global_planner).stochastic
    return exact and spec.lidar.noise_std_m == 0 and (
        spec.world.start_delay_jitter_s == 0 or not spec.world.moving
    )


def planned_runs(runs: int, scenarios: dict[int, str] | None = None,
                 methods: Sequence[Method] = METHODS) -> int:
    """How many simulations :func:`run_table3` will do (for a progress bar)."""
    total = 0
    for path in (scenarios or SCENARIOS).values():
        sc = load_scenario(path)
        total += sum(1 if deterministic(sc, m[0]) else runs for m in methods)
    return total


def aggregate(runs: Sequence[SimRun]) -> dict[str, Any]:
    """Success rate, collisions, means over successes, per-run lists with seeds."""
    ok = [r for r in runs if r.result.reached and not r.result.collisions]
    outcomes: dict[str, int] = {}
    for r in runs:
        outcomes[r.result.outcome] = outcomes.get(r.result.outcome, 0) + 1

    def mean(xs: list[float]) -> float | None:
        return statistics.fmean(xs) if xs else None

    lengths = [r.result.path_length_m for r in ok]
    return {
        "runs": len(runs),
        "successes": len(ok),
        "success_rate": len(ok) / len(runs) if runs else 0.0,
        "outcomes": outcomes,
        "runs_with_collisions": sum(1 for r in runs if r.result.collisions),
        "collisions": sum(len(r.result.collisions) for r in runs),
        "runs_with_loops": sum(1 for r in runs if r.loops),
        "loops": sum(r.loops for r in runs),
        "mean_length_m": mean(lengths),
        "best_length_m": min(lengths) if lengths else None,
        "mean_time_s": mean([r.result.travel_time_s for r in ok]),
        "min_clearance_m": min(r.result.min_clearance_m for r in runs),
        "mean_global_length_m": mean([r.plan.length_m for r in runs if r.plan is not None]),
        "mean_wall_s": mean([r.result.elapsed_s for r in runs]),
        "replans": sum(r.result.replans for r in runs),
        "seeds": [r.seed for r in runs],
        "per_run": [
            {k: v for k, v in r.summary().items() if k != "collision_events"} for r in runs
        ],
    }


def run_methods(
    scenario: Scenario,
    methods: Sequence[Method],
    runs: int,
    base_seed: int,
    progress: Callable[[str], None] | None = None,
) -> tuple[dict[str, Any], dict[str, SimRun]]:
    """Every method over the seeds; returns the aggregates and one example run each
    (the first successful one, else the first)."""
    rows: dict[str, Any] = {}
    examples: dict[str, SimRun] = {}
    for method in methods:
        g, loc, replans = _unpack(method)
        name = label(g, loc, replans)
        n = 1 if deterministic(scenario, g) else runs
        done = []
        for i in range(n):
            done.append(run_scenario(scenario, global_planner=g, local_planner=loc,
                                     seed=base_seed + i, max_replans=replans))
            if progress:
                progress(f"{scenario.name} {name}")
        rows[name] = {"global": g, "local": loc, "max_replans": replans,
                      "deterministic": n == 1 and runs > 1, **aggregate(done)}
        examples[name] = next((r for r in done if r.result.reached), done[0])
    return rows, examples


def run_table3(
    runs: int = 5,
    base_seed: int = 0,
    scenarios: dict[int, str] | None = None,
    methods: Sequence[Method] = METHODS,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    out: dict[str, Any] = {"runs": runs, "base_seed": base_seed, "tables": {}, "_examples": {}}
    for added, path in (scenarios or SCENARIOS).items():
        sc = load_scenario(path)
        rows, examples = run_methods(sc, methods, runs, base_seed, progress)
        for name, row in rows.items():
            row["paper"] = PAPER_TABLE.get((added, name))
            row["verdict"] = _verdict(added, name, row)
        out["tables"][str(added)] = {"scenario": path, "rows": rows}
        out["_examples"][str(added)] = examples
    return out


def _verdict(added: int, name: str, row: dict[str, Any]) -> str:
    paper = PAPER_TABLE.get((added, name))
    bad = [f"{k} x{v}" for k, v in row["outcomes"].items() if k != "reached"]
    if row.get("max_replans"):
        parts = [f"not in the paper; {row['replans']} replans over {row['runs']} runs"]
        if row["successes"] and (ref := PAPER_TABLE.get((added, name.split(",")[0]))):
            parts.append(f"length {100 * (row['mean_length_m'] - ref[0]) / ref[0]:+.1f}%, time "
                         f"{100 * (row['mean_time_s'] - ref[1]) / ref[1]:+.1f}% vs the "
                         "paper's A*-DWA")
        if row["collisions"]:
            parts.append(f"{row['collisions']} collisions")
        if bad:
            parts.append(f"failures: {', '.join(bad)}")
        return "; ".join(parts)
    if not row["successes"]:
        return (f"differs: the paper's {name} reaches the goal; here no run did "
                f"({', '.join(bad) or 'collisions'}); see the per-run messages in the JSON")
    parts = []
    if paper is not None and row["mean_length_m"] is not None:
        parts.append(f"length {100 * (row['mean_length_m'] - paper[0]) / paper[0]:+.1f}%, "
                     f"time {100 * (row['mean_time_s'] - paper[1]) / paper[1]:+.1f}% vs paper")
    if row["collisions"]:
        parts.append(f"{row['collisions']} collisions (the paper claims none)")
    if bad:
        parts.append(f"failures: {', '.join(bad)}")
    return "; ".join(parts) or "agrees"


def fusion_claims(results: dict[str, Any]) -> dict[str, Any]:
    """The paper's claims: IACO-IAPF shorter and faster than A*-DWA, with no collisions."""
    claims: dict[str, Any] = {}
    for added, t in results["tables"].items():
        a, i = t["rows"].get("ASTAR-DWA"), t["rows"].get("IACO-IAPF")
        if not a or not i:
            continue
        both = a["mean_length_m"] is not None and i["mean_length_m"] is not None
        claims[added] = {
            "iaco_iapf_zero_collisions": i["collisions"] == 0,
            "iaco_iapf_reaches": i["successes"] == i["runs"],
            # None: not comparable, because one of the two never reached the goal
            "iaco_iapf_shorter": i["mean_length_m"] < a["mean_length_m"] if both else None,
            "iaco_iapf_faster": i["mean_time_s"] < a["mean_time_s"] if both else None,
        }
        r = t["rows"].get("ASTAR-DWA, replanning")
        if r is not None:  # the same claims against the baseline with a stack's remedy
            ok = r["mean_length_m"] is not None and i["mean_length_m"] is not None
            claims[added]["iaco_iapf_shorter_than_replanning"] = (
                i["mean_length_m"] < r["mean_length_m"] if ok else None)
            claims[added]["iaco_iapf_faster_than_replanning"] = (
                i["mean_time_s"] < r["mean_time_s"] if ok else None)
    return claims


def _claim(ok: bool | None) -> str:
    return "n/a (the A*-DWA row never reached)" if ok is None else ("PASS" if ok else "FAIL")


def _fmt(v: float | None, digits: int = 2) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def to_markdown(results: dict[str, Any]) -> str:
    lines = [
        "# Table 3: fusion against A*-DWA with obstacles added after planning",
        "",
        f"Up to {results['runs']} seeded runs per method (seeds {results['base_seed']}..): "
        "deterministic methods run once. Success = reached with no collision; lengths and "
        "times are means over successes (best = shortest), simulated seconds. "
        "`ASTAR-DWA, replanning` is not in the paper: A*-DWA plus replanning on the scan's "
        f"marks when the route ahead is blocked or the drive stalls (at most {REPLANS} "
        "replans a run; docs/method.md#local-baselines).",
        "",
        "| Obstacles | Algorithm | Success | Length (m) | Best (m) | Time (s) | Min clearance (m) "
        "| Collisions | Global plan (m) | Paper length / time | Versus the paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for added, t in results["tables"].items():
        for name, row in t["rows"].items():
            paper = row["paper"]
            ptxt = "—" if paper is None else f"{paper[0]:.2f} / {paper[1]:.2f}"
            lines.append(
                f"| {added} | {name} | {row['successes']}/{row['runs']} | "
                f"{_fmt(row['mean_length_m'])} | {_fmt(row['best_length_m'])} | "
                f"{_fmt(row['mean_time_s'])} | {row['min_clearance_m']:.3f} | "
                f"{row['collisions']} | {_fmt(row['mean_global_length_m'])} | {ptxt} | "
                f"{row['verdict']} |"
            )
    claims = fusion_claims(results)
    lines += ["", "Paper's claims, checked: " + "; ".join(
        f"{k} obstacles: " + ", ".join(f"{c} {_claim(ok)}" for c, ok in v.items())
        for k, v in claims.items()
    ), ""]
    return "\n".join(lines)


def write_outputs(results: dict[str, Any], out_dir: Path) -> list[Path]:
    """table3.md, table3.json, table3.png (one example run per cell)."""
    runs = [r for ex in results["_examples"].values() for r in ex.values()]
    data = {**public(results), "claims": fusion_claims(results)}
    return write_experiment(out_dir, "table3", to_markdown(results), data, runs,
                            columns=max(1, len(runs) // max(len(results["_examples"]), 1)))
