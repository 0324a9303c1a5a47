"""The paper experiments on reduced settings: Table 2 failures of the right type, Table 3
collision-free fusion and obstacles really on the plan, dynamic runs seeded per run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from stack.maps.scenario import load_scenario
from stack.nav.planners import run_planner
from tools.experiments import dynamic, table2, table3

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _in_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)


def test_table2_classic_baselines_stop_in_the_u_with_a_reported_local_minimum(
    tmp_path: Path,
) -> None:
    res = table2.run_table2(controllers=("apf", "dwa"))
    for name in ("apf", "dwa"):
        row = res["rows"][name]
        assert row["outcome"] in table2.FAILURE_OUTCOMES, row["message"]
        assert row["collisions"] == 0 and row["global"] == "none"
        fx, fy = row["failure_point"]
        assert 6.0 <= fx <= 13.0 and 4.0 <= fy <= 16.0  # inside the U's mouth
        assert row["verdict"].startswith("agrees")
    md, js, png = table2.write_outputs(res, tmp_path)
    data = json.loads(js.read_text())
    assert data["seed"] == 0 and set(data["rows"]) == {"apf", "dwa"}
    text = md.read_text()
    for name in ("apf", "dwa"):
        assert f"| {name.upper()} | {res['rows'][name]['outcome']} | Failed" in text
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_table2_iapf_verdict_matches_its_outcome() -> None:
    row = table2.run_table2(controllers=("iapf",))["rows"]["iapf"]
    assert row["paper"] == (26.69, 58.69)
    assert row["verdict"].startswith("agrees" if row["reached"] else "differs")
    if row["reached"]:
        assert row["path_length_m"] > 15.0  # it must go round the U, not through it


def test_table3_fusion_has_no_collision_on_static_0() -> None:
    res = table3.run_table3(runs=1, scenarios={0: "scenarios/static_0.yaml"},
                            methods=[("iaco", "iapf")])
    row = res["tables"]["0"]["rows"]["IACO-IAPF"]
    assert row["collisions"] == 0 and row["runs_with_collisions"] == 0
    assert row["min_clearance_m"] > 0.0 and row["seeds"] == [0]
    assert row["paper"] == (28.89, 61.78)
    assert "| 0 | IACO-IAPF |" in table3.to_markdown(res)


@pytest.mark.parametrize("name", ["static_1", "static_3"])
def test_added_obstacles_lie_on_the_seed_0_iaco_path_and_keep_the_goal_reachable(
    name: str,
) -> None:
    sc = load_scenario(f"scenarios/{name}.yaml")
    assert sc.spec is not None
    plan = run_planner("iaco", sc.grid, sc.start, sc.goal, seed=sc.spec.sim.seed)
    crossed = set()
    for a, b in zip(plan.path_m[:-1], plan.path_m[1:], strict=True):
        for f in np.linspace(0.0, 1.0, 400):
            crossed.add(sc.grid.cell_at(*(a + f * (b - a))))
    added = [(r, c) for ob in sc.spec.world.added for c, r in ob.cells]
    assert len(added) == int(name[-1]) and all(cell in crossed for cell in added)
    occ = sc.grid.occupancy.copy()
    for r, c in added:
        occ[r, c] = True
    run_planner("astar", sc.grid.with_occupancy(occ), sc.start, sc.goal)  # raises if cut off


def test_deterministic_methods_run_once_and_stochastic_ones_per_seed() -> None:
    static = load_scenario("scenarios/static_0.yaml")
    moving = load_scenario("scenarios/dynamic.yaml")
    assert table3.deterministic(static, "astar") and not table3.deterministic(static, "iaco")
    assert not table3.deterministic(moving, "none")  # LiDAR noise and timing jitter


def test_dynamic_runs_are_seeded_and_the_rates_add_up() -> None:
    res = dynamic.run_dynamic(runs=2, base_seed=5, methods=[("none", "apf")])
    row = res["rows"]["APF"]
    assert row["seeds"] == [5, 6] and row["runs"] == 2
    assert row["success_rate"] == row["successes"] / row["runs"]
    assert sum(row["outcomes"].values()) == 2
    runs = row["per_run"]
    assert [r["seed"] for r in runs] == [5, 6]
    assert row["collisions"] == sum(r["collisions"] for r in runs)
    # classic APF pulled straight at the goal never succeeds on cluttered map1
    assert row["successes"] == 0 and row["verdict"].startswith("agrees")
    sc = load_scenario("scenarios/dynamic.yaml")
    assert sc.spec is not None
    delays = [[m.start_delay_s for m in sc.spec.world.to_world_spec(s).moving] for s in (5, 6)]
    assert delays[0] != delays[1] and all(0 <= d <= 20 for d in delays[0])
