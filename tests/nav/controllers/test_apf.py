"""stack.nav.controllers.apf: the attractive and classic forces, one point per obstacle
(compiled and reference), classic APF parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.apf import (
    ApfParams,
    attractive_force,
    nearest_per_obstacle,
    nearest_per_obstacle_reference,
)
from stack.nav.controllers.iapf import IapfParams
from tests.helpers.nav import D0, ETA, ORIGIN, circle, wall


def test_attractive_force_is_eta_times_distance_toward_target() -> None:
    f = attractive_force(ORIGIN, np.array([3.0, 4.0]), ETA)
    assert f == pytest.approx([15.0, 20.0])
    assert math.hypot(*f) == pytest.approx(ETA * 5.0)


def test_escape_is_off_in_classic_apf() -> None:
    assert ApfParams().subgoals.escape is False
    assert IapfParams().subgoals.escape is True
    assert ApfParams().mode == "final_goal" and IapfParams().mode == "subgoals"


def test_nearest_per_obstacle_keeps_one_point_per_surface() -> None:
    """Regression: summing every beam multiplied the repulsion by the beam density."""
    left, right = wall(-2.0, 0.5, 2.0, 0.5), wall(2.0, -0.5, -2.0, -0.5)
    pts = np.vstack([left, right])
    near = nearest_per_obstacle(ORIGIN, pts, D0, 0.3)
    assert len(near) == 2
    assert sorted(round(float(q[1]), 2) for q in near) == [-0.5, 0.5]
    assert nearest_per_obstacle(ORIGIN, wall(5, 0, 5, 1), D0, 0.3).shape == (0, 2)


def test_compiled_nearest_per_obstacle_matches_the_numpy_statement() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        pts = rng.normal(size=(int(rng.integers(0, 40)), 2))
        p = rng.normal(size=2)
        a = nearest_per_obstacle(p, pts, 1.0, 0.5)
        b = nearest_per_obstacle_reference(p, pts, 1.0, 0.5)
        assert a.shape == b.shape and np.array_equal(a, b)
    ring = circle(0.0, 0.0, 1.0)  # one obstacle across the scan's seam
    assert nearest_per_obstacle(np.zeros(2), ring, 1.2, 0.3).shape == (1, 2)
