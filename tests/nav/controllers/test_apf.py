"""stack.nav.controllers.apf: the attractive and classic forces, one point per obstacle
(compiled and reference), classic APF parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers.apf import (
    ApfParams,
    PotentialFieldController,
    attractive_force,
    nearest_per_obstacle,
    nearest_per_obstacle_reference,
)
from stack.nav.controllers.iapf import IapfParams
from stack.nav.interfaces import Pose2D, Velocity
from tests.helpers.nav import D0, ETA, ORIGIN, circle, scan_of, wall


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


def _turn_command(lead_s: float, measured_wz: float) -> float:
    """The yaw rate asked on open ground with the goal 0.5 rad to the left."""
    ctl = PotentialFieldController(ApfParams(heading_lead_s=lead_s))
    goal = (10 * math.cos(0.5), 10 * math.sin(0.5))
    ctl.set_path(np.array([[0.0, 0.0], goal]))
    pose = Pose2D(0.0, 0.0, 0.0)
    scan = scan_of(np.zeros((0, 2)), pose)
    cmd = ctl.compute_command(pose, Velocity(0.3, 0.0, measured_wz), scan)
    return cmd.wz


def test_heading_lead_damps_a_turn_already_under_way() -> None:
    """The heading error is taken where the measured yaw rate will have turned the
    rover heading_lead_s from now: a rover already turning toward the goal is asked
    less, one turning away more; with no lead the law is the plain P law."""
    gain = ApfParams().heading_gain
    assert _turn_command(0.0, 1.0) == pytest.approx(gain * 0.5)
    assert _turn_command(0.3, 0.0) == pytest.approx(gain * 0.5)
    assert _turn_command(0.3, 1.0) == pytest.approx(gain * (0.5 - 0.3))
    assert _turn_command(0.3, -1.0) == pytest.approx(min(gain * 0.8, ApfParams().max_yaw_rate_rps))
    # turning fast enough to overshoot: the command already turns back
    assert _turn_command(0.3, 2.0) < 0.0
