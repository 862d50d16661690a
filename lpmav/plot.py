"""Figures in the style of the paper's Section V (matplotlib, Agg; imported only for --plot).

Every figure explains itself: a legend for every mark it draws (and only for marks it draws), a
title naming the mission, the file and the result, axes in metres with equal aspect, and cell
numbers sized to fit their cell (drawn only where they stay legible; ``plan_figure`` then writes
a second file, ``NAME.numbers.png``, with every cell numbered).
"""
from __future__ import annotations

import bisect
import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.patches import Polygon as MplPolygon

from .errors import LogError
from .gains import FaceExit, GainTable, GoalObjective, PatrolObjective
from .polygon import Point, centroid
from .log.replay import (ControlRecord, EventRecord, FlightLog, StateRecord,
                     Summary, by_run, timestamps)

_WALL = "#222222"
_CELL = "#9aa7b8"
_FILL = "#f4f6f9"
_CYCLE = "#dfe9f5"
_MARKED = "#f1a9a0"
_EXIT = "#d9822b"
_GOAL = "#c0392b"
_OK = "#27ae60"
_FAIL = "#e74c3c"
_START = "#2c3e50"

#: Cell numbers: largest and smallest legible size (points) on a figure at its saved size.
_FONT_MAX, _FONT_MIN = 10.0, 5.0
#: Text box of an n-digit number at size f: about (0.62 n f) x (0.75 f) points.
_DIGIT_W, _DIGIT_H = 0.62, 0.75

Poly = Sequence[tuple[float, float]]


# --- the floor plan ---------------------------------------------------------------------------

def draw_cells(ax: Axes, cells: Sequence[Poly], table: GainTable, *, arrows: bool = True,
               marked: Sequence[int] = ()) -> list[Any]:
    """Cells, walls drawn heavy, exit arrows, the goal or the patrol cycle, cells ``marked`` (a
    failed plan's failing cells) in red; axes in metres with equal aspect. Returns the legend
    handles of what was drawn (numbers come later: ``number``)."""
    cycle = set(table.objective.cycle) if isinstance(table.objective, PatrolObjective) else set()
    red = set(marked)
    for c, poly in zip(table.cells, cells):
        face = _MARKED if c.id in red else _CYCLE if c.id in cycle else _FILL
        ax.add_patch(MplPolygon(poly, closed=True, facecolor=face, edgecolor=_CELL, lw=0.6))
        n, nbr = len(poly), dict(c.neighbors)
        for k in range(n):
            if k not in nbr:  # a wall
                (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
                ax.plot([x0, x1], [y0, y1], color=_WALL, lw=2.2, solid_capstyle="round")
        if arrows and isinstance(c.exit, FaceExit):
            (x0, y0), (x1, y1) = poly[c.exit.face], poly[(c.exit.face + 1) % n]
            cx, cy = centroid(poly)
            mx, my = (x0 + x1) / 2, (y0 + y1) / 2
            # from halfway to the exit face onto it: the cell's middle stays free for its number
            ax.annotate("", xy=(mx, my), xytext=(cx + 0.5 * (mx - cx), cy + 0.5 * (my - cy)),
                        arrowprops={"arrowstyle": "->", "color": _EXIT, "lw": 1.2})
    handles: list[Any] = [Line2D([], [], color=_WALL, lw=2.2, label="wall"),
                          Patch(facecolor=_FILL, edgecolor=_CELL, label="cell (its number)")]
    if cycle:
        handles.append(Patch(facecolor=_CYCLE, edgecolor=_CELL, label="patrol cycle"))
    if red:
        handles.append(Patch(facecolor=_MARKED, edgecolor=_CELL,
                             label="cell that fails (see the error)"))
    if arrows and any(isinstance(c.exit, FaceExit) for c in table.cells):
        handles.append(Line2D([], [], color=_EXIT, ls="none", marker=r"$\rightarrow$", ms=14,
                              label="exit: the face a cell leaves by"))
    if isinstance(table.objective, GoalObjective):
        handles.append(_goal(ax, table.objective.point))
    _metres(ax, cells)
    return handles


def _goal(ax: Axes, point: Point) -> Line2D:
    ax.plot([point[0]], [point[1]], marker="*", ms=15, color=_GOAL, mec="white", mew=0.6,
            ls="none", zorder=11)  # above the markers that end at the goal
    return Line2D([], [], marker="*", ms=13, color=_GOAL, ls="none", label="goal")


def _metres(ax: Axes, cells: Sequence[Poly]) -> None:
    pts = np.array([v for poly in cells for v in poly])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.03 * max(float(np.max(hi - lo)), 1e-9)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


@dataclass(frozen=True, slots=True)
class _Label:
    """Where a cell's number goes and the largest size (points) that fits the cell there."""

    x: float
    y: float
    text: str
    fit_pt: float


def _labels(cells: Sequence[Poly], points_per_m: float) -> list[_Label]:
    """Each cell's number at its pole of inaccessibility, sized to the circle that fits there."""
    import shapely
    from shapely.ops import polylabel

    out = []
    for i, poly in enumerate(cells):
        shape = shapely.Polygon(poly)
        size = math.sqrt(shape.area) or 1.0
        pole = polylabel(shape, tolerance=size / 50)
        radius_pt = shape.exterior.distance(pole) * points_per_m
        text = str(i)
        box = math.hypot(_DIGIT_W * len(text), _DIGIT_H)  # text diagonal per point of size
        out.append(_Label(pole.x, pole.y, text, 2 * radius_pt * 0.9 / box))
    return out


def _points_per_metre(ax: Axes) -> float:
    """The axes' scale at the figure's saved size, once its layout is final."""
    ax.apply_aspect()
    box = ax.get_position()
    fig_w, fig_h = ax.figure.get_size_inches()  # type: ignore[union-attr]  # a Figure here
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    return 72.0 * float(min(box.width * fig_w / (x1 - x0), box.height * fig_h / (y1 - y0)))


def number(ax: Axes, cells: Sequence[Poly], *, smallest: float = _FONT_MIN) -> int:
    """Write each cell's number where it fits at ``smallest`` points or more (call after the
    layout is final). Returns how many cells were left unnumbered."""
    skipped = 0
    for label in _labels(cells, _points_per_metre(ax)):
        if label.fit_pt < smallest:
            skipped += 1
            continue
        ax.text(label.x, label.y, label.text, ha="center", va="center", color="#3a3a3a",
                fontsize=min(_FONT_MAX, label.fit_pt), zorder=10,
                bbox={"boxstyle": "round,pad=0.08", "fc": "white", "ec": "none", "alpha": 0.6})
    return skipped


def _legend_below(ax: Axes, handles: Sequence[Any], *, columns: int = 3,
                  fontsize: float = 8) -> None:
    ax.legend(handles=list(handles), loc="upper center", bbox_to_anchor=(0.5, -0.1),
              ncol=min(columns, len(handles)), fontsize=fontsize, frameon=False,
              handlelength=1.8, columnspacing=1.4)


def _figure_size(cells: Sequence[Poly], width_in: float = 8.0) -> tuple[float, float]:
    pts = np.array([v for poly in cells for v in poly])
    w, h = np.ptp(pts[:, 0]), np.ptp(pts[:, 1])
    scale = width_in / max(w, h, 1e-9)
    return (max(5.0, w * scale + 1.5), max(4.0, h * scale + 2.2))  # room for the legend


def _save(fig: Any, path: str | Path, dpi: int) -> None:
    try:
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
    except OSError as e:
        raise LogError(str(path), e.strerror or str(e)) from None
    finally:
        plt.close(fig)


def numbers_path(path: str | Path) -> Path:
    """Where ``plan_figure`` writes the every-cell-numbered map: ``NAME.numbers.png``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.numbers{p.suffix or '.png'}")


def plan_figure(table: GainTable, path: str | Path, *, title: str = "",
                marked: Sequence[int] = ()) -> list[Path]:
    """The decomposed floor plan with cell numbers, exits and objective; cells ``marked`` (a
    failed plan's failing cells) in red. When some cells are too small for a legible number,
    also writes ``numbers_path(path)`` with all of them. Returns the files written."""
    cells = [c.vertices for c in table.cells]
    fig, ax = plt.subplots(figsize=_figure_size(cells))
    handles = draw_cells(ax, cells, table, marked=marked)
    what = (f"goal at ({table.objective.point[0]:g}, {table.objective.point[1]:g})"
            if isinstance(table.objective, GoalObjective)
            else f"patrol of {len(table.objective.cycle)} cells")
    # a table that was written passed the progress floor (lp.md): every cell certified
    result = (f"{len(marked)} cell(s) fail: no table written" if marked
              else "every cell certified to reach its exit")
    ax.set_title(title or f"{table.mission}: plan of {len(table.cells)} cells, "
                 f"{len(table.landmarks)} landmarks, {what}\n{result}", fontsize=10)
    fig.tight_layout()
    skipped = number(ax, cells)
    written = [Path(path)]
    if skipped:
        full = numbers_path(path)
        handles.append(Line2D([], [], ls="none", label=f"{skipped} cells too small to number "
                              f"here: see {full.name}"))
        numbers_figure(table, full, marked=marked)
        written.append(full)
    _legend_below(ax, handles)
    _save(fig, path, 130)
    return written


def numbers_figure(table: GainTable, path: str | Path, *, marked: Sequence[int] = ()) -> None:
    """Every cell numbered, at a size that fits the smallest cell (the figure grows, up to 60
    inches; beyond that the smallest numbers are drawn down to 2 points)."""
    cells = [c.vertices for c in table.cells]
    need = max(_FONT_MIN / max(label.fit_pt, 1e-9) for label in _labels(cells, 1.0))
    pts = np.array([v for poly in cells for v in poly])
    span = float(max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 1e-9))
    width_in = min(60.0, max(8.0, need * span / 72.0 * 1.15))
    fig, ax = plt.subplots(figsize=_figure_size(cells, width_in))
    handles = draw_cells(ax, cells, table, arrows=False, marked=marked)
    ax.set_title(f"{table.mission}: every cell numbered ({len(cells)} cells)", fontsize=10)
    fig.tight_layout()
    number(ax, cells, smallest=2.0)
    _legend_below(ax, handles)
    _save(fig, path, 100)


# --- simulation -------------------------------------------------------------------------------

def sim_figure(table: GainTable, cells: Sequence[Poly],
               trajectories: Sequence[tuple[np.ndarray, bool]], path: str | Path, *,
               title: str = "", goal: tuple[float, float] | None = None) -> None:
    """Trajectories (green: reached the goal or finished a lap; red: failed) over the (possibly
    deformed) world, with cell numbers and exits."""
    fig, ax = plt.subplots(figsize=_figure_size(cells))
    handles = draw_cells(ax, cells, table)
    if goal is not None and isinstance(table.objective, GoalObjective):
        handles = [h for h in handles if h.get_label() != "goal"]
        ax.lines[-1].remove()  # the table's goal: the world's may have moved
    ok = sum(1 for _, success in trajectories if success)
    for p, success in trajectories:
        ax.plot(p[:, 0], p[:, 1], color=_OK if success else _FAIL, lw=0.9, alpha=0.85, zorder=5)
        ax.plot(p[0, 0], p[0, 1], "o", ms=2.5, color=_START, zorder=6)
        ax.plot(p[-1, 0], p[-1, 1], "s", ms=2.5, color=_START if success else _FAIL, zorder=6)
    if ok:
        handles.append(Line2D([], [], color=_OK, label=f"run that succeeded ({ok})"))
    if ok < len(trajectories):
        handles.append(Line2D([], [], color=_FAIL, label=f"run that failed "
                              f"({len(trajectories) - ok})"))
    failed = ok < len(trajectories)
    handles += [Line2D([], [], marker="o", ms=4, color=_START, ls="none", label="start"),
                Line2D([], [], marker="s", ms=4, color=_START, ls="none",
                       label="end (red: where a failed run stopped)" if failed else "end")]
    if goal is not None:
        handles.append(_goal(ax, goal))
    ax.set_title(title or f"{table.mission}: {ok} of {len(trajectories)} runs succeeded",
                 fontsize=10)
    fig.tight_layout()
    _unnumbered_note(handles, number(ax, cells))
    _legend_below(ax, handles)
    _save(fig, path, 130)


def _unnumbered_note(handles: list[Any], skipped: int) -> None:
    if skipped:
        handles.append(Line2D([], [], ls="none", label=f"{skipped} cells too small to number "
                              "here: lpmav plan --plot numbers them all"))


# --- a recorded run ---------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _Mark:
    marker: str
    color: str
    label: str
    size: float = 8.0


def _mark(e: EventRecord) -> _Mark | None:
    """How an event of the flight is drawn; None for what is not an event of the flight itself
    (connect-time advice such as the link-cut warning, cell changes, loop timing, chatter)."""
    if e.kind == "failsafe":
        if e.level == "error" or "abort" in e.text:
            return _Mark("X", "#8e1b10", "failsafe: abort", 9.0)
        if e.level == "warning":
            return _Mark("x", _GOAL, "failsafe: hover (fixes stale or lost)")
        return _Mark("+", _OK, "fixes back: resumed", 9.0)
    if e.kind == "monitor" and e.level == "warning":
        return _Mark("d", "#8e44ad",
                     "monitor: landmarks off by more than the margin")
    if e.kind == "stall":
        return _Mark("h", "#d35400", "watchdog: stayed past the certified exit time", 9.0)
    if e.kind == "approach" and e.text.startswith("final approach:"):
        return _Mark(">", "#16a085", "final approach began")
    return {"airborne": _Mark("^", "#2980b9", "airborne after takeoff"),
            "land": _Mark("v", "#2980b9", "landing started"),
            "landed": _Mark("v", _START, "landed"),
            "operator": _Mark("P", "#8e44ad", "stopped by the operator"),
            "done": _Mark("D", _OK, "mission done", 6.0)}.get(e.kind)


def flight_figure(flight: FlightLog, path: str | Path, summary: Summary) -> None:
    """A recorded run: floor plan with the trajectory coloured by cell and the flight's events;
    speed and distance to the goal (or to the exit face) over time."""
    table = flight.table
    if table is None:
        raise LogError(flight.source, "no gain table stored in the log: cannot draw the plan")
    cells = flight.world_cells if flight.world_cells and \
        len(flight.world_cells) == len(table.cells) else [c.vertices for c in table.cells]
    fig = plt.figure(figsize=(13, 7.2))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1))
    ax, ax_v, ax_d = fig.add_subplot(grid[:, 0]), fig.add_subplot(grid[0, 1]), \
        fig.add_subplot(grid[1, 1])
    handles = draw_cells(ax, cells, table)
    goal = flight.world_goal or (table.objective.point
                                 if isinstance(table.objective, GoalObjective) else None)
    if flight.world_goal is not None and isinstance(table.objective, GoalObjective):
        handles = [h for h in handles if h.get_label() != "goal"]
        ax.lines[-1].remove()
        handles.append(_goal(ax, flight.world_goal))
    groups = by_run(flight)
    many = len(groups) > 1
    marks: dict[str, _Mark] = {}
    lost = False
    for run in sorted(groups):
        controls, states, _, events = groups[run]
        lost |= _draw_run(ax, ax_v, ax_d, controls, states, events, goal, many, marks)
    handles += _run_handles(many, lost, marks)
    if flight.monitor:
        _draw_monitor(ax_d, flight)
    ax.set_title(_flight_title(flight, summary), fontsize=11)
    ax_v.set_ylabel("horizontal speed (m/s)")
    ax_d.set_ylabel("distance to the goal (m)" if goal is not None
                    else "distance to the exit face (m)")
    ax_d.set_xlabel("time since the log started (s)")
    for a in (ax_v, ax_d):
        a.grid(alpha=0.3)
    if any(m.marker in "xX" for m in marks.values()) and not many:
        ax_v.legend(handles=[Line2D([], [], color=_GOAL, lw=0.8, ls="--", label="failsafe")],
                    fontsize=8, loc="upper right")
    notes = _unmarked_warnings(flight)
    if notes:
        fig.text(0.01, 0.005, "\n".join(notes), fontsize=8.5, color="#555555", va="bottom")
    # the legend spans the figure's width below the panels, the notes below it
    columns = 4
    rows = -(-(len(handles) + 1) // columns)  # + 1: the note on unnumbered cells, if any
    legend_h, notes_h = 0.035 * rows + 0.01, 0.03 * len(notes)
    fig.tight_layout(rect=(0, legend_h + notes_h, 1, 1))
    _unnumbered_note(handles, number(ax, cells))
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, notes_h), ncol=columns,
               fontsize=9.5, frameon=False, handlelength=1.8, columnspacing=1.6)
    _save(fig, path, 110)


def _draw_monitor(ax_d: Any, flight: FlightLog) -> None:
    """The certificate monitor (lpmav fly with landmark fixes): how far the cell's observed
    landmarks are from the table's layout, against the cell's certified margin, on a right axis."""
    t0 = min(timestamps(flight.controls, flight.states, flight.events))
    tm = [(m[0] - t0) * 1e-9 for m in flight.monitor]
    ax_m = ax_d.twinx()
    ax_m.plot(tm, [m[2] for m in flight.monitor], lw=0.8, color="#8e44ad",
              label="landmark layout residual (m, right)")
    ax_m.plot(tm, [m[3] if m[3] is not None else math.nan for m in flight.monitor], lw=0.8,
              ls=":", color="#8e44ad", label="the cell's certified margin (m, right)")
    ax_m.set_ylabel("monitor (m)", color="#8e44ad")
    ax_m.set_ylim(bottom=0)
    ax_m.legend(fontsize=7.5, loc="upper right")


def _flight_title(flight: FlightLog, summary: Summary) -> str:
    result = ("TRUNCATED (the recorder did not close the log)" if summary.truncated
              else summary.outcome or "no outcome recorded")
    what = "simulation" if flight.kind == "sim" else "flight"
    return f"{summary.mission}: {what} log {flight.source}\n{result}"


def _run_handles(many: bool, lost: bool, marks: dict[str, _Mark]) -> list[Any]:
    out: list[Any] = [Line2D([], [], color="#1f77b4", lw=1.6, label="path: colour = the cell "
                             "the controller was in" if not many else "one run (colour: its cell)")]
    if lost:
        out.append(Line2D([], [], color=_FAIL, lw=1.6, ls=":", label="path with no cell (lost)"))
    hollow = "none" if not many else _START
    out += [Line2D([], [], marker="o", ms=7, color=_START, mfc=hollow, ls="none", label="start"),
            Line2D([], [], marker="s", ms=7, color=_START, mfc=hollow, ls="none", label="end")]
    out += [Line2D([], [], marker=m.marker, ms=m.size, color=m.color, ls="none", label=m.label)
            for m in marks.values()]
    return out


def _unmarked_warnings(flight: FlightLog) -> list[str]:
    """Warnings of the log that are not flight events (e.g. the setpoint-timeout advice at
    connect): named under the figure, not drawn on the path."""
    seen: dict[str, str] = {}
    for e in flight.events:
        if e.level == "warning" and _mark(e) is None and e.kind not in ("rejected", "end", "status",
                                                                        "cell"):
            seen.setdefault(e.kind, e.text)
    out = []
    for kind, text in list(seen.items())[:3]:  # wrapped to the figure's width, two lines at most
        out += textwrap.wrap(f"note ({kind}, not drawn): {text}", 170, max_lines=2,
                             subsequent_indent="    ")
    return out


def _draw_run(ax: Any, ax_v: Any, ax_d: Any, controls: Sequence[ControlRecord],
              states: Sequence[StateRecord], events: Sequence[EventRecord],
              goal: Point | None, many: bool, marks: dict[str, _Mark]) -> bool:
    """One run's path, its start and end, and its events; returns whether it was ever lost."""
    if not states:
        return False
    colors = plt.get_cmap("tab20")
    t0 = min(timestamps(controls, states, events))
    t_ctl = [c.t_ns for c in controls]
    cell_at = [controls[max(0, bisect.bisect_right(t_ctl, s.t_ns) - 1)].command.cell
               if controls else None for s in states]
    xs, ys = [s.position[0] for s in states], [s.position[1] for s in states]
    lost, k0 = False, 0
    for k in range(1, len(states) + 1):  # one polyline per stretch in one cell
        if k == len(states) or cell_at[k] != cell_at[k0]:
            c = cell_at[k0]
            lost |= c is None and k - k0 > 1
            ax.plot(xs[k0:k + 1], ys[k0:k + 1], lw=1.0 if many else 1.8, zorder=5,
                    color=colors(c % 20) if c is not None else _FAIL, ls="-" if c is not None
                    else ":")
            k0 = k
    ms = 3 if many else 10  # hollow and large in a flight: events drawn at the same spot show
    ax.plot(xs[0], ys[0], "o", ms=ms, color=_START, mfc="none" if not many else _START, mew=1.4,
            zorder=9)
    ax.plot(xs[-1], ys[-1], "s", ms=ms, color=_START, mfc="none" if not many else _START,
            mew=1.4, zorder=9)
    t_state = [s.t_ns for s in states]
    for e in events:
        mark = _mark(e)
        if mark is None:
            continue
        marks.setdefault(mark.label, mark)
        s = states[max(0, bisect.bisect_right(t_state, e.t_ns) - 1)]
        ax.plot(s.position[0], s.position[1], mark.marker, ms=mark.size, color=mark.color,
                zorder=8, mec="white" if mark.marker in "^vDP" else None, mew=0.5)
        if mark.marker in "xX" and not many:
            for a in (ax_v, ax_d):
                a.axvline((e.t_ns - t0) * 1e-9, color=_GOAL, lw=0.8, ls="--")
    ts = [(s.t_ns - t0) * 1e-9 for s in states]
    ax_v.plot(ts, [math.hypot(s.velocity[0], s.velocity[1]) for s in states], lw=0.8)
    if goal is not None:
        ax_d.plot(ts, [math.dist(s.position[:2], goal) for s in states], lw=0.8)
    else:
        ax_d.plot([(c.t_ns - t0) * 1e-9 for c in controls],
                  [c.command.exit_distance_m if c.command.exit_distance_m is not None
                   else math.nan for c in controls], lw=0.8)
    return lost
