"""Vehicle models for one-process runs (``antfield sim --vehicle``, the benches).

``unicycle`` is the simulator's own rate-limited kinematics (the scenario's ``rover``);
``rover`` and ``rover-skid`` are ArduPilot Rover's GUIDED response on its SITL models of
those names (:class:`robot_sim.mavlink_rover.ArduRoverVehicle`, the stock defaults
files' parameters). The controller is told what the vehicle can do exactly as the
controller node is told by the bridge's ``vehicle/limits``: the same limits, read from
the same parameters, and shaped by the same rule (:func:`stack.nodes.controller.steering_limits`).
"""

from __future__ import annotations

from typing import Any, Literal, get_args

from robot_sim.mavlink_rover import ArduRoverVehicle
from robot_sim.sim import VehicleModel
from stack.nav.controllers import get_controller
from stack.nodes.controller import ControllerNodeParams, steering_limits, with_heading_lead
from stack.vehicle.limits import limits_from_params

VehicleName = Literal["unicycle", "rover", "rover-skid"]
VEHICLES: tuple[str, ...] = get_args(VehicleName)


def vehicle_model(name: str, controller: str) -> tuple[VehicleModel | None, dict[str, Any]]:
    """The model of vehicle ``name`` (None: the scenario's kinematics) and the controller
    parameters that tell ``controller`` what the controller node would be told: its
    limits when it cannot pivot and the controller takes them, and the heading lead of
    its turning lag when the controller has one
    (:func:`stack.nodes.controller.with_heading_lead`)."""
    if name == "unicycle":
        return None, {}
    if name not in VEHICLES:
        raise ValueError(f"unknown vehicle {name!r}: use one of {', '.join(VEHICLES)}")
    vehicle = ArduRoverVehicle("rover-skid" if name == "rover-skid" else "rover")
    limits = steering_limits(ControllerNodeParams(controller=controller),
                             limits_from_params(vehicle.params))
    model = get_controller(controller).params
    out: dict[str, Any] = {}
    if "vehicle" in model.model_fields and limits.shapes:
        out["vehicle"] = limits.model_dump()
    if "heading_lead_s" in model.model_fields:
        out["heading_lead_s"] = with_heading_lead(model(), limits).heading_lead_s
    return vehicle, out
