"""Why a cell's LP is infeasible, and what to change: a few more LPs (lp.md, "What follows").

Pure: numpy in, a sentence out; only for cells that ``lpmav.lp`` found infeasible.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .highs import solve
from .lp import CellSpec, LpParams, build_lp, exit_function, robust_constraints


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
    cv0 = params.c_v[0]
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
        base = replace(params, c_v=(0.0,) + params.c_v[1:])
    elif vary == "c_v1":
        base = replace(params, c_v=(1e-9, 0.0))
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

