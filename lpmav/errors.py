"""Every error lpmav raises on purpose. Each carries the facts as attributes and its CLI exit status."""
from __future__ import annotations

from typing import ClassVar


class LpmavError(Exception):
    """Base of every error lpmav raises on purpose."""

    exit_status: ClassVar[int] = 1


class MissionError(LpmavError):
    """A mission or world file is wrong at one key path."""

    exit_status = 2

    def __init__(self, source: str, path: str, problem: str) -> None:
        super().__init__(": ".join(part for part in (source, path, problem) if part))
        self.source, self.path, self.problem = source, path, problem


class GainsError(LpmavError):
    """A gain table file cannot be read or is not a valid format-1 table."""

    exit_status = 2

    def __init__(self, source: str, path: str, problem: str) -> None:
        super().__init__(": ".join(part for part in (source, path, problem) if part))
        self.source, self.path, self.problem = source, path, problem


class SolverError(LpmavError):
    """HiGHS failed on an LP for a reason other than infeasibility (a bug or a numerical breakdown)."""

    exit_status = 1

    def __init__(self, cell: int, stage: str, status: str) -> None:
        super().__init__(f"cell {cell}: LP {stage}: HiGHS returned {status}")
        self.cell, self.stage, self.status = cell, stage, status


class CellInfeasible(LpmavError):
    """One cell's robust LP has no solution; ``reason`` names the constraint family and a remedy."""

    exit_status = 3

    def __init__(self, cell: int, reason: str) -> None:
        super().__init__(f"cell {cell}: infeasible: {reason}")
        self.cell, self.reason = cell, reason


class NoProgress(CellInfeasible):
    """A non-goal cell's LP is feasible but no exit makes certified progress (lp.md's progress
    floor); ``reason`` says which exit and the remedy, and reads on from "cell N" ("on the
    patrol loop cannot make progress to cell 8: ...")."""

    def __init__(self, cell: int, reason: str) -> None:
        LpmavError.__init__(self, f"cell {cell} {reason}")
        self.cell, self.reason = cell, reason


class PlanInfeasible(LpmavError):
    """Some cells are infeasible or make no progress; the gain table is not written.

    ``cells`` are ids of the final decomposition; ``notes`` what the planner did before
    (refinement passes); ``layout`` an object the CLI may draw (the cells, exits and objective of
    the failed plan, gains all zero), or None.
    """

    exit_status = 3

    def __init__(self, cells: tuple[CellInfeasible, ...], *, n_cells: int = 0,
                 notes: tuple[str, ...] = (), layout: object = None, summary: str = "") -> None:
        lines = "; ".join(str(c) for c in cells)
        super().__init__(f"{len(cells)} cell(s) infeasible, gain table not written: {lines}")
        self.cells, self.n_cells, self.notes, self.layout = cells, n_cells, notes, layout
        self.summary = summary


class UsageError(LpmavError):
    """A command-line argument is wrong."""

    exit_status = 2


class LinkError(LpmavError):
    """The MAVLink connection could not be opened or the autopilot did not answer."""

    exit_status = 1


class LogError(LpmavError):
    """A flight log cannot be read."""

    exit_status = 2

    def __init__(self, source: str, problem: str) -> None:
        super().__init__(f"{source}: {problem}")
        self.source, self.problem = source, problem


class MapError(LpmavError):
    """A map to import (occupancy grid, DXF, GeoJSON) is unreadable or unusable."""

    exit_status = 2

    def __init__(self, source: str, problem: str) -> None:
        super().__init__(f"{source}: {problem}" if source else problem)
        self.source, self.problem = source, problem
