"""stack.nav.controllers.tracking: moving-disc tracks and the speed choice."""

from __future__ import annotations

import math

import numpy as np

from stack.nav.controllers.tracking import ObstacleTracker, outside_tracks
from stack.nav.interfaces import Pose2D
from tests.helpers.nav import circle, scan_of, wall


def test_tracker_follows_a_disc_and_ignores_walls_and_corners() -> None:
    tr = ObstacleTracker()
    pose = Pose2D(0.0, 0.0, 0.3)
    statics = np.vstack([wall(-1.0, 2.5, 6.0, 2.5), wall(3.0, -2.5, 3.0, -1.5),
                         wall(3.0, -1.5, 4.0, -1.5), wall(-2.0, -1.0, -2.0, 1.0)])
    assert tr.detect(scan_of(statics, pose), pose).shape == (0, 5)
    for k in range(12):
        t = 0.1 * k
        tr.update(scan_of(np.vstack([statics, circle(2.0, -0.6 + 0.3 * t)]), pose), pose, t)
    mov = tr.moving()
    assert mov.shape == (1, 5)
    x, y, vx, vy, r = mov[0]
    assert math.hypot(x - 2.0, y - (-0.6 + 0.3 * 1.1)) < 0.06
    assert abs(vx) < 0.05 and abs(vy - 0.3) < 0.05 and abs(r - 0.35) < 0.04


def test_tracker_keeps_a_disc_that_touches_a_wall() -> None:
    """The cluster of a disc against a wall fails the circle tests: the track is refit
    from the returns on its predicted circle instead of coasting on (or being lost)."""

    tr = ObstacleTracker()
    pose = Pose2D(0.0, 0.0, 0.0)
    side = wall(1.0, 0.37, 4.0, 0.37)
    for k in range(40):
        c = (2.5, min(-0.8 + 0.03 * k, 0.0))  # stops against the wall after 2.7 s
        scan = scan_of(np.vstack([side, circle(*c)]), pose)
        tr.update(scan, pose, 0.1 * k, scan.points(pose))
    assert tr.detect(scan, pose).shape[0] == 0  # merged with the wall
    tracks = tr.tracks
    assert tracks.shape[0] == 1 and math.hypot(tracks[0, 0] - 2.5, tracks[0, 1]) < 0.05


def test_a_disc_that_stops_to_turn_round_stays_a_moving_track() -> None:
    """A shuttling disc slows to zero at each end of its leg: it is still a disc to
    avoid, so once it has moved it stays in moving() while its track lives."""
    tr = ObstacleTracker()
    pose = Pose2D(0.0, 0.0, 0.0)
    for k in range(30):
        y = -0.6 + 0.03 * min(k, 15)  # moves for 1.5 s, then stands
        tr.update(scan_of(circle(2.5, y), pose), pose, 0.1 * k)
    mov = tr.moving()
    assert mov.shape == (1, 5) and math.hypot(mov[0, 2], mov[0, 3]) < 0.06
    still = ObstacleTracker()  # a disc that never moved is not listed
    for k in range(30):
        still.update(scan_of(circle(2.5, 0.0), pose), pose, 0.1 * k)
    assert still.tracks.shape[0] == 1 and still.moving().shape == (0, 5)


def test_outside_tracks_drops_only_the_returns_of_tracked_discs() -> None:
    side = wall(0.0, 1.0, 5.0, 1.0)
    disc = circle(2.5, 0.0)
    pts = np.vstack([side, disc])
    track = np.array([[2.5, 0.0, 0.0, 0.3, 0.35]])
    out = outside_tracks(pts, track, 0.1)
    assert np.array_equal(out, side)
    assert outside_tracks(pts, np.zeros((0, 5)), 0.1) is pts
