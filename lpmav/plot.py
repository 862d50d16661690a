"""Figures in the style of the paper's Section V (matplotlib, Agg; imported only for --plot)."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from .gains import FaceExit, GainTable, GoalObjective, PatrolObjective  # noqa: E402
from .geometry import centroid  # noqa: E402

_WALL = "#222222"
_CELL = "#9aa7b8"


def draw_cells(ax: Axes, cells: Sequence[Sequence[tuple[float, float]]], table: GainTable, *,
               ids: bool = True, arrows: bool = True, title: str = "") -> None:
    """Cells (with ids), exit arrows, the goal or the patrol cycle, walls drawn heavy."""
    cycle = set(table.objective.cycle) if isinstance(table.objective, PatrolObjective) else set()
    for c, poly in zip(table.cells, cells):
        face = "#dfe9f5" if c.id in cycle else "#f4f6f9"
        ax.add_patch(MplPolygon(poly, closed=True, facecolor=face, edgecolor=_CELL, lw=0.6))
        n = len(poly)
        nbr = dict(c.neighbors)
        for k in range(n):
            if k not in nbr:  # a wall
                (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
                ax.plot([x0, x1], [y0, y1], color=_WALL, lw=2.2, solid_capstyle="round")
        cx, cy = centroid(poly)
        if ids:
            ax.text(cx, cy, str(c.id), ha="center", va="center", fontsize=7, color="#555555")
        if arrows and isinstance(c.exit, FaceExit):
            (x0, y0), (x1, y1) = poly[c.exit.face], poly[(c.exit.face + 1) % n]
            mx, my = (x0 + x1) / 2, (y0 + y1) / 2
            ax.annotate("", xy=(mx, my), xytext=(cx + 0.35 * (mx - cx), cy + 0.35 * (my - cy)),
                        arrowprops={"arrowstyle": "->", "color": "#d9822b", "lw": 1.2})
    if isinstance(table.objective, GoalObjective):
        gx, gy = table.objective.point
        ax.plot([gx], [gy], marker="*", ms=14, color="#c0392b", zorder=5)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    if title:
        ax.set_title(title, fontsize=10)


def plan_figure(table: GainTable, path: str | Path, *, title: str = "") -> None:
    """The decomposed floor plan with cell ids, exits and objective."""
    fig, ax = plt.subplots(figsize=_size(table))
    draw_cells(ax, [c.vertices for c in table.cells], table,
               title=title or f"{table.mission}: {len(table.cells)} cells")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def sim_figure(table: GainTable, cells: Sequence[Sequence[tuple[float, float]]],
               trajectories: Sequence[tuple[np.ndarray, bool]], path: str | Path, *,
               title: str = "", goal: tuple[float, float] | None = None) -> None:
    """Trajectories (green: success, red: failure) over the (possibly deformed) world."""
    fig, ax = plt.subplots(figsize=_size(table))
    draw_cells(ax, cells, table, ids=False, arrows=True, title=title)
    for p, ok in trajectories:
        ax.plot(p[:, 0], p[:, 1], color="#27ae60" if ok else "#e74c3c", lw=0.9, alpha=0.85)
        ax.plot(p[0, 0], p[0, 1], "o", ms=2.5, color="#2c3e50")
    if goal is not None:
        ax.plot([goal[0]], [goal[1]], marker="*", ms=14, color="#c0392b", zorder=5)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _size(table: GainTable) -> tuple[float, float]:
    pts = np.array([v for c in table.cells for v in c.vertices])
    w, h = np.ptp(pts[:, 0]), np.ptp(pts[:, 1])
    scale = 8.0 / max(w, h, 1e-9)
    return (max(4.0, w * scale + 1.5), max(3.5, h * scale + 1.0))
