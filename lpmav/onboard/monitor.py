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

Fix noise. A single tick's residual holds the fixes' noise too: with 2 cm camera noise 0.01-0.05 m,
which is more than the certified margin of many cells (``wall_m`` is often 0). The deformation's
part of each landmark's residual *vector* does not change as the vehicle moves through the cell
(the fit removes the vehicle's position), the noise's part does. So the monitor averages each
landmark's residual vector over the last ``WINDOW`` ticks in the cell, and the residual it reports
is the largest averaged one; the noise left in that average is estimated from the same ticks
(the scatter of the vectors about their mean, ``sigma``) and allowed for: a cell warns when, over
at least ``MIN_TICKS`` ticks, the averaged residual exceeds ``margin + NOISE_K * sigma / sqrt(n)``.
A world the table's shape flies silent at any fix noise; a deformation shows its own size.
Pure: numbers in, numbers out.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from ..gains import GainTable

Vec2 = tuple[float, float]

#: Ticks in a cell whose residual vectors are averaged (1 s at 20 Hz).
WINDOW = 20
#: A cell warns only after this many ticks in it (a full window: the noise estimate needs them).
MIN_TICKS = 20
#: The noise allowance: NOISE_K standard errors of the averaged residual (a 2-D mean exceeds k
#: of them with probability exp(-k^2 / 2): 4e-6 per landmark and check for 5).
NOISE_K = 5.0


@dataclass(frozen=True, slots=True)
class Check:
    """One tick's verdict for the current cell."""

    cell: int
    residual_m: float  # largest landmark residual (best rigid fit), averaged over the window
    margin_m: float | None  # the cell's certified wall margin (None: not certified)
    landmarks: int  # how many of the cell's landmarks were seen
    noise_m: float = 0.0  # the fix noise left in the averaged residual (NOISE_K standard errors)
    ticks: int = MIN_TICKS  # ticks averaged

    @property
    def exceeded(self) -> bool:
        return (self.margin_m is not None and self.ticks >= MIN_TICKS
                and self.residual_m > self.margin_m + self.noise_m)


def rigid_residual(model: list[Vec2], observed: list[Vec2]) -> float:
    """Largest distance between ``observed`` points and the best rigid motion (rotation and
    translation, least squares) of the ``model`` points onto them.

    >>> round(rigid_residual([(0, 0), (1, 0), (0, 1)], [(5, 5), (5, 6), (4, 5)]), 9)
    0.0
    >>> round(rigid_residual([(0, 0), (2, 0)], [(0, 0), (3, 0)]), 3)
    0.5
    """
    return max((math.hypot(*r) for r in rigid_residuals(model, observed)), default=0.0)


def rigid_residuals(model: list[Vec2], observed: list[Vec2]) -> list[Vec2]:
    """Each observed point minus the best rigid motion of its model point (see rigid_residual)."""
    n = len(model)
    if n < 2:
        return [(0.0, 0.0)] * n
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
    out = []
    for (px, py), (qx, qy) in zip(model, observed):
        ax, ay = px - mx, py - my
        out.append((qx - (c * ax - s * ay + ox), qy - (s * ax + c * ay + oy)))
    return out


class CertificateMonitor:
    """``check(cell, fixes)`` every tick; ``warn`` says once per cell that a margin is exceeded."""

    def __init__(self, table: GainTable) -> None:
        self.landmarks = table.landmarks
        self.cells = {c.id: (c.landmark_ids, c.margins.wall_m if c.margins is not None else None)
                      for c in table.cells}
        self.warned: set[int] = set()
        self._cell: int | None = None
        self._seen: tuple[int, ...] = ()
        self._window: deque[list[Vec2]] = deque(maxlen=WINDOW)

    def check(self, cell: int | None, fixes: Mapping[int, Vec2]) -> Check | None:
        """The residual in the current cell from this tick's fixes (None: lost, or fewer than
        three of the cell's landmarks seen: a rigid fit of two explains any pair's direction)."""
        if cell is None or cell not in self.cells:
            return None
        ids, margin = self.cells[cell]
        seen = [i for i in ids if i in fixes]
        if len(seen) < 3:
            return None
        vectors = rigid_residuals([self.landmarks[i] for i in seen], [fixes[i] for i in seen])
        if cell != self._cell or tuple(seen) != self._seen:  # a new cell or other landmarks
            self._cell, self._seen = cell, tuple(seen)
            self._window.clear()
        self._window.append(vectors)
        n = len(self._window)
        worst, spread = 0.0, 0.0
        for j in range(len(seen)):
            mx = sum(v[j][0] for v in self._window) / n
            my = sum(v[j][1] for v in self._window) / n
            worst = max(worst, math.hypot(mx, my))
            spread += sum((v[j][0] - mx) ** 2 + (v[j][1] - my) ** 2 for v in self._window)
        # per-axis standard deviation of one tick's residual, then the standard error of the mean
        sigma = math.sqrt(spread / (2 * len(seen) * (n - 1))) if n > 1 else 0.0
        return Check(cell, worst, margin, len(seen), NOISE_K * sigma / math.sqrt(n), n)

    def first_excess(self, check: Check | None) -> bool:
        """Whether this check is the first of its cell over the margin (then warn)."""
        if check is None or not check.exceeded or check.cell in self.warned:
            return False
        self.warned.add(check.cell)
        return True
