"""Local planners, chosen by name (Nav2's controller_plugins).

Each module registers a :class:`ControllerSpec`; :func:`get_controller` looks one
up, :func:`make_params` validates parameters and :func:`make_controller` builds a
fresh controller. Every controller follows :class:`Controller`: the local planner
calls of :mod:`stack.nav.interfaces`, plus ``state``, a
:class:`~stack.nav.controllers.checkers.ControllerState`, for the checkers.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numba
import numpy as np
import numpy.typing as npt

from stack.errors import ConfigError
from stack.nav.controllers.checkers import ControllerState
from stack.nav.interfaces import Params, Pose2D, ScanData, Velocity
from stack.nav.registry import Registry


@numba.njit(cache=True, nogil=True)  # type: ignore[misc, unused-ignore]
def _project_kernel(
    r: npt.NDArray[np.float64], ca: npt.NDArray[np.float64], sa: npt.NDArray[np.float64],
    px: float, py: float, cy: float, sy: float, rmin: float, rmax: float,
    out: npt.NDArray[np.float64],
) -> int:
    k = 0
    for i in range(r.shape[0]):
        ri = r[i]
        if math.isfinite(ri) and ri < rmax and ri >= rmin:
            out[k, 0] = px + ri * (cy * ca[i] - sy * sa[i])
            out[k, 1] = py + ri * (sy * ca[i] + cy * sa[i])
            k += 1
    return k


class ScanProjector:
    """World (x, y) of every returned beam, as ScanData.points, with the beam
    directions cached per scan layout (one projector per controller; compiled)."""

    def __init__(self) -> None:
        self._key: tuple[int, float, float] | None = None
        self._cos = np.zeros(0)
        self._sin = np.zeros(0)

    def __call__(self, scan: ScanData, pose: Pose2D) -> npt.NDArray[np.float64]:
        pose = scan.sensor_pose(pose)
        r = np.asarray(scan.ranges, dtype=np.float64)
        key = (r.size, float(scan.angle_min), float(scan.angle_increment))
        if key != self._key:
            ang = scan.angle_min + scan.angle_increment * np.arange(r.size)
            self._key, self._cos, self._sin = key, np.cos(ang), np.sin(ang)
        out = np.empty((r.size, 2))
        k = _project_kernel(
            np.ascontiguousarray(r), self._cos, self._sin, float(pose.x), float(pose.y),
            math.cos(pose.yaw), math.sin(pose.yaw), float(scan.range_min),
            float(scan.range_max), out,
        )
        return out[:k]


class Controller(Protocol):
    """Nav2's controller interface (one command per call; obstacles only via the scan),
    reporting its state after each command."""

    state: ControllerState

    def set_path(self, path_m: npt.NDArray[np.float64]) -> None: ...

    def compute_command(self, pose: Pose2D, velocity: Velocity, scan: ScanData) -> Velocity: ...

    def reset(self) -> None: ...


@dataclass(frozen=True)
class ControllerSpec:
    """Registry entry: name, parameter model, factory taking those parameters."""

    name: str
    params: type[Params]
    factory: Callable[[Any], Controller]
    summary: str


_CONTROLLERS: Registry[ControllerSpec] = Registry("controller", __name__, ("apf", "iapf", "dwa"))
register = _CONTROLLERS.register
controllers = _CONTROLLERS.all
get_controller = _CONTROLLERS.get
make_params = _CONTROLLERS.make_params


def make_controller(name: str, params: Params | Mapping[str, Any] | None = None) -> Controller:
    """A fresh controller called name with validated parameters."""
    spec = get_controller(name)
    if isinstance(params, Params):
        if not isinstance(params, spec.params):
            raise ConfigError(
                f"controller {name!r} takes {spec.params.__name__}, got {type(params).__name__}"
            )
        p = params
    else:
        p = make_params(name, params)
    return spec.factory(p)
