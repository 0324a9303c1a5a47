"""``antfield sim --vehicle``: the same scenario driven on ArduPilot Rover's measured
response, the controller told the vehicle's limits as the bridge tells it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from tools.cli import main
from tools.vehicles import vehicle_model

ROOT = Path(__file__).resolve().parents[2]


def _sim(capsys: pytest.CaptureFixture[str], *argv: str) -> dict[str, Any]:
    assert main(["sim", *argv, "--json"]) == 0
    out: dict[str, Any] = json.loads(capsys.readouterr().out)
    return out


def test_a_skid_steered_ardupilot_rover_drives_the_static_map_like_the_kinematics(
    capsys: pytest.CaptureFixture[str],
) -> None:
    scen = str(ROOT / "scenarios" / "static_0.yaml")
    base = _sim(capsys, scen, "--seed", "1")
    skid = _sim(capsys, scen, "--seed", "1", "--vehicle", "rover-skid")
    assert base["outcome"] == skid["outcome"] == "reached"
    assert skid["collisions"] == 0
    assert skid["path_length_m"] == pytest.approx(base["path_length_m"], rel=0.1)
    # a different vehicle: not the same run
    assert skid["path_length_m"] != base["path_length_m"]


def test_the_controller_is_told_a_car_cannot_pivot() -> None:
    model, params = vehicle_model("rover", "iapf")
    assert model is not None
    assert params["vehicle"]["can_pivot"] is False
    assert params["vehicle"]["min_turn_radius_m"] > 0
    skid, skid_params = vehicle_model("rover-skid", "iapf")
    assert skid is not None and "vehicle" not in skid_params  # it pivots: commands unchanged
    # both lag as their autopilot ramps a turn: the heading lead the node would set
    assert skid_params["heading_lead_s"] == params["heading_lead_s"] > 0.0
    assert vehicle_model("rover", "dwa")[1] == {}  # DWA takes neither: the node shapes it
    assert vehicle_model("unicycle", "iapf") == (None, {})
    with pytest.raises(ValueError, match="unknown vehicle"):
        vehicle_model("boat", "iapf")


def test_an_unknown_vehicle_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", str(ROOT / "scenarios" / "static_0.yaml"), "--vehicle", "boat"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vehicle: invalid choice: 'boat'" in err[0]
