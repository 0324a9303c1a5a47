"""Pictures of maps, plans and convergence curves (matplotlib, Agg backend; not pure)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from stack.nav.grid import Cell, GridMap
from stack.nav.interfaces import PlanResult

PLANNER_COLOURS = {
    "aco": "#d62728",
    "aco_goal": "#e377c2",
    "iaco": "#1f77b4",
    "iaco_tac": "#ff7f0e",
    "astar": "#2ca02c",
    "dijkstra": "#9467bd",
    "theta_star": "#8c564b",
    "visibility": "#7f7f7f",
    "centre_visibility": "#17becf",
}


def draw_grid(ax: Any, grid: GridMap) -> None:
    """Blocked cells black on white, in world metres (x east, y north)."""
    ox, oy = grid.origin
    ax.imshow(
        grid.occupancy,
        cmap="Greys",
        vmin=0,
        vmax=1.25,
        origin="upper",
        extent=(ox, ox + grid.width_m, oy, oy + grid.height_m),
        interpolation="nearest",
    )
    if max(grid.rows, grid.cols) <= 60:
        ax.set_xticks(np.arange(ox, ox + grid.width_m + 1e-9, grid.cell_m), minor=True)
        ax.set_yticks(np.arange(oy, oy + grid.height_m + 1e-9, grid.cell_m), minor=True)
        ax.grid(which="minor", color="#dddddd", linewidth=0.4)
    ax.set_xlim(ox, ox + grid.width_m)
    ax.set_ylim(oy, oy + grid.height_m)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def draw_endpoints(ax: Any, grid: GridMap, start: Cell, goal: Cell) -> None:
    sx, sy = grid.centre(start)
    gx, gy = grid.centre(goal)
    ax.plot(sx, sy, "o", color="#2ca02c", markersize=9, label="start", zorder=5)
    ax.plot(gx, gy, "*", color="#d62728", markersize=14, label="goal", zorder=5)


def draw_path(ax: Any, result: PlanResult, label: str | None = None, **kw: Any) -> None:
    """A plan as a polyline, coloured by its row label (or planner name)."""
    xy = result.path_m
    colour = kw.pop("color", PLANNER_COLOURS.get(label or result.planner))
    ax.plot(
        xy[:, 0],
        xy[:, 1],
        "-o",
        color=colour,
        markersize=3,
        linewidth=1.8,
        label=f"{label or result.planner} {result.length_m:.2f} m",
        **kw,
    )


def save_plan_png(
    path: str | Path,
    grid: GridMap,
    results: Sequence[PlanResult],
    start: Cell,
    goal: Cell,
    title: str = "",
) -> None:
    """One map with one or more plans on it."""
    fig, ax = plt.subplots(figsize=(7, 7))
    draw_grid(ax, grid)
    for r in results:
        draw_path(ax, r)
    draw_endpoints(ax, grid, start, goal)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save_maps_png(
    path: str | Path,
    panels: Sequence[tuple[str, GridMap, Cell, Cell, Mapping[str, PlanResult]]],
) -> None:
    """Side-by-side maps, each with its plans by label."""
    fig, axes = plt.subplots(1, len(panels), figsize=(7 * len(panels), 7), squeeze=False)
    for ax, (title, grid, start, goal, results) in zip(axes[0], panels, strict=True):
        draw_grid(ax, grid)
        for label, r in results.items():
            draw_path(ax, r, label)
        draw_endpoints(ax, grid, start, goal)
        ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def save_convergence_png(
    path: str | Path,
    curves: Mapping[str, Mapping[str, Sequence[Sequence[float]]]],
    references: Mapping[str, Mapping[str, float]] | None = None,
) -> None:
    """Best-so-far length per iteration: one panel per map; per planner the median over
    the runs that have found a path by then, and the band between the quartiles."""
    fig, axes = plt.subplots(1, len(curves), figsize=(7 * len(curves), 4.5), squeeze=False)
    for ax, (map_name, by_planner) in zip(axes[0], curves.items(), strict=True):
        for planner, runs in by_planner.items():
            arr = np.asarray([list(r) for r in runs if len(r)], dtype=np.float64)
            if arr.size == 0:
                continue
            arr[~np.isfinite(arr)] = np.nan
            seen = ~np.all(np.isnan(arr), axis=0)
            if not seen.any():
                continue
            it = np.arange(1, arr.shape[1] + 1)[seen]
            q1, med, q3 = np.nanpercentile(arr[:, seen], [25, 50, 75], axis=0)
            colour = PLANNER_COLOURS.get(planner)
            ax.plot(it, med, color=colour, label=f"{planner} (median of {arr.shape[0]})")
            ax.fill_between(it, q1, q3, color=colour, alpha=0.15)
        for name, value in (references or {}).get(map_name, {}).items():
            ax.axhline(value, linestyle="--", linewidth=1, color=PLANNER_COLOURS.get(name, "k"),
                       label=f"{name} {value:.2f} m")
        ax.set_title(f"{map_name}: best length so far")
        ax.set_xlabel("iteration")
        ax.set_ylabel("length (m)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
