"""The per-cell LPs written the usual research way: one cvxpy problem per cell, solved by HiGHS.

    python tools/bench_cvxpy.py missions/building.yaml            # time it, check the optima
    python tools/bench_cvxpy.py /tmp/wh1000.yaml --max-cells 200   # a sample of a big floor

Same LP as ``lpmav.plan.lp`` (lp.md): the robust rows ``W.u + G.x + k <= S`` of each cell (from
``lpmav.plan.lp.robust_constraints``), each dualised over the state polytope with its own multiplier
vector; the objective stages of the mission's objective (weighted: ``min w_b sum(S_b) + w_l S_l``;
progress: ``min S_l``, then ``S_l <= s S_l*`` and ``min sum(S_b)``), then the L1 stage keeping the
last optimum within the same tolerance and minimising the weighted ``sum |K1_ij|``, each stage a
cvxpy problem of its own. The cells are the
planner's, with the exits it chose. ``tools/bench_plan.py`` imports ``solve_all`` to time this
on the same floors in the same run.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cvxpy as cp
import numpy as np

from lpmav import mission as mission_mod
from lpmav.plan import planner as plan_mod
from lpmav.gains import FaceExit, GainTable
from lpmav.plan.lp import (
    STAGE2_TOL,
    CellSpec,
    LpParams,
    centred,
    l1_weights,
    robust_constraints,
    state_polytope,
)


@dataclass(frozen=True)
class Result:
    """One cell: the last objective stage's optimum, wall seconds for all stages (modelling and
    solving), and the solver's own time as cvxpy reports it."""

    objective: float
    wall_s: float
    solver_s: float


def solve_cell(cell: CellSpec, params: LpParams) -> Result:
    """Both stages of one cell's LP with cvxpy (a fresh problem each, as a script would)."""
    started = time.perf_counter()
    cell = centred(cell)
    rc = robust_constraints(cell, params)
    A_x, b_x = state_polytope(cell, params)
    m, order = len(cell.landmarks), params.order
    Y = np.asarray(cell.landmarks, dtype=float).reshape(-1)
    P = np.kron(np.ones((m, 1)), np.eye(2))  # y = Y - P p, so u = K1 Y - K1 P p + K2 v
    K1 = cp.Variable((2, 2 * m))
    K2 = cp.Variable((2, 2)) if order == 2 else None
    S = cp.Variable(rc.n_slack)
    cons = [S <= 0]
    for r in range(len(rc.kind)):
        w = rc.W[r]
        lam = cp.Variable(len(b_x), nonneg=True)  # the dual of "for all x in X"
        alpha = -(P.T @ (K1.T @ w)) + rc.G[r, :2]
        if K2 is not None:
            alpha = cp.hstack([alpha, K2.T @ w + rc.G[r, 2:]])
        beta = w @ (K1 @ Y) + rc.k[r]
        rhs = S[int(rc.slack[r])] if rc.slack[r] >= 0 else rc.bound[r]
        cons += [A_x.T @ lam == alpha, b_x @ lam + beta <= rhs]
    is_l = np.array([kd == "clf" for kd in rc.kind])
    l_col = int(rc.slack[is_l][0])
    problems = []
    if params.rates.objective == "progress":
        stage_a = cp.Problem(cp.Minimize(S[l_col]), cons)
        stage_a.solve(solver=cp.HIGHS)
        if stage_a.status != cp.OPTIMAL:
            raise RuntimeError(f"cvxpy stage A: {stage_a.status}")
        best = min(0.0, float(stage_a.value))
        cons = cons + [S[l_col] <= params.rates.progress_share * best
                       + STAGE2_TOL * max(1.0, abs(best))]
        cost = np.ones(rc.n_slack)
        cost[l_col] = 0.0
        problems.append(stage_a)
    else:
        cost = np.full(rc.n_slack, params.rates.w_b)
        cost[l_col] = params.rates.w_l
    stage1 = cp.Problem(cp.Minimize(cost @ S), cons)
    stage1.solve(solver=cp.HIGHS)
    if stage1.status != cp.OPTIMAL:
        raise RuntimeError(f"cvxpy stage 1 (B): {stage1.status}")
    opt = float(stage1.value)
    weights = l1_weights(cell).reshape(2, 2 * m)
    keep = cost @ S <= opt + STAGE2_TOL * max(1.0, abs(opt))
    stage2 = cp.Problem(cp.Minimize(cp.sum(cp.multiply(weights, cp.abs(K1)))), cons + [keep])
    stage2.solve(solver=cp.HIGHS)
    if stage2.status != cp.OPTIMAL:
        raise RuntimeError(f"cvxpy stage 2: {stage2.status}")
    solver_s = sum(p.solver_stats.solve_time or 0.0 for p in (*problems, stage1, stage2))
    return Result(opt, time.perf_counter() - started, solver_s)


def planned_cells(path: Path) -> tuple[list[CellSpec], LpParams, GainTable]:
    """The cells of a mission with the exits lpmav's planner chose, and its gain table."""
    m = mission_mod.load(path)
    result = plan_mod.plan(m)
    specs = plan_mod.cell_specs(result.decomposition, result.routing)
    return specs, plan_mod.lp_params(m), result.table


def solve_all(specs: Sequence[CellSpec], params: LpParams) -> list[Result]:
    """Every cell with cvxpy, in order."""
    return [solve_cell(s, params) for s in specs]


def check(results: Sequence[Result], table: GainTable, ids: Sequence[int]) -> float:
    """Largest difference between cvxpy's last objective optima and lpmav's (``lp_objective``)."""
    worst = 0.0
    for r, i in zip(results, ids):
        ref = table.cells[i].lp_objective
        assert ref is not None
        worst = max(worst, abs(r.objective - ref) / max(1.0, abs(ref)))
    return worst


def main(argv: list[str] | None = None) -> int:
    """Time cvxpy on a mission's cells and check its optima against lpmav's."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mission", type=Path)
    p.add_argument("--max-cells", type=int, help="only the first N cells")
    args = p.parse_args(argv)
    specs, params, table = planned_cells(args.mission)
    ids = list(range(len(specs)))[:args.max_cells]
    for i, spec in enumerate(specs):
        exit_ = table.cells[i].exit
        if isinstance(exit_, FaceExit):
            assert spec.exit_face == exit_.face
    started = time.perf_counter()
    results = solve_all([specs[i] for i in ids], params)
    wall = time.perf_counter() - started
    per = [r.wall_s for r in results]
    print(f"{args.mission.name}: {len(ids)} cells with cvxpy+HiGHS in {wall:.2f} s "
          f"({1e3 * statistics.median(per):.1f} ms median per cell; solver "
          f"{sum(r.solver_s for r in results):.2f} s); largest relative difference of the "
          f"optimum from lpmav's: {check(results, table, ids):.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
