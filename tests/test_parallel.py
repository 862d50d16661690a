"""``plan.parallel``: cells solved in worker processes give exactly what one process gives."""
from __future__ import annotations

import pickle

import pytest

from lpmav.errors import (CellInfeasible, GainsError, LogError, MapError, MissionError, NoProgress,
                          PlanInfeasible, SolverError)
from lpmav.plan import parallel
from lpmav.plan.lp import CellSolution, CellSpec, Infeasible, LpParams, solve_cells
from lpmav.rates import Rates


def _rectangle(w: float, h: float) -> tuple[tuple[float, float], ...]:
    return ((0.0, 0.0), (w, 0.0), (w, h), (0.0, h))


def _cell(w: float) -> CellSpec:
    """A w x 2 m cell leaving through its right face (a 40 m one is infeasible for progress)."""
    r = _rectangle(w, 2.0)
    return CellSpec(vertices=r, landmarks=r, exit_face=1, goal_vertex=None,
                    wall=(True, False, True, True))


PARAMS = LpParams(order=1, rates=Rates(c_b=(0.5,), c_v=(0.1,), c_dyn=1.0, w_b=1.0, w_l=1.0),
                  u_max=1.0, v_max=None, clearance=0.0)


def test_workers_give_the_outcomes_of_one_process() -> None:
    """Three chunks: a worker takes the front one (an infeasible cell in it), this process the
    back; the outcomes are those of one process."""
    n = 3 * parallel.CHUNK
    widths = [2.0 + 0.01 * (k % 50) for k in range(n)]
    widths[3] = 40.0  # the front chunk goes to a worker first
    cells = [_cell(w) for w in widths]
    ids = list(range(100, 100 + n))
    alone = solve_cells(cells, PARAMS, ids)
    with parallel.Pool(2) as pool:
        shared = pool.solve(cells, PARAMS, ids)
        assert len(pool.workers) == 1
    assert shared[3] == alone[3] == Infeasible(103)
    for a, b in zip(alone, shared):
        assert type(a) is type(b)
        if isinstance(a, CellSolution):
            assert isinstance(b, CellSolution)
            assert (a.K1, a.K2, a.S_b, a.S_l, a.objective) == (b.K1, b.K2, b.S_b, b.S_l,
                                                               b.objective)


@pytest.mark.parametrize("error", [
    MissionError("m.yaml", "map.boundary", "polygon is self-intersecting"),
    GainsError("g.json", "cells[0].K1", "expected a 2 x 4 matrix"),
    SolverError(4, "stage 1", "kUnbounded"),
    CellInfeasible(7, "progress (CLF): depth 40.00 m", family="progress"),
    NoProgress(8, "on the patrol loop cannot make progress to cell 9: lower c_v"),
    PlanInfeasible((CellInfeasible(1, "safety (CBF)", family="safety"),), n_cells=3,
                   notes=("re-planned",)),
    LogError("f.mcap", "not an lpmav log"),
    MapError("office.dxf", "no closed outline"),
])
def test_errors_pickle_with_their_facts(error: Exception) -> None:
    """The workers send lpmav's errors as they are: same class, message and attributes."""
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is type(error) and str(copy) == str(error)
    facts = {k: repr(v) for k, v in vars(error).items() if k != "_facts"}  # repr: nested errors
    assert {k: repr(v) for k, v in vars(copy).items() if k != "_facts"} == facts
