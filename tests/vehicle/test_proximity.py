"""stack.vehicle.proximity: a scan as OBSTACLE_DISTANCE in MAV_FRAME_BODY_FRD, the
message's own conventions for "no obstacle" and "no reading", and what the bridge sends."""

from __future__ import annotations

import math

import pytest

from stack.vehicle.proximity import (
    ANGLE_OFFSET_DEG,
    MAV_FRAME_BODY_FRD,
    SECTORS,
    UINT16_MAX,
    obstacle_distance,
)


def _scan(hits: dict[int, float], beams: int = 360) -> list[float]:
    """A 360-beam scan from -pi (FLU, CCW), no return except ``hits`` (beam -> m)."""
    return [hits.get(j, math.inf) for j in range(beams)]


def test_a_return_lands_in_the_sector_of_its_clockwise_angle() -> None:
    inc = 2 * math.pi / 360
    # beam 180 + 90 = +90 deg FLU: the vehicle's left, -90 deg in FRD
    od = obstacle_distance(_scan({270: 1.234}), -math.pi, inc, 0.05, 8.0)
    assert od.frame == MAV_FRAME_BODY_FRD and len(od.distances_cm) == SECTORS
    k = od.distances_cm.index(123)
    assert od.sector_angle_deg(k) == pytest.approx(-90.0)
    assert od.nearest_cm() == 123
    # everything else is covered and saw nothing: max_distance + 1
    assert all(d == od.max_distance_cm + 1 for i, d in enumerate(od.distances_cm) if i != k)
    assert od.angle_offset_deg == ANGLE_OFFSET_DEG and od.max_distance_cm == 800


def test_nearest_return_per_sector_and_range_limits() -> None:
    inc = 2 * math.pi / 360
    nose = 180  # beam at 0 rad
    od = obstacle_distance(_scan({nose: 3.0, nose + 1: 2.5, nose + 60: 0.01}), -math.pi,
                           inc, 0.05, 8.0)
    k = round((0.0 - ANGLE_OFFSET_DEG) / od.increment_deg)
    assert od.distances_cm[k] == 250
    # a return inside the sensor's blind zone is no reading, not a close obstacle
    assert od.nearest_cm() == 250


def test_a_narrow_scan_leaves_unseen_sectors_without_reading() -> None:
    # 90 beams over +-45 deg only
    od = obstacle_distance([math.inf] * 91, -math.pi / 4, math.pi / 180, 0.05, 8.0)
    seen = [i for i, d in enumerate(od.distances_cm) if d != UINT16_MAX]
    assert all(-50.0 <= od.sector_angle_deg(i) <= 50.0 for i in seen)
    assert len(seen) == 19 and od.nearest_cm() is None
