"""The progress watchdog: a vehicle that stays in a cell well past its certified exit time.

The table certifies, for every non-goal cell with ``S_l < 0``, a bound on the time to leave it
(``margins.exit_time_s``: ``ln(1 + c_v0 depth / |S_l|) / c_v0``, lp.md). A real vehicle is slower
than the model (a velocity lag, a tracking error), so the watchdog allows
``max(FACTOR * exit time, FLOOR_S)``. Cells without a certified time (``S_l = 0``) are allowed
the time to cross their depth at ``UNCERTIFIED_SPEED_SHARE`` of the speed limit, by the same
factor and floor. The goal cells count as one region (the vehicle may pass from one to another
around the goal): its allowance is the largest of theirs, from the first goal cell entered until
the goal is reached. Pure: the clock is passed in.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..gains import GainTable, GoalExit

#: The allowance is max(FACTOR * the cell's exit time, FLOOR_S).
FACTOR = 2.0
FLOOR_S = 15.0
#: Cells without a certified exit time: their depth at this share of u_max.
UNCERTIFIED_SPEED_SHARE = 0.25
#: The region id of the goal cells in messages.
GOAL_REGION = -1


@dataclass(frozen=True, slots=True)
class Stall:
    """A stall: where, for how long, and the certified (or expected) exit time it is judged by."""

    cell: int  # GOAL_REGION for the goal cells
    stayed_s: float
    exit_s: float
    certified: bool
    allowed_s: float

    @property
    def text(self) -> str:
        where = "the goal cells" if self.cell == GOAL_REGION else f"cell {self.cell}"
        basis = "certified exit" if self.certified else "expected exit (no certified time)"
        return (f"no progress in {where} for {self.stayed_s:.0f} s; {basis} "
                f"{self.exit_s:.0f} s")


def expected_exit(table: GainTable) -> dict[int, tuple[float, bool]]:
    """Each cell's exit time (s) and whether the table certifies it."""
    out: dict[int, tuple[float, bool]] = {}
    u = table.params.u_max if table.order == 1 else (table.params.v_max or table.params.u_max)
    for c in table.cells:
        t = c.margins.exit_time_s if c.margins is not None else None
        if t is not None and math.isfinite(t) and not isinstance(c.exit, GoalExit):
            out[c.id] = (t, True)
            continue
        depth = c.depth_m if c.depth_m is not None else _diameter(c.vertices)
        out[c.id] = (depth / (UNCERTIFIED_SPEED_SHARE * u), False)
    return out


class StallWatch:
    """``update(now, cell)`` every tick; returns a Stall once per visit when the allowance passes."""

    def __init__(self, table: GainTable, *, factor: float = FACTOR,
                 floor_s: float = FLOOR_S) -> None:
        self.exits = expected_exit(table)
        goal = [c.id for c in table.cells if isinstance(c.exit, GoalExit)]
        self.goal_cells = frozenset(goal)
        self.factor, self.floor_s = factor, floor_s
        if goal:
            worst = max(goal, key=lambda i: self.exits[i][0])
            self.exits[GOAL_REGION] = self.exits[worst]
        self.region: int | None = None
        self.since = 0.0
        self.reported = False

    def allowed_s(self, region: int) -> float:
        return max(self.factor * self.exits[region][0], self.floor_s)

    def update(self, now: float, cell: int | None) -> Stall | None:
        """The current cell (None: lost or stale, the clock keeps running in the last region)."""
        if cell is None:
            return self._judge(now)
        region = GOAL_REGION if cell in self.goal_cells else cell
        if region != self.region:
            self.region, self.since, self.reported = region, now, False
            return None
        return self._judge(now)

    def _judge(self, now: float) -> Stall | None:
        if self.region is None or self.reported:
            return None
        stayed = now - self.since
        allowed = self.allowed_s(self.region)
        if stayed <= allowed:
            return None
        self.reported = True
        exit_s, certified = self.exits[self.region]
        return Stall(self.region, stayed, exit_s, certified, allowed)


def _diameter(vertices: tuple[tuple[float, float], ...]) -> float:
    return max((math.dist(a, b) for a in vertices for b in vertices), default=0.0)
