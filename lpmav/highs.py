"""A small LP model and one HiGHS call (highspy directly: no per-call modelling overhead).

Solver statuses are translated in one table; a failed solve is reported by status, never printed.
"""
from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass

import highspy
import numpy as np

_STATUS = {
    highspy.HighsModelStatus.kOptimal: "optimal",
    highspy.HighsModelStatus.kInfeasible: "infeasible",
    highspy.HighsModelStatus.kUnboundedOrInfeasible: "infeasible",
    highspy.HighsModelStatus.kUnbounded: "unbounded",
    highspy.HighsModelStatus.kTimeLimit: "time limit",
    highspy.HighsModelStatus.kIterationLimit: "iteration limit",
}
_INF = highspy.kHighsInf
#: Tighter than HiGHS's 1e-7 default, so optima agree to ~1e-9 across implementations.
FEASIBILITY_TOL = 1e-9
#: Iteration bounds of one run, far above what a cell's LP needs (see ``_highs``).
SIMPLEX_ITERATIONS = 20_000
#: HiGHS's simplex_strategy values: dual (its default) and primal.
DUAL, PRIMAL = 1, 4
IPM_ITERATIONS = 500


@dataclass(slots=True)
class Lp:
    """``min cost.x  s.t.  row_lower <= A x <= row_upper, col_lower <= x <= col_upper`` (CSR A).

    ``start`` has ``n_row + 1`` entries. The arrays may be shared between LPs: copy before
    changing one.
    """

    n_col: int
    n_row: int
    start: np.ndarray
    index: np.ndarray
    value: np.ndarray
    cost: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray

    @classmethod
    def from_coo(cls, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, *, n_row: int,
                 cost: np.ndarray, col_lower: np.ndarray, col_upper: np.ndarray,
                 row_lower: np.ndarray, row_upper: np.ndarray) -> Lp:
        """Build from triplets (duplicates are summed, zeros dropped)."""
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        vals = np.asarray(vals, dtype=float)
        n_col = len(cost)
        order = np.lexsort((cols, rows))
        rows, cols, vals = rows[order], cols[order], vals[order]
        if len(rows):
            first = np.ones(len(rows), dtype=bool)
            first[1:] = (rows[1:] != rows[:-1]) | (cols[1:] != cols[:-1])
            group = np.cumsum(first) - 1
            vals = np.bincount(group, weights=vals)
            rows, cols = rows[first], cols[first]
            nonzero = vals != 0
            rows, cols, vals = rows[nonzero], cols[nonzero], vals[nonzero]
        start = np.zeros(n_row + 1, dtype=np.int32)
        np.cumsum(np.bincount(rows, minlength=n_row), out=start[1:])
        return cls(n_col, n_row, start, cols.astype(np.int32), vals, np.asarray(cost, float),
                   np.asarray(col_lower, float), np.asarray(col_upper, float),
                   np.asarray(row_lower, float), np.asarray(row_upper, float))


@dataclass(frozen=True, slots=True)
class L1Stage:
    """The fixed part of ``solve_then_l1``'s second stage for LPs of one layout.

    New columns ``t >= |x[columns]|`` (rows ``x_c - t <= 0``, ``-x_c - t <= 0``), and the
    stage-1 objective's columns, which become a row.
    """

    n_col: int
    columns: np.ndarray
    t_lower: np.ndarray
    t_upper: np.ndarray
    t_start: np.ndarray
    row_lower: np.ndarray
    row_upper: np.ndarray
    row_start: np.ndarray
    row_index: np.ndarray
    row_value: np.ndarray
    objective_cols: np.ndarray
    objective_coef: np.ndarray
    objective_start: np.ndarray
    objective_lower: np.ndarray
    zero_cost: np.ndarray

    @classmethod
    def of(cls, columns: np.ndarray, cost: np.ndarray) -> L1Stage:
        """For LPs with objective ``cost`` whose entries ``columns`` get the L1 penalty."""
        n, n_col = len(columns), len(cost)
        t = n_col + np.arange(n, dtype=np.int32)
        index = np.empty(4 * n, dtype=np.int32)
        index[0::4], index[1::4], index[2::4], index[3::4] = columns, t, columns, t
        nz = np.flatnonzero(cost).astype(np.int32)
        return cls(n_col, np.asarray(columns, dtype=np.int32), np.zeros(n), np.full(n, _INF),
                   np.zeros(n, dtype=np.int32), np.full(2 * n, -_INF), np.zeros(2 * n),
                   np.arange(0, 4 * n, 2, dtype=np.int32), index,
                   np.tile([1.0, -1.0, -1.0, -1.0], n), nz, cost[nz].astype(float),
                   np.zeros(1, dtype=np.int32), np.array([-_INF]), np.zeros(len(nz)))


@dataclass(frozen=True, slots=True)
class LpResult:
    """Status ("optimal", "infeasible", ...), primal point, objective and HiGHS's own run time."""

    status: str
    x: np.ndarray
    objective: float
    highs_s: float


_solver: highspy.Highs | None = None


def _highs() -> highspy.Highs:
    global _solver
    if _solver is None:
        with _quiet_stdout():  # HiGHS prints its banner from C++ before options can be set
            _solver = highspy.Highs()  # type: ignore[no-untyped-call]
        _solver.setOptionValue("output_flag", False)
        _solver.setOptionValue("primal_feasibility_tolerance", FEASIBILITY_TOL)
        _solver.setOptionValue("dual_feasibility_tolerance", FEASIBILITY_TOL)
        _solver.setOptionValue("threads", 1)
        # these LPs have tens of columns: presolve costs more than it saves (3x per solve)
        _solver.setOptionValue("presolve", "off")
        # keep every coefficient: landmark coordinates of 1e-9 m must not vanish from some rows
        # and stay in others (HiGHS drops entries below 1e-9 by default)
        _solver.setOptionValue("small_matrix_value", 1e-12)
        # a cell's LP takes tens of iterations; a sliver can make simplex or IPM wander for
        # ever: these bound every run (per run, deterministic; HiGHS's time_limit is cumulative)
        _solver.setOptionValue("simplex_iteration_limit", SIMPLEX_ITERATIONS)
        _solver.setOptionValue("ipm_iteration_limit", IPM_ITERATIONS)
    return _solver


def solve(lp: Lp) -> LpResult:
    """Solve with HiGHS (dual simplex by default). Infinite bounds may be given as numpy inf."""
    h = _highs()
    if not _pass(h, lp):
        return LpResult("model error", np.zeros(lp.n_col), float("nan"), 0.0)
    return _run(h, lp.n_col)


def solve_then_l1(lp: Lp, stage: L1Stage, weights: np.ndarray, tolerance: float, *,
                  progress: ProgressStage | None = None) -> tuple[LpResult, LpResult, LpResult]:
    """Lexicographic stages in one warm-started HiGHS model: solve ``lp``; with ``progress``,
    then bound its S_l column by ``share * S_l*`` (S_l* the first optimum) and minimise the
    stage's cost instead; last, keep the last optimum within ``tolerance * max(1, |opt|)`` and
    minimise ``sum weights * |x[stage.columns]|``.

    Returns (first, second, L1) results (first and second without their points; without
    ``progress`` the second is the first). A stage that is not optimal ends the run, and is
    returned in its place and every later one's.
    """
    h = _highs()
    if not _pass(h, lp):
        failed = LpResult("model error", np.zeros(lp.n_col), float("nan"), 0.0)
        return failed, failed, failed
    first = _run(h, lp.n_col, point=False)
    if first.status != "optimal":
        return first, first, first
    second = first
    if progress is not None:
        col = progress.s_l_col
        best = min(0.0, first.objective)
        bound = min(0.0, progress.share * best + tolerance * max(1.0, abs(best)))
        h.changeColsBounds(1, np.array([col], dtype=np.int32), np.array([-_INF]),
                           np.array([bound]))
        h.changeColsCost(len(progress.cost_cols), progress.cost_cols, progress.cost_values)
        # the basis stays primal feasible (the bound only loosens) but not dual feasible (new
        # costs): primal simplex takes half the iterations dual simplex does
        h.setOptionValue("simplex_strategy", PRIMAL)
        second = _run(h, lp.n_col, point=False)
        h.setOptionValue("simplex_strategy", DUAL)
        if second.status != "optimal":
            return first, second, second
    n = len(stage.columns)
    h.addCols(n, weights, stage.t_lower, stage.t_upper, 0, stage.t_start, stage.t_start[:0],
              stage.t_lower[:0])
    h.addRows(2 * n, stage.row_lower, stage.row_upper, 4 * n, stage.row_start, stage.row_index,
              stage.row_value)
    bound = second.objective + tolerance * max(1.0, abs(second.objective))
    nz = stage.objective_cols
    h.addRows(1, stage.objective_lower, np.array([bound]), len(nz), stage.objective_start, nz,
              stage.objective_coef)
    h.changeColsCost(len(nz), nz, stage.zero_cost)
    last = _run(h, lp.n_col + n)
    return first, second, LpResult(last.status, last.x[:lp.n_col], last.objective, last.highs_s)


@dataclass(frozen=True, slots=True)
class ProgressStage:
    """lp.md's progress objective after its stage A (min S_l): bound column ``s_l_col`` by
    ``share * S_l*`` and set the costs of ``cost_cols`` to ``cost_values`` (stage B: 1 on every
    S_b, 0 on S_l)."""

    s_l_col: int
    share: float
    cost_cols: np.ndarray
    cost_values: np.ndarray


def _pass(h: highspy.Highs, lp: Lp) -> bool:
    # passModel discards the previous model, its basis and its solution (no clearModel needed)
    status = h.passModel(lp.n_col, lp.n_row, len(lp.index), 2, 1, 0.0, lp.cost,
                         _clip(lp.col_lower), _clip(lp.col_upper), _clip(lp.row_lower),
                         _clip(lp.row_upper), lp.start[:-1], lp.index, lp.value,
                         _integrality(lp.n_col))
    return bool(status != highspy.HighsStatus.kError)


def _run(h: highspy.Highs, n_col: int, *, point: bool = True) -> LpResult:
    """Run HiGHS on its current model; ``point=False`` leaves the primal point out (empty)."""
    started = time.perf_counter()
    h.run()
    model_status = h.getModelStatus()
    name = _STATUS.get(model_status, h.modelStatusToString(model_status))
    for option, value, normal in (("presolve", "on", "off"), ("solver", "ipm", "choose")):
        if name in ("optimal", "infeasible"):
            break
        # simplex may stop undecided on a badly scaled infeasible LP: presolve, then the
        # interior point method (with crossover) decide it
        h.setOptionValue(option, value)
        h.clearSolver()
        h.run()
        h.setOptionValue(option, normal)
        model_status = h.getModelStatus()
        name = _STATUS.get(model_status, h.modelStatusToString(model_status))
    elapsed = time.perf_counter() - started
    if name != "optimal":
        return LpResult(name, np.zeros(n_col), float("nan"), elapsed)
    x = np.asarray(h.getSolution().col_value, dtype=float) if point else np.zeros(0)
    return LpResult(name, x, float(h.getObjectiveValue()), elapsed)


@functools.lru_cache(maxsize=64)
def _integrality(n_col: int) -> np.ndarray:
    return np.zeros(n_col, dtype=np.int32)


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Send file descriptor 1 to /dev/null for the duration (C-level prints included)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (pytest capture, embedded)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def _clip(a: np.ndarray) -> np.ndarray:
    # HiGHS's infinity is IEEE inf in highspy: numpy's inf passes as it is
    return a if _INF == np.inf else np.clip(a, -_INF, _INF)
