"""Closed-loop simulation of ``lpmav.Controller`` in a nominal or deformed world, judged by geometry.

The vehicle is the paper's ideal integrator (order 1: velocity = command; order 2: acceleration =
command), integrated exactly over each control period (zero-order hold); order 1 optionally
with a first-order velocity lag, ``dv/dt = (command - v) / lag_s``, as real autopilots fly. Fixes are the world's
landmarks minus the true position, for the landmarks of the true cell and its neighbours (what a
camera would see), with optional Gaussian noise. The judge works on the world's geometry only:
the free space is the union of the world's cells, and a run fails if it ever leaves it, or
re-enters the clearance band once clear of it (lp.md: tolerance 1e-6 m).
"""
from __future__ import annotations

import copy
import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import shapely

from ..onboard.control import GOAL_TOLERANCE_M, Command, Controller, ControllerConfig
from ..onboard.laps import LapCounter
from ..errors import MissionError
from ..freespace import cells_union
from ..gains import GainTable, GoalObjective, PatrolObjective
from ..plan.geometry import Decomposition, build, outward_normal
from ..mission import Mission
from ..polygon import Point, Polygon, centroid, signed_area

#: Judge tolerance (m): lp.md.
WALL_TOL_M = 1e-6
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True, slots=True)
class World:
    """What the vehicle really flies in: landmark positions by table id and the cells (ccw)."""

    landmarks: tuple[Point, ...]
    cells: tuple[Polygon, ...]
    goal: Point | None
    name: str = "nominal"


@dataclass(frozen=True, slots=True)
class Run:
    """One simulated flight. Arrays: ``t`` (s), ``p`` and ``v`` (ENU m, m/s), one row per step."""

    start: Point
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    cells: tuple[int | None, ...]
    commands: tuple[Command, ...]
    fixes: tuple[dict[int, tuple[float, float]], ...]
    outcome: str  # "goal", "lap", "timeout", "crossed a wall", "entered the clearance band", ...
    time_to_goal_s: float | None
    min_clearance_m: float

    @property
    def success(self) -> bool:
        return self.outcome in ("goal", "lap")


def nominal_world(table: GainTable) -> World:
    """The world the table was planned for."""
    goal = table.objective.point if isinstance(table.objective, GoalObjective) else None
    return World(table.landmarks, tuple(c.vertices for c in table.cells), goal)


def deformed_world(table: GainTable, world: Mission) -> World:
    """A world mission whose cells are the table's cells moved (mission.md). Raises MissionError."""
    src = world.source
    if world.cells is None:
        raise MissionError(src, "map.cells", "a world needs explicit cells: write one with "
                           "'lpmav plan MISSION --export-cells WORLD.yaml' and move its vertices")
    if len(world.cells) != len(table.cells):
        raise MissionError(src, "map.cells", f"{len(world.cells)} cells, but the gain table has "
                           f"{len(table.cells)}; make the world from 'lpmav plan --export-cells'")
    dec = build(world.cells)
    index = {p: i for i, p in enumerate(table.landmarks)}
    positions: dict[int, Point] = {}
    for i, (cell, ids) in enumerate(zip(table.cells, dec.landmark_ids)):
        if len(ids) != len(cell.vertices):
            raise MissionError(src, f"map.cells[{i}]", f"{len(ids)} vertices, but cell {i} of the "
                               f"gain table has {len(cell.vertices)}")
        table_ids = [index[v] for v in cell.vertices]
        for k, (w_id, t_id) in enumerate(zip(ids, table_ids)):
            if positions.setdefault(t_id, dec.landmarks[w_id]) != dec.landmarks[w_id]:
                raise MissionError(src, f"map.cells[{i}][{k}]", f"landmark {t_id} is at two "
                                   "places in this world: keep the cells' shared vertices shared")
    if len(positions) != len(table.landmarks):
        raise MissionError(src, "map.cells", "the world's cells do not match the gain table's "
                           "landmarks; make the world from 'lpmav plan --export-cells'")
    landmarks = tuple(positions[i] for i in range(len(table.landmarks)))
    cells = tuple(tuple(landmarks[index[v]] for v in cell.vertices) for cell in table.cells)
    goal = None
    if isinstance(table.objective, GoalObjective):
        goal = landmarks[index[table.objective.point]]
    return World(landmarks, cells, goal, name=world.name)


#: Starts keep this much more than the clearance from every wall (m).
START_MARGIN_M = 0.02


def default_starts(world: World, clearance: float, count: int | None = None,
                   seed: int = 0) -> list[Point]:
    """Start points in every cell, clear of the clearance band where the cell allows it, and in
    the cell's certified safe set (lp.md: every barrier of the cell ``h >= 0``).

    Without ``count``: each cell's centroid and the points halfway from it to each vertex.
    With ``count``: about that many in all, spread by area, at least one per cell (seeded).
    Candidates within ``clearance + START_MARGIN_M`` of a wall, or less than ``START_MARGIN_M``
    inside one of the cell's barriers, are dropped: a point clear of the walls but outside its
    cell's safe set (a wall face's line running on past the end of a short wall piece) is where
    the certificate promises nothing. A cell left without one gets a point of its safe set clear
    of the band, and only a cell with no such point gets a start in the band (its point farthest
    from the walls): ``in_band`` finds those.
    """
    free = cells_union(world.cells)
    walls = free.boundary
    keep = clearance + START_MARGIN_M
    safe: shapely.Geometry | None = None
    dec = build(world.cells) if clearance > 0 else None
    rng = random.Random(seed)
    areas = [signed_area(c) for c in world.cells]
    total = sum(areas)
    starts: list[Point] = []
    for i, (cell, area) in enumerate(zip(world.cells, areas)):
        c = centroid(cell)
        if count is None:
            candidates = [c] + [((c[0] + v[0]) / 2, (c[1] + v[1]) / 2) for v in cell]
        else:
            n = max(1, round(count * area / total))
            candidates = [c] + [_sample(cell, rng) for _ in range(n - 1)]
        rows = _barriers(dec, i, clearance + START_MARGIN_M) if dec is not None else []
        ok = [p for p in candidates if walls.distance(shapely.Point(p)) >= keep
              and all(a * p[0] + b * p[1] <= c for a, b, c in rows)]
        if not ok:
            if safe is None:
                safe = shapely.buffer(free, -keep)
            ok = [_clear_point(cell, _clipped(safe, rows), walls)]
        starts.extend(ok)
    return starts


def _barriers(dec: Decomposition, i: int, offset: float) -> list[tuple[float, float, float]]:
    """Cell ``i``'s barriers as half-planes ``a x + b y <= c`` (lp.md: its wall faces moved in
    by ``offset``, its corner barriers at ``offset`` from their corners)."""
    cell = dec.cells[i]
    rows = []
    for k, nbr in enumerate(dec.neighbors[i]):
        if nbr is None:
            nx, ny = outward_normal(cell, k)
            rows.append((nx, ny, nx * cell[k][0] + ny * cell[k][1] - offset))
    for k, (mx, my) in dec.corners[i]:
        q = cell[k]
        rows.append((-mx, -my, -(mx * q[0] + my * q[1]) - offset))
    return rows


def _clipped(region: shapely.Geometry, rows: list[tuple[float, float, float]]) -> shapely.Geometry:
    """``region`` cut to the half-planes ``rows``."""
    x0, y0, x1, y1 = region.bounds if not region.is_empty else (0.0, 0.0, 0.0, 0.0)
    big = 2.0 * (abs(x0) + abs(y0) + abs(x1) + abs(y1)) + 1.0
    for a, b, c in rows:
        # the half-plane a x + b y <= c as a large square on its inner side of the line
        px, py = a * c, b * c  # the line's point nearest the origin (a, b is a unit normal)
        tx, ty = -b, a
        half = shapely.Polygon([(px + tx * big, py + ty * big), (px - tx * big, py - ty * big),
                                (px - tx * big - a * 2 * big, py - ty * big - b * 2 * big),
                                (px + tx * big - a * 2 * big, py + ty * big - b * 2 * big)])
        region = shapely.intersection(region, half)
    return region


def _clear_point(cell: Polygon, safe: shapely.Geometry, walls: shapely.Geometry) -> Point:
    """A point of the cell clear of the band (``safe``: the free space eroded by it), or the
    cell's point farthest from the walls when all of it is in the band."""
    poly = shapely.Polygon(cell)
    region = shapely.intersection(poly, safe)
    if not region.is_empty and region.area > 0:
        p = region.representative_point()
        return (float(p.x), float(p.y))
    # all of the cell is in the band: the farthest point from the walls among a grid of its
    # points (the band's rule judges such a start from when it first clears the band)
    xs, ys = zip(*cell)
    grid = [(x0 + (x1 - x0) * i / 8, y0 + (y1 - y0) * j / 8)
            for x0, x1, y0, y1 in [(min(xs), max(xs), min(ys), max(ys))]
            for i in range(1, 8) for j in range(1, 8)]
    inside = [q for q in grid if poly.contains(shapely.Point(q))] or [centroid(cell)]
    return max(inside, key=lambda q: walls.distance(shapely.Point(q)))


def in_band(world: World, clearance: float, starts: Sequence[Point]) -> list[int]:
    """Indices of the starts inside the clearance band (lp.md: closer than ``clearance`` to a
    wall, tolerance 1e-6 m). The judge holds them to the band only once they have cleared it."""
    if clearance <= 0 or not starts:
        return []
    walls = cells_union(world.cells).boundary
    d = shapely.distance(walls, shapely.points(np.asarray(starts, dtype=float)))
    return [int(i) for i in np.flatnonzero(d < clearance - WALL_TOL_M)]


def _sample(cell: Polygon, rng: random.Random) -> Point:
    """A uniform random point in a convex polygon (fan triangles weighted by area)."""
    tris = [(cell[0], cell[k], cell[k + 1]) for k in range(1, len(cell) - 1)]
    weights = [abs(signed_area(t)) for t in tris]
    a, b, c = rng.choices(tris, weights)[0]
    r1, r2 = rng.random(), rng.random()
    if r1 + r2 > 1:
        r1, r2 = 1 - r1, 1 - r2
    return (a[0] + r1 * (b[0] - a[0]) + r2 * (c[0] - a[0]),
            a[1] + r1 * (b[1] - a[1]) + r2 * (c[1] - a[1]))


@dataclass(frozen=True, slots=True)
class SimOptions:
    """Control period (s), time limit (s), fix noise (m, std per axis), goal tolerance (m).

    ``lag_s``: order 1, the vehicle's velocity time constant (0: ideal, velocity = command).
    ``response_time_s``: the Controller's lag compensation (``ControllerConfig``).
    ``period_s``, ``goal_tolerance_m`` and ``response_time_s`` make the simulated Controller's
    config (``controller_config``); the simulation reads them back from the controller.
    """

    period_s: float = 0.05
    t_max_s: float = 300.0
    noise_m: float = 0.0
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    settle_s: float = 1.0
    seed: int = 0
    laps: int = 1
    lag_s: float = 0.0
    response_time_s: float = 0.0

    def controller_config(self) -> ControllerConfig:
        """The simulated Controller's settings."""
        return ControllerConfig(period_s=self.period_s, goal_tolerance_m=self.goal_tolerance_m,
                                response_time_s=self.response_time_s)


@dataclass(frozen=True, slots=True)
class _Prepared:
    """What every run on one table and world shares (built once, not once per start)."""

    controller: Controller
    visible: tuple[tuple[tuple[int, float, float], ...], ...]  # per cell: (id, east, north)
    free: shapely.Geometry
    walls: shapely.Geometry


_last: tuple[GainTable, World, ControllerConfig, _Prepared] | None = None


def _prepared(table: GainTable, world: World, options: SimOptions) -> _Prepared:
    """The shared parts for this table, world and options; the last ones are kept (by identity:
    ``simulate_many`` and ``lpmav sim`` call ``simulate`` once per start with the same objects)."""
    global _last
    key = options.controller_config()
    if _last is not None and _last[0] is table and _last[1] is world and _last[2] == key:
        return _last[3]
    ctl = Controller(table, config=key)
    L = world.landmarks
    visible = tuple(tuple((i, L[i][0], L[i][1]) for i in ids) for ids in _visibility(table))
    free = cells_union(world.cells)
    prep = _Prepared(ctl, visible, free, free.boundary)
    _last = (table, world, key, prep)
    return prep


def simulate(table: GainTable, world: World, start: Point, options: SimOptions = SimOptions(),
             *, record: bool = False) -> Run:
    """Fly one start to the end and judge it."""
    prep = _prepared(table, world, options)
    ctl = copy.copy(prep.controller)  # its own current cell; the prepared cells are shared
    ctl.reset()
    rng = random.Random(options.seed)
    uniform, sigma = rng.random, options.noise_m
    visible = prep.visible
    polys = world.cells
    dt, tolerance = ctl.config.period_s, ctl.config.goal_tolerance_m
    lag = options.lag_s if table.order == 1 else 0.0
    decay = math.exp(-dt / lag) if lag > 0 else 0.0  # exact first-order lag over one period
    give_v = ctl.uses_velocity
    p = [float(start[0]), float(start[1])]
    v = [0.0, 0.0]
    true_cell = _true_cell(polys, p, None, table)
    ts, ps, vs, cells, commands, fix_log = [0.0], [tuple(p)], [tuple(v)], [true_cell], [], []
    cycle = table.objective.cycle if isinstance(table.objective, PatrolObjective) else ()
    lap = LapCounter(cycle)
    settled_since: float | None = None
    outcome, t_goal = "timeout", None
    steps = round(options.t_max_s / dt)
    for k in range(1, steps + 1):
        seen = visible[true_cell] if true_cell is not None else ()
        px, py = p
        if sigma > 0:
            # noise east then north per landmark, in id order: the pair of normal draws that
            # two rng.gauss(0, sigma) calls give (CPython's Box-Muller: cos, then the sin it
            # keeps), inlined: a noisy simulation runs twice as fast
            fixes = {}
            for i, x, y in seen:
                x2pi = uniform() * _TWO_PI
                g2rad = math.sqrt(-2.0 * math.log(1.0 - uniform()))
                fixes[i] = (x - px + (0.0 + math.cos(x2pi) * g2rad * sigma),
                            y - py + (0.0 + math.sin(x2pi) * g2rad * sigma))
        else:
            fixes = {i: (x - px + 0.0, y - py + 0.0) for i, x, y in seen}
        cmd = ctl.step(fixes, (v[0], v[1]) if give_v else None)
        if record:
            commands.append(cmd)
            fix_log.append(fixes)
        if table.order == 1 and lag > 0:
            (ux, uy), w = cmd.velocity, lag * (1.0 - decay)
            p = [p[0] + ux * dt + (v[0] - ux) * w, p[1] + uy * dt + (v[1] - uy) * w]
            v = [ux + (v[0] - ux) * decay, uy + (v[1] - uy) * decay]
        elif table.order == 1:
            v = [cmd.velocity[0], cmd.velocity[1]]
            p = [p[0] + v[0] * dt, p[1] + v[1] * dt]
        else:
            assert cmd.accel is not None
            a = cmd.accel
            p = [p[0] + v[0] * dt + 0.5 * a[0] * dt * dt, p[1] + v[1] * dt + 0.5 * a[1] * dt * dt]
            v = [v[0] + a[0] * dt, v[1] + a[1] * dt]
        t = k * dt
        true_cell = _true_cell(polys, p, true_cell, table)
        ts.append(t)
        ps.append((p[0], p[1]))
        vs.append((v[0], v[1]))
        cells.append(true_cell)
        if true_cell is None:
            outcome = "left the free space"
            break
        if world.goal is not None:
            near = math.dist(p, world.goal) <= tolerance and math.hypot(*v) < 0.05
            if near and settled_since is None:
                settled_since = t
            elif not near:
                settled_since = None
            if settled_since is not None and t - settled_since >= options.settle_s:
                outcome, t_goal = "goal", settled_since
                break
        elif lap.update(true_cell) and lap.laps >= options.laps:
            outcome, t_goal = "lap", t
            break
    P = np.asarray(ps)
    # a lagging vehicle moves on a curve between samples: judged like order 2, with its largest
    # acceleration (|command - v| <= 2 sqrt(2) u_max, over lag_s)
    verdict, min_clear = _judge(prep.free, prep.walls, P, table.params.clearance,
                                order=2 if lag > 0 else table.order, period_s=dt,
                                accel_max=table.params.u_max * (2.83 / lag if lag > 0 else 1.0))
    if verdict is not None:
        outcome = verdict
    return Run(start=(float(start[0]), float(start[1])), t=np.asarray(ts), p=P,
               v=np.asarray(vs), cells=tuple(cells), commands=tuple(commands),
               fixes=tuple(fix_log), outcome=outcome,
               time_to_goal_s=t_goal if outcome in ("goal", "lap") else None,
               min_clearance_m=min_clear)


def simulate_many(table: GainTable, world: World, starts: Sequence[Point],
                  options: SimOptions = SimOptions(), *,
                  progress: Callable[[int, int], None] | None = None) -> list[Run]:
    """Every start, in order (each with its own seed offset)."""
    runs = []
    for i, s in enumerate(starts):
        opts = replace(options, seed=options.seed + i)
        runs.append(simulate(table, world, s, opts))
        if progress is not None:
            progress(i + 1, len(starts))
    return runs


def _visibility(table: GainTable) -> list[tuple[int, ...]]:
    """Landmarks a camera sees from each cell: its own and its neighbours'."""
    index = {p: i for i, p in enumerate(table.landmarks)}
    own = [set(c.landmark_ids) | {index[v] for v in c.vertices} for c in table.cells]
    out = []
    for c in table.cells:
        ids = set(own[c.id])
        for _, n in c.neighbors:
            ids |= own[n]
        out.append(tuple(sorted(ids)))
    return out


def _inside(poly: Polygon, p: Sequence[float], eps: float = 1e-9) -> bool:
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        if (x1 - x0) * (p[1] - y0) - (y1 - y0) * (p[0] - x0) < -eps * math.hypot(x1 - x0, y1 - y0):
            return False
    return True


def _true_cell(polys: tuple[Polygon, ...], p: Sequence[float], last: int | None,
               table: GainTable) -> int | None:
    """The world cell containing p: the last one, its neighbours, then all cells."""
    if last is not None:
        if _inside(polys[last], p):
            return last
        for _, n in table.cells[last].neighbors:
            if _inside(polys[n], p):
                return n
    for i, poly in enumerate(polys):
        if _inside(poly, p):
            return i
    return None


def judge(world: World, p: np.ndarray, clearance: float, *, order: int = 1,
          accel_max: float = 0.0, period_s: float = 0.05) -> tuple[str | None, float]:
    """Check a trajectory against the world's walls. Returns (failure or None, min clearance m).

    Between samples, order 1 moves on the chord; order 2 on a parabola within
    ``accel_max * period_s^2 / 8`` of it, which is added to the tolerance of the chord test.
    """
    free = cells_union(world.cells)
    return _judge(free, free.boundary, p, clearance, order=order, accel_max=accel_max,
                  period_s=period_s)


_buffers: dict[tuple[int, float], tuple[shapely.Geometry, shapely.Geometry]] = {}


def _buffered(free: shapely.Geometry, distance: float) -> shapely.Geometry:
    """``free.buffer(distance)``, kept for the free space of the last runs (one per start)."""
    key = (id(free), distance)
    if key not in _buffers or _buffers[key][0] is not free:
        if len(_buffers) > 8:
            _buffers.clear()
        _buffers[key] = (free, free.buffer(distance))
    return _buffers[key][1]


def _judge(free: shapely.Geometry, walls: shapely.Geometry, p: np.ndarray, clearance: float, *,
           order: int, accel_max: float, period_s: float) -> tuple[str | None, float]:
    d = shapely.distance(walls, shapely.points(p))
    inside = shapely.contains_xy(free, p[:, 0], p[:, 1]) | (d <= WALL_TOL_M)
    sag = accel_max * period_s ** 2 / 8 if order == 2 else 0.0
    if not inside.all():
        return "crossed a wall", float(-d[~inside].max())
    seg_len = np.linalg.norm(np.diff(p, axis=0), axis=1)
    near = np.flatnonzero(np.minimum(d[:-1], d[1:]) <= seg_len + clearance + sag)
    seg_d = np.full(len(seg_len), np.inf)
    if near.size:
        segs = shapely.linestrings(np.stack([p[near], p[near + 1]], axis=1))
        covered = shapely.covered_by(segs, _buffered(free, WALL_TOL_M + sag))
        if not covered.all():
            return "crossed a wall", 0.0
        seg_d[near] = shapely.distance(walls, segs) - sag
    min_clear = float(min(d.min(), seg_d.min()))
    if clearance > 0:
        clear = d >= clearance - WALL_TOL_M
        if clear.any():
            first = int(np.argmax(clear))
            later = np.concatenate([d[first:], seg_d[first:]])
            if (later < clearance - WALL_TOL_M).any():
                return "entered the clearance band", min_clear
    return None, min_clear
