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

import bisect  # noqa: E402
import math  # noqa: E402
from typing import Any  # noqa: E402

from .errors import LogError  # noqa: E402
from .gains import FaceExit, GainTable, GoalObjective, PatrolObjective  # noqa: E402
from .geometry import centroid  # noqa: E402
from .replay import (ControlRecord, EventRecord, Flight, Point, StateRecord,  # noqa: E402
                     Summary, by_run, timestamps)

_WALL = "#222222"
_CELL = "#9aa7b8"

#: Info events marked on the floor plan (warnings and errors always are); events labelled there.
_MARKED = ("failsafe", "done", "land", "landed", "airborne")
_LABELLED = ("failsafe", "operator", "monitor", "stall")


def draw_cells(ax: Axes, cells: Sequence[Sequence[tuple[float, float]]], table: GainTable, *,
               ids: bool = True, arrows: bool = True, title: str = "",
               marked: Sequence[int] = ()) -> None:
    """Cells (with ids), exit arrows, the goal or the patrol cycle, walls drawn heavy; cells
    ``marked`` (a failed plan's failing cells) in red."""
    cycle = set(table.objective.cycle) if isinstance(table.objective, PatrolObjective) else set()
    red = set(marked)
    for c, poly in zip(table.cells, cells):
        face = "#f1a9a0" if c.id in red else "#dfe9f5" if c.id in cycle else "#f4f6f9"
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


def plan_figure(table: GainTable, path: str | Path, *, title: str = "",
                marked: Sequence[int] = ()) -> None:
    """The decomposed floor plan with cell ids, exits and objective; ``marked`` cells red."""
    fig, ax = plt.subplots(figsize=_size(table))
    draw_cells(ax, [c.vertices for c in table.cells], table,
               title=title or f"{table.mission}: {len(table.cells)} cells", marked=marked)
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


def flight_figure(flight: Flight, path: str | Path, summary: Summary) -> None:
    """A recorded run: floor plan with the trajectory coloured by cell and the events marked;
    speed and distance to the goal (or to the exit face) over time."""
    table = flight.table
    if table is None:
        raise LogError(flight.source, "no gain table stored in the log: cannot draw the plan")
    fig = plt.figure(figsize=(12, 6.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1))
    ax, ax_v, ax_d = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), \
        fig.add_subplot(grid[1, 1])
    cells = flight.world_cells if flight.world_cells and \
        len(flight.world_cells) == len(table.cells) else [c.vertices for c in table.cells]
    draw_cells(ax, cells, table, title=f"{flight.source}: {summary.mission} ({flight.kind})")
    goal = flight.world_goal or (table.objective.point
                                 if isinstance(table.objective, GoalObjective) else None)
    groups = by_run(flight)
    colors = plt.get_cmap("tab20")
    for run in sorted(groups):
        controls, states, _, events = groups[run]
        _draw_run(ax, ax_v, ax_d, controls, states, events, goal, colors, len(groups) > 1)
    if flight.monitor:  # the certificate monitor: residual against the current cell's margin
        t0 = min(timestamps(flight.controls, flight.states, flight.events))
        tm = [(m[0] - t0) * 1e-9 for m in flight.monitor]
        ax_d.plot(tm, [m[2] for m in flight.monitor], lw=0.8, color="#8e44ad",
                  label="monitor residual (m)")
        ax_d.plot(tm, [m[3] if m[3] is not None else math.nan for m in flight.monitor],
                  lw=0.8, ls=":", color="#8e44ad", label="cell margin (m)")
        ax_d.legend(fontsize=7, loc="upper right")
    ax_v.set_ylabel("speed (m/s)")
    ax_d.set_ylabel("distance to goal (m)" if goal is not None else "distance to exit (m)")
    ax_d.set_xlabel("time (s)")
    for a in (ax_v, ax_d):
        a.grid(alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as e:
        raise LogError(str(path), e.strerror or str(e)) from None
    finally:
        plt.close(fig)


def _draw_run(ax: Any, ax_v: Any, ax_d: Any, controls: Sequence[ControlRecord],
              states: Sequence[StateRecord], events: Sequence[EventRecord],
              goal: Point | None, colors: Any, many: bool) -> None:
    if not states:
        return
    t0 = min(timestamps(controls, states, events))
    t_ctl = [c.t_ns for c in controls]
    cell_at = [controls[max(0, bisect.bisect_right(t_ctl, s.t_ns) - 1)].command.cell
               if controls else None for s in states]
    xs, ys = [s.position[0] for s in states], [s.position[1] for s in states]
    k0 = 0
    for k in range(1, len(states) + 1):  # one polyline per stretch in one cell
        if k == len(states) or cell_at[k] != cell_at[k0]:
            c = cell_at[k0]
            ax.plot(xs[k0:k + 1], ys[k0:k + 1], lw=1.0 if many else 1.6,
                    color=colors(c % 20) if c is not None else "#e74c3c")
            k0 = k
    ax.plot(xs[0], ys[0], "o", ms=3, color="#2c3e50")
    t_state = [s.t_ns for s in states]
    for e in events:
        if e.level == "info" and not (e.kind in _MARKED or (e.kind == "mode" and "->" in e.text)):
            continue  # routine (cells, status, loop timing, autopilot chatter), or the initial mode
        s = states[max(0, bisect.bisect_right(t_state, e.t_ns) - 1)]
        marker, color = ("x", "#c0392b") if e.level != "info" else ("^", "#2980b9")
        ax.plot(s.position[0], s.position[1], marker, ms=7, color=color, zorder=6)
        if not many and e.kind in _LABELLED:  # label failsafes; other events stay markers
            ax.annotate(e.text[:32], (s.position[0], s.position[1]), fontsize=6, color=color,
                        xytext=(3, 3), textcoords="offset points")
    ts = [(s.t_ns - t0) * 1e-9 for s in states]
    ax_v.plot(ts, [math.hypot(s.velocity[0], s.velocity[1]) for s in states], lw=0.8)
    if goal is not None:
        ax_d.plot(ts, [math.dist(s.position[:2], goal) for s in states], lw=0.8)
    else:
        ax_d.plot([(c.t_ns - t0) * 1e-9 for c in controls],
                  [c.command.exit_distance_m if c.command.exit_distance_m is not None
                   else math.nan for c in controls], lw=0.8)
    if not many:
        for e in events:
            if e.level != "info":
                for a in (ax_v, ax_d):
                    a.axvline((e.t_ns - t0) * 1e-9, color="#c0392b", lw=0.6, ls="--")
