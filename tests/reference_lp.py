"""An independent reading of lp.md for the tests (the conftest fixtures ``spec_lp`` and
``certificate`` hand it out).

Written from the spec text, not from ``lpmav.plan.lp``: it enumerates the vertices of the state
polytope instead of dualising, so agreement between the two is evidence that both read the spec
the same way.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest


# --- lp.md, read independently ----------------------------------------------------------------

@dataclass(frozen=True)
class Row:
    """One lp.md constraint family member, to hold at every vertex of X.

    ``sense`` "ge": ``f(x, u) >= -S``; "le": ``f(x, u) <= S``; "input": ``f(x, u) <= u_max``.
    ``slack``: index into (S_b..., S_l) or None. ``f`` is affine in ``u``.
    """

    family: str
    sense: str
    slack: int | None
    f: Callable[[np.ndarray, np.ndarray], float]
    wall: bool = False


def _normals(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """lp.md "One cell": outward unit normal n_j of face q_j -> q_j+1 and beta_j = n_j.q_j."""
    k = len(V)
    N = np.empty((k, 2))
    for j in range(k):
        d = V[(j + 1) % k] - V[j]
        N[j] = np.array([d[1], -d[0]]) / math.hypot(*d)  # ccw: the right-hand normal is outward
    return N, np.array([N[j] @ V[j] for j in range(k)])


def lyapunov(V: np.ndarray, exit_face: int | None, goal_vertex: int | None
             ) -> tuple[np.ndarray, np.ndarray]:
    """lp.md "Functions": z and p_0 of V(x) = z.(p - p_0)."""
    k = len(V)
    if exit_face is not None:
        N, _ = _normals(V)
        return -N[exit_face], V[exit_face]
    g = V[goal_vertex]
    e1, e2 = V[(goal_vertex + 1) % k] - g, V[(goal_vertex - 1) % k] - g
    z = e1 / np.linalg.norm(e1) + e2 / np.linalg.norm(e2)
    if np.linalg.norm(z) < 1e-9:  # 180 degree vertex: inward normal of that edge
        z = np.array([-e1[1], e1[0]])
    return z / np.linalg.norm(z), g


def spec_rows(cell: Any, params: Any) -> list[Row]:
    """Every constraint of lp.md's table for one cell, in lp.md's slack order.

    ``cell`` has vertices (ccw), exit_face, goal_vertex, wall, corners; ``params`` has order,
    c_b, c_v, c_dyn, u_max, v_max, clearance (lpmav's CellSpec/LpParams are used as plain data).
    """
    V = np.asarray(cell.vertices, dtype=float)
    N, beta = _normals(V)
    order, cl = params.order, params.clearance
    c0 = params.rates.c_b[0]
    c1 = params.rates.c_b[1] if order == 2 else 0.0
    rows: list[Row] = []

    def vel(x: np.ndarray) -> np.ndarray:
        return x[2:4] if order == 2 else np.zeros(2)

    for j in range(len(V)):
        if j == cell.exit_face:
            continue
        d = cl if cell.wall[j] else 0.0

        def face(x: np.ndarray, u: np.ndarray, n: np.ndarray = N[j], b: float = beta[j],
                 d: float = d) -> float:
            h = b - d - n @ x[:2]
            return -n @ u + c0 * h + c1 * (-n @ vel(x))
        rows.append(Row("face", "ge", len(rows), face, wall=bool(cell.wall[j])))
    if cl > 0:
        for q, m_q in sorted(cell.corners):
            m_arr = np.asarray(m_q, float)

            def corner(x: np.ndarray, u: np.ndarray, m: np.ndarray = m_arr,
                       q: np.ndarray = V[q]) -> float:
                h = m @ (x[:2] - q) - cl
                return m @ u + c0 * h + c1 * (m @ vel(x))
            rows.append(Row("corner", "ge", len(rows), corner, wall=True))
    if order == 2:
        for i, s in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
            def velocity(x: np.ndarray, u: np.ndarray, i: int = i, s: float = s) -> float:
                return -s * u[i] + params.rates.c_dyn * (params.v_max - s * x[2 + i])
            rows.append(Row("velocity", "ge", len(rows), velocity))
    z, p0 = lyapunov(V, cell.exit_face, cell.goal_vertex)
    cv0 = params.rates.c_v[0]
    cv1 = params.rates.c_v[1] if order == 2 else 0.0

    def clf(x: np.ndarray, u: np.ndarray) -> float:
        return z @ u + cv0 * (z @ (x[:2] - p0)) + cv1 * (z @ vel(x))
    rows.append(Row("clf", "le", len(rows), clf))
    for i in (0, 1):
        for s in (1.0, -1.0):
            rows.append(Row("input", "input", None,
                            lambda x, u, i=i, s=s: s * u[i]))
    return rows


def state_vertices(cell: Any, params: Any) -> np.ndarray:
    """Vertices of X: cell vertices (order 1), or each with each velocity-box corner (order 2)."""
    V = np.asarray(cell.vertices, dtype=float)
    if params.order == 1:
        return V
    vm = params.v_max
    return np.array([[*p, a * vm, b * vm] for p in V for a in (1, -1) for b in (1, -1)])


def control(landmarks: np.ndarray, K1: np.ndarray, K2: np.ndarray, x: np.ndarray,
            errors: np.ndarray | None = None) -> np.ndarray:
    """lp.md: u = K1 y + K2 v, y = (l_1 - p, ..., l_m - p) (+ fix errors, one row per landmark)."""
    y = np.asarray(landmarks, float) - x[:2]
    if errors is not None:
        y = y + errors
    u = np.asarray(K1, float) @ y.reshape(-1)
    if len(x) == 4:
        u = u + np.asarray(K2, float) @ x[2:4]
    return u


def _regressor(landmarks: np.ndarray, x: np.ndarray, order: int) -> np.ndarray:
    """u = Phi(x) theta, theta = (K1 row-major, then K2 row-major for order 2)."""
    m = len(landmarks)
    y = (np.asarray(landmarks, float) - x[:2]).reshape(-1)
    n = 4 * m + (4 if order == 2 else 0)
    Phi = np.zeros((2, n))
    for i in (0, 1):
        Phi[i, i * 2 * m:(i + 1) * 2 * m] = y
        if order == 2:
            Phi[i, 4 * m + 2 * i:4 * m + 2 * i + 2] = x[2:4]
    return Phi


@dataclass(frozen=True)
class RefSolution:
    """The vertex-enumeration LP's optimum, or ``status`` "infeasible".

    ``objective``: the last objective stage's optimum (weighted: ``w_b sum S_b + w_l S_l``;
    progress: stage B's ``sum S_b``); ``progress_best``: progress mode's stage-A ``S_l*``.
    """

    status: str
    objective: float
    K1: np.ndarray
    K2: np.ndarray
    slacks: np.ndarray  # S_b..., S_l
    l1: float
    progress_best: float | None = None


def _objective_mode(params: Any) -> tuple[str, float]:
    """lp.md "The LP": the objective ("weighted" when the params do not say) and the share."""
    mode = getattr(params.rates, "objective", None) or "weighted"
    share = getattr(params.rates, "progress_share", None)
    return mode, 0.5 if share is None else float(share)


def vertex_lp(cell: Any, params: Any, *, fix_objective: float | None = None,
              l1_tol: float = 1e-9) -> RefSolution:
    """Solve lp.md's LP with "for all x in X" replaced by "at every vertex of X" (scipy HiGHS).

    ``params.rates.objective`` "weighted" (the default): minimise ``w_b sum S_b + w_l S_l``.
    "progress": stage A minimises ``S_l`` (optimum ``S_l*``), stage B keeps ``S_l <= s S_l*``
    (``s = params.rates.progress_share``) and minimises ``sum S_b``; each stage a separate LP.
    With ``fix_objective``, instead minimise sum |K1_ij| subject to the last objective staying
    within ``l1_tol * max(1, |fix_objective|)`` of it (and, progress, ``S_l <= s S_l*``):
    lp.md's recommended last stage.
    """
    from scipy.optimize import linprog

    rows = spec_rows(cell, params)
    L = np.asarray(cell.landmarks, float)
    m = len(L)
    n_theta = 4 * m + (4 if params.order == 2 else 0)
    n_s = sum(r.slack is not None for r in rows)
    n_t = 4 * m
    n = n_theta + n_s + n_t
    A, b = [], []
    for x in state_vertices(cell, params):
        Phi = _regressor(L, x, params.order)
        for r in rows:
            f0 = r.f(x, np.zeros(2))
            grad = np.array([r.f(x, e) - f0 for e in np.eye(2)])  # f is affine in u
            a = np.zeros(n)
            a[:n_theta] = grad @ Phi
            if r.sense == "ge":  # f >= -S  <=>  -grad.Phi theta - S <= f0
                a, rhs = -a, f0
                a[n_theta + r.slack] = -1.0
            elif r.sense == "le":  # f <= S
                rhs = -f0
                a[n_theta + r.slack] = -1.0
            else:
                rhs = params.u_max
            A.append(a)
            b.append(rhs)
    for c in range(4 * m):  # |K1_c| <= t_c (t free of cost until the L1 stage)
        for sign in (1.0, -1.0):
            a = np.zeros(n)
            a[c], a[n_theta + n_s + c] = sign, -1.0
            A.append(a)
            b.append(0.0)
    clf = next(r.slack for r in rows if r.family == "clf")
    s_l = n_theta + clf
    mode, share = _objective_mode(params)
    bounds = [(None, None)] * n_theta + [(None, 0.0)] * n_s + [(0.0, None)] * n_t

    def solve(cost: np.ndarray, A: list[np.ndarray], b: list[float]) -> Any:
        # tight first; HiGHS occasionally gives up ("Not Set", or an iteration limit) at 1e-9,
        # and under load its threaded simplex does not always take the same path: then another
        for method, tol in (("highs", 1e-9), ("highs", 1e-7), ("highs-ipm", 1e-9),
                            ("highs-ds", 1e-7)):
            options: dict[str, Any] = {"primal_feasibility_tolerance": tol,
                                       "dual_feasibility_tolerance": tol}
            res = linprog(cost, A_ub=np.array(A), b_ub=np.array(b), bounds=bounds,
                          method=method, options=options)
            if res.status in (0, 2):
                break
        return res

    def infeasible() -> RefSolution:
        return RefSolution("infeasible", math.nan, np.zeros(0), np.zeros(0), np.zeros(0), math.nan)

    cost = np.zeros(n)
    best = None
    if mode == "progress":
        cost[s_l] = 1.0  # stage A: min S_l
        res = solve(cost, A, b)
        if res.status == 2:
            return infeasible()
        assert res.status == 0, f"reference LP, stage A: status {res.status}: {res.message}"
        best = min(0.0, float(res.fun))
        a = np.zeros(n)
        a[s_l] = 1.0  # stage B: S_l <= s S_l*, min sum S_b
        A, b = A + [a], b + [share * best + l1_tol * max(1.0, abs(best))]
        cost = np.zeros(n)
        for r in rows:
            if r.slack is not None and r.slack != clf:
                cost[n_theta + r.slack] = 1.0
    else:
        for r in rows:
            if r.slack is not None:
                cost[n_theta + r.slack] = params.rates.w_l if r.slack == clf else params.rates.w_b
    if fix_objective is not None:
        A, b = A + [cost.copy()], b + [fix_objective + l1_tol * max(1.0, abs(fix_objective))]
        cost = np.zeros(n)
        cost[n_theta + n_s:] = 1.0
    res = solve(cost, A, b)
    if res.status == 2:
        return infeasible()
    assert res.status == 0, f"reference LP: status {res.status}: {res.message}"
    theta = res.x[:n_theta]
    K1 = theta[:4 * m].reshape(2, 2 * m)
    K2 = theta[4 * m:].reshape(2, 2) if params.order == 2 else np.zeros((0, 0))
    return RefSolution("optimal", float(res.fun), K1, K2, res.x[n_theta:n_theta + n_s],
                       float(np.abs(K1).sum()), best)


def evaluate(cell: Any, params: Any, K1: Any, K2: Any, errors: np.ndarray | None = None
             ) -> tuple[list[Row], np.ndarray]:
    """For each lp.md row, the worst value over the vertices of X with these gains.

    Returned in "<= S" form: ``max_x (-f)`` for "ge" rows, ``max_x f`` for "le" rows and
    ``max_x f - u_max`` for inputs (met when <= 0).
    """
    rows = spec_rows(cell, params)
    K2 = np.asarray(K2, float) if len(K2) else np.zeros((2, 2))
    worst = np.full(len(rows), -np.inf)
    for x in state_vertices(cell, params):
        u = control(np.asarray(cell.landmarks, float), np.asarray(K1, float), K2, x, errors)
        for k, r in enumerate(rows):
            v = r.f(x, u)
            worst[k] = max(worst[k], -v if r.sense == "ge" else v - params.u_max
                           if r.sense == "input" else v)
    return rows, worst


def assert_certificate(cell: Any, params: Any, K1: Any, K2: Any, S_b: Sequence[float],
                       S_l: float, *, tol: float = 1e-7) -> None:
    """Every lp.md constraint holds at every vertex of X, and the slacks are the tight ones."""
    rows, worst = evaluate(cell, params, K1, K2)
    slacks = [*S_b, S_l]
    assert len(slacks) == sum(r.slack is not None for r in rows), "slack vector length"
    for r, w in zip(rows, worst):
        if r.slack is None:
            assert w <= tol, f"input limit exceeded by {w:.3g}"
            continue
        s = slacks[r.slack]
        assert s <= 0.0, f"{r.family} slack {s} > 0"
        assert w <= s + tol, f"{r.family} row {r.slack}: violated by {w - s:.3g}"
        assert s == pytest.approx(min(0.0, w), abs=tol), f"{r.family} row {r.slack} not tight"
