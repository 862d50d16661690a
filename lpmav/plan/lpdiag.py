"""Why a cell's LP is infeasible, and what to change: a few more LPs (lp.md, "What follows").

Pure: numpy in, a sentence out; only for cells that ``lpmav.plan.lp`` found infeasible.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..errors import Family
from .highs import solve
from .lp import (PROGRESS_FLOOR, CellSpec, LpParams, Robust, build_lp, centred, exit_function,
                 robust_constraints)


def diagnose(cell: CellSpec, params: LpParams) -> tuple[Family, str]:
    """Which constraint family makes the cell infeasible, and a concrete remedy."""
    z, p0 = exit_function(cell)
    depth = float(np.max((np.asarray(cell.vertices) - p0) @ z))
    limit = "max_speed" if params.order == 1 else "max_accel"
    if params.order == 2 and cell.exit_face is None and params.rates.c_v[1] != params.rates.c_b[1]:
        # at the goal h = V = 0 for every velocity in the box, so the two goal faces' barriers
        # give K2' n = -c_b[1] n and the Lyapunov constraint K2' z = -c_v[1] z, z between them
        return "goal", (f"goal (order 2): at the goal the barriers need K2 = -c_b[1] and the "
                        f"Lyapunov function K2 = -c_v[1] along the exit direction; with c_b[1] = "
                        f"{params.rates.c_b[1]:g} set c_v[1] = {params.rates.c_b[1]:g}")
    if _feasible_without_clf(cell, params):
        return "progress", _diagnose_clf(cell, params, depth)
    if params.clearance > 0:
        best = _largest(cell, params, "clearance")
        if best is not None and best >= 0:
            return "safety", (f"safety (CBF): vehicle.clearance {params.clearance:g} m is more "
                              f"than this cell allows with {limit} {params.u_max:g}; at most "
                              f"{_floor3(best)} m is feasible (narrow passage: widen it or lower "
                              "the clearance)")
    if params.order == 2:
        return "safety", (f"safety (CBF) with input limits: braking from max_speed "
                          f"{params.v_max:g} m/s with c_b = {list(params.rates.c_b)} needs more "
                          "than "
                          f"max_accel {params.u_max:g} m/s^2; lower c_b[1] or max_speed, or raise "
                          "max_accel")
    return "safety", (f"safety (CBF) with input limits: no velocity field within {limit} "
                      f"{params.u_max:g} keeps this cell's barriers; lower c_b or raise {limit}")


def _diagnose_clf(cell: CellSpec, params: LpParams, depth: float) -> str:
    cv0 = params.rates.c_v[0]
    best = _largest(cell, params, "c_v0")
    if params.order == 1:
        if best is None or best <= 0:
            return (f"progress (CLF): no exit rate c_v[0] > 0 works for this cell (depth "
                    f"{depth:.2f} m); split it or change its exit")
        text = (f"progress (CLF): c_v[0] = {cv0:g} is too fast for this cell (depth {depth:.2f} m, "
                f"max_speed {params.u_max:g} m/s); at most c_v[0] = {_floor3(best)} is feasible")
        if cv0 * depth > params.u_max:
            return text + (f"; or split this cell: depth {depth:.2f} m > max_speed/c_v[0] = "
                           f"{params.u_max / cv0:.2f} m (set map.max_cell_size)")
        # shallow enough, yet the barriers leave too little speed toward the exit (a sliver,
        # or an exit face at a sharp angle to the walls)
        return text + "; or change the cell's shape or its exit (its walls leave it too slow)"
    assert params.v_max is not None
    need = params.rates.c_v[1] * params.v_max + cv0 * depth
    text = (f"progress (CLF): order 2 needs about max_accel >= c_v[1]*max_speed + c_v[0]*depth = "
            f"{params.rates.c_v[1]:g}*{params.v_max:g} + {cv0:g}*{depth:.2f} = {need:.2f} "
            "m/s^2 here "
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
        base = params.with_rates(c_v=(0.0,) + params.rates.c_v[1:])
    elif vary == "c_v1":
        base = params.with_rates(c_v=(1e-9, 0.0))
    else:
        base = replace(params, clearance=0.0)
    rc = robust_constraints(cell, base, vary=vary)
    lp, lay = build_lp(cell, base, rc, param=True)
    lp.cost[:] = 0.0
    lp.cost[lay.rho] = -1.0  # maximise rho
    lp.col_lower[lay.rho] = 0.0
    lp.col_upper[lay.rho] = 1e6
    res = solve(lp)
    return float(res.x[lay.rho]) if res.status == "optimal" else None



# --- the progress floor (lp.md): feasible cells that make no certified progress ---------------

def no_progress(cell: CellSpec, params: LpParams, s_l: float, *, explicit: bool = True) -> str:
    """Remedies for a feasible face-exit cell whose ``S_l`` is above lp.md's progress floor,
    each computed with a few LPs: for ``weighted``, the ``w_l`` that gives progress (or the
    progress objective); for both, the largest ``c_v[0]``, the smallest ``u_max`` and the
    depth of a split that would pass the floor."""
    cell = centred(cell)
    u_max, floor = params.u_max, PROGRESS_FLOOR * params.u_max
    limit = "max_speed" if params.order == 1 else "max_accel"
    share = params.share or 1.0  # weighted: all of it
    target = -floor / share  # stage A must reach this for S_l <= share * S_l* to pass
    best = best_progress(cell, params)
    out: list[str] = []
    if best is not None and best <= -floor:
        if params.rates.objective == "weighted":
            w = _weight_for_progress(cell, params, -floor)
            if w is not None:
                out.append(f"raise controller.w_l to {_ceil3(w)}")
            out.append(f"set controller.objective: progress (this cell's best S_l is "
                       f"{best:.3g})")
        elif share < 1:
            out.append(f"raise controller.progress_share to {_ceil3(floor / -best)} (this "
                       f"cell's best S_l is {best:.3g})")
    if best is None or best > target:
        c_v0 = _largest_with_progress(cell, params, target)
        if c_v0 is not None and c_v0 > 0:
            out.append(f"lower c_v[0] to {_floor3(c_v0)} (it is {params.rates.c_v[0]:g})")
        u = _smallest_limit(cell, params, PROGRESS_FLOOR / share)
        if u is not None:
            out.append(f"raise {limit} to {_ceil3(u)} (it is {u_max:g})")
        z, p0 = exit_function(cell)
        depth = float(np.max((np.asarray(cell.vertices) - p0) @ z))
        d = _split_depth(cell, params, target, depth)
        if d is None:
            out.append("change the cell's shape or its exit: even a thin slice of it at the "
                       "exit makes no progress (its walls leave it too slow)")
        elif explicit:
            out.append(f"split it so that no piece is deeper than {d:.2f} m toward its exit "
                       f"(it is {depth:.2f} m deep)")
        else:
            out.append(f"set map.max_cell_size to about {d:.2g} m (this cell is {depth:.2f} m "
                       "deep toward its exit)")
    if not out:
        return "lower c_v, raise max_speed, or split the cell"
    return "; or ".join(out)


def best_progress(cell: CellSpec, params: LpParams) -> float | None:
    """Stage A of the progress objective: the cell's smallest S_l (S_l*), None if infeasible."""
    p = replace(params, rates=params.rates.as_progress())
    rc = robust_constraints(cell, p)
    lp, _ = build_lp(cell, p, rc)
    res = solve(lp)
    return float(res.objective) if res.status == "optimal" else None


def _s_l_column(rc: Robust, lay: object) -> int:
    is_clf = np.array([kd == "clf" for kd in rc.kind])
    return int(lay.s + rc.slack[is_clf][0])  # type: ignore[attr-defined]


def _weight_for_progress(cell: CellSpec, params: LpParams, target: float) -> float | None:
    """Smallest w_l (to 3 significant digits, w_b kept) whose weighted optimum has S_l <=
    ``target``; None if not even w_l = 1e6 gives it."""
    def s_l(w: float) -> float:
        p = params.with_rates(w_l=w)
        rc = robust_constraints(cell, p)
        lp, lay = build_lp(cell, p, rc)
        res = solve(lp)
        return float(res.x[_s_l_column(rc, lay)]) if res.status == "optimal" else 0.0

    lo, hi = params.weights[1], 1e6
    if s_l(hi) > target:
        return None
    for _ in range(40):
        if hi / lo < 1.001:
            break
        mid = math.sqrt(lo * hi)
        if s_l(mid) <= target:
            hi = mid
        else:
            lo = mid
    return hi


def _largest_with_progress(cell: CellSpec, params: LpParams, target: float) -> float | None:
    """Largest c_v[0] whose stage A reaches S_l <= ``target`` (one LP), or None."""
    base = replace(params, rates=replace(params.rates.as_progress(),
                                        c_v=(0.0,) + params.rates.c_v[1:]))
    rc = robust_constraints(cell, base, vary="c_v0")
    lp, lay = build_lp(cell, base, rc, param=True)
    lp.cost[:] = 0.0
    lp.cost[lay.rho] = -1.0  # maximise rho = c_v[0]
    lp.col_lower[lay.rho] = 0.0
    lp.col_upper[lay.rho] = 1e6
    lp.col_upper[_s_l_column(rc, lay)] = target
    res = solve(lp)
    return float(res.x[lay.rho]) if res.status == "optimal" else None


def _smallest_limit(cell: CellSpec, params: LpParams, ratio: float) -> float | None:
    """Smallest u_max (max_speed, or max_accel for order 2) whose stage A reaches S_l <= -ratio
    * u_max (one LP with u_max a variable), or None."""
    base = replace(params, rates=params.rates.as_progress(), u_max=0.0)
    rc = robust_constraints(cell, base)
    is_input = np.array([kd == "input" for kd in rc.kind])
    k1 = np.where(is_input, -1.0, 0.0)  # input rows: W.u - rho <= 0
    rc = replace(rc, k1=k1, G1=np.zeros_like(rc.G1))
    lp, lay = build_lp(cell, base, rc, param=True)
    col = _s_l_column(rc, lay)
    # one more row: S_l + ratio * rho <= 0
    lp = replace(lp, n_row=lp.n_row + 1,
                 start=np.append(lp.start, lp.start[-1] + 2).astype(lp.start.dtype),
                 index=np.append(lp.index, [col, lay.rho]).astype(lp.index.dtype),
                 value=np.append(lp.value, [1.0, ratio]),
                 row_lower=np.append(lp.row_lower, -np.inf), row_upper=np.append(lp.row_upper, 0.0))
    lp.cost[:] = 0.0
    lp.cost[lay.rho] = 1.0  # minimise rho = u_max
    lp.col_lower[lay.rho] = 0.0
    lp.col_upper[lay.rho] = 1e6
    res = solve(lp)
    return float(res.x[lay.rho]) if res.status == "optimal" else None


def _split_depth(cell: CellSpec, params: LpParams, target: float, depth: float) -> float | None:
    """Largest depth (m, to about 2 %) of the slice of the cell next to its exit whose stage A
    reaches S_l <= ``target``; None if not even a slice 5 % deep does."""
    def ok(d: float) -> bool:
        piece = truncated(cell, d)
        best = best_progress(piece, params) if piece is not None else None
        return best is not None and best <= target

    lo = 0.05 * depth
    if not ok(lo):
        return None
    hi = depth
    while hi - lo > 0.02 * depth:
        mid = (lo + hi) / 2
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def truncated(cell: CellSpec, d: float) -> CellSpec | None:
    """The part of a face-exit cell within ``d`` of its exit (``V <= d``): its new face (the
    cut) is shared with the rest, its landmarks are its own vertices."""
    assert cell.exit_face is not None
    z, p0 = exit_function(cell)
    V = [np.asarray(v, dtype=float) for v in cell.vertices]
    f = [float(z @ (v - p0)) - d for v in V]
    k = len(V)
    out: list[tuple[tuple[float, float], int]] = []  # (vertex, label of the edge leaving it)
    for j in range(k):
        a, b, fa, fb = V[j], V[(j + 1) % k], f[j], f[(j + 1) % k]
        if fa <= 0:
            out.append(((float(a[0]), float(a[1])), j))
            if fb > 0:
                q = a + (b - a) * (fa / (fa - fb))
                out.append(((float(q[0]), float(q[1])), -1))  # the cut
        elif fb <= 0:
            q = a + (b - a) * (fa / (fa - fb))
            out.append(((float(q[0]), float(q[1])), j))
    kept = [pt for n, pt in enumerate(out) if pt[0] != out[(n + 1) % len(out)][0]]
    if len(kept) < 3:
        return None
    verts = tuple(p for p, _ in kept)
    labels = [lab for _, lab in kept]
    if cell.exit_face not in labels:
        return None
    wall = tuple(cell.wall[lab] if lab >= 0 else False for lab in labels)
    old = {v: n for n, v in enumerate(cell.vertices)}
    corners = tuple((verts.index(cell.vertices[q]), m) for q, m in cell.corners
                    if cell.vertices[q] in verts and old.get(cell.vertices[q]) == q)
    return CellSpec(vertices=verts, landmarks=verts, exit_face=labels.index(cell.exit_face),
                    goal_vertex=None, wall=wall, corners=corners)


def _ceil3(x: float) -> str:
    """x rounded up to 3 significant digits."""
    if x <= 0:
        return f"{x:g}"
    scale = 10 ** (math.floor(math.log10(x)) - 2)
    return f"{math.ceil(x / scale * (1 - 1e-12)) * scale:.3g}"


def progress_limits(cell: CellSpec, params: LpParams) -> dict[str, float | None]:
    """What it takes for the cell to pass lp.md's progress floor: ``best`` its stage-A S_l*; where
    that already passes (with the share of progress mode), in weighted mode ``w_l`` the weight
    that does; else ``c_v0`` the largest c_v[0] and ``u_max`` the smallest u_max with which
    stage A passes (a goal cell: is feasible), one LP each. None where none does."""
    cell = centred(cell)
    share = params.share or 1.0  # weighted: all of it
    # a goal cell has no floor (its S_l is 0): it only has to be feasible
    ratio = PROGRESS_FLOOR / share if cell.exit_face is not None else 0.0
    out: dict[str, float | None] = {"best": None, "w_l": None}
    if cell.exit_face is not None:
        best = out["best"] = best_progress(cell, params)
        if best is not None and best <= -ratio * params.u_max:
            # the objective, not the rates, holds it back: weighted needs a larger w_l
            if params.rates.objective == "weighted":
                out["w_l"] = _weight_for_progress(cell, params, -ratio * params.u_max)
            return out
    out["c_v0"] = _largest_with_progress(cell, params, -ratio * params.u_max)
    out["u_max"] = _smallest_limit(cell, params, ratio)
    return out
