"""One cell's robust CLF-CBF LP (lp.md), in its dual form, solved with HiGHS.

Every robust constraint of lp.md is written ``w.u(x) + g.x + k <= S`` for all ``x`` in the state
polytope ``X = {A_x x <= b_x}``, with ``u(x) = K1 Y + K_x x`` affine in the gains, so its left side
is ``alpha(K).x + beta(K)``. It is replaced by its dual (paper, Lemmas 1-2): ``A_x' lam = alpha``,
``b_x' lam + beta <= S``, ``lam >= 0``. Stage 1 minimises ``w_b sum(S_b) + w_l S_l``; stage 2 keeps
that optimum (within ``STAGE2_TOL``) and minimises ``sum |K1_ij|``: the sparsest, smallest gains
that realise the optimal field, which do not rely on large weights cancelling on the nominal map.

Pure: numpy in, numpy out; no I/O.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from .errors import CellInfeasible, SolverError
from .highs import Lp, solve, solve_then_l1
from .mission import Point

#: Stage 2 may give up this much of the stage-1 objective, relative to max(1, |optimum|).
STAGE2_TOL = 1e-9
#: Stage-2 L1 weight of the goal landmark's gains in a goal cell (others weigh 1).
GOAL_WEIGHT = 0.5
#: A constraint counts as met when it is violated by no more than this (m/s or m/s^2).
CERT_TOL = 1e-7

Kind = str  # "face" | "corner" | "velocity" | "clf" | "input"


@dataclass(frozen=True, slots=True)
class CellSpec:
    """One cell's data for the LP (ENU m).

    ``vertices`` counter-clockwise; ``landmarks`` in K1 column order; ``exit_face`` None for a
    goal cell, whose goal is vertex ``goal_vertex``; ``wall[j]`` true when face ``j`` has no
    neighbour; ``corners`` as (vertex index, unit bisector into the free space).
    """

    vertices: tuple[Point, ...]
    landmarks: tuple[Point, ...]
    exit_face: int | None
    goal_vertex: int | None
    wall: tuple[bool, ...]
    corners: tuple[tuple[int, Point], ...] = ()


@dataclass(frozen=True, slots=True)
class LpParams:
    """Rates, weights and limits (lp.md). ``u_max``: m/s (order 1) or m/s^2 (order 2)."""

    order: int
    c_b: tuple[float, ...]
    c_v: tuple[float, ...]
    c_dyn: float
    w_b: float
    w_l: float
    u_max: float
    v_max: float | None
    clearance: float


@dataclass(frozen=True, slots=True)
class Margins:
    """Certified margins of a solved cell.

    ``wall_m``: largest fix error (m, per landmark, any direction) under which every wall and
    corner barrier still holds over the whole cell; ``progress_m``: the same for the exit
    (Lyapunov) constraint, None in a goal cell (its slack is 0 by design); ``exit_time_s``: bound
    on the time to leave the cell (order 1, ``depth / |S_l|``), None when not finite.
    """

    wall_m: float | None
    progress_m: float | None
    exit_time_s: float | None


@dataclass(frozen=True, slots=True)
class CellSolution:
    """Gains of one cell, the tight slacks they achieve, and what it took to find them."""

    K1: tuple[tuple[float, ...], ...]
    K2: tuple[tuple[float, ...], ...]
    S_b: tuple[float, ...]
    S_l: float
    objective: float
    lp_objective: float
    depth_m: float
    margins: Margins
    solve_s: float
    highs_s: float


@dataclass(frozen=True, slots=True)
class Robust:
    """The robust constraints of a cell as arrays: row r is ``W[r].u + G[r].x + k[r] <= S``.

    ``slack[r]`` indexes the slack vector (S_b then S_l) or is -1 for a constant bound
    ``bound[r]``; ``G1``/``k1`` are the derivative of ``G``/``k`` in one parameter, used only to
    find the largest feasible rate or clearance when a cell is infeasible.
    """

    W: np.ndarray
    G: np.ndarray
    k: np.ndarray
    slack: np.ndarray
    bound: np.ndarray
    kind: tuple[Kind, ...]
    G1: np.ndarray
    k1: np.ndarray
    n_slack: int


def state_polytope(cell: CellSpec, params: LpParams) -> tuple[np.ndarray, np.ndarray]:
    """``A_x, b_x`` of the cell's state polytope: faces, then (order 2) the velocity box."""
    V = np.asarray(cell.vertices, dtype=float)
    N, beta = _faces(V)
    if params.order == 1:
        return N, beta
    assert params.v_max is not None
    box = np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
    A = np.block([[N, np.zeros((len(N), 2))], [np.zeros((4, 2)), box]])
    return A, np.concatenate([beta, np.full(4, params.v_max)])


def state_vertices(cell: CellSpec, params: LpParams) -> np.ndarray:
    """Vertices of the state polytope (order 2: every cell vertex with every velocity corner)."""
    V = np.asarray(cell.vertices, dtype=float)
    if params.order == 1:
        return V
    assert params.v_max is not None
    corners = params.v_max * np.array([[1.0, 1], [1, -1], [-1, 1], [-1, -1]])
    return np.hstack([np.repeat(V, 4, axis=0), np.tile(corners, (len(V), 1))])


def exit_function(cell: CellSpec) -> tuple[np.ndarray, np.ndarray]:
    """``z, p0`` of the Lyapunov function ``V = z.(p - p0)`` (lp.md)."""
    V = np.asarray(cell.vertices, dtype=float)
    k = len(V)
    if cell.exit_face is not None:
        N, _ = _faces(V)
        return -N[cell.exit_face], V[cell.exit_face]
    assert cell.goal_vertex is not None
    g = V[cell.goal_vertex]
    e1, e2 = V[(cell.goal_vertex + 1) % k] - g, V[(cell.goal_vertex - 1) % k] - g
    z = e1 / np.linalg.norm(e1) + e2 / np.linalg.norm(e2)
    if np.linalg.norm(z) < 1e-9:  # a 180 degree vertex: the inward normal of that edge
        z = np.array([-e1[1], e1[0]])
    return z / np.linalg.norm(z), g


def robust_constraints(cell: CellSpec, params: LpParams, *, vary: str | None = None) -> Robust:
    """Every robust constraint of lp.md for this cell, in slack order.

    ``vary`` names the parameter whose derivative goes into ``G1``/``k1``: "c_v0", "c_v1" or
    "clearance".
    """
    V = np.asarray(cell.vertices, dtype=float)
    N, beta = _faces(V)
    k = len(V)
    n_x = 2 * params.order
    c0 = params.c_b[0]
    c1 = params.c_b[1] if params.order == 2 else 0.0
    rows: list[tuple[Kind, np.ndarray, np.ndarray, float, int, float, np.ndarray, float]] = []
    n_s = 0

    def add(kind: Kind, w: np.ndarray, g: np.ndarray, kk: float, slack: bool, bound: float = 0.0,
            g1: np.ndarray | None = None, k1: float = 0.0) -> None:
        nonlocal n_s
        rows.append((kind, w, g, kk, n_s if slack else -1, bound,
                     np.zeros(n_x) if g1 is None else g1, k1))
        n_s += slack

    def pos_vel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.concatenate([a, b]) if params.order == 2 else a

    for j in range(k):
        if j == cell.exit_face:
            continue
        delta = params.clearance if cell.wall[j] else 0.0
        # -n.u + c0 h + c1 (-n.v) >= -S  with h = beta - delta - n.p
        add("face", N[j], pos_vel(c0 * N[j], c1 * N[j]), -c0 * (beta[j] - delta), True,
            k1=c0 if (vary == "clearance" and cell.wall[j]) else 0.0)
    # lp.md: corner barriers only when clearance > 0 (and when finding the largest clearance)
    for q, m in (cell.corners if params.clearance > 0 or vary == "clearance" else ()):
        m_ = np.asarray(m, dtype=float)
        # m.u + c0 h_q + c1 m.v >= -S  with h_q = m.(p - q) - clearance
        add("corner", -m_, pos_vel(-c0 * m_, -c1 * m_),
            c0 * (float(m_ @ V[q]) + params.clearance), True,
            k1=c0 if vary == "clearance" else 0.0)
    if params.order == 2:
        assert params.v_max is not None
        for i in (0, 1):
            for s in (1.0, -1.0):
                e = np.zeros(2)
                e[i] = s
                # -s u_i + c_dyn (v_max - s v_i) >= -S
                add("velocity", e, np.concatenate([np.zeros(2), params.c_dyn * e]),
                    -params.c_dyn * params.v_max, True)
    z, p0 = exit_function(cell)
    cv0 = params.c_v[0]
    cv1 = params.c_v[1] if params.order == 2 else 0.0
    # z.u + cv0 z.(p - p0) + cv1 z.v <= S_l
    g1 = {"c_v0": pos_vel(z, np.zeros(2)), "c_v1": pos_vel(np.zeros(2), z)}.get(vary or "")
    add("clf", z, pos_vel(cv0 * z, cv1 * z), -cv0 * float(z @ p0), True, g1=g1,
        k1=-float(z @ p0) if vary == "c_v0" else 0.0)
    for i in (0, 1):
        for s in (1.0, -1.0):
            e = np.zeros(2)
            e[i] = s
            add("input", e, np.zeros(n_x), 0.0, False, bound=params.u_max)
    kind, W, G, kk, slack, bound, G1, k1 = zip(*rows)
    return Robust(W=np.array(W), G=np.array(G), k=np.array(kk), slack=np.array(slack),
                  bound=np.array(bound), kind=kind, G1=np.array(G1), k1=np.array(k1),
                  n_slack=n_s)


# --- the LP -----------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _Layout:
    """Column offsets of the decision vector [K1 | K2 | S | lam | rho]."""

    m: int
    n_x: int
    n_rows: int
    n_rc: int
    n_slack: int
    param: bool

    @property
    def k1(self) -> int:
        return 0

    @property
    def k2(self) -> int:
        return 4 * self.m

    @property
    def s(self) -> int:
        return self.k2 + (4 if self.n_x == 4 else 0)

    @property
    def lam(self) -> int:
        return self.s + self.n_slack

    @property
    def rho(self) -> int:
        return self.lam + self.n_rc * self.n_rows

    @property
    def n_col(self) -> int:
        return self.rho + (1 if self.param else 0)


def build_lp(cell: CellSpec, params: LpParams, rc: Robust, *, param: bool = False) -> tuple[Lp, _Layout]:
    """The dualised LP (lp.md, "The LP") as a sparse row-wise model."""
    A_x, b_x = state_polytope(cell, params)
    Y = np.asarray(cell.landmarks, dtype=float).reshape(-1)  # (l1e, l1n, l2e, ...)
    m, n_x, n_rows, R = len(cell.landmarks), 2 * params.order, len(b_x), len(rc.kind)
    lay = _Layout(m, n_x, n_rows, R, rc.n_slack, param)
    rows, cols, vals = [], [], []
    # equality block, row r*n_x + e:  A_x[:, e].lam_r - (W_r . K_x[:, e]) - rho G1[r, e] = G[r, e]
    r_idx, e_idx, q_idx = np.nonzero(np.broadcast_to(A_x.T[None], (R, n_x, n_rows)) != 0)
    rows.append(r_idx * n_x + e_idx)
    cols.append(lay.lam + r_idx * n_rows + q_idx)
    vals.append(A_x[q_idx, e_idx])
    # K_x[i, e] = -sum_j K1[i, 2j+e] for positions: coefficient +W[r, i] on every K1[i, 2j+e]
    r_, e_, i_, j_ = (a.reshape(-1) for a in np.meshgrid(np.arange(R), np.arange(2), np.arange(2),
                                                          np.arange(m), indexing="ij"))
    rows.append(r_ * n_x + e_)
    cols.append(lay.k1 + i_ * 2 * m + 2 * j_ + e_)
    vals.append(rc.W[r_, i_])
    if n_x == 4:  # K_x[i, 2 + e] = K2[i, e]: coefficient -W[r, i]
        r_, e_, i_ = (a.reshape(-1) for a in np.meshgrid(np.arange(R), np.arange(2), np.arange(2),
                                                          indexing="ij"))
        rows.append(r_ * n_x + 2 + e_)
        cols.append(lay.k2 + i_ * 2 + e_)
        vals.append(-rc.W[r_, i_])
    if param:
        r_, e_ = np.nonzero(rc.G1)
        rows.append(r_ * n_x + e_)
        cols.append(np.full(len(r_), lay.rho))
        vals.append(-rc.G1[r_, e_])
    n_eq = R * n_x
    # inequality rows n_eq + r:  b_x.lam_r + W_r . K1 Y + rho k1[r] - S_r <= bound_r - k[r]
    r_, q_ = (a.reshape(-1) for a in np.meshgrid(np.arange(R), np.arange(n_rows), indexing="ij"))
    keep = b_x[q_] != 0
    rows.append(n_eq + r_[keep])
    cols.append(lay.lam + r_[keep] * n_rows + q_[keep])
    vals.append(b_x[q_[keep]])
    r_, i_, c_ = (a.reshape(-1) for a in np.meshgrid(np.arange(R), np.arange(2), np.arange(2 * m),
                                                      indexing="ij"))
    v = rc.W[r_, i_] * Y[c_]
    keep = v != 0
    rows.append(n_eq + r_[keep])
    cols.append(lay.k1 + i_[keep] * 2 * m + c_[keep])
    vals.append(v[keep])
    has_s = np.flatnonzero(rc.slack >= 0)
    rows.append(n_eq + has_s)
    cols.append(lay.s + rc.slack[has_s])
    vals.append(np.full(len(has_s), -1.0))
    if param:
        r_ = np.flatnonzero(rc.k1)
        rows.append(n_eq + r_)
        cols.append(np.full(len(r_), lay.rho))
        vals.append(rc.k1[r_])
    row_lower = np.concatenate([rc.G.reshape(-1), np.full(R, -np.inf)])
    row_upper = np.concatenate([rc.G.reshape(-1), rc.bound - rc.k])
    col_lower = np.full(lay.n_col, -np.inf)
    col_upper = np.full(lay.n_col, np.inf)
    col_upper[lay.s:lay.lam] = 0.0  # S_b, S_l <= 0
    col_lower[lay.lam:lay.rho] = 0.0  # lam >= 0
    cost = np.zeros(lay.n_col)
    is_l = np.array([kd == "clf" for kd in rc.kind])
    cost[lay.s + rc.slack[(rc.slack >= 0) & ~is_l]] = params.w_b
    cost[lay.s + rc.slack[is_l]] = params.w_l
    lp = Lp.from_coo(np.concatenate(rows), np.concatenate(cols), np.concatenate(vals),
                     n_row=n_eq + R, cost=cost, col_lower=col_lower, col_upper=col_upper,
                     row_lower=row_lower, row_upper=row_upper)
    return lp, lay


def solve_cell(cell: CellSpec, params: LpParams, cell_id: int = 0) -> CellSolution:
    """Optimal gains of one cell (both stages). Raises CellInfeasible with a diagnosis."""
    started = time.perf_counter()
    cell = centred(cell)
    rc = robust_constraints(cell, params)
    lp, lay = build_lp(cell, params, rc)
    first, second = solve_then_l1(lp, lay.k1 + np.arange(4 * lay.m), l1_weights(cell),
                                  STAGE2_TOL)
    if first.status == "infeasible":
        raise CellInfeasible(cell_id, diagnose(cell, params))
    if first.status != "optimal":
        raise SolverError(cell_id, "stage 1", first.status)
    if second.status != "optimal":  # stage 1's point is feasible for stage 2: should not happen
        raise SolverError(cell_id, "stage 2 (L1 of K1)", second.status)
    K1, K2 = _gains(second.x, lay)
    return _solution(cell, params, rc, K1, K2, first.objective, time.perf_counter() - started,
                     first.highs_s + second.highs_s)


def l1_weights(cell: CellSpec) -> np.ndarray:
    """Stage-2 weight of each K1 entry (row-major): 1, but GOAL_WEIGHT on a goal's own landmark.

    In a goal cell the optimal field vanishes at the goal, so it can always be written on the
    goal's landmark alone (``u = K_g (l_g - p)``); the lower weight picks that form among equal L1
    norms, and then the equilibrium follows the goal in a deformed world (lp.md).
    """
    m = len(cell.landmarks)
    w = np.ones((2, m, 2))
    if cell.goal_vertex is not None:
        g = cell.vertices[cell.goal_vertex]
        for j, landmark in enumerate(cell.landmarks):
            if landmark == g:
                w[:, j, :] = GOAL_WEIGHT
    return w.reshape(-1)


def _gains(x: np.ndarray, lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    K1 = x[lay.k1:lay.k1 + 4 * lay.m].reshape(2, 2 * lay.m)
    K2 = x[lay.k2:lay.k2 + 4].reshape(2, 2) if lay.n_x == 4 else np.zeros((0, 0))
    # exact zeros instead of solver dust keep the table readable and the loop cheap
    K1 = np.where(np.abs(K1) < 1e-12, 0.0, K1)
    K2 = np.where(np.abs(K2) < 1e-12, 0.0, K2)
    return K1, K2


def _solution(cell: CellSpec, params: LpParams, rc: Robust, K1: np.ndarray, K2: np.ndarray,
              lp_objective: float, solve_s: float, highs_s: float) -> CellSolution:
    lhs = constraint_values(cell, params, rc, K1, K2)  # (R, n_vertices)
    tight = lhs.max(axis=1)
    S = np.zeros(rc.n_slack)
    for r in np.flatnonzero(rc.slack >= 0):
        # solver dust within CERT_TOL of 0 is 0: a slack is <= 0 by construction
        S[rc.slack[r]] = min(0.0, tight[r]) if tight[r] < -1e-12 or tight[r] > CERT_TOL else 0.0
    is_l = np.array([kd == "clf" for kd in rc.kind])
    s_l = float(S[rc.slack[is_l][0]])
    s_b = np.delete(S, rc.slack[is_l][0])
    objective = params.w_b * float(s_b.sum()) + params.w_l * s_l
    z, p0 = exit_function(cell)
    depth = float(np.max((np.asarray(cell.vertices) - p0) @ z))
    margins = _margins(cell, params, rc, K1, tight, depth, s_l)
    return CellSolution(K1=_tuple2(K1), K2=_tuple2(K2), S_b=tuple(map(float, s_b)), S_l=s_l,
                        objective=objective, lp_objective=lp_objective, depth_m=depth,
                        margins=margins, solve_s=solve_s, highs_s=highs_s)


def constraint_values(cell: CellSpec, params: LpParams, rc: Robust, K1: np.ndarray,
                      K2: np.ndarray) -> np.ndarray:
    """Left side minus bound of every robust constraint at every vertex of X: (R, n_vertices).

    For slack rows this is ``W.u + G.x + k`` (to compare with S <= 0); for input rows
    ``W.u - u_max`` (<= 0 when met). Independent of the dual: the certificate.
    """
    X = state_vertices(cell, params)
    u = control(cell, K1, K2, X)  # (n_vertices, 2)
    vals = rc.W @ u.T + rc.G @ X.T + rc.k[:, None]
    return vals - rc.bound[:, None]


def control(cell: CellSpec, K1: np.ndarray, K2: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``u = K1 y + K2 v`` at states X (rows: p or (p, v)), y from the cell's map landmarks."""
    L = np.asarray(cell.landmarks, dtype=float)
    y = (L[None, :, :] - X[:, None, :2]).reshape(len(X), -1)
    u = y @ K1.T
    if K2.size:
        u = u + X[:, 2:] @ K2.T
    return u


def certify(cell: CellSpec, params: LpParams, sol: CellSolution) -> float:
    """Largest violation (>= 0) of any lp.md constraint at any vertex of X by the solution."""
    rc = robust_constraints(cell, params)
    K1, K2 = np.asarray(sol.K1), np.asarray(sol.K2) if sol.K2 else np.zeros((0, 0))
    vals = constraint_values(cell, params, rc, K1, K2)
    return float(max(0.0, vals.max()))


def _margins(cell: CellSpec, params: LpParams, rc: Robust, K1: np.ndarray, tight: np.ndarray,
             depth: float, s_l: float) -> Margins:
    m = len(cell.landmarks)
    blocks = K1.reshape(2, m, 2)  # [i, j, e]: row i of landmark j's 2x2 block
    # a fix error e_j moves u by sum_j K1_j e_j: w.u moves by at most eps * sum_j |K1_j' w|
    gain = np.linalg.norm(np.einsum("ri,ije->rje", rc.W, blocks), axis=2).sum(axis=1)

    def worst(mask: np.ndarray) -> float | None:
        if not mask.any():
            return None
        with np.errstate(divide="ignore", invalid="ignore"):  # 0/0 where gain = 0: np.where drops it
            eps = np.where(gain[mask] > 0, np.maximum(-tight[mask], 0.0) / gain[mask], np.inf)
        value = float(eps.min())
        return value if math.isfinite(value) else None

    is_wall = np.zeros(len(rc.kind), dtype=bool)
    face_rows = [r for r, kd in enumerate(rc.kind) if kd == "face"]
    faces = [j for j in range(len(cell.vertices)) if j != cell.exit_face]
    for r, j in zip(face_rows, faces):
        is_wall[r] = cell.wall[j]
    is_wall |= np.array([kd == "corner" for kd in rc.kind])
    is_clf = np.array([kd == "clf" for kd in rc.kind])
    progress = worst(is_clf) if cell.exit_face is not None else None
    exit_time = depth / -s_l if (params.order == 1 and s_l < 0 and cell.exit_face is not None) \
        else None
    return Margins(wall_m=worst(is_wall), progress_m=progress, exit_time_s=exit_time)


# --- diagnosis --------------------------------------------------------------------------------

def diagnose(cell: CellSpec, params: LpParams) -> str:
    """Which constraint family makes the cell infeasible, and a concrete remedy."""
    z, p0 = exit_function(cell)
    depth = float(np.max((np.asarray(cell.vertices) - p0) @ z))
    limit = "max_speed" if params.order == 1 else "max_accel"
    if params.order == 2 and cell.exit_face is None and params.c_v[1] != params.c_b[1]:
        # at the goal h = V = 0 for every velocity in the box, so the two goal faces' barriers
        # give K2' n = -c_b[1] n and the Lyapunov constraint K2' z = -c_v[1] z, z between them
        return (f"goal (order 2): at the goal the barriers need K2 = -c_b[1] and the Lyapunov "
                f"function K2 = -c_v[1] along the exit direction; with c_b[1] = "
                f"{params.c_b[1]:g} set c_v[1] = {params.c_b[1]:g}")
    if _feasible_without_clf(cell, params):
        return _diagnose_clf(cell, params, depth)
    if params.clearance > 0:
        best = _largest(cell, params, "clearance")
        if best is not None and best >= 0:
            return (f"safety (CBF): vehicle.clearance {params.clearance:g} m is more than this "
                    f"cell allows with {limit} {params.u_max:g}; at most {_floor3(best)} m is "
                    "feasible (narrow passage: widen it or lower the clearance)")
    if params.order == 2:
        return (f"safety (CBF) with input limits: braking from max_speed {params.v_max:g} m/s "
                f"with c_b = {list(params.c_b)} needs more than max_accel {params.u_max:g} m/s^2; "
                "lower c_b[1] or max_speed, or raise max_accel")
    return (f"safety (CBF) with input limits: no velocity field within {limit} "
            f"{params.u_max:g} keeps this cell's barriers; lower c_b or raise {limit}")


def _diagnose_clf(cell: CellSpec, params: LpParams, depth: float) -> str:
    limit = "max_speed" if params.order == 1 else "max_accel"
    cv0 = params.c_v[0]
    best = _largest(cell, params, "c_v0")
    if params.order == 1:
        if best is None or best <= 0:
            return (f"progress (CLF): no exit rate c_v[0] > 0 works for this cell (depth "
                    f"{depth:.2f} m); split it or change its exit")
        return (f"progress (CLF): c_v[0] = {cv0:g} is too fast for this cell (depth {depth:.2f} m, "
                f"max_speed {params.u_max:g} m/s); at most c_v[0] = {_floor3(best)} is feasible; "
                f"or split this cell: depth {depth:.2f} m > max_speed/c_v[0] = "
                f"{params.u_max / cv0:.2f} m (set map.max_cell_size)")
    assert params.v_max is not None
    need = params.c_v[1] * params.v_max + cv0 * depth
    text = (f"progress (CLF): order 2 needs about max_accel >= c_v[1]*max_speed + c_v[0]*depth = "
            f"{params.c_v[1]:g}*{params.v_max:g} + {cv0:g}*{depth:.2f} = {need:.2f} m/s^2 here "
            f"(max_accel is {params.u_max:g})")
    if best is not None and best > 0:
        return text + f"; at most c_v[0] = {_floor3(best)} is feasible"
    best1 = _largest(cell, params, "c_v1")
    if best1 is not None and best1 > 0:
        return text + f"; at most c_v[1] = {_floor3(best1)} is feasible (with c_v[0] -> 0)"
    return text + "; raise max_accel, lower max_speed, or split the cell"


def _floor3(x: float) -> str:
    return f"{math.floor(x * 1000 * (1 - 1e-9)) / 1000:g}"


def _feasible_without_clf(cell: CellSpec, params: LpParams) -> bool:
    rc = robust_constraints(cell, params)
    is_clf = np.array([kd == "clf" for kd in rc.kind])
    # the CLF row stays but its slack may take any value: the layout is unchanged
    lp, lay = build_lp(cell, params, rc)
    s_l = lay.s + int(rc.slack[is_clf][0])
    lp.col_upper[s_l] = np.inf
    return solve(lp).status == "optimal"


def _largest(cell: CellSpec, params: LpParams, vary: str) -> float | None:
    """Largest value of c_v0 or clearance keeping the cell feasible (one more LP), or None."""
    if vary == "c_v0":
        base = params.__class__(**{**_asdict(params), "c_v": (0.0,) + params.c_v[1:]})
    elif vary == "c_v1":
        base = params.__class__(**{**_asdict(params), "c_v": (1e-9, 0.0)})
    else:
        base = params.__class__(**{**_asdict(params), "clearance": 0.0})
    rc = robust_constraints(cell, base, vary=vary)
    lp, lay = build_lp(cell, base, rc, param=True)
    lp.cost[:] = 0.0
    lp.cost[lay.rho] = -1.0  # maximise rho
    lp.col_lower[lay.rho] = 0.0
    lp.col_upper[lay.rho] = 1e6
    res = solve(lp)
    return float(res.x[lay.rho]) if res.status == "optimal" else None


def _asdict(params: LpParams) -> dict[str, object]:
    return {f: getattr(params, f) for f in params.__slots__}  # type: ignore[attr-defined]


# --- helpers ----------------------------------------------------------------------------------

def _faces(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals and offsets of a ccw polygon: inside is ``N p <= beta``."""
    d = np.roll(V, -1, axis=0) - V
    N = np.stack([d[:, 1], -d[:, 0]], axis=1)
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return N, np.einsum("ij,ij->i", N, V)


def _tuple2(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in a)


def centred(cell: CellSpec) -> CellSpec:
    """The cell moved so that its vertices' mean is the origin.

    The law sees only relative vectors (``y = l - p``), so the LP's gains and optimum are the same
    in any translated frame; near the origin the coefficients are well scaled even for a cell far
    from the mission origin.
    """
    n = len(cell.vertices)
    cx = sum(v[0] for v in cell.vertices) / n
    cy = sum(v[1] for v in cell.vertices) / n

    def move(p: Point) -> Point:
        return (p[0] - cx, p[1] - cy)

    return replace(cell, vertices=tuple(map(move, cell.vertices)),
                   landmarks=tuple(map(move, cell.landmarks)))


def spec_from_polygon(vertices: Sequence[Point], *, exit_face: int | None,
                      goal_vertex: int | None = None, wall: Sequence[bool] | None = None) -> CellSpec:
    """A CellSpec whose landmarks are its own vertices (tests and tools)."""
    verts = tuple((float(x), float(y)) for x, y in vertices)
    return CellSpec(vertices=verts, landmarks=verts, exit_face=exit_face, goal_vertex=goal_vertex,
                    wall=tuple(wall) if wall is not None else (True,) * len(verts))
