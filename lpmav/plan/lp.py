"""The cells' robust CLF-CBF LPs (lp.md), in their dual form, solved with HiGHS.

Every robust constraint of lp.md is written ``w.u(x) + g.x + k <= S`` for all ``x`` in the state
polytope ``X = {A_x x <= b_x}``, with ``u(x) = K1 Y + K_x x`` affine in the gains, so its left side
is ``alpha(K).x + beta(K)``. It is replaced by its dual (paper, Lemmas 1-2): ``A_x' lam = alpha``,
``b_x' lam + beta <= S``, ``lam >= 0``. The objective stages (lp.md, "The LP"): ``weighted``
minimises ``w_b sum(S_b) + w_l S_l``; ``progress`` minimises ``S_l`` (stage A, optimum ``S_l*``),
then keeps ``S_l <= s S_l*`` and minimises ``sum(S_b)`` (stage B). A last stage keeps the last
optimum (within ``STAGE2_TOL``; in progress mode also the bound on ``S_l``) and minimises
``sum |K1_ij|``: the sparsest, smallest gains that realise the optimal field, which do not rely
on large weights cancelling on the nominal map. All stages of a cell run in one warm-started
HiGHS model.

Many cells at once (``solve_cells``): cells of one *shape* (vertex and landmark counts, exit face
or goal, corner count, order) share the LP's layout and sparsity pattern, so their constraint rows,
matrices and certificates are built with one numpy pass per shape, each step the same operation in
the same order as for a single cell (the LPs, and HiGHS's answers, are bit for bit those of one
cell alone). HiGHS is then called once per cell: one block-diagonal LP of many cells is slower,
simplex being superlinear in the LP's size. ``planner.solve_cell`` is the one-cell case.

Pure: numpy in, numpy out; no I/O.
"""
from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import LpmavError, SolverError
from .highs import L1Stage, Lp, ProgressStage, solve_then_l1
from ..polygon import Point
from ..rates import Rates

#: A later stage may give up this much of an earlier stage's optimum, relative to
#: max(1, |optimum|) (the L1 stage of the last objective, stage B of S_l*).
STAGE2_TOL = 1e-9
#: lp.md's progress floor: a non-goal cell with S_l above -PROGRESS_FLOOR * u_max makes no
#: certified progress.
PROGRESS_FLOOR = 0.01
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
    """Rates, objective and weights (``rates``, the mission's) and limits (lp.md). ``u_max``: m/s
    (order 1) or m/s^2 (order 2)."""

    order: int
    rates: Rates
    u_max: float
    v_max: float | None
    clearance: float

    @property
    def cost(self) -> tuple[float, float]:
        """(w_b, w_l) of the LP's first stage: progress mode's stage A is ``min S_l``."""
        return (0.0, 1.0) if self.rates.objective == "progress" else self.weights

    @property
    def weights(self) -> tuple[float, float]:
        """(w_b, w_l) of the weighted objective."""
        w_b, w_l = self.rates.w_b, self.rates.w_l
        if w_b is None or w_l is None:
            raise ValueError("the weighted objective needs w_b and w_l")
        return w_b, w_l

    @property
    def share(self) -> float | None:
        """Progress mode: the share of the cell's best progress its gains keep; None weighted."""
        if self.rates.objective != "progress":
            return None
        if self.rates.progress_share is None:
            raise ValueError("the progress objective needs progress_share")
        return self.rates.progress_share

    def with_rates(self, **changes: Any) -> LpParams:
        """These parameters with some of the rates' fields changed."""
        return replace(self, rates=replace(self.rates, **changes))


@dataclass(frozen=True, slots=True)
class Margins:
    """Certified margins of a solved cell.

    ``wall_m``: largest fix error (m, per landmark, any direction) under which every wall and
    corner barrier still holds over the whole cell; ``progress_m``: the same for the exit
    (Lyapunov) constraint, None in a goal cell (its slack is 0 by design); ``exit_time_s``: bound
    on the time to leave the cell (order 1: ``ln(1 + c_v0 depth / |S_l|) / c_v0``, within lp.md's
    ``depth / |S_l|``), None when not finite.
    """

    wall_m: float | None
    progress_m: float | None
    exit_time_s: float | None


@dataclass(frozen=True, slots=True)
class Infeasible:
    """Cell ``cell``'s first LP has no solution. Why is ``lpdiag.diagnose``'s job: the planner
    asks it and raises ``CellInfeasible`` with the answer."""

    cell: int


@dataclass(frozen=True, slots=True)
class CellSolution:
    """Gains of one cell, the tight slacks they achieve, and what it took to find them.

    ``violation``: largest violation (>= 0) of any lp.md constraint at any vertex of X by these
    gains, from the same values as the slacks (the certificate, independent of HiGHS).
    ``lp_objective``: the optimum of the last objective stage (weighted: ``w_b sum S_b + w_l
    S_l``; progress: stage B's ``sum S_b``); ``progress_best``: progress mode's stage-A optimum
    ``S_l*`` (None in weighted mode).
    ``solve_s`` is the cell's wall time (its HiGHS calls and its share of building its shape's
    LPs); ``highs_s`` HiGHS's own run time.
    """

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
    violation: float = 0.0
    progress_best: float | None = None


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


# --- shapes -----------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class _Shape:
    """What fixes the rows, the layout and the sparsity pattern of a cell's LP."""

    k: int  # vertices
    m: int  # landmarks
    exit_face: int | None  # None: a goal cell
    n_corners: int  # corner barriers in the LP
    order: int

    @property
    def n_x(self) -> int:
        return 2 * self.order

    @property
    def n_rows(self) -> int:
        """Rows of A_x: the faces, then (order 2) the velocity box."""
        return self.k + (4 if self.order == 2 else 0)

    @property
    def faces(self) -> list[int]:
        """Faces with a barrier: all but the exit face."""
        return [j for j in range(self.k) if j != self.exit_face]

    @property
    def kind(self) -> tuple[Kind, ...]:
        """Kind of each robust row, in slack order (lp.md), then the four input rows."""
        return (("face",) * len(self.faces) + ("corner",) * self.n_corners
                + ("velocity",) * (4 if self.order == 2 else 0) + ("clf",) + ("input",) * 4)

    @property
    def n_slack(self) -> int:
        return len(self.kind) - 4

    @property
    def slack(self) -> np.ndarray:
        return np.concatenate([np.arange(self.n_slack), np.full(4, -1)])


def _shape(cell: CellSpec, params: LpParams, vary: str | None = None) -> _Shape:
    # lp.md: corner barriers only when clearance > 0 (and when finding the largest clearance)
    corners = len(cell.corners) if params.clearance > 0 or vary == "clearance" else 0
    return _Shape(len(cell.vertices), len(cell.landmarks), cell.exit_face, corners, params.order)


@dataclass(frozen=True, slots=True)
class _Rows:
    """The robust rows (as in ``Robust``) and the polytope of B cells of one shape, centred."""

    shape: _Shape
    V: np.ndarray  # (B, k, 2) vertices
    L: np.ndarray  # (B, m, 2) landmarks
    wall: np.ndarray  # (B, k) faces without a neighbour
    W: np.ndarray  # (B, R, 2)
    G: np.ndarray  # (B, R, n_x)
    k: np.ndarray  # (B, R)
    bound: np.ndarray  # (R,)
    G1: np.ndarray  # (B, R, n_x)
    k1: np.ndarray  # (B, R)
    A_x: np.ndarray  # (B, n_rows, n_x)
    b_x: np.ndarray  # (B, n_rows)
    z: np.ndarray  # (B, 2) Lyapunov direction
    p0: np.ndarray  # (B, 2) a point on the exit


def _rows(cells: Sequence[CellSpec], params: LpParams, shape: _Shape,
          vary: str | None = None, *, centre: bool = False) -> _Rows:
    """Every robust constraint of lp.md for cells of one shape, in slack order.

    ``vary`` names the parameter whose derivative goes into ``G1``/``k1``: "c_v0", "c_v1" or
    "clearance". ``centre``: the cells moved as ``centred`` moves them.
    """
    B, k, n_x, R = len(cells), shape.k, shape.n_x, len(shape.kind)
    V = np.array([c.vertices for c in cells], dtype=float).reshape(B, k, 2)
    L = np.array([c.landmarks for c in cells], dtype=float).reshape(B, shape.m, 2)
    if centre:
        mean = np.zeros((B, 2))
        for j in range(k):  # in vertex order, as ``centred`` sums
            mean += V[:, j]
        mean /= k
        V, L = V - mean[:, None, :], L - mean[:, None, :]
        if shape.exit_face is None:
            cells = [centred(c) for c in cells]  # goal cells' exit_function, below
    wall = np.array([c.wall for c in cells], dtype=bool).reshape(B, k)
    N, beta = _faces(V)
    c0 = params.rates.c_b[0]
    c1 = params.rates.c_b[1] if params.order == 2 else 0.0
    W, G, kk = np.zeros((B, R, 2)), np.zeros((B, R, n_x)), np.zeros((B, R))
    G1, k1 = np.zeros((B, R, n_x)), np.zeros((B, R))
    faces = shape.faces
    f = slice(0, len(faces))
    # -n.u + c0 h + c1 (-n.v) >= -S  with h = beta - delta - n.p
    W[:, f], G[:, f, :2] = N[:, faces], c0 * N[:, faces]
    if n_x == 4:
        G[:, f, 2:] = c1 * N[:, faces]
    on_wall = wall[:, faces]
    kk[:, f] = -c0 * (beta[:, faces] - np.where(on_wall, params.clearance, 0.0))
    if vary == "clearance":
        k1[:, f] = np.where(on_wall, c0, 0.0)
    r = len(faces)
    if shape.n_corners:
        c = slice(r, r + shape.n_corners)
        q = np.array([[v for v, _ in cell.corners] for cell in cells], dtype=int)
        m = np.array([[mq for _, mq in cell.corners] for cell in cells], dtype=float)
        # m.u + c0 h_q + c1 m.v >= -S  with h_q = m.(p - q) - clearance
        W[:, c], G[:, c, :2] = -m, -c0 * m
        if n_x == 4:
            G[:, c, 2:] = -c1 * m
        kk[:, c] = c0 * (_dot(m, V[np.arange(B)[:, None], q]) + params.clearance)
        if vary == "clearance":
            k1[:, c] = c0
        r += shape.n_corners
    if params.order == 2:
        assert params.v_max is not None
        for i in (0, 1):
            for s in (1.0, -1.0):
                # -s u_i + c_dyn (v_max - s v_i) >= -S
                W[:, r, i], G[:, r, 2 + i] = s, params.rates.c_dyn * s
                kk[:, r] = -params.rates.c_dyn * params.v_max
                r += 1
    z, p0 = _exits(cells, shape, N, V)
    zp0 = _dot(z, p0)
    cv0 = params.rates.c_v[0]
    cv1 = params.rates.c_v[1] if params.order == 2 else 0.0
    # z.u + cv0 z.(p - p0) + cv1 z.v <= S_l
    W[:, r], G[:, r, :2], kk[:, r] = z, cv0 * z, -cv0 * zp0
    if n_x == 4:
        G[:, r, 2:] = cv1 * z
    if vary == "c_v0":
        G1[:, r, :2], k1[:, r] = z, -zp0
    elif vary == "c_v1":
        G1[:, r, 2:] = z
    bound = np.zeros(R)
    for i in (0, 1):
        for s in (1.0, -1.0):
            r += 1
            W[:, r, i], bound[r] = s, params.u_max
    A_x, b_x = N, beta
    if params.order == 2:
        assert params.v_max is not None
        A_x = np.zeros((B, k + 4, 4))
        A_x[:, :k, :2], A_x[:, k:, 2:] = N, np.array([[1.0, 0], [-1, 0], [0, 1], [0, -1]])
        b_x = np.concatenate([beta, np.full((B, 4), params.v_max)], axis=1)
    return _Rows(shape, V, L, wall, W, G, kk, bound, G1, k1, A_x, b_x, z, p0)


def _exits(cells: Sequence[CellSpec], shape: _Shape, N: np.ndarray,
           V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``z, p0`` of every cell's Lyapunov function (B, 2) each."""
    if shape.exit_face is not None:
        return -N[:, shape.exit_face], V[:, shape.exit_face]
    pairs = [exit_function(c) for c in cells]  # goal cells: a handful per map
    return np.array([z for z, _ in pairs]), np.array([p for _, p in pairs])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a[..., :] . b[..., :]`` per leading index, computed as numpy computes ``a @ b`` for one
    pair of vectors (BLAS), so that a batch gives exactly the numbers one cell gives."""
    out: np.ndarray = np.matmul(a[..., None, :], b[..., :, None])[..., 0, 0]
    return out


def robust_constraints(cell: CellSpec, params: LpParams, *, vary: str | None = None) -> Robust:
    """Every robust constraint of lp.md for this cell, in slack order.

    ``vary`` names the parameter whose derivative goes into ``G1``/``k1``: "c_v0", "c_v1" or
    "clearance".
    """
    shape = _shape(cell, params, vary)
    rows = _rows([cell], params, shape, vary)
    return Robust(W=rows.W[0], G=rows.G[0], k=rows.k[0], slack=shape.slack, bound=rows.bound,
                  kind=shape.kind, G1=rows.G1[0], k1=rows.k1[0], n_slack=shape.n_slack)


def state_polytope(cell: CellSpec, params: LpParams) -> tuple[np.ndarray, np.ndarray]:
    """``A_x, b_x`` of the cell's state polytope: faces, then (order 2) the velocity box."""
    rows = _rows([cell], params, _shape(cell, params))
    return rows.A_x[0], rows.b_x[0]


def state_vertices(cell: CellSpec, params: LpParams) -> np.ndarray:
    """Vertices of the state polytope (order 2: every cell vertex with every velocity corner)."""
    out: np.ndarray = _state_vertices(np.asarray(cell.vertices, dtype=float)[None], params)[0]
    return out


def _state_vertices(V: np.ndarray, params: LpParams) -> np.ndarray:
    """(B, n_vertices, n_x): state-polytope vertices of B cells with vertices V (B, k, 2)."""
    if params.order == 1:
        return V
    assert params.v_max is not None
    corners = params.v_max * np.array([[1.0, 1], [1, -1], [-1, 1], [-1, -1]])
    B, k = V.shape[:2]
    return np.concatenate([np.repeat(V, 4, axis=1), np.tile(corners, (B, k, 1))], axis=2)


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


@dataclass(frozen=True, slots=True)
class _Pattern:
    """The sparsity pattern of one shape's LP, sorted by (row, column) as HiGHS takes it.

    Entry ``e`` of a cell's matrix is ``source[src[e]]`` of the cell's source vector (see
    ``_values``); entries that are 0 for a cell are dropped from its matrix. ``row_start[r]`` is
    the first entry of row ``r`` (CSR over the whole pattern).
    """

    lay: _Layout
    n_row: int
    cols: np.ndarray
    src: np.ndarray
    row_start: np.ndarray
    cost: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    l1: L1Stage
    progress: ProgressStage | None


@functools.lru_cache(maxsize=256)
def _pattern(shape: _Shape, w_b: float, w_l: float, param: bool,
             share: float | None = None) -> _Pattern:
    """Every possibly nonzero entry of the dualised LP (lp.md, "The LP") of one shape.

    ``share`` None: the weighted objective ``w_b sum S_b + w_l S_l``, then L1. A number: the
    progress objective (``w_b, w_l`` = 0, 1: stage A), then stage B with that share, then L1.
    """
    m, n_x, n_rows, R = shape.m, shape.n_x, shape.n_rows, len(shape.kind)
    lay = _Layout(m, n_x, n_rows, R, shape.n_slack, param)
    # offsets of the source vector: A_x | W | -W | b_x | W_ri Y_c | -1 | -G1 | k1
    o_a, o_w = 0, n_rows * n_x
    o_mw, o_b = o_w + 2 * R, o_w + 4 * R
    o_wy = o_b + n_rows
    o_one = o_wy + 4 * m * R
    o_g1 = o_one + 1
    o_k1 = o_g1 + R * n_x
    grid = np.meshgrid
    rows, cols, src = [], [], []
    # equality block, row r*n_x + e:  A_x[:, e].lam_r - (W_r . K_x[:, e]) - rho G1[r, e] = G[r, e]
    r_, e_, q_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(n_x), np.arange(n_rows),
                                                indexing="ij"))
    rows.append(r_ * n_x + e_)
    cols.append(lay.lam + r_ * n_rows + q_)
    src.append(o_a + q_ * n_x + e_)
    # K_x[i, e] = -sum_j K1[i, 2j+e] for positions: coefficient +W[r, i] on every K1[i, 2j+e]
    r_, e_, i_, j_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(2), np.arange(2),
                                                    np.arange(m), indexing="ij"))
    rows.append(r_ * n_x + e_)
    cols.append(lay.k1 + i_ * 2 * m + 2 * j_ + e_)
    src.append(o_w + 2 * r_ + i_)
    if n_x == 4:  # K_x[i, 2 + e] = K2[i, e]: coefficient -W[r, i]
        r_, e_, i_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(2), np.arange(2),
                                                    indexing="ij"))
        rows.append(r_ * n_x + 2 + e_)
        cols.append(lay.k2 + i_ * 2 + e_)
        src.append(o_mw + 2 * r_ + i_)
    if param:
        r_, e_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(n_x), indexing="ij"))
        rows.append(r_ * n_x + e_)
        cols.append(np.full(len(r_), lay.rho))
        src.append(o_g1 + r_ * n_x + e_)
    n_eq = R * n_x
    # inequality rows n_eq + r:  b_x.lam_r + W_r . K1 Y + rho k1[r] - S_r <= bound_r - k[r]
    r_, q_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(n_rows), indexing="ij"))
    rows.append(n_eq + r_)
    cols.append(lay.lam + r_ * n_rows + q_)
    src.append(o_b + q_)
    r_, i_, c_ = (a.reshape(-1) for a in grid(np.arange(R), np.arange(2), np.arange(2 * m),
                                                indexing="ij"))
    rows.append(n_eq + r_)
    cols.append(lay.k1 + i_ * 2 * m + c_)
    src.append(o_wy + 4 * m * r_ + 2 * m * i_ + c_)
    slack = shape.slack
    has_s = np.flatnonzero(slack >= 0)
    rows.append(n_eq + has_s)
    cols.append(lay.s + slack[has_s])
    src.append(np.full(len(has_s), o_one))
    if param:
        rows.append(n_eq + np.arange(R))
        cols.append(np.full(R, lay.rho))
        src.append(o_k1 + np.arange(R))
    row, col, source = (np.concatenate(a) for a in (rows, cols, src))
    order = np.lexsort((col, row))
    row, col, source = row[order], col[order], source[order]
    assert not ((row[1:] == row[:-1]) & (col[1:] == col[:-1])).any()  # no entry twice
    n_row = n_eq + R
    row_start = np.zeros(n_row + 1, dtype=np.int64)
    np.cumsum(np.bincount(row, minlength=n_row), out=row_start[1:])
    col_lower = np.full(lay.n_col, -np.inf)
    col_upper = np.full(lay.n_col, np.inf)
    col_upper[lay.s:lay.lam] = 0.0  # S_b, S_l <= 0
    col_lower[lay.lam:lay.rho] = 0.0  # lam >= 0
    cost = np.zeros(lay.n_col)
    is_l = np.array([kd == "clf" for kd in shape.kind])
    cost[lay.s + slack[(slack >= 0) & ~is_l]] = w_b
    cost[lay.s + slack[is_l]] = w_l
    progress = None
    last = cost
    if share is not None:  # stage B: 1 on every S_b, 0 on S_l
        b_cols = lay.s + slack[(slack >= 0) & ~is_l]
        l_col = int(lay.s + slack[is_l][0])
        cols_b = np.concatenate([b_cols, [l_col]]).astype(np.int32)
        values = np.concatenate([np.ones(len(b_cols)), [0.0]])
        progress = ProgressStage(l_col, share, cols_b, values)
        last = np.zeros(lay.n_col)
        last[b_cols] = 1.0
    for a in (cost, col_lower, col_upper):
        a.flags.writeable = False  # shared by every LP of the shape
    return _Pattern(lay, n_row, col.astype(np.int32), source, row_start, cost, col_lower,
                    col_upper, L1Stage.of(lay.k1 + np.arange(4 * m), last), progress)


@dataclass(frozen=True, slots=True)
class _Matrices:
    """The LPs of B cells of one shape: their nonzero entries one cell after the other (cell b's
    are ``offset[b]:offset[b + 1]``), CSR row starts and row bounds."""

    pattern: _Pattern
    index: np.ndarray
    value: np.ndarray
    offset: np.ndarray  # (B + 1,)
    start: np.ndarray  # (B, n_row + 1)
    row_lower: np.ndarray  # (B, n_row)
    row_upper: np.ndarray  # (B, n_row)

    def lp(self, b: int) -> Lp:
        """Cell b's LP (HiGHS's row-wise form)."""
        p, a, z = self.pattern, self.offset[b], self.offset[b + 1]
        return Lp(p.lay.n_col, p.n_row, self.start[b], self.index[a:z], self.value[a:z],
                  p.cost, p.col_lower, p.col_upper, self.row_lower[b], self.row_upper[b])


def _matrices(rows: _Rows, params: LpParams, *, param: bool = False) -> _Matrices:
    """The dualised LPs (lp.md, "The LP") of cells of one shape, built in one pass."""
    pat = _pattern(rows.shape, *params.cost, param,
                   params.share)
    B = len(rows.V)
    Y = rows.L.reshape(B, -1)  # (l1e, l1n, l2e, ...)
    source = np.concatenate([
        rows.A_x.reshape(B, -1), rows.W.reshape(B, -1), -rows.W.reshape(B, -1), rows.b_x,
        (rows.W[:, :, :, None] * Y[:, None, None, :]).reshape(B, -1), np.full((B, 1), -1.0),
        -rows.G1.reshape(B, -1), rows.k1], axis=1)
    values = source[:, pat.src]
    keep = values != 0  # a cell's zeros are left out of its matrix
    kept = np.zeros((B, keep.shape[1] + 1), dtype=np.int32)
    np.cumsum(keep, axis=1, out=kept[:, 1:])
    offset = np.zeros(B + 1, dtype=np.int64)
    np.cumsum(kept[:, -1], out=offset[1:])
    index = np.broadcast_to(pat.cols, values.shape)[keep]
    R = rows.W.shape[1]
    G = rows.G.reshape(B, -1)
    row_lower = np.concatenate([G, np.full((B, R), -np.inf)], axis=1)
    row_upper = np.concatenate([G, rows.bound - rows.k], axis=1)
    return _Matrices(pat, index, values[keep], offset, kept[:, pat.row_start], row_lower,
                     row_upper)


def build_lp(cell: CellSpec, params: LpParams, rc: Robust, *,
             param: bool = False) -> tuple[Lp, _Layout]:
    """The dualised LP (lp.md, "The LP") of one cell with rows ``rc`` (a copy its caller may
    change)."""
    shape = _Shape(len(cell.vertices), len(cell.landmarks), cell.exit_face,
                   rc.kind.count("corner"), params.order)
    rows = replace(_rows([cell], params, shape), W=rc.W[None], G=rc.G[None], k=rc.k[None],
                   bound=rc.bound, G1=rc.G1[None], k1=rc.k1[None])
    mats = _matrices(rows, params, param=param)
    lp = mats.lp(0)
    lp = replace(lp, cost=lp.cost.copy(), col_lower=lp.col_lower.copy(),
                 col_upper=lp.col_upper.copy())
    return lp, mats.pattern.lay


# --- solving ----------------------------------------------------------------------------------

Outcome = CellSolution | Infeasible | LpmavError
Progress = Callable[[int], None]


def solve_cells(cells: Sequence[CellSpec], params: LpParams, ids: Sequence[int], *,
                progress: Progress | None = None,
                timing: dict[str, float] | None = None) -> list[Outcome]:
    """Optimal gains of every cell (both stages), in order; a cell that fails gives its error.

    An infeasible cell gives Infeasible (the planner diagnoses it), a failed solve SolverError.
    ``progress(n)`` is called after each cell's LPs with the number solved so far; ``timing``
    accumulates the seconds spent on "build" (rows and matrices), "solve" (HiGHS calls) and
    "check" (certificates, slacks and margins).
    """
    clock = time.perf_counter
    spent = {"build": 0.0, "solve": 0.0, "check": 0.0}
    groups: dict[_Shape, list[int]] = {}
    for i, c in enumerate(cells):
        groups.setdefault(_shape(c, params), []).append(i)
    out: list[Outcome | None] = [None] * len(cells)
    done = 0
    for shape, members in groups.items():
        t0 = clock()
        # the law sees only relative vectors: each cell is solved centred (see ``centred``)
        rows = _rows([cells[i] for i in members], params, shape, centre=True)
        mats = _matrices(rows, params)
        t1 = clock()
        share = (t1 - t0) / len(members)
        solved, points, seconds = [], [], []
        for b, i in enumerate(members):
            t = clock()
            r = _solve_one(mats, b, cells[i], params, ids[i])
            if isinstance(r, (Infeasible, LpmavError)):
                out[i] = r
            else:
                solved.append(b)
                points.append(r)
                seconds.append(clock() - t + share)
            done += 1
            if progress is not None:
                progress(done)
        t2 = clock()
        for b, sol in zip(solved, _solutions(rows, params, solved, points, seconds)):
            out[members[b]] = sol
        spent["build"] += t1 - t0
        spent["solve"] += t2 - t1
        spent["check"] += clock() - t2
    if timing is not None:
        for key, value in spent.items():
            timing[key] = timing.get(key, 0.0) + value
    assert all(o is not None for o in out)
    return out  # type: ignore[return-value]


def _solve_one(mats: _Matrices, b: int, cell: CellSpec, params: LpParams,
               cell_id: int
               ) -> tuple[np.ndarray, float, float, float | None] | Infeasible | LpmavError:
    """Every stage for cell b: (L1-stage point, last objective's optimum, HiGHS seconds, stage
    A's S_l* or None) or the error."""
    weights = l1_weights(centred(cell)) if cell.goal_vertex is not None else _ones(len(
        cell.landmarks))
    progress = mats.pattern.progress
    first, second, last = solve_then_l1(mats.lp(b), mats.pattern.l1, weights, STAGE2_TOL,
                                        progress=progress)
    if first.status == "infeasible":
        return Infeasible(cell_id)
    if first.status != "optimal":
        return SolverError(cell_id, "stage 1" if progress is None else "stage A (min S_l)",
                           first.status)
    # each stage's start is the previous stage's optimum, feasible for it: should not fail
    if second.status != "optimal":
        return SolverError(cell_id, "stage B (min sum S_b)", second.status)
    if last.status != "optimal":
        return SolverError(cell_id, "L1 stage (L1 of K1)", last.status)
    highs_s = first.highs_s + last.highs_s + (second.highs_s if progress is not None else 0.0)
    return (last.x, second.objective, highs_s,
            min(0.0, first.objective) if progress is not None else None)


def l1_weights(cell: CellSpec) -> np.ndarray:
    """Stage-2 weight of each K1 entry (row-major): 1, but GOAL_WEIGHT on a goal's own landmark.

    In a goal cell the optimal field vanishes at the goal, so it can always be written on the
    goal's landmark alone (``u = K_g (l_g - p)``); the lower weight picks that form among equal L1
    norms, and then the equilibrium follows the goal in a deformed world (lp.md).
    """
    m = len(cell.landmarks)
    if cell.goal_vertex is None:
        return _ones(m)
    w = np.ones((2, m, 2))
    g = cell.vertices[cell.goal_vertex]
    for j, landmark in enumerate(cell.landmarks):
        if landmark == g:
            w[:, j, :] = GOAL_WEIGHT
    return w.reshape(-1)


@functools.lru_cache(maxsize=64)
def _ones(m: int) -> np.ndarray:
    w = np.ones(4 * m)
    w.flags.writeable = False
    return w


# --- gains, slacks and certificates -----------------------------------------------------------

def _solutions(rows: _Rows, params: LpParams, members: Sequence[int],
               solved: Sequence[tuple[np.ndarray, float, float, float | None]],
               seconds: Sequence[float]) -> list[CellSolution]:
    """Cells ``members`` of a shape, from their stage-2 points: gains, the tight slacks they
    achieve at the vertices of X (the certificate), depth and margins."""
    if not members:
        return []
    shape, idx = rows.shape, np.asarray(members)
    sub = replace(rows, V=rows.V[idx], L=rows.L[idx], wall=rows.wall[idx], W=rows.W[idx],
                  G=rows.G[idx], k=rows.k[idx], z=rows.z[idx], p0=rows.p0[idx])
    lay = _pattern(shape, *params.cost, False).lay
    x = np.array([point for point, _, _, _ in solved])
    B, m = len(idx), shape.m
    K1 = x[:, lay.k1:lay.k1 + 4 * m].reshape(B, 2, 2 * m)
    K2 = x[:, lay.k2:lay.k2 + 4].reshape(B, 2, 2) if shape.n_x == 4 else np.zeros((B, 0, 0))
    # exact zeros instead of solver dust keep the table readable and the loop cheap
    K1 = np.where(np.abs(K1) < 1e-12, 0.0, K1)
    K2 = np.where(np.abs(K2) < 1e-12, 0.0, K2)
    lhs = _constraint_values(sub, params, K1, K2)  # (B, R, n_vertices)
    tight = lhs.max(axis=2)
    slack = shape.slack
    t = tight[:, slack >= 0]
    # solver dust within CERT_TOL of 0 is 0: a slack is <= 0 by construction
    S = np.where((t < -1e-12) | (t > CERT_TOL), np.minimum(0.0, t), 0.0)
    l_col = shape.kind.index("clf")
    s_l = S[:, l_col]
    s_b = np.delete(S, l_col, axis=1)
    depth = np.matmul(sub.V - sub.p0[:, None, :], sub.z[:, :, None])[:, :, 0].max(axis=1)
    margins = _margins(sub, params, K1, tight, depth, s_l)
    violation = np.maximum(0.0, lhs.reshape(B, -1).max(axis=1))
    out = []
    for b, (_, lp_objective, highs_s, best) in enumerate(solved):
        out.append(CellSolution(
            K1=_tuple2(K1[b]), K2=_tuple2(K2[b]), S_b=tuple(s_b[b].tolist()),
            S_l=float(s_l[b]), objective=_objective(params, s_b[b], float(s_l[b])),
            lp_objective=lp_objective,
            depth_m=float(depth[b]), margins=margins[b], solve_s=seconds[b], highs_s=highs_s,
            violation=float(violation[b]), progress_best=best))
    return out


def _objective(params: LpParams, s_b: np.ndarray, s_l: float) -> float:
    """The last objective stage's value at the certified slacks (gains.md ``objective``)."""
    # one cell's own sum: numpy sums a row of a 2-D array in another order than a 1-D array
    if params.rates.objective == "progress":
        return float(s_b.sum())
    w_b, w_l = params.weights
    return w_b * float(s_b.sum()) + w_l * s_l


def _constraint_values(rows: _Rows, params: LpParams, K1: np.ndarray,
                       K2: np.ndarray) -> np.ndarray:
    """Left side minus bound of every robust row at every vertex of X: (B, R, n_vertices)."""
    X = _state_vertices(rows.V, params)
    u = _control(rows.L, K1, K2, X)  # (B, n_vertices, 2)
    vals = rows.W @ u.transpose(0, 2, 1) + rows.G @ X.transpose(0, 2, 1) + rows.k[:, :, None]
    out: np.ndarray = vals - rows.bound[None, :, None]
    return out


def _control(L: np.ndarray, K1: np.ndarray, K2: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``u = K1 y + K2 v`` at states X (B, n, n_x), y from the landmarks L (B, m, 2)."""
    B, n = X.shape[:2]
    y = (L[:, None, :, :] - X[:, :, None, :2]).reshape(B, n, -1)
    u = y @ K1.transpose(0, 2, 1)
    if K2.size:
        u = u + X[:, :, 2:] @ K2.transpose(0, 2, 1)
    out: np.ndarray = u
    return out


def constraint_values(cell: CellSpec, params: LpParams, rc: Robust, K1: np.ndarray,
                      K2: np.ndarray) -> np.ndarray:
    """Left side minus bound of every robust constraint at every vertex of X: (R, n_vertices).

    For slack rows this is ``W.u + G.x + k`` (to compare with S <= 0); for input rows
    ``W.u - u_max`` (<= 0 when met). Independent of the dual: the certificate.
    """
    rows = _rows([cell], params, _Shape(len(cell.vertices), len(cell.landmarks), cell.exit_face,
                                        rc.kind.count("corner"), params.order))
    rows = replace(rows, W=rc.W[None], G=rc.G[None], k=rc.k[None], bound=rc.bound)
    K2 = K2.reshape(1, 2, 2) if K2.size else np.zeros((1, 0, 0))
    out: np.ndarray = _constraint_values(rows, params, K1[None], K2)[0]
    return out


def control(cell: CellSpec, K1: np.ndarray, K2: np.ndarray, X: np.ndarray) -> np.ndarray:
    """``u = K1 y + K2 v`` at states X (rows: p or (p, v)), y from the cell's map landmarks."""
    L = np.asarray(cell.landmarks, dtype=float)
    K2 = K2.reshape(1, 2, 2) if K2.size else np.zeros((1, 0, 0))
    out: np.ndarray = _control(L[None], K1[None], K2, X[None])[0]
    return out


def _margins(rows: _Rows, params: LpParams, K1: np.ndarray, tight: np.ndarray,
             depth: np.ndarray, s_l: np.ndarray) -> list[Margins]:
    shape = rows.shape
    B, m = len(K1), shape.m
    blocks = K1.reshape(B, 2, m, 2)  # [b, i, j, e]: row i of landmark j's 2x2 block
    # a fix error e_j moves u by sum_j K1_j e_j: w.u moves by at most eps * sum_j |K1_j' w|
    gain = np.linalg.norm(np.einsum("bri,bije->brje", rows.W, blocks), axis=3).sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):  # 0/0 where gain = 0: np.where drops it
        eps = np.where(gain > 0, np.maximum(-tight, 0.0) / gain, np.inf)
    kind = np.array(shape.kind)
    is_wall = np.zeros((B, len(kind)), dtype=bool)
    is_wall[:, :len(shape.faces)] = rows.wall[:, shape.faces]
    is_wall |= kind == "corner"
    wall = np.where(is_wall, eps, np.inf).min(axis=1)
    progress = eps[:, shape.kind.index("clf")]
    out = []
    for b in range(B):
        exit_time = None
        if params.order == 1 and s_l[b] < 0 and shape.exit_face is not None:
            # V' <= -c V + S_l (S_l < 0) from V = depth reaches 0 by ln(1 + c depth/|S_l|)/c,
            # shorter than lp.md's depth/|S_l| (comparison lemma)
            c = params.rates.c_v[0]
            exit_time = math.log1p(c * float(depth[b]) / -float(s_l[b])) / c
        out.append(Margins(wall_m=_finite(wall[b]),
                           progress_m=_finite(progress[b]) if shape.exit_face is not None
                           else None, exit_time_s=exit_time))
    return out


def _finite(x: np.floating) -> float | None:
    value = float(x)
    return value if math.isfinite(value) else None


# --- helpers ----------------------------------------------------------------------------------

def _faces(V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Outward unit normals and offsets of ccw polygons V (..., k, 2): inside is ``N p <= beta``."""
    d = np.roll(V, -1, axis=-2) - V
    N = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    return N, np.einsum("...ij,...ij->...i", N, V)


def _tuple2(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(map(tuple, a.tolist()))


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
