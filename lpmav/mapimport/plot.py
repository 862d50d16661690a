"""``lpmav import --plot``: the source map with what was kept, closed and dropped drawn over it."""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from shapely.geometry import Polygon

from . import Imported


def figure(imported: Imported, path: Path) -> None:
    """Draw the source (grid image or drawing outlines) and the imported walls; save a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = imported.cleaned
    fig, ax = plt.subplots(figsize=(11, 8), dpi=110)
    _backdrop(ax, imported)
    _fill(ax, c.dropped, "#f2c14e", 0.45, "free region dropped")
    _fill(ax, c.closed, "#d7263d", 0.85, f"closed: narrower than {imported.options.min_gap_m:g} m")
    _fill(ax, c.specks, "#1b998b", 0.9, f"specks dropped (< {imported.options.min_area_m2:g} m^2)")
    _rings(ax, [c.free], "#1f4e9c", f"mission walls ({c.vertices_after} vertices)")
    objective = imported.data["objective"]
    points = [objective["goal"]] if "goal" in objective else objective["patrol"]
    ax.plot([p[0] for p in points], [p[1] for p in points], "*" if "goal" in objective else "o-",
            color="#2a9d2a", ms=14, label="goal" if "goal" in objective else "patrol")
    ax.set_aspect("equal")
    ax.set_xlabel("x (east, m)")
    ax.set_ylabel("y (north, m)")
    ax.set_title(f"lpmav import {imported.source.name} -> {imported.data['name']}")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _backdrop(ax: Any, imported: Imported) -> None:
    src = imported.source
    if src.kind == "grid":
        import numpy as np
        from matplotlib.transforms import Affine2D
        values, meta = src.backdrop
        rows, cols = values.shape
        shade = np.where(values == 0, 1.0, np.where(values < 0, 0.8, 1.0 - values / 100.0))
        ox, oy, yaw = meta.origin
        im = ax.imshow(shade, cmap="gray", vmin=0, vmax=1, interpolation="nearest",
                       extent=(0, cols * meta.resolution, 0, rows * meta.resolution))
        im.set_transform(Affine2D().rotate(yaw).translate(ox, oy) + ax.transData)
        ax.set_xlim(*_span([ox], cols * meta.resolution, rows * meta.resolution, yaw, 0))
        ax.set_ylim(*_span([oy], cols * meta.resolution, rows * meta.resolution, yaw, 1))
    else:
        _rings(ax, src.backdrop or [], "#888888", "source drawing", lw=2.5)


def _span(o: Sequence[float], w: float, h: float, yaw: float, axis: int) -> tuple[float, float]:
    import math
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(0, 0), (w, 0), (0, h), (w, h)]
    v = [(c * x - s * y, s * x + c * y)[axis] + o[0] for x, y in corners]
    return min(v), max(v)


def _fill(ax: Any, polys: Sequence[Polygon], colour: str, alpha: float, label: str) -> None:
    from matplotlib.patches import Polygon as Patch
    first = True
    for p in polys:
        ax.add_patch(Patch(list(p.exterior.coords), closed=True, facecolor=colour, alpha=alpha,
                           edgecolor="none", label=label if first else None))
        first = False


def _rings(ax: Any, polys: Sequence[Polygon], colour: str, label: str, *, lw: float = 1.2) -> None:
    first = True
    for p in polys:
        for ring in (p.exterior, *p.interiors):
            xs, ys = ring.xy
            ax.plot(xs, ys, color=colour, lw=lw, label=label if first else None)
            first = False
