"""``plan.highs``: HiGHS's statuses in the table's words, on tiny LPs solved by hand."""
from __future__ import annotations

import numpy as np
import pytest

from lpmav.plan.highs import Lp, solve

INF = np.inf


def _lp(cost: list[float], rows: list[list[float]], lower: list[float], upper: list[float],
        col_lower: list[float], col_upper: list[float]) -> Lp:
    a = np.asarray(rows, dtype=float)
    r, c = np.nonzero(a)
    return Lp.from_coo(r, c, a[r, c], n_row=len(rows), cost=np.asarray(cost),
                       col_lower=np.asarray(col_lower), col_upper=np.asarray(col_upper),
                       row_lower=np.asarray(lower), row_upper=np.asarray(upper))


def test_optimal_with_its_point_and_value() -> None:
    """min -x - y  s.t.  x + 2y <= 4, 3x + y <= 6, x, y >= 0: optimum at (8/5, 6/5), -14/5."""
    res = solve(_lp([-1, -1], [[1, 2], [3, 1]], [-INF, -INF], [4, 6], [0, 0], [INF, INF]))
    assert res.status == "optimal"
    assert res.x == pytest.approx([1.6, 1.2], abs=1e-9)
    assert res.objective == pytest.approx(-2.8, abs=1e-9)


@pytest.mark.parametrize(("lp", "status"), [
    # x >= 2 and x <= 1
    (_lp([1], [[1]], [2], [INF], [-INF], [1]), "infeasible"),
    # min -x, x >= 0 free above
    (_lp([-1], [[1]], [0], [INF], [-INF], [INF]), "unbounded"),
])
def test_undecided_or_failed_status_is_named(lp: Lp, status: str) -> None:
    res = solve(lp)
    assert res.status == status and np.isnan(res.objective)


def test_from_coo_sums_duplicates_and_drops_zeros() -> None:
    lp = Lp.from_coo(np.array([1, 0, 1, 0]), np.array([0, 1, 0, 0]), np.array([2.0, 3.0, 1.0, 0.0]),
                     n_row=2, cost=np.zeros(2), col_lower=np.zeros(2), col_upper=np.ones(2),
                     row_lower=np.zeros(2), row_upper=np.ones(2))
    assert lp.start.tolist() == [0, 1, 2]
    assert lp.index.tolist() == [1, 0] and lp.value.tolist() == [3.0, 3.0]
