"""Marking what the LiDAR sees onto the planner's grid, for replanning (pure).

A global planner plans on the static map; an obstacle added after planning is known
only to the scan. A navigation stack that replans therefore plans on a global costmap
whose obstacle layer marks the cells the scan's returns fall in (Nav2's
``ObstacleLayer``: marking within ``obstacle_max_range``, the static layer underneath).
:func:`mark_scan` is that marking on a boolean grid: each return within
``max_range_m`` of the sensor, moved ``nudge_m`` further along its beam so that a hit
on a cell's face lands in the cell behind the face, counts for the cell it lies in,
and a cell with at least ``min_hits`` returns is blocked: a beam that grazes a corner
ends, nudged, in the free cell past it, and one stray return must not close a free
cell (a face seen within a few metres returns dozens of beams of a 1-degree scan). Marks
are never cleared here: the caller keeps the grid for the rest of the run, as a
costmap keeps its marks until a beam clears them.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from stack.nav.grid import BoolGrid, GridMap


def mark_scan(
    grid: GridMap,
    occupancy: BoolGrid,
    points: npt.NDArray[np.float64],
    sensor_xy: tuple[float, float],
    *,
    max_range_m: float = 3.0,
    nudge_m: float = 0.02,
    min_hits: int = 3,
) -> int:
    """Block in ``occupancy`` (``grid``'s shape, changed in place) every cell that at
    least ``min_hits`` scan returns within ``max_range_m`` of ``sensor_xy`` fall in
    (module doc). Returns how
    many cells were newly blocked. Returns off the map are ignored."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if pts.shape[0] == 0:
        return 0
    rel = pts - np.asarray(sensor_xy, dtype=np.float64)
    dist = np.hypot(rel[:, 0], rel[:, 1])
    keep = (dist <= max_range_m) & (dist > 1e-9)
    if not keep.any():
        return 0
    hit = pts[keep] + nudge_m * rel[keep] / dist[keep, None]
    cols = np.floor((hit[:, 0] - grid.origin[0]) / grid.cell_m).astype(np.int64)
    rows = grid.rows - 1 - np.floor((hit[:, 1] - grid.origin[1]) / grid.cell_m).astype(np.int64)
    on = (rows >= 0) & (rows < grid.rows) & (cols >= 0) & (cols < grid.cols)
    counts = np.zeros(occupancy.shape, dtype=np.int64)
    np.add.at(counts, (rows[on], cols[on]), 1)
    before = int(np.count_nonzero(occupancy))
    occupancy |= counts >= min_hits
    return int(np.count_nonzero(occupancy)) - before
