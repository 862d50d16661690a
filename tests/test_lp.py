"""The per-cell LP (lp.md) against an independent vertex-enumeration formulation, by hand, and as a
certificate: the returned gains meet every constraint at every vertex of the state polytope."""
from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from lpmav.errors import CellInfeasible
from lpmav.plan.lp import CellSpec, LpParams
from lpmav.plan.planner import solve_cell
from lpmav.rates import Rates

SETTINGS = settings(max_examples=80, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


# --- strategies -----------------------------------------------------------------------------

@st.composite
def convex_cells(draw: st.DrawFn) -> np.ndarray:
    """3-8 vertices on a rotated, shifted ellipse, counter-clockwise and strictly convex.

    Coordinates are whole millimetres, as a floor plan gives them (see
    ``test_tiny_nonzero_coordinates_do_not_break_the_lp`` for why not arbitrary floats).
    """
    n = draw(st.integers(3, 8))
    steps = sorted(draw(st.lists(st.integers(0, 23), min_size=n, max_size=n, unique=True)))
    angles = np.radians(np.array(steps) * 15.0 + draw(st.integers(0, 14)))
    a = draw(st.floats(0.5, 5.0))
    b = a * draw(st.floats(0.3, 1.0))
    phi = math.radians(draw(st.integers(0, 359)))
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    pts = np.stack([a * np.cos(angles), b * np.sin(angles)], axis=1) @ R.T
    shift = np.array([draw(st.integers(-20, 20)), draw(st.integers(-20, 20))])
    pts = np.round(pts + shift, 3) + 0.0  # + 0.0: no negative zeros
    d = np.roll(pts, -1, axis=0) - pts
    turn = d[:, 0] * np.roll(d[:, 1], -1) - d[:, 1] * np.roll(d[:, 0], -1)
    assume(bool(np.all(turn > 1e-3 * np.linalg.norm(d, axis=1) * np.roll(np.linalg.norm(d, axis=1), -1))))
    return pts


def _inward_bisector(V: np.ndarray, k: int) -> np.ndarray:
    n = len(V)
    a, b = V[(k + 1) % n] - V[k], V[k - 1] - V[k]
    m = a / np.linalg.norm(a) + b / np.linalg.norm(b)
    return m / np.linalg.norm(m)


@st.composite
def lp_cases(draw: st.DrawFn, order: int, *, goal: bool | None = None,
             clearance: bool = True) -> tuple[CellSpec, LpParams]:
    """A random convex cell with a face exit or a goal vertex, walls, corners and rates."""
    V = draw(convex_cells())
    k = len(V)
    is_goal = draw(st.booleans()) if goal is None else goal
    exit_face = None if is_goal else draw(st.integers(0, k - 1))
    goal_vertex = draw(st.integers(0, k - 1)) if is_goal else None
    wall = [draw(st.booleans()) for _ in range(k)]
    if exit_face is not None:
        wall[exit_face] = False  # an exit face always has a neighbour
    elif draw(st.integers(0, 3)):  # mission.md: with a clearance the goal is off the walls
        wall[goal_vertex - 1] = wall[goal_vertex] = False
    corners = []
    for q in range(k):  # lp.md: a corner touched at a vertex alone, so neither face is a wall
        if not wall[q - 1] and not wall[q] and draw(st.integers(0, 3)) == 0:
            turn = math.radians(draw(st.floats(-20, 20)))
            c, s = math.cos(turn), math.sin(turn)
            m = np.array([[c, -s], [s, c]]) @ _inward_bisector(V, q)
            corners.append((q, (float(m[0]), float(m[1]))))
    landmarks = [tuple(map(float, p)) for p in V]
    if draw(st.booleans()):  # lp.md: landmarks default to the vertices, but any set is allowed
        landmarks.append((float(V[:, 0].mean() + draw(st.floats(-3, 3))),
                          float(V[:, 1].mean() + draw(st.floats(-3, 3)))))
    cell = CellSpec(vertices=tuple(tuple(map(float, p)) for p in V), landmarks=tuple(landmarks),
                    exit_face=exit_face, goal_vertex=goal_vertex, wall=tuple(wall),
                    corners=tuple(corners))
    rate = st.floats(0.1, 2.0)
    c_b = (draw(rate),) if order == 1 else (draw(rate), draw(st.floats(0.1, 1.0)))
    c_v = (draw(st.floats(0.01, 0.3)),) if order == 1 else (draw(st.floats(0.01, 0.1)),
                                                            draw(st.floats(0.1, 1.0)))
    if order == 2 and draw(st.integers(0, 3)):
        # an order-2 goal cell is feasible only with c_v[1] == c_b[1]
        # (see test_order2_goal_cell_needs_equal_velocity_rates)
        c_v = (c_v[0], c_b[1])
    cl = draw(st.sampled_from([0.0, 0.0, 0.02, 0.1, 0.3])) if clearance else 0.0
    rates = Rates(c_b=c_b, c_v=c_v, c_dyn=draw(st.floats(0.2, 2.0)),
                  w_b=draw(st.floats(0.1, 5.0)), w_l=draw(st.floats(0.1, 5.0)),
                  objective=draw(st.sampled_from(["weighted", "progress"])),
                  progress_share=draw(st.sampled_from([0.5, 0.5, 0.2, 1.0])))
    params = LpParams(order=order, rates=rates, u_max=draw(st.floats(0.5, 3.0)),
                      v_max=draw(st.floats(0.3, 1.2)) if order == 2 else None, clearance=cl)
    return cell, params


def _solve(cell: CellSpec, params: LpParams):  # type: ignore[no-untyped-def]
    try:
        return solve_cell(cell, params)
    except CellInfeasible:
        return None


# --- (a) the dual LP equals the vertex-enumeration LP ---------------------------------------

@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_dual_optimum_equals_vertex_enumeration(order, data, spec_lp):
    """lp.md's optimum is unique: the dual LP and the test's primal by vertices must agree."""
    cell, params = data.draw(lp_cases(order))
    ref = spec_lp.vertex_lp(cell, params)
    sol = _solve(cell, params)
    event("feasible" if ref.status == "optimal" else "infeasible")
    assert (sol is None) == (ref.status == "infeasible"), \
        f"lpmav {'infeasible' if sol is None else 'feasible'}, vertex LP {ref.status}"
    if sol is None:
        return
    event(params.rates.objective)
    assert sol.lp_objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-8)
    assert sol.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-8)
    if params.rates.objective == "progress":  # lp.md: the optimum is (S_l*, stage B's sum)
        assert sol.progress_best == pytest.approx(ref.progress_best, rel=1e-7, abs=1e-8)
        # the last stages keep stage A's bound
        assert sol.S_l <= params.rates.progress_share * sol.progress_best + 1e-7
    else:
        assert sol.progress_best is None


# --- (b) certificate ------------------------------------------------------------------------

@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_gains_meet_every_constraint_at_every_vertex(order, data, certificate):
    """The returned gains satisfy lp.md's table at every vertex of X; S_b, S_l are the tight values."""
    cell, params = data.draw(lp_cases(order))
    sol = _solve(cell, params)
    if sol is None:
        return
    certificate(cell, params, sol.K1, sol.K2, sol.S_b, sol.S_l)
    expected = (sum(sol.S_b) if params.rates.objective == "progress"
                else params.rates.w_b * sum(sol.S_b) + params.rates.w_l * sol.S_l)
    assert sol.objective == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert len(sol.K1) == 2 and all(len(r) == 2 * len(cell.landmarks) for r in sol.K1)
    assert (len(sol.K2), len(sol.K2[0]) if sol.K2 else 0) == ((2, 2) if order == 2 else (0, 0))


# --- (c) known answers ----------------------------------------------------------------------

def _rectangle(W: float, H: float) -> tuple[tuple[float, float], ...]:
    return ((0.0, 0.0), (W, 0.0), (W, H), (0.0, H))


def _params(order: int = 1, **kw: object) -> LpParams:
    """Defaults for order ``order``; ``kw`` may set fields of the rates and of the limits."""
    rates: dict[str, object] = dict(c_b=(0.5,) if order == 1 else (0.5, 1.0),
                                    c_v=(0.1,) if order == 1 else (0.05, 1.0), c_dyn=1.0,
                                    w_b=1.0, w_l=1.0)
    limits: dict[str, object] = dict(u_max=1.0, v_max=None if order == 1 else 1.0,
                                     clearance=0.0)
    rate_keys = {f.name for f in dataclasses.fields(Rates)}
    for k, v in kw.items():
        (rates if k in rate_keys else limits)[k] = v
    return LpParams(order=order, rates=Rates(**rates), **limits)  # type: ignore[arg-type]


@pytest.mark.parametrize("W, H, c0, c_v, u_max, delta, w_b, w_l", [
    (1.0, 1.0, 0.5, 0.1, 1.0, 0.0, 1.0, 1.0),
    (6.0, 4.0, 0.5, 0.1, 1.0, 0.0, 1.0, 1.0),    # c0 H = 2 = 2 u_max: both bounds meet
    (6.0, 4.0, 1.0, 0.1, 1.0, 0.0, 1.0, 1.0),    # c0 H > 2 u_max: the input limit binds
    (5.0, 2.0, 0.5, 0.1, 1.5, 0.3, 2.0, 0.5),    # with a clearance on the walls
    (8.0, 3.0, 0.2, 0.125, 1.0, 0.0, 1.0, 3.0),  # CLF at its limit: S_l = 0
])
def test_rectangle_with_face_exit_known_answer(W, H, c0, c_v, u_max, delta, w_b, w_l):
    """[0,W]x[0,H], exit through the east face (1), walls elsewhere, order 1. By hand:

    the field separates into u_x(x) and u_y(y). North/south: u_y(0) = A, u_y(H) = B give
    S_0 + S_2 = -(min(c0 H, 2 u_max) - 2 c0 delta). West: u_x = u_max gives
    S_3 = -(u_max - c0 delta). CLF V = W - x: u_x(0) >= c_v W - S_l gives S_l = -(u_max - c_v W).
    """
    cell = CellSpec(vertices=_rectangle(W, H), landmarks=_rectangle(W, H), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    params = _params(c_b=(c0,), c_v=(c_v,), u_max=u_max, clearance=delta, w_b=w_b, w_l=w_l)
    sol = solve_cell(cell, params)
    ns = -(min(c0 * H, 2 * u_max) - 2 * c0 * delta)
    west = -(u_max - c0 * delta)
    s_l = -(u_max - c_v * W)
    assert len(sol.S_b) == 3  # faces 0, 2, 3: the exit face has no barrier
    assert sol.S_b[0] + sol.S_b[1] == pytest.approx(ns, abs=1e-8)
    assert sol.S_b[2] == pytest.approx(west, abs=1e-8)
    assert sol.S_l == pytest.approx(s_l, abs=1e-8)
    assert sol.objective == pytest.approx(w_b * (ns + west) + w_l * s_l, abs=1e-8)
    assert sol.depth_m == pytest.approx(W)


@pytest.mark.parametrize("L, expected", [(1.0, -0.5), (3.0, -1.0)])
def test_square_goal_cell_known_answer(L, expected):
    """Square [0,L]^2, goal at vertex 0, order 1, c0 0.5, u_max 1. By hand: the field vanishes at
    the goal; the west/south barriers through it give -M00, -M11 <= c0, the input limit
    L |M00| <= u_max, so S_1 = S_2 = -min(c0 L, u_max); the goal's faces 0 and 3 and S_l are 0."""
    cell = CellSpec(vertices=_rectangle(L, L), landmarks=_rectangle(L, L), exit_face=None,
                    goal_vertex=0, wall=(True,) * 4)
    sol = solve_cell(cell, _params())
    assert sol.S_l == 0.0
    assert sol.S_b == pytest.approx((0.0, expected, expected, 0.0), abs=1e-8)
    assert sol.objective == pytest.approx(2 * expected, abs=1e-8)
    assert sol.margins.progress_m is None and sol.margins.exit_time_s is None


@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_goal_cell_is_an_equilibrium(order, data):
    """lp.md "What follows": in a goal cell S_l = 0 and the two faces at the goal have slack 0."""
    cell, params = data.draw(lp_cases(order, goal=True))
    sol = _solve(cell, params)
    if sol is None:
        return
    g, k = cell.goal_vertex, len(cell.vertices)
    assert sol.S_l == pytest.approx(0.0, abs=1e-8)
    # a goal cell keeps every face's barrier, so S_b[j] is face j's; the goal's are g-1 and g
    assert sol.S_b[(g - 1) % k] == pytest.approx(0.0, abs=1e-8)
    assert sol.S_b[g] == pytest.approx(0.0, abs=1e-8)


def test_exit_time_bound_holds_in_closed_loop():
    """lp.md: S_l < 0 gives exit in finite time <= depth / |S_l| (order 1); with V' <= -c V + S_l
    the certified bound is ln(1 + c depth/|S_l|)/c, and the closed loop from the deepest point
    leaves the cell within it."""
    cell = CellSpec(vertices=_rectangle(4, 2), landmarks=_rectangle(4, 2), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    sol = solve_cell(cell, _params())
    assert sol.S_l == pytest.approx(-(1.0 - 0.1 * 4))
    bound = sol.margins.exit_time_s
    assert bound == pytest.approx(math.log1p(0.1 * 4 / 0.6) / 0.1)
    assert bound <= 4 / 0.6
    K1, L = np.asarray(sol.K1), np.asarray(cell.landmarks, dtype=float)
    dt, t = 1e-3, 0.0
    for start in ((0.0, 0.0), (0.0, 1.0), (0.0, 2.0)):  # the face opposite the exit (x = 0)
        p, t = np.array(start), 0.0
        while p[0] < 4.0:
            p = p + dt * (K1 @ (L - p).reshape(-1))
            t += dt
            assert t <= bound + dt, f"from {start}: still inside after the bound {bound:.3f} s"


# --- (d) slack order ------------------------------------------------------------------------

def test_slack_order_faces_then_corners_then_velocity_rows(spec_lp):
    """S_b: faces in increasing index without the exit, then corners by vertex, then +ve,-ve,+vn,-vn."""
    V = ((0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (3.0, 4.0), (0.0, 3.0))
    corners = ((3, (0.0, -1.0)), (4, (0.6, -0.8)))  # both faces at vertices 3 and 4 are shared
    cell = CellSpec(vertices=V, landmarks=V, exit_face=1, goal_vertex=None,
                    wall=(True, False, False, False, False), corners=corners)
    params = _params(order=2, clearance=0.05, u_max=2.0)
    sol = solve_cell(cell, params)
    rows, worst = spec_lp.evaluate(cell, params, sol.K1, sol.K2)
    families = [r.family for r in rows if r.slack is not None]
    assert families == ["face"] * 4 + ["corner"] * 2 + ["velocity"] * 4 + ["clf"]
    assert len(sol.S_b) == 10
    tight = [min(0.0, w) for r, w in zip(rows, worst) if r.slack is not None]
    assert sol.S_b == pytest.approx(tight[:-1], abs=1e-9)
    assert sol.S_l == pytest.approx(tight[-1], abs=1e-9)
    # the values differ, so a permuted order could not pass the comparison above
    assert len({round(s, 6) for s in sol.S_b}) >= 4


def test_corner_barriers_only_with_a_clearance(spec_lp):
    """lp.md: corner barriers exist "when vehicle.clearance > 0"; at 0 they add no slack."""
    V = ((0.0, 0.0), (6.0, 0.0), (6.0, 3.0), (3.0, 4.0), (0.0, 3.0))
    cell = CellSpec(vertices=V, landmarks=V, exit_face=1, goal_vertex=None,
                    wall=(True, False, False, False, False), corners=((3, (0.0, -1.0)),))
    sol = solve_cell(cell, _params(clearance=0.0))
    assert len(sol.S_b) == 4
    ref = spec_lp.vertex_lp(cell, _params(clearance=0.0))
    assert sol.objective == pytest.approx(ref.objective, abs=1e-8)


# --- (e) the K1 choice ----------------------------------------------------------------------

@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_k1_has_the_smallest_l1_norm_among_optimal_gains(order, data, spec_lp):
    """Stage 2 (lp.md, recommended): no optimal gains have a smaller sum |K1_ij| (face exits)."""
    cell, params = data.draw(lp_cases(order, goal=False))
    sol = _solve(cell, params)
    if sol is None:
        return
    best = spec_lp.vertex_lp(cell, params, fix_objective=sol.lp_objective)
    assert best.status == "optimal"
    l1 = float(np.abs(np.asarray(sol.K1)).sum())
    assert l1 <= best.l1 + 1e-6 * max(1.0, best.l1)


@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_goal_cell_law_uses_only_the_goal_landmark(order, data):
    """lp.md: the equilibrium follows the goal when the gains weigh the goal's landmark alone.

    Moving every landmark at random, the field's zero (order 2: at rest) is the moved goal.
    """
    cell, params = data.draw(lp_cases(order, goal=True))
    sol = _solve(cell, params)
    if sol is None:
        return
    g = cell.vertices[cell.goal_vertex]
    j = cell.landmarks.index(g)
    K1 = np.asarray(sol.K1).reshape(2, -1, 2)  # [row, landmark, east/north]
    others = np.delete(K1, j, axis=1)
    assert np.abs(others).max(initial=0.0) <= 1e-7 * max(1.0, np.abs(K1).max())
    moved = np.asarray(cell.landmarks) + data.draw(
        st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)),
                 min_size=len(cell.landmarks), max_size=len(cell.landmarks)))
    A = K1.sum(axis=1)  # u = sum_j K1_j (l'_j - p): zero at p* = A^-1 sum_j K1_j l'_j
    p_star = np.linalg.solve(A, np.einsum("ije,je->i", K1, moved))
    assert p_star == pytest.approx(moved[j], abs=1e-6)


# --- (f) infeasible cells -------------------------------------------------------------------

def _number_after(text: str, prefix: str) -> float:
    match = re.search(re.escape(prefix) + r"\s*([0-9.eE+-]+)", text)
    assert match, f"{prefix!r} not in {text!r}"
    return float(match.group(1).rstrip("."))


def test_long_cell_is_infeasible_for_progress_with_a_working_remedy():
    """A 40 m cell at c_v0 0.1 and max_speed 1 needs 4 m/s: "progress (CLF)", and the c_v[0] it
    suggests makes the cell feasible."""
    cell = CellSpec(vertices=_rectangle(40, 4), landmarks=_rectangle(40, 4), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    with pytest.raises(CellInfeasible) as info:
        solve_cell(cell, _params(), 7)
    e = info.value
    assert e.cell == 7 and str(e).startswith("cell 7: infeasible: progress (CLF)")
    assert "depth 40.00 m" in e.reason and "max_cell_size" in e.reason
    best = _number_after(e.reason, "at most c_v[0] =")
    assert 0.024 <= best <= 0.025  # u_max / depth = 0.025, rounded down
    assert solve_cell(cell, _params(c_v=(best,))).S_l <= 0.0


def test_clearance_wider_than_half_the_cell_is_infeasible_for_safety():
    """A 2 m wide cell with clearance 1.2 m: "safety (CBF)", at most ~1 m (half the width)."""
    cell = CellSpec(vertices=_rectangle(4, 2), landmarks=_rectangle(4, 2), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    with pytest.raises(CellInfeasible) as info:
        solve_cell(cell, _params(clearance=1.2), 3)
    reason = info.value.reason
    assert reason.startswith("safety (CBF)") and "vehicle.clearance 1.2 m" in reason
    best = _number_after(reason, "at most")
    assert 0.99 <= best <= 1.0
    solve_cell(cell, _params(clearance=best))  # the remedy works


def test_order2_without_enough_accel_to_brake_is_infeasible():
    """Order 2 braking at a wall from max_speed needs max_accel >= c1 * v_max; 0.5 < 1."""
    cell = CellSpec(vertices=_rectangle(4, 4), landmarks=_rectangle(4, 4), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    with pytest.raises(CellInfeasible) as info:
        solve_cell(cell, _params(order=2, u_max=0.5))
    reason = info.value.reason
    assert reason.startswith("safety (CBF)") and "max_accel 0.5" in reason
    assert "raise max_accel" in reason
    solve_cell(cell, _params(order=2, u_max=1.5))


def test_order2_long_cell_is_infeasible_for_progress():
    """Order 2 progress needs about max_accel >= c_v1 v_max + c_v0 depth; the message says so."""
    cell = CellSpec(vertices=_rectangle(40, 4), landmarks=_rectangle(40, 4), exit_face=1,
                    goal_vertex=None, wall=(True, False, True, True))
    with pytest.raises(CellInfeasible) as info:
        solve_cell(cell, _params(order=2, u_max=1.5, c_v=(0.05, 1.0)))
    reason = info.value.reason
    assert reason.startswith("progress (CLF)") and "max_accel" in reason
    assert "1*1 + 0.05*40.00 = 3.00 m/s^2" in reason


# --- (g) the certified wall margin ----------------------------------------------------------

def _wall_rows(rows):  # type: ignore[no-untyped-def]
    return [r for r in rows if r.wall]


@pytest.mark.parametrize("order", [1, 2])
@SETTINGS
@given(data=st.data())
def test_wall_margin_is_a_tight_bound_on_fix_errors(order, data, spec_lp):
    """With fix errors of norm <= margins.wall_m every wall/corner barrier (S = 0) still holds at
    every vertex of X; 0.1 % above it, the worst errors break one (the bound is tight)."""
    cell, params = data.draw(lp_cases(order, goal=False))
    sol = _solve(cell, params)
    if sol is None or sol.margins.wall_m is None:
        return
    eps = sol.margins.wall_m
    m = len(cell.landmarks)
    K1 = np.asarray(sol.K1).reshape(2, m, 2)
    K2 = np.asarray(sol.K2) if sol.K2 else np.zeros((2, 2))
    rows = _wall_rows(spec_lp.rows(cell, params))
    assert rows
    L = np.asarray(cell.landmarks)
    X = spec_lp.state_vertices(cell, params)
    # random errors within the margin: one direction and length per landmark
    angle = np.asarray(data.draw(st.lists(st.floats(0, 2 * math.pi), min_size=m, max_size=m)))
    length = np.asarray(data.draw(st.lists(st.floats(0, 1), min_size=m, max_size=m)))
    errors = eps * length[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    for x in X:
        u = spec_lp.control(L, sol.K1, K2, x, errors)
        for r in rows:
            assert r.f(x, u) >= -1e-8
    # the worst errors for the tightest (row, vertex), scaled 0.1 % past the margin
    worst = None
    for x in X:
        u = spec_lp.control(L, sol.K1, K2, x)
        for r in rows:
            g = np.array([r.f(x, e) for e in np.eye(2)]) - r.f(x, np.zeros(2))  # df/du
            push = np.einsum("i,ije->je", g, K1)  # df/de_j
            gain = np.linalg.norm(push, axis=1).sum()
            if gain > 0 and (worst is None or r.f(x, u) / gain < worst[0]):
                worst = (r.f(x, u) / gain, x, r, push)
    assert worst is not None
    assert eps == pytest.approx(max(0.0, worst[0]), rel=1e-6, abs=1e-8)
    _, x, r, push = worst
    norms = np.linalg.norm(push, axis=1, keepdims=True)
    bad = -(1.001 * eps + 1e-6) * np.divide(push, norms, out=np.zeros_like(push), where=norms > 0)
    assert r.f(x, spec_lp.control(L, sol.K1, K2, x, bad)) < 0


# --- found by the properties above ----------------------------------------------------------

def test_order2_goal_cell_needs_equal_velocity_rates():
    """Order 2, goal cell: at (g, v) the goal faces' barriers force u = -c_b[1] v for every v in
    the box, and then the CLF needs (c_v[1] - c_b[1]) z.v <= 0 for all v: only c_v[1] == c_b[1]
    is feasible, whatever max_accel. (lp.md does not say so; mission.md lets them differ.)"""
    sq = _rectangle(4, 4)
    cell = CellSpec(vertices=sq, landmarks=sq, exit_face=None, goal_vertex=0, wall=(True,) * 4)
    solve_cell(cell, _params(order=2, c_b=(0.5, 0.8), c_v=(0.05, 0.8), u_max=2.0))
    for c_v1 in (0.7, 0.9):
        with pytest.raises(CellInfeasible):
            solve_cell(cell, _params(order=2, c_b=(0.5, 0.8), c_v=(0.05, c_v1), u_max=100.0))


def test_order2_goal_cell_remedy_makes_it_feasible():
    """At the goal both barriers and the CLF pin K2: only c_v[1] == c_b[1] is feasible."""
    sq = _rectangle(4, 4)
    cell = CellSpec(vertices=sq, landmarks=sq, exit_face=None, goal_vertex=0, wall=(True,) * 4)
    with pytest.raises(CellInfeasible) as info:
        solve_cell(cell, _params(order=2, c_b=(0.5, 0.8), c_v=(0.05, 1.0), u_max=2.0))
    best = _number_after(info.value.reason, "set c_v[1] =")
    solve_cell(cell, _params(order=2, c_b=(0.5, 0.8), c_v=(0.05, best), u_max=2.0))


def test_tiny_nonzero_coordinates_do_not_break_the_lp(spec_lp, certificate):
    """A 20-degree sliver of a 2 m circle whose first vertex is 2e-9 m off the axis."""
    V = ((2.0, 2e-09), (1.9696155056771196, 0.3472963573034762),
         (1.8793852408877765, 0.6840402885307226))
    cell = CellSpec(vertices=V, landmarks=V, exit_face=0, goal_vertex=None,
                    wall=(False, False, True))
    params = _params(w_b=0.1, c_v=(0.25,))
    sol = solve_cell(cell, params)
    ref = spec_lp.vertex_lp(cell, params)
    assert sol.lp_objective == pytest.approx(ref.objective, rel=1e-7)
    certificate(cell, params, sol.K1, sol.K2, sol.S_b, sol.S_l)
