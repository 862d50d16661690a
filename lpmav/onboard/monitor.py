"""The in-flight certificate monitor: how far the world the fixes show is from the table's.

The gains of a cell are certified for fix errors up to ``margins.wall_m`` per landmark (the walls'
barriers hold for any error of at most that size at each landmark). With landmark fixes the loop
sees, every tick, the vectors ``y_j = l'_j - p`` to the current cell's landmarks as they really
are. Where the vehicle is (``p``) and how it is turned are unknown to the monitor, so it removes
them: the best rigid fit (rotation and translation, least squares, closed form) of the table's
landmark positions onto the observed vectors, and the residual is the largest distance left
between a fitted and an observed landmark. A world that is the table's, moved or turned as a
whole, has residual ~0 (plus fix noise); a deformed one has the size of its deformation, up to
how much of it a rigid motion explains. The residual is compared with the cell's ``wall_m``.
Pure: numbers in, numbers out.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ..gains import GainTable

Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Check:
    """One tick's verdict for the current cell."""

    cell: int
    residual_m: float  # largest landmark distance after the best rigid fit
    margin_m: float | None  # the cell's certified wall margin (None: not certified)
    landmarks: int  # how many of the cell's landmarks were seen

    @property
    def exceeded(self) -> bool:
        return self.margin_m is not None and self.residual_m > self.margin_m


def rigid_residual(model: list[Vec2], observed: list[Vec2]) -> float:
    """Largest distance between ``observed`` points and the best rigid motion (rotation and
    translation, least squares) of the ``model`` points onto them.

    >>> round(rigid_residual([(0, 0), (1, 0), (0, 1)], [(5, 5), (5, 6), (4, 5)]), 9)
    0.0
    >>> round(rigid_residual([(0, 0), (2, 0)], [(0, 0), (3, 0)]), 3)
    0.5
    """
    n = len(model)
    if n < 2:
        return 0.0
    mx = sum(p[0] for p in model) / n
    my = sum(p[1] for p in model) / n
    ox = sum(p[0] for p in observed) / n
    oy = sum(p[1] for p in observed) / n
    # 2-D Kabsch: the rotation angle maximising sum(q . R p) over centred points
    sxx = sxy = 0.0
    for (px, py), (qx, qy) in zip(model, observed):
        ax, ay, bx, by = px - mx, py - my, qx - ox, qy - oy
        sxx += ax * bx + ay * by
        sxy += ax * by - ay * bx
    theta = math.atan2(sxy, sxx)
    c, s = math.cos(theta), math.sin(theta)
    worst = 0.0
    for (px, py), (qx, qy) in zip(model, observed):
        ax, ay = px - mx, py - my
        fx, fy = c * ax - s * ay + ox, s * ax + c * ay + oy
        worst = max(worst, math.hypot(fx - qx, fy - qy))
    return worst


class CertificateMonitor:
    """``check(cell, fixes)`` every tick; ``warn`` says once per cell that a margin is exceeded."""

    def __init__(self, table: GainTable) -> None:
        self.landmarks = table.landmarks
        self.cells = {c.id: (c.landmark_ids, c.margins.wall_m if c.margins is not None else None)
                      for c in table.cells}
        self.warned: set[int] = set()

    def check(self, cell: int | None, fixes: Mapping[int, Vec2]) -> Check | None:
        """The residual in the current cell from this tick's fixes (None: lost, or fewer than
        three of the cell's landmarks seen: a rigid fit of two explains any pair's direction)."""
        if cell is None or cell not in self.cells:
            return None
        ids, margin = self.cells[cell]
        seen = [i for i in ids if i in fixes]
        if len(seen) < 3:
            return None
        residual = rigid_residual([self.landmarks[i] for i in seen], [fixes[i] for i in seen])
        return Check(cell, residual, margin, len(seen))

    def first_excess(self, check: Check | None) -> bool:
        """Whether this check is the first of its cell over the margin (then warn)."""
        if check is None or not check.exceeded or check.cell in self.warned:
            return False
        self.warned.add(check.cell)
        return True
