"""Mission -> GainTable: decomposition, routing and one robust LP per cell; every failure collected."""
from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from .. import __version__
from ..errors import (CellInfeasible, Family, LpmavError, MissionError, NoProgress, PlanInfeasible,
                      SolverError)
from ..gains import (CellGains, CellMargins, Exit, FaceExit, GainTable, GoalExit, GoalObjective,
                    Params, PatrolObjective)
from ..polygon import Polygon, diameter, min_width
from .geometry import Decomposition, decompose, routable
from .lp import (CERT_TOL, PROGRESS_FLOOR, CellSolution, CellSpec, Infeasible, LpParams, Outcome,
                 centred, solve_cells)
from .lpdiag import _ceil3, _floor3, diagnose, no_progress, progress_limits
from ..mission import Goal, Mission
from .mapcheck import free_space, narrow_places
from .parallel import Pool
from .route import Routing, face_between, route

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
Stage = Callable[[str], None]
#: A face exit whose S_l is above -WEAK_PROGRESS * u_max makes little progress: the planner then
#: tries the cell's other loop-free exits and keeps the best. Above lp.md's progress floor
#: (-PROGRESS_FLOOR * u_max) an exit is unusable; a cell with no usable exit fails the plan.
WEAK_PROGRESS = 0.02
#: A cell this many times longer than wide, which HiGHS cannot solve, is called a sliver.
SLIVER_ASPECT = 100.0


@dataclass(frozen=True, slots=True)
class Timings:
    """Wall-clock seconds of each planning stage; ``highs_s`` is HiGHS's own solve time.

    ``lp_s`` is the wall time of all the LPs. Within it, ``build_s`` (rows and matrices, one
    numpy pass per cell shape), ``solve_s`` (the HiGHS calls of each cell, ``highs_s`` included)
    and ``check_s`` (certificates, slacks and margins) are summed over every process when
    ``jobs > 1``, like ``highs_s``. ``passes``: plans made (refinement; the table is the
    last's), ``earlier_passes_s`` the time before the last; ``cell_lps``: cells' LPs solved in
    all passes, ``cell_lps_reused``: answers a pass took from an earlier one instead (the same
    cell, exit and parameters).
    """

    decompose_s: float
    route_s: float
    lp_s: float
    highs_s: float
    worst_cell_s: float
    worst_cell: int
    build_s: float = 0.0
    solve_s: float = 0.0
    check_s: float = 0.0
    jobs: int = 1
    passes: int = 1
    earlier_passes_s: float = 0.0
    cell_lps: int = 0
    cell_lps_reused: int = 0


@dataclass(frozen=True, slots=True)
class PlanResult:
    """The table and what produced it. ``notes``: what the planner did on its own (refinement
    passes), for the user to read."""

    table: GainTable
    decomposition: Decomposition
    routing: Routing
    timings: Timings
    warnings: tuple[str, ...]
    notes: tuple[str, ...] = ()


def lp_params(mission: Mission) -> LpParams:
    """The LP parameters of a mission (lp.md: u_max is max_speed for order 1, max_accel for 2)."""
    v = mission.vehicle
    u_max = v.max_speed if v.order == 1 else v.max_accel
    assert u_max is not None
    return LpParams(order=v.order, rates=mission.controller, u_max=u_max,
                    v_max=v.max_speed if v.order == 2 else None, clearance=v.clearance)


def cell_specs(dec: Decomposition, routing: Routing) -> list[CellSpec]:
    """One LP input per cell: its landmarks (its vertices), exit, walls and corners."""
    specs = []
    for i, cell in enumerate(dec.cells):
        exit_ = routing.exits[i]
        specs.append(CellSpec(
            vertices=cell,
            landmarks=tuple(dec.landmarks[k] for k in dec.landmark_ids[i]),
            exit_face=exit_.face if isinstance(exit_, FaceExit) else None,
            goal_vertex=cell.index(exit_.goal) if isinstance(exit_, GoalExit) else None,
            wall=tuple(n is None for n in dec.neighbors[i]),
            corners=dec.corners[i]))
    return specs


#: Auto cells too large to be feasible are re-planned this many times, each time with a
#: max_cell_size of REFINE_FACTOR times the largest failing cell's diameter.
REFINE_ROUNDS = 4
REFINE_FACTOR = 0.7


@dataclass(slots=True)
class _Memo:
    """What one ``plan`` call has computed, for its later passes (refinement, re-routing,
    re-splitting) to take instead of computing it again: each cell size's layer and triangles
    (``geometry.decompose``'s memo) and each cell's LP outcome, diagnosed, by its LP input and
    parameters. The same input gives the same answer: each cell's LP is built and solved alone,
    in a HiGHS model that keeps nothing from the cell before (``lp.solve_cells``), so a cell
    met again, with the same shape, landmarks, walls, corners and exit, is not solved again.
    ``solved``/``reused``: cells' LPs solved and answers taken from here."""

    meshes: dict[Any, Any] = field(default_factory=dict)
    outcomes: dict[tuple[CellSpec, LpParams], Outcome] = field(default_factory=dict)
    #: each pass's outcome by its mission and cells (see ``_plan_once``)
    passes: dict[Any, Any] = field(default_factory=dict)
    solved: int = 0
    reused: int = 0


#: With ``jobs > 1``, maps of at least this many cells solve their LPs in several processes
#: (below it, starting a process costs more than it saves).
PARALLEL_MIN_CELLS = 1500


def plan(mission: Mission, *, progress: Progress | None = None, jobs: int = 1,
         stage: Stage | None = None) -> PlanResult:
    """Plan a checked mission. Raises PlanInfeasible listing every cell that is infeasible or
    makes no certified progress (ids of the final decomposition).

    With ``cells: auto``, cells that cannot be made feasible (or make no progress) for their
    size are refined: the mission is re-planned with a smaller ``max_cell_size`` (at most
    REFINE_ROUNDS times), and a note says so (``PlanResult.notes``, ``PlanInfeasible.notes``).
    ``jobs > 1`` solves the LPs of a large map in that many processes (the results are the
    same). ``stage(name)`` is told when decomposition, routing and the LPs start.
    """
    with Pool(jobs) as pool:
        return _resplit(mission, progress, pool, stage, _Memo())


# --- re-splitting auto cells that fail (issue 14) -------------------------------------------

#: Auto cells whose LP fails are re-split (their pieces left unmerged) at most this many times.
RESPLIT_ROUNDS = 3


def _resplit(mission: Mission, progress: Progress | None, pool: Pool,
             stage: Stage | None, memo: _Memo) -> PlanResult:
    """``_refined``, and where auto cells still fail, again with those cells' pieces unmerged
    (smaller cells, more exits to choose from), keeping the regions of earlier rounds."""
    unmerged: list[Polygon] = []
    notes: list[str] = []
    started = time.perf_counter()
    for round_ in range(RESPLIT_ROUNDS + 1):
        failed: list[Polygon] = []
        try:
            result = _refined(mission, progress, pool, stage, unmerged, failed, started, memo)
        except PlanInfeasible as e:
            if round_ == RESPLIT_ROUNDS or mission.cells is not None or not failed:
                e.notes = tuple(notes) + e.notes
                narrow = narrow_places(free_space(mission.boundary, mission.obstacles), mission.vehicle.clearance,
                                       cells=failed)
                if narrow:  # where the promise does not hold, say where, in metres
                    text = "; ".join(p.text(mission.vehicle.clearance) for p in narrow[:6])
                    more = f" (and {len(narrow) - 6} more)" if len(narrow) > 6 else ""
                    e.summary = f"narrow places: {text}{more}" + (
                        "\n" + e.summary if e.summary else "")
                raise
            notes.append(f"re-split {len(failed)} auto cell(s) that failed their LP "
                         "(their pieces left unmerged) and re-planned")
            unmerged += failed
            continue
        return replace(result, notes=tuple(notes) + result.notes)
    raise AssertionError("unreachable: the last round raises or returns")


#: A failing cell tries at most this many exits toward neighbours that are not closer.
REROUTE_TRIES = 6


def _reroute(specs: list[CellSpec], params: LpParams, dec: Decomposition, routing: Routing,
             outcomes: list[CellSolution | CellInfeasible], exits: list[Exit], pool: Pool,
             timing: dict[str, float], memo: _Memo
             ) -> tuple[list[CellSolution | CellInfeasible], list[Exit]]:
    """A cell that fails on every exit toward a closer neighbour tries the others, nearest to
    the goal first: an exit into cell n keeps the routing loop-free as long as the exits from n
    on do not come back to the cell (followed with the exits as they are now). The cells that
    exit into it are unaffected: they only need it to reach the goal, which it still does."""
    floor = -PROGRESS_FLOOR * params.u_max
    out, exits = list(outcomes), list(exits)
    for i, o in enumerate(outcomes):
        if not isinstance(o, CellInfeasible) or not isinstance(exits[i], FaceExit):
            continue
        if routing.distance and routing.distance[i] == 0.0:
            continue  # on a patrol cycle: its exit is the cycle's
        tried = 0
        for n in sorted({n for n in dec.neighbors[i] if n is not None},
                        key=lambda n: (routing.distance[n] if routing.distance else 0.0, n)):
            if n == exits[i].next or tried >= REROUTE_TRIES:  # type: ignore[union-attr]
                continue
            j, seen = n, set()
            while isinstance(exits[j], FaceExit) and j != i and j not in seen:
                seen.add(j)
                j = exits[j].next  # type: ignore[union-attr]
            if j == i or j in seen:
                continue
            face = face_between(dec, i, n)
            assert face is not None
            tried += 1
            (sol,) = _solve([replace(specs[i], exit_face=face)], params, [i], pool, None, timing,
                            memo)
            if isinstance(sol, CellSolution) and sol.violation <= CERT_TOL and sol.S_l <= floor:
                out[i], exits[i] = sol, FaceExit(face, n)
                log.info("cell %d: re-routed through face %d to cell %d", i, face, n)
                break
    return out, exits


def _refined(mission: Mission, progress: Progress | None, pool: Pool, stage: Stage | None,
             unmerged: list[Polygon], failed: list[Polygon] | None,
             started: float, memo: _Memo) -> PlanResult:
    notes: list[str] = []
    previous: Mission | None = None
    for round_ in range(REFINE_ROUNDS + 1):
        pass_started = time.perf_counter()
        try:
            result = _plan_once(mission, progress, pool, memo, stage,
                                refine=round_ < REFINE_ROUNDS, unmerged=unmerged,
                                failed=failed)
        except MissionError as e:
            if previous is None or mission.cells is not None:
                raise
            # the smaller cells could not be made (the layer's edges would not triangulate):
            # the failures of the last size that could are the answer
            notes.append(f"cells <= {mission.max_cell_size:.2g} m could not be made ({e.problem}); "
                         "the failures below are those of the previous size")
            mission, previous = previous, None
            try:
                result = _plan_once(mission, progress, pool, memo, stage, refine=False,
                                    unmerged=unmerged, failed=failed)
            except PlanInfeasible as failure:
                failure.notes = tuple(notes) + failure.notes
                raise
            return replace(result, notes=tuple(notes) + result.notes)
        except _Refine as r:
            previous = mission
            ids = ", ".join(map(str, r.cells[:8])) + (", ..." if len(r.cells) > 8 else "")
            at = (f"{mission.max_cell_size:.2g} m" if mission.max_cell_size is not None
                  else "the map's own cell sizes")
            hint = ("; a larger controller.w_l may give them progress at their size"
                    if "progress" in r.why and mission.controller.objective == "weighted"
                    else "")
            notes.append(f"re-planned with cells <= {r.size:.2g} m: {len(r.cells)} of "
                         f"{r.n_cells} cells ({ids}) {r.why} at {at}{hint}")
            mission = replace(mission, max_cell_size=r.size)
            continue
        except PlanInfeasible as e:
            e.notes = tuple(notes) + e.notes
            raise
        t = replace(result.timings, passes=round_ + 1,
                    earlier_passes_s=pass_started - started, cell_lps=memo.solved,
                    cell_lps_reused=memo.reused)
        return replace(result, timings=t, notes=tuple(notes) + result.notes)
    raise AssertionError("unreachable: the last pass does not refine")


def _route(mission: Mission, dec: Decomposition) -> Routing:
    """Routing on the faces an exit can use (``geometry.routable``); where hiding the others
    cuts a cell off, routing on every face (that cell then fails its LP and says why)."""
    try:
        return route(mission, routable(dec))
    except MissionError:
        return route(mission, dec)


class _Refine(Exception):
    """Auto cells too large: plan again with ``size``."""

    def __init__(self, size: float, cells: tuple[int, ...], n_cells: int, why: str) -> None:
        super().__init__(size)
        self.size, self.cells, self.n_cells, self.why = size, cells, n_cells, why


def _plan_once(mission: Mission, progress: Progress | None, pool: Pool, memo: _Memo,
               stage: Stage | None = None, *, refine: bool = True,
               unmerged: list[Polygon] | None = None,
               failed: list[Polygon] | None = None) -> PlanResult:
    """One plan. ``unmerged``: regions where auto cells are left unmerged; ``failed``, when
    given, receives the polygons of the cells that fail before PlanInfeasible is raised."""
    t0 = time.perf_counter()
    if stage is not None:
        stage("decomposing")
    dec = decompose(mission, unmerged=unmerged or (), memo=memo.meshes)
    t1 = time.perf_counter()
    # the rest of the pass depends on nothing but these: a re-split round whose unmerged
    # regions leave every cell as it was (the failing cells cannot be split further) meets
    # a pass it has made before, and its outcome is that pass's
    key = (mission, refine, dec.cells, dec.no_exit)
    seen = memo.passes.get(key)
    if seen is None:
        try:
            result = _pass(mission, dec, progress, pool, memo, stage, refine, t0, t1)
        except _Refine as r:
            memo.passes[key] = r
            raise
        except PlanInfeasible as e:  # kept as raised (the callers add notes to e)
            memo.passes[key] = (e.cells, e.n_cells, e.layout, e.summary)
            if failed is not None:
                failed.extend(dec.cells[f.cell] for f in e.cells)
            raise
        memo.passes[key] = result
        return result
    if isinstance(seen, PlanResult):
        return seen
    if isinstance(seen, _Refine):
        raise _Refine(seen.size, seen.cells, seen.n_cells, seen.why)
    cells, n_cells, layout, summary = seen
    if failed is not None:
        failed.extend(dec.cells[f.cell] for f in cells)
    raise PlanInfeasible(cells, n_cells=n_cells, layout=layout, summary=summary)


def _pass(mission: Mission, dec: Decomposition, progress: Progress | None, pool: Pool,
          memo: _Memo, stage: Stage | None, refine: bool, t0: float, t1: float) -> PlanResult:
    """``_plan_once`` after the decomposition: routing, the LPs, the failures."""
    if stage is not None:
        stage("routing")
    routing = _route(mission, dec)
    t2 = time.perf_counter()
    params = lp_params(mission)
    specs = cell_specs(dec, routing)
    timing: dict[str, float] = {}
    if stage is not None:
        stage("solving")
    outcomes, exits = _solve_exits(specs, params, dec, routing, pool, progress, timing, memo,
                                   explicit=mission.cells is not None)
    outcomes, exits = _reroute(specs, params, dec, routing, outcomes, exits, pool, timing, memo)
    failures = [o for o in outcomes if isinstance(o, CellInfeasible)]
    if failures:
        floor = max(4 * mission.vehicle.clearance, 0.5)
        # smaller cells help progress (depth * c_v <= u_max), not a clearance too wide for a
        # passage
        if refine and mission.cells is None and all(
                f.family == "progress" for f in failures):
            size = REFINE_FACTOR * max(diameter(dec.cells[f.cell]) for f in failures)
            if mission.max_cell_size is not None:
                size = min(size, REFINE_FACTOR * mission.max_cell_size)
            if size >= floor:
                why = ("infeasible" if not any(isinstance(f, NoProgress) for f in failures)
                       else "without progress" if all(isinstance(f, NoProgress)
                                                     for f in failures)
                       else "infeasible or without progress")
                raise _Refine(size, tuple(f.cell for f in failures), len(dec.cells), why)
        raise PlanInfeasible(tuple(failures), n_cells=len(dec.cells),
                             layout=_layout(mission, dec, routing, exits),
                             summary=_summary(mission, params, dec, specs, exits, failures))
    solutions = [o for o in outcomes if isinstance(o, CellSolution)]
    routing = Routing(tuple(exits), routing.cycle, routing.goal, routing.distance)
    table = _table(mission, dec, routing, solutions)
    t3 = time.perf_counter()
    worst = max(range(len(solutions)), key=lambda i: solutions[i].solve_s)
    timings = Timings(decompose_s=t1 - t0, route_s=t2 - t1, lp_s=t3 - t2,
                      highs_s=sum(s.highs_s for s in solutions),
                      worst_cell_s=solutions[worst].solve_s, worst_cell=worst,
                      build_s=timing.get("build", 0.0), solve_s=timing.get("solve", 0.0),
                      check_s=timing.get("check", 0.0),
                      jobs=pool.jobs if pool.used else 1)
    return PlanResult(table, dec, routing, timings, tuple(_warnings(mission, dec, routing)))


def _solve_exits(specs: list[CellSpec], params: LpParams, dec: Decomposition, routing: Routing,
                 pool: Pool, progress: Progress | None, timing: dict[str, float], memo: _Memo, *,
                 explicit: bool = True
                 ) -> tuple[list[CellSolution | CellInfeasible], list[Exit]]:
    """Every cell's LP for its routed exit; a cell whose exit is infeasible or weak tries its
    other loop-free exits, best route first, in rounds of one more exit per cell.

    A cell HiGHS cannot solve reliably (an undecided status, or gains that fail their
    certificate) on any exit is reported like an infeasible one, with its shape: in practice
    it is a sliver (see ``_unsolvable``). A face-exit cell whose best exit is above lp.md's
    progress floor gives NoProgress with a remedy (``lpdiag.no_progress``).
    """
    n = len(specs)
    best: list[tuple[CellSolution, Exit] | None] = [None] * n
    first: list[CellInfeasible | None] = [None] * n
    others: dict[int, list[FaceExit]] = {}
    todo: list[tuple[int, Exit]] = [(i, routing.exits[i]) for i in range(n)]
    for round_ in range(n + 1):
        if not todo:
            break
        cells = [replace(specs[i], exit_face=e.face)
                 if isinstance(e, FaceExit) and e.face != specs[i].exit_face else specs[i]
                 for i, e in todo]
        ids = [i for i, _ in todo]
        outcomes = _solve(cells, params, ids, pool, progress if round_ == 0 else None, timing,
                          memo)
        again: list[tuple[int, Exit]] = []
        for (i, exit_), o in zip(todo, outcomes):
            if isinstance(o, CellSolution) and o.violation > CERT_TOL:
                o = SolverError(i, "certificate", f"gains that violate a constraint by "
                                f"{o.violation:.3g}")
            if isinstance(o, SolverError):
                o = _unsolvable(specs[i], o)
            if isinstance(o, CellInfeasible):
                first[i] = first[i] or o
            else:
                assert isinstance(o, CellSolution)
                if best[i] is None or o.S_l < best[i][0].S_l:  # type: ignore[index]
                    best[i] = (o, exit_)
                if not isinstance(exit_, FaceExit) or o.S_l < -WEAK_PROGRESS * params.u_max:
                    continue
            if i not in others:
                others[i] = routing.alternatives(dec, i)
            if others[i]:
                again.append((i, others[i].pop(0)))
        todo = again
    out: list[CellSolution | CellInfeasible] = []
    exits = list(routing.exits)
    floor = -PROGRESS_FLOOR * params.u_max
    stuck = 0
    for i in range(n):
        found = best[i]
        if found is None:
            failed = first[i]
            assert failed is not None
            out.append(failed)
            continue
        if isinstance(found[1], FaceExit) and found[0].S_l > floor:
            stuck += 1
            out.append(_no_progress(specs[i], params, i, found, routing, explicit,
                                    remedy=stuck <= DETAILED_FAILURES))
            exits[i] = found[1]
            continue
        out.append(found[0])
        exits[i] = found[1]
        if found[1] != routing.exits[i]:
            log.info("cell %d: exit through face %s instead (the routed exit was %s)", i,
                     getattr(found[1], "face", "?"), "infeasible" if first[i] else "weak")
    return out, exits


#: Failing cells whose remedies are computed one by one (a few dozen LPs each) and printed in
#: full; the others are summarised (``_summary``).
DETAILED_FAILURES = 12


def _no_progress(spec: CellSpec, params: LpParams, i: int, found: tuple[CellSolution, Exit],
                 routing: Routing, explicit: bool, *, remedy: bool = True) -> NoProgress:
    """lp.md's progress floor failed on every exit of cell i: what, and the remedy."""
    sol, exit_ = found
    assert isinstance(exit_, FaceExit)
    cell = replace(spec, exit_face=exit_.face)
    on_loop = i in routing.cycle
    where = (f"on the patrol loop cannot make progress to cell {exit_.next}" if on_loop
             else f"cannot make progress to its exit (face {exit_.face}, to cell {exit_.next})")
    tried = "" if on_loop else " on any loop-free exit"
    text = (no_progress(cell, params, sol.S_l, explicit=explicit) if remedy
            else "lower c_v, raise max_speed, or split the cell (see the remedies above)")
    return NoProgress(i, f"{where}: S_l = {sol.S_l:.3g} is above the progress floor "
                      f"{-PROGRESS_FLOOR * params.u_max:.3g} ({PROGRESS_FLOOR:g} * u_max){tried}; "
                      f"{text}")


def _summary(mission: Mission, params: LpParams, dec: Decomposition, specs: list[CellSpec],
             exits: list[Exit], failures: list[CellInfeasible]) -> str:
    """One remedy for every failing cell at once, where the failures are all about progress:
    the c_v[0] and the max_speed (max_accel) with which every one of them passes lp.md's
    progress floor (two LPs a cell); and why auto cells were not refined further."""
    if not all(f.family == "progress" for f in failures):
        return ""
    c_v0: list[float] = []
    u_max: list[float] = []
    w_l: list[float] = []
    neither: list[int] = []
    for f in failures:
        e = exits[f.cell]
        spec = replace(specs[f.cell], exit_face=e.face) if isinstance(e, FaceExit) else specs[f.cell]
        limits = progress_limits(spec, params)
        if limits.get("w_l") is not None:
            w_l.append(limits["w_l"])  # type: ignore[arg-type]
            continue
        if limits.get("c_v0") is not None and limits["c_v0"] > 0:  # type: ignore[operator]
            c_v0.append(limits["c_v0"])  # type: ignore[arg-type]
        if limits.get("u_max") is not None:
            u_max.append(limits["u_max"])  # type: ignore[arg-type]
        if (limits.get("c_v0") is None or limits["c_v0"] <= 0) and limits.get("u_max") is None:  # type: ignore[operator]
            neither.append(f.cell)
    limit = "max_speed" if params.order == 1 else "max_accel"
    n = len(failures)
    parts = []
    if w_l:
        who = "all" if len(w_l) == n else f"{len(w_l)} of the"
        parts.append(f"{who} {n} failing cells pass with controller.w_l >= "
                     f"{_ceil3(max(w_l))} (it is {params.weights[1]:g}), or with "
                     "objective: progress")
    if c_v0 and min(c_v0) < params.rates.c_v[0]:
        who = "all" if len(c_v0) == n else f"{len(c_v0)} of the"
        parts.append(f"{who} {n} failing cells pass with c_v[0] <= "
                     f"{_floor3(min(c_v0))} (it is {params.rates.c_v[0]:g})")
    if u_max and max(u_max) > params.u_max:
        who = "all" if len(u_max) == n else f"{len(u_max)} of the"
        parts.append(f"{who} {n} pass with {limit} >= {_ceil3(max(u_max))} "
                     f"(it is {params.u_max:g})")
    if neither:
        ids = ", ".join(map(str, neither[:10])) + (", ..." if len(neither) > 10 else "")
        parts.append(f"{len(neither)} (cells {ids}) pass with neither: their walls leave them "
                     "too slow toward their exits (smaller cells or another shape)")
    text = "; ".join(parts)
    if mission.cells is None:
        smallest = max(4 * mission.vehicle.clearance, 0.5)
        text += ("; " if text else "") + (
            f"auto cells are not refined below {smallest:.2g} m (4 x vehicle.clearance, at "
            "least 0.5 m)")
    return text


def _unsolvable(cell: CellSpec, error: SolverError) -> CellInfeasible:
    """A numerical failure, as the cell's diagnosis: what HiGHS did, the cell's shape, a remedy."""
    width, length = min_width(cell.vertices), diameter(cell.vertices)
    shape = f"{width:.3g} m wide and {length:.3g} m long"
    if width > 0 and length / width > SLIVER_ASPECT:
        return CellInfeasible(error.cell, f"numerically unsolvable (LP {error.stage}: HiGHS "
                              f"returned {error.status}): the cell is a sliver, {shape}; widen "
                              "that part of the free space, wall it off, or give explicit cells",
                              family="numerics")
    return CellInfeasible(error.cell, f"numerically unsolvable (LP {error.stage}: HiGHS returned "
                          f"{error.status}; the cell is {shape}); please report it with the "
                          "mission", family="numerics")


def _solve(cells: list[CellSpec], params: LpParams, ids: list[int], pool: Pool,
           progress: Progress | None, timing: dict[str, float], memo: _Memo) -> list[Outcome]:
    """Each cell's outcome (diagnosed), from ``memo`` where an earlier pass solved the same LP;
    the others are solved (in ``pool`` when they are many) and kept there."""
    total = len(cells)
    keys = [(c, params) for c in cells]
    todo: dict[tuple[CellSpec, LpParams], int] = {}
    for k, key in enumerate(keys):
        if key not in memo.outcomes and key not in todo:
            todo[key] = k
    new = list(todo.values())
    known = total - len(new)
    memo.solved += len(new)
    memo.reused += known
    if progress is not None and known:
        progress(known, total)
    report = (lambda k: progress(known + k, total)) if progress is not None and new else None
    fresh: dict[tuple[CellSpec, LpParams], Outcome] = {}
    if new:
        batch, batch_ids = [cells[k] for k in new], [ids[k] for k in new]
        if pool.jobs > 1 and len(new) >= PARALLEL_MIN_CELLS:
            pool.used = True
            outcomes = pool.solve(batch, params, batch_ids, progress=report, timing=timing)
        else:
            outcomes = solve_cells(batch, params, batch_ids, progress=report, timing=timing)
        fresh = dict(zip(todo, _diagnosed(batch, params, outcomes)))
        for key, o in fresh.items():
            memo.outcomes[key] = o
    return [_as_cell(fresh[key] if key in fresh else memo.outcomes[key], i)
            for key, i in zip(keys, ids)]


def _as_cell(outcome: Outcome, i: int) -> Outcome:
    """A remembered outcome as cell i's (the failures name their cell)."""
    if isinstance(outcome, CellSolution) or getattr(outcome, "cell", i) == i:
        return outcome
    if type(outcome) is CellInfeasible:
        return CellInfeasible(i, outcome.reason, family=outcome.family)
    if type(outcome) is SolverError:
        return SolverError(i, outcome.stage, outcome.status)
    raise AssertionError(f"unexpected LP outcome {outcome!r}")


def _diagnosed(cells: list[CellSpec], params: LpParams, outcomes: list[Outcome]) -> list[Outcome]:
    """Each Infeasible outcome as CellInfeasible saying why (a few more LPs, only for those)."""
    return [_infeasible(o.cell, *diagnose(centred(c), params)) if isinstance(o, Infeasible)
            else o for c, o in zip(cells, outcomes)]


def _infeasible(cell: int, family: Family, reason: str) -> CellInfeasible:
    return CellInfeasible(cell, reason, family=family)


def solve_cell(cell: CellSpec, params: LpParams, cell_id: int = 0) -> CellSolution:
    """Optimal gains of one cell (both stages). Raises CellInfeasible with a diagnosis."""
    (result,) = _diagnosed([cell], params, solve_cells([cell], params, [cell_id]))
    if isinstance(result, LpmavError):
        raise result
    assert isinstance(result, CellSolution)
    return result


def _table(mission: Mission, dec: Decomposition, routing: Routing,
           solutions: list[CellSolution]) -> GainTable:
    v = mission.vehicle
    cells = []
    for i, sol in enumerate(solutions):
        m = sol.margins
        cells.append(CellGains(
            id=i, vertices=dec.cells[i],
            neighbors=tuple((f, n) for f, n in enumerate(dec.neighbors[i]) if n is not None),
            exit=routing.exits[i], landmark_ids=dec.landmark_ids[i], K1=sol.K1, K2=sol.K2,
            S_b=sol.S_b, S_l=sol.S_l, objective=sol.objective,
            margins=CellMargins(m.wall_m, m.progress_m, m.exit_time_s), depth_m=sol.depth_m,
            corners=dec.corners[i] if v.clearance > 0 else (),  # lp.md: only with a clearance
            lp_objective=sol.lp_objective, solve_s=sol.solve_s,
            progress_best=sol.progress_best))
    return _table_of(mission, dec, routing, tuple(cells))


def _table_of(mission: Mission, dec: Decomposition, routing: Routing,
              cells: tuple[CellGains, ...]) -> GainTable:
    v, c = mission.vehicle, mission.controller
    params = lp_params(mission)
    objective = (GoalObjective(routing.goal) if routing.goal is not None
                 else PatrolObjective(routing.cycle))
    return GainTable(
        mission=mission.name, frame="enu", order=v.order,
        params=Params(rates=c, u_max=params.u_max, v_max=params.v_max, altitude=v.altitude,
                      clearance=v.clearance),
        objective=objective, landmarks=dec.landmarks, cells=cells,
        lpmav_version=__version__)


def _layout(mission: Mission, dec: Decomposition, routing: Routing,
            exits: list[Exit]) -> GainTable:
    """A failed plan's cells, exits and objective as a table with zero gains: for drawing only
    (the CLI's --plot on exit status 3), never written."""
    cells = []
    for i, cell in enumerate(dec.cells):
        m = len(dec.landmark_ids[i])
        cells.append(CellGains(
            id=i, vertices=cell,
            neighbors=tuple((f, n) for f, n in enumerate(dec.neighbors[i]) if n is not None),
            exit=exits[i], landmark_ids=dec.landmark_ids[i], K1=((0.0,) * (2 * m),) * 2,
            K2=((0.0, 0.0), (0.0, 0.0)) if mission.vehicle.order == 2 else (), S_b=(),
            S_l=0.0, objective=0.0))
    return _table_of(mission, dec, routing, tuple(cells))


def _warnings(mission: Mission, dec: Decomposition, routing: Routing) -> list[str]:
    out = []
    if mission.vehicle.clearance == 0:
        out.append("vehicle.clearance is 0: optimal gains may graze walls; set it to the "
                   "vehicle's radius plus a margin")
    if isinstance(mission.objective, Goal) and routing.goal is not None:
        for i, cell in enumerate(dec.cells):
            if routing.goal in cell:
                k = cell.index(routing.goal)
                u, g, w = cell[k - 1], cell[k], cell[(k + 1) % len(cell)]
                cross = (g[0] - u[0]) * (w[1] - g[1]) - (g[1] - u[1]) * (w[0] - g[0])
                if abs(cross) < 1e-12 * max(1.0, abs(g[0]) + abs(g[1])) ** 2:
                    out.append(f"cell {i}: the goal is a straight (180 degree) vertex: this cell "
                               "converges to its face, not to the goal point; split the cell at "
                               "the goal")
    return out


def export_cells(mission: Mission, dec: Decomposition) -> dict[str, Any]:
    """The planned cells as an explicit-cell mission: a template for a deformed world."""
    objective: dict[str, Any]
    if isinstance(mission.objective, Goal):
        objective = {"goal": list(mission.objective.point)}
    else:
        objective = {"patrol_cells": list(route(mission, dec).cycle)}
    v, c = mission.vehicle, mission.controller
    vehicle: dict[str, Any] = {"order": v.order, "max_speed": v.max_speed}
    if v.max_accel is not None:
        vehicle["max_accel"] = v.max_accel
    vehicle.update(altitude=v.altitude, clearance=v.clearance)
    return {
        "lpmav": 1, "name": mission.name, "frame": "enu",
        "map": {"boundary": [list(p) for p in mission.boundary],
                "obstacles": [[list(p) for p in o] for o in mission.obstacles],
                "cells": [[list(p) for p in cell] for cell in dec.numbered]},
        "objective": objective, "vehicle": vehicle,
        "controller": {"c_b": list(c.c_b), "c_v": list(c.c_v), "c_dyn": c.c_dyn,
                       "objective": c.objective,
                       **({"w_b": c.w_b, "w_l": c.w_l} if c.objective == "weighted"
                          else {"progress_share": c.progress_share})},
    }
