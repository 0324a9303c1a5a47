"""Pictures of a simulated run: a PNG of the whole run and a GIF of it (matplotlib, Agg).

The PNG shows the static map, added obstacles (orange cells), the global path, the
driven trajectory, every moving obstacle's track over the run (thin line) and its
final disc, collisions (red dots) and the failure point (red cross). The GIF replays
the run with at most ``max_frames`` frames (every Nth step), written with
matplotlib's PillowWriter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.patches import Circle, Rectangle

from robot_sim.run import SimRun
from tools.plotting import PLANNER_COLOURS, draw_grid

TRAJ_COLOUR = "#9467bd"
MOVING_COLOUR = "#e377c2"
ADDED_COLOUR = "#ff7f0e"


def _draw_static(ax: Any, run: SimRun) -> None:
    grid = run.world.grid
    draw_grid(ax, grid)
    a, (ox, oy) = grid.cell_m, grid.origin
    for added in run.world.spec.added:
        for r, c in added.all_cells():
            ax.add_patch(Rectangle((ox + a * c, oy + a * (grid.rows - 1 - r)), a, a,
                                   color=ADDED_COLOUR, alpha=0.9, zorder=3))
    if run.plan is not None:
        xy = run.plan.path_m
        colour = PLANNER_COLOURS.get(run.global_planner, "#1f77b4")
        ax.plot(xy[:, 0], xy[:, 1], "--o", color=colour, markersize=3, linewidth=1.2,
                label=f"{run.global_planner} plan {run.plan.length_m:.2f} m", zorder=4)
    for k, plan in enumerate(run.replanned):
        xy = plan.path_m
        ax.plot(xy[:, 0], xy[:, 1], ":", color="#17becf", linewidth=1.4, zorder=4,
                label=f"replans ({len(run.replanned)})" if k == 0 else None)
    ax.plot(*run.start_xy, "o", color="#2ca02c", markersize=9, label="start", zorder=6)
    ax.plot(*run.goal_xy, "*", color="#d62728", markersize=14, label="goal", zorder=6)


def _tracks(run: SimRun, times: np.ndarray) -> np.ndarray:
    """Moving-obstacle centres (T, N, 3) at the given times."""
    return np.stack([run.world.obstacles_at(float(t)) for t in times])


def _title(run: SimRun) -> str:
    r = run.result
    return (f"{run.scenario.name}: {run.label}, seed {run.seed}: {r.outcome}, "
            f"{r.path_length_m:.2f} m, {r.travel_time_s:.1f} s")


def draw_run(ax: Any, run: SimRun, title: str | None = None) -> None:
    """The whole run on one axis (module doc)."""
    _draw_static(ax, run)
    traj = run.result.trajectory
    if run.world.spec.moving:
        tracks = _tracks(run, np.linspace(0.0, max(traj[-1, 0], 1e-9), 400))
        for j, m in enumerate(run.world.spec.moving):
            ax.plot(tracks[:, j, 0], tracks[:, j, 1], "-", color=MOVING_COLOUR, linewidth=0.8,
                    alpha=0.7, label="moving obstacle tracks" if j == 0 else None, zorder=4)
            x, y, rad = tracks[-1, j]
            ax.add_patch(Circle((x, y), rad, color=MOVING_COLOUR, alpha=0.6, zorder=4))
            ax.annotate(m.id, (x, y), fontsize=7, ha="center", va="center", zorder=7)
    ax.plot(traj[:, 1], traj[:, 2], "-", color=TRAJ_COLOUR, linewidth=2.0,
            label=f"driven {run.result.path_length_m:.2f} m", zorder=5)
    for k, c in enumerate(run.result.collisions):
        ax.plot(c.x, c.y, "o", color="red", markersize=6, zorder=8,
                label=f"collisions ({len(run.result.collisions)})" if k == 0 else None)
    if run.result.failure_point is not None:
        ax.plot(*run.result.failure_point, "x", color="red", markersize=14, mew=3, zorder=9,
                label=f"{run.result.outcome} at t={run.result.failure_time_s or 0:.1f} s")
    ax.legend(loc="upper left", fontsize=7, framealpha=0.9)
    ax.set_title(title or _title(run), fontsize=9)


def save_run_png(path: str | Path, run: SimRun) -> None:
    """The whole run in one picture."""
    fig, ax = plt.subplots(figsize=(7.5, 7.5))
    draw_run(ax, run)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_runs_png(path: str | Path, runs: Sequence[SimRun], columns: int = 3) -> None:
    """Several runs side by side (the paper experiments' figures)."""
    cols = max(1, min(columns, len(runs)))
    rows = math.ceil(len(runs) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 6 * rows), squeeze=False)
    for ax, run in zip(axes.ravel(), runs, strict=False):
        draw_run(ax, run)
    for ax in axes.ravel()[len(runs):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def save_run_gif(path: str | Path, run: SimRun, max_frames: int = 120, fps: int = 10) -> None:
    """Replay of the run: robot disc, trajectory so far, moving discs; every Nth step."""
    traj = run.result.trajectory
    every = max(1, math.ceil(len(traj) / max(max_frames, 1)))
    frames = list(range(0, len(traj), every))
    if frames[-1] != len(traj) - 1:
        frames.append(len(traj) - 1)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    _draw_static(ax, run)
    ax.minorticks_off()  # the cell grid lines dominate the drawing time of every frame
    ax.grid(False)
    ax.legend(loc="upper left", fontsize=6, framealpha=0.8)
    (line,) = ax.plot([], [], "-", color=TRAJ_COLOUR, linewidth=1.8, zorder=5)
    robot = Circle((traj[0, 1], traj[0, 2]), run.robot_radius_m, color=TRAJ_COLOUR, zorder=7)
    ax.add_patch(robot)
    discs = [Circle((0.0, 0.0), m.radius_m, color=MOVING_COLOUR, alpha=0.7, zorder=6)
             for m in run.world.spec.moving]
    for d in discs:
        ax.add_patch(d)
    title = ax.set_title("", fontsize=8)

    def draw(k: int) -> None:
        t = float(traj[k, 0])
        line.set_data(traj[: k + 1, 1], traj[: k + 1, 2])
        robot.center = (float(traj[k, 1]), float(traj[k, 2]))
        for d, (x, y, _) in zip(discs, run.world.obstacles_at(t), strict=True):
            d.center = (float(x), float(y))
        end = f": {run.result.outcome}" if k == len(traj) - 1 else ""
        title.set_text(f"{run.scenario.name} {run.label} t={t:.1f} s{end}")

    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi=70):
        for k in frames:
            draw(k)
            writer.grab_frame()
    plt.close(fig)
