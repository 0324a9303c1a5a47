"""stack.nav.controllers (the package): the registry, parameter errors, and the scan
projector (a controller in a graph ticks faster than its LiDAR)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.errors import ConfigError, UnknownName
from stack.nav.controllers import (
    ScanProjector,
    controllers,
    get_controller,
    make_controller,
    make_params,
)
from stack.nav.controllers.iapf import IapfParams
from stack.nav.interfaces import Pose2D, ScanData


def test_registry_lists_the_three_controllers() -> None:
    assert {"apf", "iapf", "dwa"} <= set(controllers())
    for name in ("apf", "iapf", "dwa"):
        c = make_controller(name)
        assert callable(c.compute_command) and get_controller(name).name == name


def test_unknown_controller_name() -> None:
    with pytest.raises(UnknownName, match="unknown controller 'bug2'"):
        get_controller("bug2")
    with pytest.raises(UnknownName):
        make_controller("bug2")


def test_bad_parameters_are_config_errors() -> None:
    with pytest.raises(ConfigError, match="influence_range_m"):
        make_params("iapf", {"influence_range_m": -1.0})
    with pytest.raises(ConfigError, match="known:"):
        make_params("apf", {"repulsive_gian": 3.0})
    with pytest.raises(ConfigError, match="takes DwaParams"):
        make_controller("dwa", IapfParams())
    p = make_params("iapf", {"goal_distance_exponent": 3, "subgoals": {"switch_radius_m": 0.4}})
    assert isinstance(p, IapfParams) and p.subgoals.switch_radius_m == 0.4
    with pytest.raises(ValueError):
        p.influence_range_m = 2.0  # type: ignore[misc]


def test_a_scan_with_an_origin_is_projected_from_where_it_was_taken() -> None:
    """One return 2 m ahead of a sensor at (1, 0) facing +x: at (3, 0) whatever pose the
    controller has moved to since, and from the given pose without an origin."""
    r = np.full(4, np.inf, dtype=np.float32)
    r[0] = 2.0
    scan = ScanData(r, 0.0, math.pi / 2, 8.0, origin=Pose2D(1.0, 0.0, 0.0))
    later = Pose2D(1.5, 0.2, 0.3)
    assert scan.points(later) == pytest.approx(np.array([[3.0, 0.0]]))

    assert ScanProjector()(scan, later) == pytest.approx(np.array([[3.0, 0.0]]))
    plain = ScanData(r, 0.0, math.pi / 2, 8.0)
    assert ScanProjector()(plain, later)[0] == pytest.approx(
        [1.5 + 2 * math.cos(0.3), 0.2 + 2 * math.sin(0.3)])
