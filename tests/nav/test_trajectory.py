"""Loops of a driven path: a full circle is one loop, a straight or gently curved drive
none, a small wiggle below the minimum none, and several separate circles count each."""

from __future__ import annotations

import math

import numpy as np

from stack.nav.trajectory import count_loops, crossings, path_length_m


def _circle_detour(radius: float, turns: int = 1, step: float = 0.02) -> np.ndarray:
    """A prolate trochoid (a wheel's rim point beyond its tread): driving east while it
    circles ``turns`` times with radius ``radius``, each circle crossing its own track
    once, as a robot circling a disc does."""
    tread = 0.5 * radius  # far enough apart that the circles do not cross each other
    t = np.arange(-math.pi, math.pi * (2 * turns - 1), step / radius)
    xy = np.column_stack([tread * t - radius * np.sin(t), -radius * np.cos(t)])
    return np.vstack([[xy[0] - (2.0, 0.0)], xy, [xy[-1] + (2.0, 0.0)]])


def test_a_straight_drive_has_no_loop() -> None:
    xy = np.column_stack([np.linspace(0, 10, 200), np.zeros(200)])
    assert count_loops(xy) == 0
    assert path_length_m(xy) == 10.0


def test_a_full_circle_round_a_disc_is_one_loop() -> None:
    xy = _circle_detour(0.6)
    assert count_loops(xy) == 1


def test_three_circles_are_three_loops() -> None:
    assert count_loops(_circle_detour(0.6, turns=3)) == 3


def test_a_crossing_around_less_than_the_minimum_is_no_loop() -> None:
    xy = _circle_detour(0.15)  # under a metre of path inside the crossing
    assert crossings(xy, 1.5) == []
    assert count_loops(xy, 1.5) == 0
    assert count_loops(xy, 0.1) == 1


def test_stopping_and_turning_on_the_spot_is_no_loop() -> None:
    xy = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)])
    assert count_loops(xy) == 0


def test_crossings_name_segments_of_the_original_points() -> None:
    # a figure of a loop with a repeated point inside: indices refer to the input
    xy = np.array([(0, 0), (2, 0), (2, 0), (2, 1), (1, 1), (1, -1), (1, -2)], dtype=float)
    pairs = crossings(xy, 0.5)
    assert pairs == [(0, 4)]
