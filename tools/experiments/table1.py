"""Table 1 of the paper: global planners on map1 (20x20, 25%) and map2 (30x30, 30%).

Stochastic planners run ``runs`` times with seeds ``base_seed + i``; deterministic
ones run once for their path and ``timing_runs`` times for their time. Every length
is printed as a ratio to the two exact bounds: ``visibility`` (any-angle, the lower
bound of every length) and ``centre_visibility`` (the best a path through free cell
centres can reach, which is what node-optimised ant paths are).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stack.errors import NoPathFound
from stack.maps.loader import load_map
from stack.nav.grid import Cell, GridMap
from stack.nav.interfaces import PlanResult
from stack.nav.planners import get_planner, run_planner

MAPS = {"map1": "scenarios/maps/map1.yaml", "map2": "scenarios/maps/map2.yaml"}
STOCHASTIC: dict[str, tuple[str, dict[str, Any]]] = {
    # row label -> (planner, parameters beyond the paper's)
    "aco": ("aco", {}),
    "aco_goal": ("aco", {"heuristic": "goal_distance"}),
    "iaco_tac": ("iaco_tac", {}),
    "iaco_paper": ("iaco_paper", {}),
    "iaco": ("iaco", {}),
}
"""``aco`` is the classic ant system exactly as docs/method.md#classic-aco defines it
(eta = 1/d_ij); ``aco_goal`` is the same with the goal-distance heuristic most grid-ACO
codes use, so the comparison is also made against the stronger classic baseline.
``iaco_paper`` is IACO as the paper writes it, ``iaco`` (the default) adds the decisions
of docs/method.md#iaco-as-shipped; the paper's IACO row is printed beside both."""
PAPER_ROW = {"iaco_paper": "iaco"}
"""Row label -> the paper's row it is compared with, where the names differ."""
EXACT = ("astar", "dijkstra", "theta_star", "centre_visibility", "visibility")
PAPER_PARAMS: dict[str, Any] = {
    "iterations": 100,
    "ants": 50,
    "q": 1.0,
    "alpha": 0.9,
    "beta": 9.0,
    "rho": 0.3,
}

# The paper's Table 1 (map, algorithm) -> min, avg, std, turning points, iterations.
PAPER_TABLE: dict[tuple[str, str], tuple[float, float, float, float, float | None]] = {
    ("map1", "aco"): (37.41, 37.82, 1.14, 14.10, 33.16),
    ("map1", "iaco_tac"): (29.21, 29.21, 0.00, 8.00, 15.50),
    ("map1", "astar"): (29.21, 29.21, 0.00, 8.00, None),
    ("map1", "dijkstra"): (29.21, 29.21, 0.00, 10.00, None),
    ("map1", "iaco"): (28.50, 28.52, 0.08, 6.23, 10.56),
    ("map2", "aco"): (60.00, 70.30, 11.31, 30.66, 47.90),
    ("map2", "iaco_tac"): (46.52, 48.20, 1.65, 20.90, 30.55),
    ("map2", "astar"): (45.70, 45.70, 0.00, 20.00, None),
    ("map2", "dijkstra"): (45.70, 45.70, 0.00, 21.00, None),
    ("map2", "iaco"): (44.26, 44.96, 0.43, 15.20, 23.70),
}
PAPER_CLAIMS = {"length": 26.23, "turning_points": 60.00, "iterations": 73.75}


@dataclass
class Row:
    """Statistics of one planner on one map."""

    planner: str
    lengths: list[float] = field(default_factory=list)
    turns: list[int] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    best: PlanResult | None = None
    curves: list[list[float]] = field(default_factory=list)
    failures: list[dict[str, Any]] = field(default_factory=list)

    def add(self, r: PlanResult) -> None:
        self.lengths.append(r.length_m)
        self.turns.append(r.turning_points)
        if r.iterations is not None:
            self.iterations.append(r.iterations)
        if r.seed is not None:
            self.seeds.append(r.seed)
        if r.convergence:
            self.curves.append(list(r.convergence))
        if self.best is None or r.length_m < self.best.length_m:
            self.best = r

    def summary(self) -> dict[str, Any]:
        n = len(self.lengths)
        if n == 0:
            return {"planner": self.planner, "runs": 0, "failures": self.failures,
                    "min_length_m": None, "avg_length_m": None, "std_length_m": None,
                    "avg_turning_points": None, "avg_iterations": None,
                    "avg_time_ms": statistics.fmean(self.times) * 1e3 if self.times else None,
                    "seeds": self.seeds}
        return {
            "planner": self.planner,
            "runs": n,
            "failures": self.failures,
            "min_length_m": min(self.lengths),
            "avg_length_m": statistics.fmean(self.lengths),
            "std_length_m": statistics.pstdev(self.lengths) if n > 1 else 0.0,
            "avg_turning_points": statistics.fmean(self.turns),
            "avg_iterations": statistics.fmean(self.iterations) if self.iterations else None,
            "avg_time_ms": statistics.fmean(self.times) * 1e3,
            "seeds": self.seeds,
            "lengths_m": self.lengths,
            "turning_points": self.turns,
            "iterations": self.iterations,
        }


def _params(name: str) -> dict[str, Any]:
    fields = get_planner(name).params.model_fields
    return {k: v for k, v in PAPER_PARAMS.items() if k in fields}


def run_table1(
    runs: int = 30,
    base_seed: int = 0,
    timing_runs: int = 5,
    progress: Callable[[str], None] | None = None,
    maps: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Run every planner on every map; returns the JSON-ready results with best paths."""
    out: dict[str, Any] = {"runs": runs, "base_seed": base_seed, "params": PAPER_PARAMS, "maps": {}}
    for map_name, map_path in (maps or MAPS).items():
        loaded = load_map(map_path)
        assert loaded.start is not None and loaded.goal is not None
        grid, start, goal = loaded.grid, loaded.start, loaded.goal
        rows: dict[str, Row] = {}
        for label, (name, extra) in STOCHASTIC.items():
            row = rows[label] = Row(name)
            params = {**_params(name), **extra}
            for i in range(runs):
                t0 = time.perf_counter()
                try:
                    r = run_planner(name, grid, start, goal, params=params, seed=base_seed + i)
                except NoPathFound as err:
                    row.failures.append({"seed": base_seed + i, "error": str(err)})
                    row.times.append(time.perf_counter() - t0)
                else:
                    row.add(r)
                    row.times.append(r.elapsed_s)
                if progress:
                    progress(f"{map_name} {label}")
        for name in EXACT:
            row = rows[name] = Row(name)
            for _ in range(timing_runs):
                r = run_planner(name, grid, start, goal)
                row.times.append(r.elapsed_s)
                if progress:
                    progress(f"{map_name} {name}")
            row.add(r)
        out["maps"][map_name] = _map_summary(map_name, map_path, grid, start, goal, rows)
        out["maps"][map_name]["_rows"] = rows
        out["maps"][map_name]["_grid"] = (grid, start, goal)
    return out


def _map_summary(
    map_name: str, path: str, grid: GridMap, start: Cell, goal: Cell, rows: dict[str, Row]
) -> dict[str, Any]:
    summaries = {name: row.summary() for name, row in rows.items()}
    vis = summaries["visibility"]["min_length_m"]
    cvis = summaries["centre_visibility"]["min_length_m"]
    for s in summaries.values():
        ok = s["avg_length_m"] is not None
        s["avg_over_visibility"] = s["avg_length_m"] / vis if ok else None
        s["avg_over_centre_visibility"] = s["avg_length_m"] / cvis if ok else None
    astar = summaries["astar"]
    checks: dict[str, bool] = {}
    for label in ("iaco_paper", "iaco"):
        iaco = summaries[label]
        if iaco["avg_length_m"] is None:
            checks[f"{label}_solved"] = False
            continue
        checks |= {
            f"{label}_avg_within_2pct_of_centre_visibility": iaco["avg_length_m"] <= 1.02 * cvis,
            f"{label}_avg_below_astar": iaco["avg_length_m"] < astar["min_length_m"],
            f"{label}_std_at_most_1pct": iaco["std_length_m"] <= 0.01 * iaco["avg_length_m"],
            f"{label}_turns_at_most_astar":
                iaco["avg_turning_points"] <= astar["avg_turning_points"],
        }
    paper_ratio = {
        "length": _reduction(PAPER_TABLE[(map_name, "iaco")][0], PAPER_TABLE[(map_name, "aco")][0]),
        "turning_points": _reduction(
            PAPER_TABLE[(map_name, "iaco")][3], PAPER_TABLE[(map_name, "aco")][3]
        ),
        "iterations": _reduction(
            PAPER_TABLE[(map_name, "iaco")][4] or 0.0, PAPER_TABLE[(map_name, "aco")][4] or 1.0
        ),
    }

    def measured(iaco: dict[str, Any]) -> dict[str, Any]:
        return {
            base: {
                "length": _reduction(iaco["min_length_m"], aco["min_length_m"]),
                "turning_points": _reduction(iaco["avg_turning_points"],
                                             aco["avg_turning_points"]),
                "iterations": _reduction(iaco["avg_iterations"], aco["avg_iterations"]),
                "aco_solved": f"{aco['runs']}/{aco['runs'] + len(aco['failures'])}",
            }
            for base, aco in ((b, summaries[b]) for b in ("aco", "aco_goal"))
        }

    return {
        "file": path,
        "grid": {"rows": grid.rows, "cols": grid.cols, "density": grid.density, "name": grid.name},
        "start": [start[1], start[0]],
        "goal": [goal[1], goal[0]],
        "corner_rule": rows["astar"].best.corner_rule if rows["astar"].best else "strict",
        "planners": summaries,
        "iaco_vs_aco_reduction_pct": {
            "measured": measured(summaries["iaco_paper"]),
            "measured_general_variant": measured(summaries["iaco"]),
            "paper_table": paper_ratio,
            "paper_claim": PAPER_CLAIMS,
        },
        "checks": checks,
    }


def _reduction(new: float | None, old: float | None) -> float | None:
    if new is None or old is None or old == 0:
        return None
    return 100.0 * (old - new) / old


def _f(v: float | None, fmt: str = ".2f") -> str:
    return "—" if v is None else format(v, fmt)


def to_markdown(results: dict[str, Any]) -> str:
    """The Markdown table written as table1.md."""
    lines = [
        "# Table 1: global planners",
        "",
        f"{results['runs']} seeded runs per stochastic planner (seeds {results['base_seed']}.."
        f"{results['base_seed'] + results['runs'] - 1}); parameters "
        + ", ".join(f"{k}={v}" for k, v in results["params"].items())
        + ". Lengths in metres, cell length 1 m.",
        "",
    ]
    for map_name, m in results["maps"].items():
        g = m["grid"]
        lines += [
            f"## {map_name}: {g['cols']}x{g['rows']}, {100 * g['density']:.0f}% obstacles, "
            f"start {m['start']} goal {m['goal']} (COL,ROW), {m['corner_rule']} corner rule",
            "",
            "| Algorithm | Solved | Min (m) | Avg (m) | Std | Turning pts | Iterations | Time (ms) "
            "| Avg / visibility | Avg / centre_vis | Paper min / avg / turns / iters |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for name, s in m["planners"].items():
            paper = PAPER_TABLE.get((map_name, PAPER_ROW.get(name, name)))
            shown = (paper[0], paper[1], paper[3], paper[4]) if paper else ()
            ptxt = " / ".join("—" if v is None else f"{v:g}" for v in shown) if paper else "—"
            solved = f"{s['runs']}/{s['runs'] + len(s['failures'])}"
            lines.append(
                f"| {name} | {solved} | {_f(s['min_length_m'])} | {_f(s['avg_length_m'])} | "
                f"{_f(s['std_length_m'])} | {_f(s['avg_turning_points'])} | "
                f"{_f(s['avg_iterations'])} | {_f(s['avg_time_ms'], '.1f')} | "
                f"{_f(s['avg_over_visibility'], '.4f')} | "
                f"{_f(s['avg_over_centre_visibility'], '.4f')} | {ptxt} |"
            )
        red = m["iaco_vs_aco_reduction_pct"]
        lines.append("")
        for which, key in (("IACO as the paper writes it (iaco_paper)", "measured"),
                           ("IACO as shipped, with the generalising decisions (iaco)",
                            "measured_general_variant")):
            for base, got in red[key].items():
                lines.append(
                    f"{which} against {base} (solved {got['aco_solved']}), reduction in %: "
                    + "; ".join(
                        f"{k} measured {_f(got[k], '.1f')} (paper's table "
                        f"{_f(red['paper_table'][k], '.1f')}, paper's claim "
                        f"{red['paper_claim'][k]:.2f})"
                        for k in ("length", "turning_points", "iterations")
                    )
                    + "  "
                )
        lines += [
            "",
            "Checks: "
            + ", ".join(f"{k} {'PASS' if v else 'FAIL'}" for k, v in m["checks"].items()),
            "",
        ]
    return "\n".join(lines)


def public(results: dict[str, Any]) -> dict[str, Any]:
    """The JSON form: drops the in-memory rows and grids."""
    return {
        **{k: v for k, v in results.items() if k != "maps"},
        "maps": {
            name: {k: v for k, v in m.items() if not k.startswith("_")}
            for name, m in results["maps"].items()
        },
    }


def write_outputs(results: dict[str, Any], out_dir: Path) -> list[Path]:
    """table1.md, table1.json, table1_paths.png, table1_convergence.png."""
    import json

    from tools.plotting import save_convergence_png, save_maps_png

    out_dir.mkdir(parents=True, exist_ok=True)
    md, js = out_dir / "table1.md", out_dir / "table1.json"
    md.write_text(to_markdown(results))
    js.write_text(json.dumps(public(results), indent=1))
    panels = []
    curves: dict[str, dict[str, list[list[float]]]] = {}
    refs: dict[str, dict[str, float]] = {}
    for name, m in results["maps"].items():
        grid, start, goal = m["_grid"]
        rows: dict[str, Row] = m["_rows"]
        shown = ("aco", "aco_goal", "iaco_tac", "astar", "iaco_paper", "iaco", "visibility")
        best = {label: rows[label].best for label in shown}
        panels.append((name, grid, start, goal, {k: v for k, v in best.items() if v is not None}))
        curves[name] = {p: rows[p].curves for p in STOCHASTIC}
        refs[name] = {
            "centre_visibility": m["planners"]["centre_visibility"]["min_length_m"],
            "astar": m["planners"]["astar"]["min_length_m"],
        }
    paths_png, conv_png = out_dir / "table1_paths.png", out_dir / "table1_convergence.png"
    save_maps_png(paths_png, panels)
    save_convergence_png(conv_png, curves, refs)
    return [md, js, paths_png, conv_png]
