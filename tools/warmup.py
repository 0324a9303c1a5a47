"""Compile every numba kernel once, so the first plan, scan or controller step of a new
checkout does not pay for it (``make`` runs this after installing).

numba caches compiled kernels beside their modules (``__pycache__/*.nbi``); a fresh
checkout has none, and the first call of each kernel would otherwise take seconds,
inside a timed run or a node's first tick.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def main() -> int:
    from robot_sim.lidar import Lidar
    from robot_sim.world import World, WorldSpec
    from stack.nav.controllers import controllers, make_controller
    from stack.nav.grid import GridMap
    from stack.nav.interfaces import Pose2D, Velocity
    from stack.nav.planners import planners, run_planner

    t0 = time.perf_counter()
    print("compiling the numba kernels (once per checkout) ...", flush=True)
    occ = np.zeros((6, 6), dtype=bool)
    occ[2:4, 2:4] = True
    grid = GridMap(occ, name="warm-up")
    for name in planners():
        run_planner(name, grid, (5, 0), (0, 5), seed=0)
    scan = Lidar().scan(World(grid, WorldSpec()), Pose2D(0.5, 0.5, 0.0), 0.0)
    for name in controllers():
        ctl = make_controller(name)
        ctl.set_path(np.array([[0.5, 0.5], [5.5, 5.5]]))
        ctl.compute_command(Pose2D(0.5, 0.5, 0.0), Velocity(), scan)
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
