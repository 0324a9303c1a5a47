"""A LiDAR scan as MAVLink's OBSTACLE_DISTANCE: what ArduPilot's proximity library reads
(PURE: no I/O, no pymavlink; docs/mavlink.md#obstacle-distance).

OBSTACLE_DISTANCE (message 330) carries up to 72 distances in centimetres, one per
sector of ``increment_f`` degrees, the first at ``angle_offset`` degrees, in
``MAV_FRAME_BODY_FRD`` (angles clockwise from the vehicle's nose, seen from above). By
the message's definition a distance of ``max_distance + 1`` says "no obstacle in this
sector" and ``UINT16_MAX`` "no reading". The scan is in the body FLU convention (angles
counter-clockwise from the nose, REP 103), so a beam at angle ``a`` lies at ``-a`` in
FRD.

:func:`obstacle_distance` bins the beams into 72 sectors of 5 degrees covering the whole
circle, the first centred at -180 degrees (behind the vehicle, turning clockwise: left,
nose, right). Each sector keeps its nearest return; a sector whose beams all have no
return (non-finite or beyond ``range_max``) says "no obstacle"; one no beam falls into
(a scan narrower than the circle) says "no reading". Ranges below ``range_min`` are
the sensor's own blind zone and count as no reading.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

SECTORS = 72
INCREMENT_DEG = 360.0 / SECTORS
ANGLE_OFFSET_DEG = -180.0
UINT16_MAX = 65535
MAV_FRAME_BODY_FRD = 12
MAV_DISTANCE_SENSOR_LASER = 0


@dataclass(frozen=True)
class ObstacleDistance:
    """The fields of one OBSTACLE_DISTANCE message (distances in cm)."""

    distances_cm: tuple[int, ...]
    min_distance_cm: int
    max_distance_cm: int
    increment_deg: float = INCREMENT_DEG
    angle_offset_deg: float = ANGLE_OFFSET_DEG
    frame: int = MAV_FRAME_BODY_FRD
    sensor_type: int = MAV_DISTANCE_SENSOR_LASER

    def sector_angle_deg(self, i: int) -> float:
        """The FRD angle of sector ``i``'s centre."""
        return self.angle_offset_deg + i * self.increment_deg

    def nearest_cm(self) -> int | None:
        """The nearest obstacle of any sector, or None when no sector saw one."""
        seen = [d for d in self.distances_cm if d <= self.max_distance_cm]
        return min(seen) if seen else None


def obstacle_distance(
    ranges: Sequence[float], angle_min: float, angle_increment: float,
    range_min: float, range_max: float,
) -> ObstacleDistance:
    """The scan (ranges in m, beam ``j`` at ``angle_min + j * angle_increment`` rad, FLU)
    as one OBSTACLE_DISTANCE (module doc)."""
    lo = max(1, math.ceil(range_min * 100.0))
    hi = max(lo + 1, min(UINT16_MAX - 2, math.floor(range_max * 100.0)))
    nearest = [math.inf] * SECTORS
    covered = [False] * SECTORS
    for j, r in enumerate(ranges):
        a_frd = -math.degrees(angle_min + j * angle_increment)
        k = round((a_frd - ANGLE_OFFSET_DEG) / INCREMENT_DEG) % SECTORS
        if not math.isfinite(r):
            if r > 0:  # +inf: the beam saw nothing within its range
                covered[k] = True
            continue
        if r < range_min:
            continue
        covered[k] = True
        if r <= range_max and r < nearest[k]:
            nearest[k] = r
    distances = tuple(
        UINT16_MAX if not covered[k]
        else hi + 1 if math.isinf(nearest[k])
        else min(hi, max(lo, round(nearest[k] * 100.0)))
        for k in range(SECTORS)
    )
    return ObstacleDistance(distances, lo, hi)
