"""stack.nav.controllers.tracking and velocity_obstacle: the named columns of their
arrays and the two vectors that carry the velocity-obstacle choice's inputs to its
kernel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stack.nav.controllers import tracking as tk
from stack.nav.controllers import velocity_obstacle as vo
from stack.nav.interfaces import Pose2D
from tests.helpers.nav import circle, scan_of

SIZES = {"DET_COLS", "TRK_COLS", "TRK_STATE_COLS", "IN_LEN", "CF_LEN"}


@pytest.mark.parametrize(
    ("module", "prefix", "size"),
    [(tk, "DET_", tk.DET_COLS), (tk, "TRK_", tk.TRK_STATE_COLS), (vo, "IN_", vo.IN_LEN),
     (vo, "CF_", vo.CF_LEN)],
)
def test_each_layout_names_every_column_once(module: object, prefix: str, size: int) -> None:
    cols = [v for k, v in vars(module).items() if k.startswith(prefix) and k not in SIZES]
    assert sorted(cols) == list(range(size))


def test_a_track_row_is_the_head_of_a_track_state_row() -> None:
    assert list(range(tk.TRK_COLS)) == [tk.TRK_X, tk.TRK_Y, tk.TRK_VX, tk.TRK_VY, tk.TRK_R]


def test_detections_and_tracks_read_by_their_column_names() -> None:
    pr = tk.TrackingParams()
    tr = tk.ObstacleTracker(pr)
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(10):
        t = 0.1 * k
        scan = scan_of(circle(2.0, -0.5 + 0.4 * t, r=0.3), pose)
        tr.update(scan, pose, t)
    det = tr.detect(scan, pose)
    assert det.shape == (1, tk.DET_COLS)
    assert math.hypot(det[0, tk.DET_CX] - 2.0, det[0, tk.DET_CY] - (-0.5 + 0.4 * 0.9)) < 0.06
    assert abs(det[0, tk.DET_R] - 0.3) < 0.04 and 0.0 <= det[0, tk.DET_RMS] <= pr.fit_rms_m
    assert det[0, tk.DET_N] >= pr.min_points and det[0, tk.DET_N] == int(det[0, tk.DET_N])
    mov = tr.moving()
    assert mov.shape == (1, tk.TRK_COLS)
    assert abs(mov[0, tk.TRK_VX]) < 0.05 and abs(mov[0, tk.TRK_VY] - 0.4) < 0.05
    assert abs(mov[0, tk.TRK_R] - 0.3) < 0.04


def test_integer_limits_compile_no_second_kernel() -> None:
    """The pose, command and limits reach the kernel as float64 vectors, so a caller
    passing ints (max speed 1) runs the signature a float caller compiled."""
    track = np.array([[1.6, -1.2, 0.0, 0.4, 0.35]])
    pr = vo.VelocityObstacleParams()
    a = vo.VelocityObstacleChooser(pr, 1, 2, 2, 0)
    first = a(Pose2D(0, 0, 0), 0, 1, 0, track, np.zeros((0, 2)), None)
    before = len(vo._choose_kernel.signatures)
    b = vo.VelocityObstacleChooser(pr, 1.0, 2.0, 2.0, 0.0)
    again = b(Pose2D(0.0, 0.0, 0.0), 0.0, 1.0, 0.0, track, np.zeros((0, 2)), None)
    assert len(vo._choose_kernel.signatures) == before
    assert again == first
