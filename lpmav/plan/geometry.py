"""Convex cells of the free space: auto decomposition, goal split, landmarks, neighbours, corners.

Cells are tuples of ``(east, north)`` vertices. The auto decomposition (``auto_cells``): a
boundary layer of convex cells along every wall (``layered_mesh``: a spur from each wall vertex
along its bisector, but for the convex vertices ``_absorbed`` leaves inside a layer cell's wall
run, consecutive spur ends joined, so every cell at a wall has a wall face there), door throats
(``door_throats``), the inside triangulated (scipy's Delaunay, with the goal and, under
``max_cell_size``, a lattice as Steiner points), then merged greedily into convex cells
(Hertel-Mehlhorn, longest shared edge first) within ``max_cell_size`` (cell diameter), every
shared vertex a strict corner.
"""
from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Polygon as ShPolygon

from ..errors import MissionError
from .mapcheck import free_space, tolerances
from ..mission import Goal, Mission, landmarks
from ..polygon import Point, Polygon, centroid, diameter, signed_area

#: Largest angle at the goal (radians) of a piece made by the goal split; strictly < pi keeps the
#: goal an equilibrium (paper, Proposition 3: the cone at the goal must be proper).
MAX_GOAL_WEDGE = math.radians(170.0)
_COLLINEAR = 1e-9  # |sin| of a turn below which three points count as collinear
#: Layer quads are at least this many clearances deep where the free width allows: a quad
#: shallower than the clearance can only leave through its inner face (lp.md's wall barrier).
LAYER_FLOOR = 1.5
#: |sin| of the least turn a merged cell may make at a vertex another cell also uses: a face
#: nearly in line with an exit face leaves the exit little room for progress (lp.md: none when
#: exactly in line), and Hertel-Mehlhorn on ragged walls makes many such vertices.
MERGE_TURN = 0.17  # sin(9.8 degrees)
#: |sin| of the least turn at a layer quad's corners (as MERGE_TURN: a quad nearly a triangle has
#: a face nearly in line with its exit). A spur is shortened until its quads turn this much.
QUAD_TURN = 0.17
#: Rounds of the layer's clash repair, and the factor a clashing spur shrinks by each round.
CLASH_ROUNDS = 80
CLASH_SHRINK = 0.8
CLASH_PATIENCE = 4


@dataclass(frozen=True, slots=True)
class Decomposition:
    """Cells ready for routing and the LP.

    ``cells[i]`` is counter-clockwise; face ``j`` runs from vertex ``j`` to ``j+1``.
    ``landmark_ids[i][j]`` is the landmark at vertex ``j`` of cell ``i``; ``neighbors[i][j]`` the
    cell across face ``j`` (None on a wall); ``corners[i]`` the reflex free-space corners the cell
    touches at a vertex alone, as ``(vertex index, unit bisector into the free space)``.
    """

    cells: tuple[Polygon, ...]
    landmarks: tuple[Point, ...]
    landmark_ids: tuple[tuple[int, ...], ...]
    neighbors: tuple[tuple[int | None, ...], ...]
    corners: tuple[tuple[tuple[int, Point], ...], ...]
    numbered: tuple[Polygon, ...]
    #: pairs of neighbouring cells (both orders) that must not exit into each other: a door
    #: throat and the cells beside its narrowed ends (see ``door_throats``)
    no_exit: frozenset[tuple[int, int]] = frozenset()


def decompose(mission: Mission, *, unmerged: Sequence[Polygon] = (),
              memo: dict[Any, Any] | None = None) -> Decomposition:
    """Cells of a checked mission (explicit or auto), the goal split done, numbered and linked.

    ``unmerged`` (auto cells only): regions, usually cells whose LP failed, where the layer
    quads and triangles are left as they are instead of merged (see ``auto_cells``).
    ``memo``: a dict the caller keeps between calls on the same map (one plan's passes), where
    the layer and triangles of each cell size are kept (they do not depend on ``unmerged``).
    """
    tol = tolerances(mission.boundary).length
    sides: set[frozenset[Point]] = set()
    if mission.cells is not None:
        cells = [tuple(c) for c in mission.cells]
    else:
        cells, sides = _auto_cells(mission, unmerged, memo)
    if isinstance(mission.objective, Goal):
        cells = split_goal(cells, mission.objective.point, tol)
    dec = build(cells)
    if not sides:
        return dec
    no_exit = set()
    for i, cell in enumerate(dec.cells):
        for f, n in enumerate(dec.neighbors[i]):
            if n is not None and frozenset((cell[f], cell[(f + 1) % len(cell)])) in sides:
                no_exit |= {(i, n), (n, i)}
    return replace(dec, no_exit=frozenset(no_exit))


def build(cells: Sequence[Polygon]) -> Decomposition:
    """Number landmarks in the given vertex order, orient counter-clockwise, link neighbours."""
    points, ids = landmarks(cells)
    ccw_cells, ccw_ids = [], []
    for cell, cell_ids in zip(cells, ids):
        if signed_area(cell) < 0:  # keep vertex 0 first, as shapely's orient() does
            cell, cell_ids = (cell[0],) + tuple(reversed(cell[1:])), (cell_ids[0],) + tuple(
                reversed(cell_ids[1:]))
        ccw_cells.append(tuple(cell))
        ccw_ids.append(tuple(cell_ids))
    owner: dict[tuple[int, int], int] = {}
    for i, cell_ids in enumerate(ccw_ids):
        for a, b in zip(cell_ids, cell_ids[1:] + cell_ids[:1]):
            owner[(a, b)] = i
    neighbors = tuple(tuple(owner.get((b, a)) for a, b in zip(cell_ids, cell_ids[1:] + cell_ids[:1]))
                      for cell_ids in ccw_ids)
    corners = _corners(ccw_cells, ccw_ids, neighbors, points)
    return Decomposition(tuple(ccw_cells), points, tuple(ccw_ids), neighbors, corners,
                         tuple(tuple(c) for c in cells))


def routable(dec: Decomposition) -> Decomposition:
    """The decomposition as routing should see it: without the faces no exit can use.

    A shared face in line with a wall face of the same cell (a straight vertex between them) is
    no exit: at that vertex the wall's barrier keeps the vehicle from crossing the line the exit
    lies on (lp.md: S_l = 0 at best, infeasible with a clearance). Such faces (a door throat's
    continuation along its jambs, a wall run cut between two cells) are hidden from both cells'
    neighbour lists; the cells keep their other faces, and the LP still sees the true neighbours.
    """
    hidden: set[tuple[int, int]] = set(dec.no_exit)
    for i, (cell, nbrs) in enumerate(zip(dec.cells, dec.neighbors)):
        n = len(cell)
        for f, other in enumerate(nbrs):
            if other is None:
                continue
            for g, at in (((f - 1) % n, f), ((f + 1) % n, (f + 1) % n)):
                if nbrs[g] is None and abs(_turn(cell[at - 1], cell[at],
                                                 cell[(at + 1) % n])) <= 1e-6:
                    hidden |= {(i, other), (other, i)}
    if not hidden:
        return dec
    neighbors = tuple(tuple(None if n is not None and (i, n) in hidden else n for n in nbrs)
                      for i, nbrs in enumerate(dec.neighbors))
    return replace(dec, neighbors=neighbors)


# --- auto decomposition ---------------------------------------------------------------------

def auto_cells(mission: Mission, unmerged: Sequence[Polygon] = ()) -> list[Polygon]:
    """Convex cells tiling the free space of a mission with ``cells: auto`` (``_auto_cells``)."""
    return _auto_cells(mission, unmerged)[0]


def _auto_cells(mission: Mission, unmerged: Sequence[Polygon] = (),
                memo: dict[Any, Any] | None = None
                ) -> tuple[list[Polygon], set[frozenset[Point]]]:
    """Convex cells tiling the free space of a mission with ``cells: auto``.

    A boundary layer of quadrilaterals along every wall, the rest of the free space triangulated
    (Delaunay, with the goal and, with ``max_cell_size``, an interior lattice as Steiner points),
    then merged greedily into convex cells (Hertel-Mehlhorn, longest shared edge first) within
    ``max_cell_size``. Pieces whose centroid lies in one of the ``unmerged`` polygons are not
    merged: the planner re-splits a cell that fails its LP this way (smaller cells, other exits).
    Door throats (``door_throats``) are cells of their own, never merged; the second value is
    their narrowed sides (as endpoint pairs), which no exit may cross.
    """
    free = free_space(mission.boundary, mission.obstacles)
    tol = tolerances(mission.boundary).length
    limit = mission.max_cell_size
    goal = mission.objective.point if isinstance(mission.objective, Goal) else None
    pool = _VertexPool()
    step = limit / 2 if limit is not None else math.inf
    clearance = mission.vehicle.clearance
    key = (mission.boundary, mission.obstacles, limit, goal, clearance)
    if memo is not None and key in memo:
        throats, meshes, fixed = memo[key]
    else:
        throats, pieces, fixed = door_throats(free, step, goal, tol, clearance)
        try:
            jambs = frozenset(t[k] for t in throats for k in (1, 2, 5, 6))
            meshes = [layered_mesh(piece, limit, goal, tol, clearance, fixed, jambs)
                      for piece in pieces]
        except (_NoThroats, MissionError):
            if not throats:
                raise
            throats, meshes = [], [layered_mesh(free, limit, goal, tol, clearance)]
        if memo is not None:  # read only from here on
            memo[key] = throats, meshes, fixed
    cells = [pool.cycle(t) for t in throats]
    # no exit across a taper, nor across the face from its tip to the spur end below it
    sides = {frozenset((t[k], t[(k + 1) % 8])) for t in throats for k in (0, 2, 4, 6)}
    sides |= {frozenset((t[k], fixed[t[k]])) for t in throats for k in (0, 3, 4, 7)}
    ends = {frozenset((t[a], t[b], fixed[t[a]], fixed[t[b]])) for t in throats
            for a, b in ((7, 0), (3, 4))}
    # where segment recovery split an end's cell (``_layered_mesh``), no exit from the piece on
    # the throat's end into the piece beside it: that exit lies at a tip, and a vehicle riding
    # the end's line into it would skim the wall cell beside (measured: 2 mm into its band)
    sides |= {frozenset((t[k], _mid(fixed[t[a]], fixed[t[b]]))) for t in throats
              for a, b in ((7, 0), (3, 4)) for k in (a, b)}
    for quads, triangles in meshes:
        cells += [pool.cycle(q) for q in quads] + [pool.cycle(t) for t in triangles]
    keep = frozenset({pool.index[goal]} if goal is not None and goal in pool.index else ())
    frozen = _inside_any(cells, pool, unmerged) | frozenset(range(len(throats))) | frozenset(
        i for i, c in enumerate(cells) if len(c) == 4
        and frozenset(pool.points[k] for k in c) in ends)
    if memo is not None and (key, frozen) in memo:  # the same pieces left unmerged as before
        return list(memo[key, frozen]), sides
    cells = _merge(cells, pool, limit, keep, frozen)
    out = [tuple(pool.points[k] for k in cell)
           for cell in _ordered(_drop_redundant(cells, pool, keep), pool)]
    if memo is not None:
        memo[key, frozen] = out
    return list(out), sides


#: A door jamb: a wall edge at most this long (m) ...
JAMB_MAX = 0.6
#: ... facing another one (normals within this angle of opposite) across at most this width (m).
THROAT_ANGLE = math.radians(25.0)
THROAT_MAX = 2.5
#: Least width (m) of a throat's ends: its doorway less twice the clearance.
THROAT_END = 0.05
#: |sin| of the turn at each end of a jamb: the wall turns back by at least 45 degrees there.
JAMB_TURN = math.sin(math.radians(45.0))
#: A throat runs on this many clearances beyond each jamb end, narrowed by one clearance: a
#: 45 degree taper from the jamb's corner.
TAPER = 1.0


class _NoThroats(Exception):
    """The pieces around the throats could not be meshed: decompose without throats."""


def door_throats(free: ShPolygon, step: float, goal: Point | None, tol: float,
                 clearance: float) -> tuple[list[list[Point]], list[ShPolygon],
                                            dict[Point, Point]]:
    """Door throats, the free space without them, and the spurs the layer must use.

    A throat is the region between two short wall edges that face each other across a narrow
    opening (the jambs of a door in a thick wall), continued along the jambs' lines on both
    sides: one convex cell with the two jambs as its walls and its two ends as faces. A layer
    of quads along each jamb would cut a door into slivers (a 0.15 m jamb between two reflex
    corners leaves room for quads a few cm deep), and a cell whose
    exit is the doorway itself touches both jamb corners at a vertex alone, whose corner barriers
    (lp.md) then need a doorway of 2 sqrt(2) clearances; continued, the throat has a wall face at
    each corner, and the wall quads beside the door take the continuation as their side.
    The continuation is a 45 degree taper from each jamb corner to its tip, ``TAPER``
    clearances along the jamb and one across (the jamb's band then reaches no further into the
    throat than a square corner's remainder, lp.md's ``clearance (1 - cos 45 deg)``; a longer
    taper let it reach 0.43 clearances). ``fixed`` maps each jamb corner and its tip to one
    spur end, ``LAYER_FLOOR`` clearances along the jamb line: the wall cell beside the jamb runs
    along the taper and on to it, so that its side holds no point on its barrier line but the
    tip, and a cell of the throat's end lies between the end and the layer (``layered_mesh``).
    The rest of the free space is layered and triangulated piece by piece. Throats are taken
    narrowest first, apart from each other and from the goal. Only with a clearance (without,
    a door is no narrower than its width).
    """
    if clearance <= 0:
        return [], [free], {}
    rings = []
    for ring, outer in [(free.exterior, True)] + [(r, False) for r in free.interiors]:
        coords = [(float(x), float(y)) for x, y in ring.coords[:-1]]
        if (signed_area(coords) > 0) != outer:  # free space on the left of every edge
            coords.reverse()
        rings.append(coords)
    # a jamb: a short wall edge whose two ends are sharp reflex corners (the wall turns back)
    jambs = [(r[k], r[(k + 1) % len(r)]) for r in rings for k in range(len(r))
             if 0 < math.dist(r[k], r[(k + 1) % len(r)]) <= JAMB_MAX
             and _turn(r[k - 1], r[k], r[(k + 1) % len(r)]) < -JAMB_TURN
             and _turn(r[k], r[(k + 1) % len(r)], r[(k + 2) % len(r)]) < -JAMB_TURN]
    if len(jambs) < 2:
        return [], [free], {}
    mids = np.array([_mid(a, b) for a, b in jambs])
    tree = shapely.STRtree(shapely.points(mids))
    wall_edges = {(a, b) for r in rings for a, b in zip(r, r[1:] + r[:1])}
    shapely.prepare(free)
    candidates = []
    for i, (p, q) in enumerate(jambs):
        n_i = _left_normal(p, q)
        for j in tree.query(shapely.Point(mids[i]), predicate="dwithin",
                            distance=THROAT_MAX + JAMB_MAX).tolist():
            if j <= i:
                continue
            r, t = jambs[j]
            n_j = _left_normal(r, t)
            if n_i[0] * n_j[0] + n_i[1] * n_j[1] > -math.cos(THROAT_ANGLE):
                continue
            across = (mids[j][0] - mids[i][0]) * n_i[0] + (mids[j][1] - mids[i][1]) * n_i[1]
            if not 0 < across <= THROAT_MAX:
                continue
            # the jambs face each other squarely: each one's span along the other mostly shared
            d = _unit(q[0] - p[0], q[1] - p[1])
            a0, a1 = 0.0, math.dist(p, q)
            b0, b1 = sorted((x[0] - p[0]) * d[0] + (x[1] - p[1]) * d[1] for x in (r, t))
            overlap = min(a1, b1) - max(a0, b0)
            if overlap < 0.8 * max(a1 - a0, b1 - b0):
                continue
            quad = [p, q, r, t]  # p->q and r->t face each other: counter-clockwise
            if (len({p, q, r, t}) < 4 or (q, r) in wall_edges or (t, p) in wall_edges
                    or min(_turn(quad[k - 1], quad[k], quad[(k + 1) % 4]) for k in range(4))
                    <= 0.05 or max(math.dist(q, r), math.dist(t, p)) > step):
                continue
            poly = ShPolygon(quad)
            if not poly.is_valid or not free.covers(poly.buffer(-100 * tol)):
                continue
            if goal is not None and poly.distance(shapely.Point(goal)) <= 1e3 * tol:
                continue
            if across < 2 * clearance + THROAT_END:
                continue  # narrower than its barriers allow: a narrow place, not a throat
            ext = _continued(quad, TAPER * clearance, clearance)
            deep = _continued(quad, LAYER_FLOOR * clearance, clearance)  # and the tips
            ext_poly = ShPolygon(deep)
            if not ext_poly.is_valid or not free.covers(ext_poly.buffer(-100 * tol)) or (
                    free.boundary.intersection(ext_poly).length
                    > math.dist(p, q) + math.dist(r, t) + 1e3 * tol):
                continue  # the continuation runs into a wall
            if goal is not None and ext_poly.distance(shapely.Point(goal)) <= clearance:
                continue
            candidates.append((across, quad, ext, deep, ext_poly))
    throats: list[list[Point]] = []
    taken: list[ShPolygon] = []
    fixed: dict[Point, Point] = {}
    for _, quad, ext, deep, poly in sorted(candidates, key=lambda c: c[0]):
        if set(fixed) & set(ext) or any(poly.buffer(clearance).intersects(t) for t in taken):
            continue
        throats.append(ext)
        taken.append(poly)
        for k in (0, 3, 4, 7):  # a jamb corner and its tip share the tip's deep point
            fixed[ext[k]] = fixed[ext[k + (1 if k in (0, 4) else -1)]] = deep[k]
    if not throats:
        return [], [free], {}
    rest = free.difference(shapely.union_all([ShPolygon(t) for t in throats]))
    pieces = [g for g in getattr(rest, "geoms", [rest]) if g.area > 0]
    known = {p for r in rings for p in r} | set(fixed)
    for piece in pieces:  # the cut must not move or add a vertex: else no throats
        ring_pts = {(float(x), float(y)) for ring in [piece.exterior, *piece.interiors]
                    for x, y in ring.coords}
        if not ring_pts <= known or not piece.is_valid:
            return [], [free], {}
    return throats, pieces, fixed


def _continued(quad: list[Point], length: float, inset: float) -> list[Point]:
    """A throat [p, q, r, t] (jambs p->q and r->t) continued by ``length`` beyond both ends of
    both jambs and narrowed by ``inset`` on each side there: [p', p, q, q', r', r, t, t'],
    counter-clockwise. Narrowed by the clearance, its ends hold only points clear of the jambs'
    lines: a vehicle entering through an end is clear of its barriers' bands (lp.md's promise
    that it then stays clear holds), where one entering beside a jamb's line would be inside
    them while still clear of the wall itself, and could cut the corner."""
    p, q, r, t = quad

    def beyond(a: Point, b: Point, inward: Point) -> Point:  # from b, away from a, and in
        d = _unit(b[0] - a[0], b[1] - a[1])
        return (b[0] + length * d[0] + inset * inward[0],
                b[1] + length * d[1] + inset * inward[1])

    n_a, n_b = _left_normal(p, q), _left_normal(r, t)
    return [beyond(q, p, n_a), p, q, beyond(p, q, n_a), beyond(t, r, n_b), r, t,
            beyond(r, t, n_b)]


_TRIANGULATION_FAILED = ("could not triangulate the free space (walls too close to each other "
                         "for their length); simplify the map or give explicit cells")


def layered_mesh(free: ShPolygon, limit: float | None, goal: Point | None, tol: float,
                 clearance: float = 0.0, fixed: dict[Point, Point] | None = None,
                 jambs: frozenset[Point] = frozenset(),
                 ) -> tuple[list[list[Point]], list[list[Point]]]:
    """``_layered_mesh``; where its segment recovery gives up, again with the layer as thin as
    its clashes need (no LAYER_FLOOR: layers that nearly meet across a narrow place leave
    Delaunay no room for their inner edges)."""
    try:
        return _layered_mesh(free, limit, goal, tol, clearance, fixed, jambs, deep=True)
    except MissionError:
        if fixed:
            raise  # decompose again without throats first
        return _layered_mesh(free, limit, goal, tol, clearance, fixed, jambs, deep=False)


def _layered_mesh(free: ShPolygon, limit: float | None, goal: Point | None, tol: float,
                  clearance: float, fixed: dict[Point, Point] | None,
                  jambs: frozenset[Point] = frozenset(), *,
                  deep: bool) -> tuple[list[list[Point]], list[list[Point]]]:
    """A boundary layer of convex quadrilaterals, and Delaunay triangles inside it.

    Walls are cut into pieces of at most ``limit / 2``. Every wall vertex gets a spur along its
    bisector into the free space, and consecutive spur ends are joined: the quadrilateral
    between a wall piece and its offset is the only cell that touches that piece, so every cell
    at a wall vertex has a wall face there (lp.md's barriers guard faces and reflex corners, not
    a cell that touches a wall at a vertex alone). The region inside the offset rings is
    triangulated from the offset points, the goal and (with ``limit``) a lattice of spacing
    ``limit / 2``; an offset edge missing from the triangulation is halved, with its quad
    (segment recovery, as in Ruppert's). The quads are not triangulated: their vertices would
    make cocircular sets whose Delaunay diagonal is a coin toss. ``fixed`` (see
    ``door_throats``): spur ends that must be kept. A throat's jamb corner (in ``jambs``) and
    its taper's tip share a spur end; the taper's triangle joins the wall cell at the corner,
    and the edge between two tips (a throat's end) gets a cell of its own, without walls.
    """
    fixed = fixed or {}
    from scipy.spatial import Delaunay

    step = limit / 2 if limit is not None else math.inf
    rings = _wall_rings(free, step, goal, tol)
    absorbed = _absorbed(rings, ABSORB_DEPTH * clearance, fixed, goal) if deep else set()
    spurred = [[v for v in ring if v not in absorbed] for ring in rings]
    # a reflex vertex beside an absorbed one keeps its own bisector: along the chord's (to the
    # next kept vertex, past a room's corner) its spur leans over the cell on its other side
    # (a ragged wall's last 0.2 m edge before a corner: that cell 0.29 m deep, no point of it
    # clear of the band)
    own: dict[Point, tuple[Point, Point]] = {}
    for ring in rings:
        n = len(ring)
        for k, v in enumerate(ring):
            u, w = ring[k - 1], ring[(k + 1) % n]
            corner = [x for j, x in ((k - 1, u), (k + 1, w)) if x in absorbed
                      and _signed_turn(ring[j - 1], x, ring[(j + 1) % n]) >= OWN_CORNER]
            if v not in absorbed and v not in fixed and corner and _signed_turn(u, v, w) < 0:
                own[v] = (u, w)
    offsets = _layer(free, spurred, limit, goal, clearance, fixed, deep=deep, own=own)
    # inner (offset) edge -> its cell: the wall run between two spurs, then the inner edge
    quads: dict[tuple[Point, Point], list[Point]] = {}
    links: dict[Point, Point] = {}  # inner edges without a quad
    tapers: list[tuple[list[Point], Point, bool]] = []
    for ring, spur_ring, offset in zip(rings, spurred, offsets):
        n = len(spur_ring)
        at = {v: k for k, v in enumerate(ring)}
        for k in range(n):
            a, b = offset[k], offset[(k + 1) % n]
            v, w = spur_ring[k], spur_ring[(k + 1) % n]
            run = [ring[(at[v] + j) % len(ring)]
                   for j in range((at[w] - at[v]) % len(ring) + 1)]
            if a == b and a not in (v, w):  # a taper: a jamb corner and its tip share a spur
                tapers.append((run, a, v in jambs))
                continue
            if a == v or b == w or a == b:  # an edge of a throat's end or continuation
                if a != b:
                    links[a] = b
                continue
            for q in _halved_to(limit, [*run, b, a]):
                quads[(q[-1], q[-2])] = q
    # a taper's triangle joins the wall cell at its jamb corner: that cell's side then runs
    # along the taper to its tip and on to the shared spur end, deeper than the clearance
    for run, a, corner_first in tapers:
        key = next((key for key, q in quads.items()
                    if ((q[-3] == run[0] and q[-2] == a) if corner_first
                        else (q[0] == run[-1] and q[-1] == a))), None)
        if key is None:
            raise _NoThroats()
        q = quads[key]
        quads[key] = [*q[:-2], *run[1:], *q[-2:]] if corner_first else [*run[:-1], *q]
    offsets = _inner_rings(rings, quads, links)
    corners = _corner_cells(quads, fixed)  # after: it moves the quads' wall ends off the corners
    inner = ShPolygon(offsets[0], offsets[1:])
    if not inner.is_valid or inner.area <= 0:
        raise MissionError("", "map", _TRIANGULATION_FAILED)
    pts = {p for offset in offsets for p in offset}
    if goal is not None and inner.contains(shapely.Point(goal)):
        pts.add(goal)
    if limit is not None:
        edge = inner.boundary
        lattice = sorted(_lattice(free, step))
        if lattice:  # vectorised (the same predicates, one call each)
            xy = np.array(lattice)
            shapely.prepare(inner)
            ok = shapely.contains_xy(inner, xy[:, 0], xy[:, 1])
            ok[ok] = shapely.distance(edge, shapely.points(xy[ok])) >= step / 4
            pts |= {p for p, keep_p in zip(lattice, ok.tolist()) if keep_p}
    budget = 20 * len(pts) + 1000
    for _ in range(64):
        triangles = _inner_triangles(Delaunay, sorted(pts), inner, tol)
        edges = {e for t in triangles for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))}
        # a quad [v, w, b, a] runs b -> a along its inner edge, the triangle beside it a -> b
        if any((a, b) not in edges for a, b in links.items()):
            raise _NoThroats()
        missing = [e for e in quads if e not in edges]
        if not missing:
            break
        if len(pts) + len(missing) > budget:
            raise MissionError("", "map", _TRIANGULATION_FAILED)
        for a, b in missing:
            # halve the quad: a midpoint on its inner edge alone would be a straight vertex
            # beside a face that may be an exit (S_l = 0 there)
            cell, m = quads.pop((a, b)), _mid(a, b)
            run = cell[:-2]
            if len(run) == 1:  # a piece of a throat end's cell: fan from its end
                pieces = [[run[0], m, a], [run[0], b, m]]
            elif len(run) == 2 and run[0] in fixed and run[1] in fixed:
                pieces = [[run[0], run[1], m, a], [run[1], b, m]]  # a throat's end stays whole
            else:
                pieces = _halves(cell, fixed)
            for q in pieces:
                quads[(q[-1], q[-2])] = q
            pts.add(m)
    else:
        raise MissionError("", "map", _TRIANGULATION_FAILED)
    return list(quads.values()) + corners, [list(t) for t in triangles]


#: |sin| of the least turn at a convex wall corner that gets a corner cell (30 degrees).
CORNER_TURN = 0.5


def _corner_cells(quads: dict[tuple[Point, Point], list[Point]],
                  fixed: dict[Point, Point]) -> list[list[Point]]:
    """At a convex wall corner (the free space turns left by CORNER_TURN or more), one cell
    holding both walls: the feet of the corner's spur end on the two walls, the corner (and the
    wall vertices between it and the feet, where a layer cell's wall is a run of short edges)
    and the spur end; the two layer cells beside it end at the feet, square to their walls.

    Two quads meeting on the corner's bisector each keep their own wall's clearance only up to
    the bisector, and exactly there: a vehicle riding one wall's barrier into the corner crosses
    the bisector on the other quad's barrier line, and one control period's overshoot puts it in
    that quad's band (measured on the imported office: 0.22 m of a 0.25 m clearance). The cells
    are changed in place (same inner edges); the corner cells are returned."""
    ending = {q[-3]: key for key, q in quads.items()}  # wall vertex -> cell whose wall ends there
    starting = {q[0]: key for key, q in quads.items()}  # ... whose wall starts there
    out = []
    for v in sorted(set(ending) & set(starting)):
        k1, k2 = ending[v], starting[v]
        q1, q2 = quads[k1], quads[k2]
        o = q1[-2]
        if v in fixed or q2[-1] != o or o == v:
            continue
        run1, run2 = q1[:-2], q2[:-2]  # run1 ends at v, run2 starts there
        if _turn(run1[-2], v, run2[1]) < CORNER_TURN:
            continue
        cut1 = cut2 = None
        for j in range(len(run1) - 2, -1, -1):  # the foot of o on run1, from v back
            f, t = _foot(o, run1[j], run1[j + 1])
            if t >= 0.999:
                break
            if t > (0.25 if j == 0 else 0.05):
                cut1 = (j, f)
                break
        for j in range(len(run2) - 1):  # ... and on run2, from v on
            f, t = _foot(o, run2[j], run2[j + 1])
            if t <= 0.001:
                break
            if t < (0.75 if j == len(run2) - 2 else 0.95):
                cut2 = (j, f)
                break
        if cut1 is None or cut2 is None:
            continue
        (j1, f1), (j2, f2) = cut1, cut2
        new1 = [*run1[:j1 + 1], f1, o, q1[-1]]
        corner = [f1, *run1[j1 + 1:], *run2[1:j2 + 1], f2, o]
        new2 = [f2, *run2[j2 + 1:], q2[-2], o]
        if all(_strictly_convex(c) for c in (new1, corner, new2)):
            quads[k1], quads[k2] = new1, new2
            out.append(corner)
    return out


def _foot(p: Point, a: Point, b: Point) -> tuple[Point, float]:
    """The foot of p on the line a-b, and its parameter along a -> b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    t = ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)
    return (a[0] + t * dx, a[1] + t * dy), t


def _strictly_convex(poly: list[Point]) -> bool:
    n = len(poly)
    return all(_turn(poly[k - 1], poly[k], poly[(k + 1) % n]) > _COLLINEAR for k in range(n))


def _inner_triangles(delaunay: type, pts: list[Point], inner: ShPolygon,
                     tol: float) -> list[tuple[Point, Point, Point]]:
    """Delaunay triangles of ``pts`` inside ``inner``, counter-clockwise."""
    coords = np.array(pts)
    tri = delaunay(coords)
    kept, cx, cy = [], [], []
    for a, b, c in tri.simplices.tolist():
        t = (pts[a], pts[b], pts[c])
        area = signed_area(t)
        if abs(area) > tol * tol:
            kept.append(t if area > 0 else (t[0], t[2], t[1]))
            cx.append((t[0][0] + t[1][0] + t[2][0]) / 3)
            cy.append((t[0][1] + t[1][1] + t[2][1]) / 3)
    shapely.prepare(inner)  # one index for every centroid (unprepared: a pass over all walls each)
    inside = shapely.contains_xy(inner, np.array(cx), np.array(cy)).tolist() if kept else []
    return [t for t, ok in zip(kept, inside) if ok]


def _jitter(p: Point) -> float:
    """A fixed pseudo-random number in [-1, 1] for a point: puts lattices and offsets in general
    position (no collinear rows, no cocircular squares) so that Delaunay has no ties to break."""
    h = math.sin(p[0] * 12.9898 + p[1] * 78.233) * 43758.5453
    return 2.0 * (h - math.floor(h)) - 1.0


def _mid(p: Point, q: Point) -> Point:
    return ((p[0] + q[0]) / 2, (p[1] + q[1]) / 2)


def _halves(quad: list[Point], fixed: dict[Point, Point] | None = None) -> list[list[Point]]:
    """A layer cell [v, ..., w, b, a] (wall run v-...-w, inner edge b-a) cut in two across the
    middle: from the middle of its inner edge to the middle of the run's middle edge (a chord
    of a convex cell leaves two convex pieces; a straight wall vertex, see ``_absorbed``).
    An edge between two ``fixed`` points (a throat's taper, joined to the wall cell at its jamb
    corner) is not cut: its middle would be a vertex on the throat's side that the throat does
    not have (the throat then has no neighbour there, a wall face in its LP)."""
    run, b, a = quad[:-2], quad[-2], quad[-1]
    m = _mid(a, b)
    k = (len(run) - 2) // 2  # the middle edge, cut at its middle: a straight wall vertex
    if fixed:
        free_edges = [j for j in range(len(run) - 1)
                      if not (run[j] in fixed and run[j + 1] in fixed)]
        if free_edges:
            k = min(free_edges, key=lambda j: (abs(j - (len(run) - 2) / 2), j))
    f = _mid(run[k], run[k + 1])
    return [[*run[:k + 1], f, m, a], [f, *run[k + 1:], b, m]]


def _halved_to(limit: float | None, quad: list[Point]) -> list[list[Point]]:
    """The quad, halved until every piece's diameter is within ``limit``, or until halving no
    longer makes it smaller (a piece no longer than its layer is deep: its depth is the layer's,
    not the cell size's, to choose).

    >>> [len(_halved_to(2.0, [(x, 0.0), (0.0, 0.0), (0.0, 0.45), (x, 0.45)])) for x in (1, 5, 9)]
    [1, 4, 8]
    >>> len(_halved_to(0.1, [(1.0, 0.0), (0.0, 0.0), (0.0, 0.45), (1.0, 0.45)]))  # deeper than 0.1
    8
    """
    size = diameter(quad)
    if limit is None or size <= limit:
        return [quad]
    halves = _halves(quad)
    if max(diameter(h) for h in halves) > 0.95 * size:
        return [quad]
    return [q for half in halves for q in _halved_to(limit, half)]


def _inner_rings(rings: list[list[Point]], quads: dict[tuple[Point, Point], list[Point]],
                 links: dict[Point, Point] | None = None) -> list[list[Point]]:
    """Each ring's offset polyline through every quad's inner vertices (and along ``links``,
    inner edges without a quad), in ring order."""
    after = {a: b for (a, b) in quads}  # key (a, b): inner edge from a to b, ring direction
    after.update(links or {})
    first: dict[Point, Point] = {}  # wall vertex -> inner vertex of the first quad starting there
    for q in quads.values():
        first.setdefault(q[0], q[-1])
    out = []
    for ring in rings:
        start = next(first[v] for v in ring if v in first)
        line, p = [start], after[start]
        while p != start:
            line.append(p)
            p = after[p]
        out.append(line)
    return out


def _wall_rings(free: ShPolygon, step: float, goal: Point | None,
                tol: float) -> list[list[Point]]:
    """Each wall ring with the free space on its left, cut at the goal and into pieces <= step."""
    out = []
    for ring, outer in [(free.exterior, True)] + [(r, False) for r in free.interiors]:
        coords = [(float(x), float(y)) for x, y in ring.coords[:-1]]
        if (signed_area(coords) > 0) != outer:  # a ccw exterior, a cw hole
            coords.reverse()
        pieces = _wall_pieces(coords + coords[:1], step, {goal} if goal else set(), tol)
        out.append([a for a, _ in pieces])
    return out


def _layer(free: ShPolygon, rings: list[list[Point]], limit: float | None,
           goal: Point | None, clearance: float,
           fixed: dict[Point, Point] | None = None, *, deep: bool = True,
           own: dict[Point, tuple[Point, Point]] | None = None) -> list[list[Point]]:
    """Offset point of every wall vertex: along its bisector, at a depth that keeps the layer
    quads convex, clear of each other, of the goal and of the walls opposite; where there is
    room, at least three clearances deep (a thinner quad would lie in the clearance band), and
    (``deep``) never thinner than LAYER_FLOOR clearances where the free width allows. A vertex
    in ``fixed`` has that offset point, whatever its neighbours do; one in ``own`` has the
    bisector of those two wall neighbours instead of its neighbours in ``rings``."""
    fixed = fixed or {}
    cap = max(limit / 3, 3 * clearance) if limit is not None else math.inf
    goal_room = free.boundary.distance(shapely.Point(goal)) if goal is not None else math.inf
    if goal is not None and any(goal in ring for ring in rings):
        goal_room = math.inf  # a goal on a wall (a door) is a ring vertex: no quad can hold it
    dirs, depth, floors = [], [], []
    caster = _RayCaster(free)
    for ring in rings:
        n = len(ring)
        d_ring, l_ring, f_ring = [], [], []
        for k in range(n):
            u, v, w = ring[k - 1], ring[k], ring[(k + 1) % n]
            m, half = _bisector(u, v, w)
            if own and v in own:
                m, half = _own_spur(u, v, w, own[v], m, half)
            reach = caster.reach(v, m, beyond=2.5 * cap)
            d_ring.append((m, 1.0 / max(math.sin(half), 0.5)))
            length = min(cap, reach / 2.5) * (1 + 0.02 * _jitter(v))
            # a layer quad shallower than the clearance can leave only through its inner face
            floor = min(LAYER_FLOOR * clearance, reach / 2.2, length * 4) if deep else 0.0
            if goal is not None and math.dist(v, goal) < 3 * length + goal_room:
                length = min(length, 0.5 * goal_room)
                floor = min(floor, length)
            l_ring.append(max(length, floor))
            f_ring.append(floor)
        for k, v in enumerate(ring):
            if v in fixed:  # a throat's spur: along the jamb, as deep as the continuation
                d = (fixed[v][0] - v[0], fixed[v][1] - v[1])
                length = math.hypot(d[0], d[1])
                d_ring[k] = ((d[0] / length, d[1] / length) if length else (0.0, 0.0), 1.0)
                l_ring[k] = f_ring[k] = length
        for _ in range(2):  # neighbours of similar depth keep the quads convex
            l_ring = [max(f_ring[k], min(l_ring[k - 1], l_ring[k], l_ring[(k + 1) % n]) * 0.5
                          + l_ring[k] * 0.5)
                      if l_ring[k] > 1.5 * min(l_ring[k - 1], l_ring[(k + 1) % n])
                      and ring[k] not in fixed else l_ring[k]
                      for k in range(n)]
        dirs.append(d_ring)
        depth.append(l_ring)
        floors.append(f_ring)
    # a quad that turns too little is made shallower down to its floor and to half its depth
    soft_floor = [[max(f, 0.5 * d) for f, d in zip(fs, ds)] for fs, ds in zip(floors, depth)]
    stuck: dict[tuple[int, int], int] = {}  # rounds a spur has clashed at its floor
    # a wall cut (a piece's end) lies a hair off its wall: a spur from it is inside if it is
    # inside the free space grown by a hair (else it would shrink to nothing)
    x0, y0, x1, y1 = free.bounds
    inside = free.buffer(1e-9 * max(x1 - x0, y1 - y0, 1.0), join_style="mitre")
    for _ in range(CLASH_ROUNDS):
        offsets = [[fixed[v] if v in fixed else (v[0] + l * f * m[0], v[1] + l * f * m[1])
                    for v, (m, f), l in zip(r, d, ls)]
                   for r, d, ls in zip(rings, dirs, depth)]
        hard, soft, deep_side = _layer_clashes(rings, offsets, inside, fixed)
        bad = {(i, k) for i, k in hard if rings[i][k] not in fixed}
        soft = {(i, k) for i, k in soft if rings[i][k] not in fixed
                and depth[i][k] > soft_floor[i][k] * (1 + 1e-9)}
        deep_side = {(i, k) for i, k in deep_side - soft if rings[i][k] not in fixed
                     and depth[i][k] > floors[i][k] * (1 + 1e-9)}
        if not bad and not soft and not deep_side:
            return offsets
        for ring_i, k in soft - bad:
            depth[ring_i][k] = max(depth[ring_i][k] * CLASH_SHRINK, soft_floor[ring_i][k])
        for ring_i, k in deep_side - bad:  # down to its floor: the other spur stays
            depth[ring_i][k] = max(depth[ring_i][k] * CLASH_SHRINK, floors[ring_i][k])
        # shrink gently, down to the floor first; a spur that keeps clashing at its floor for
        # CLASH_PATIENCE rounds (the other spur of the clash had room to give) lowers it: a quad
        # thinner than the clearance leaves its neighbours in the band
        for ring_i, k in bad:
            if depth[ring_i][k] <= floors[ring_i][k] * (1 + 1e-9):
                stuck[ring_i, k] = stuck.get((ring_i, k), 0) + 1
                if stuck[ring_i, k] >= CLASH_PATIENCE:
                    floors[ring_i][k] *= CLASH_SHRINK
            depth[ring_i][k] = max(depth[ring_i][k] * CLASH_SHRINK, floors[ring_i][k])
        for key in set(stuck) - bad:
            del stuck[key]
    return offsets


#: A reflex vertex keeps its own spur (``_own_spur``) beside an absorbed vertex turning at
#: least this much (a room's corner), not beside a ragged wall's small turns.
OWN_CORNER = math.radians(60.0)
#: ... where its chord's bisector leans more than this off its own (measured: 50 degrees in the
#: ragged room's seed 6; at most 35 on seed 2's 60 m floor, whose cells the own spurs made
#: worse there: 0.21-0.30 m feasible clearance beside corners).
OWN_LEAN = math.radians(45.0)


def _own_spur(u: Point, v: Point, w: Point, local: tuple[Point, Point], m: Point,
              half: float) -> tuple[Point, float]:
    """The spur direction at v, a reflex vertex whose kept neighbours are u and w (an absorbed
    vertex between), where the bisector of u-v-w leans more than OWN_LEAN off its own: its own
    bisector (of its wall neighbours ``local``), turned toward the
    bisector of u-v-w (``m``, ``half``) just enough that the quads on the chords v-w and u-v
    turn at least QUAD_TURN at v; that bisector where they cannot."""
    least = 2 * math.asin(QUAD_TURN)
    a_w = math.atan2(w[1] - v[1], w[0] - v[0])
    span = (math.atan2(u[1] - v[1], u[0] - v[0]) - a_w) % (2 * math.pi)
    if span <= 2 * least or span >= math.pi:
        return m, half
    m_own, _ = _bisector(local[0], v, local[1])
    if m[0] * m_own[0] + m[1] * m_own[1] >= math.cos(OWN_LEAN):
        return m, half
    phi = math.remainder(math.atan2(m_own[1], m_own[0]) - a_w, 2 * math.pi)
    phi = min(max(phi, least), span - least)
    return (math.cos(a_w + phi), math.sin(a_w + phi)), min(phi, span - phi)


#: Spurs from neighbouring convex wall vertices that would meet nearer the wall than this many
#: clearances are too close: the one of the two that turns less loses its spur (``_absorbed``).
ABSORB_DEPTH = 2.0
#: A convex wall vertex turning less than this (radians) loses its spur where it can.
ABSORB_TURN = math.radians(30.0)
#: Most wall edges a layer cell's run may span (each is a barrier row of its LP: a finely
#: traced curved wall would otherwise make one cell of hundreds).
MAX_RUN = 6


def _absorbed(rings: list[list[Point]], depth: float, fixed: dict[Point, Point] | None,
              goal: Point | None) -> set[Point]:
    """Convex wall vertices that get no spur: their layer cell spans the wall run through them.

    Two reasons. A spur between two layer cells at a convex vertex (the free space turns left
    there) is the bisector of two walls whose barrier lines cross on it: a vehicle riding one
    cell's barrier line into the next is on the next one's line at the spur and, one control
    step later, in its band (a ragged wall's 8 degree turn: 0.2 mm). A cell that holds both
    walls keeps both barriers. So every convex vertex turning less than ABSORB_TURN loses its
    spur where it can (larger turns get a corner cell, ``_corner_cells``); at a reflex vertex
    the next wall turns away and a spur is harmless. And spurs along the bisectors of two
    neighbouring convex vertices (a room's corner and the short ragged edge beside it) converge,
    and meet at ``L / (tan(t1 / 2) + tan(t2 / 2))`` from a wall edge of length L between turns
    t1 and t2: a short edge beside a corner leaves room only for a layer a few cm deep, whose
    cells hold no point clear of both walls (infeasible with a clearance). Where two spurs would
    meet nearer than ``depth``, the vertex that turns less is absorbed (the other if it may not
    be), the nearest meeting first. The layer is then made along the chord between the kept
    vertices, and the cell on that chord keeps the absorbed vertices on its wall (convex: they
    turn left). Throat vertices, the ends of a throat, the goal keep their spurs, and so does a
    vertex whose absorption would leave a cell turning less than QUAD_TURN at a spur's foot or
    a run of more than MAX_RUN edges."""
    fixed = fixed or {}
    out: set[Point] = set()
    if depth > 0:
        for ring in rings:
            if len(ring) >= 4:
                out |= _absorbed_ring(ring, depth, fixed, goal)
    return out


def _absorbed_ring(ring: list[Point], depth: float, fixed: dict[Point, Point],
                   goal: Point | None) -> set[Point]:
    """``_absorbed`` on one wall ring."""
    out: set[Point] = set()
    n = len(ring)
    turns = [_signed_turn(ring[k - 1], ring[k], ring[(k + 1) % n]) for k in range(n)]
    prev = [(k - 1) % n for k in range(n)]
    nxt = [(k + 1) % n for k in range(n)]
    alive = [True] * n
    count = [n]

    def absorb(x: int) -> bool:
        if (count[0] <= 3 or not (1e-6 < turns[x]) or (nxt[x] - prev[x]) % n > MAX_RUN
                or not _absorbable(ring, prev, nxt, x, fixed, goal)):
            return False
        a, b = prev[x], nxt[x]
        nxt[a], prev[b] = b, a
        alive[x] = False
        count[0] -= 1
        out.add(ring[x])
        return True

    def kept_turn(k: int) -> float:
        return _signed_turn(ring[prev[k]], ring[k], ring[nxt[k]])

    for x in sorted(range(n), key=lambda k: turns[k]):
        if turns[x] < ABSORB_TURN and alive[x] and abs(kept_turn(x)) < ABSORB_TURN:
            absorb(x)

    def meet(a: int) -> float:  # where the spurs of a and the next kept vertex meet
        b = nxt[a]
        ta, tb = kept_turn(a), kept_turn(b)
        denom = math.tan(ta / 2) + math.tan(tb / 2)
        if ta <= 0 and tb <= 0 or denom <= 1e-12:
            return math.inf
        return math.dist(ring[a], ring[b]) / denom

    heap = [(meet(k), k, nxt[k]) for k in range(n) if alive[k]]
    heap = [h for h in heap if h[0] < depth]
    heapq.heapify(heap)
    while heap:
        h, a, b = heapq.heappop(heap)
        if not (alive[a] and alive[b] and nxt[a] == b) or h != meet(a):
            continue
        for x in sorted((a, b), key=lambda k: kept_turn(k)):
            if absorb(x):
                for k in (prev[prev[x]], prev[x], nxt[x]):
                    if alive[k] and (m := meet(k)) < depth:
                        heapq.heappush(heap, (m, k, nxt[k]))
                break
    return out


def _absorbable(ring: list[Point], prev: list[int], nxt: list[int], x: int,
                fixed: dict[Point, Point], goal: Point | None) -> bool:
    """Whether ``ring[x]`` may lose its spur (see ``_absorbed``): ``prev`` and ``nxt`` link the
    vertices that keep theirs."""
    v = ring[x]
    if v in fixed or v == goal or any(fixed.get(ring[k]) == ring[k] for k in (prev[x], nxt[x])):
        return False
    n = len(ring)
    a, b = prev[x], nxt[x]
    for u, before_u, after_u in ((a, prev[a], b), (b, a, nxt[b])):  # the spurs that turn
        if ring[u] in fixed:
            continue  # a throat's spur: its cells are made for it
        m_u, _ = _bisector(ring[before_u], ring[u], ring[after_u])
        tip = (ring[u][0] + m_u[0], ring[u][1] + m_u[1])
        if (_turn(ring[(u - 1) % n], ring[u], tip) < QUAD_TURN
                or _turn(tip, ring[u], ring[(u + 1) % n]) < QUAD_TURN):
            return False
    return True


def _signed_turn(u: Point, v: Point, w: Point) -> float:
    """The turn at v in radians (positive: left), in (-pi, pi]."""
    a = math.atan2(v[1] - u[1], v[0] - u[0])
    b = math.atan2(w[1] - v[1], w[0] - v[0])
    return math.remainder(b - a, 2 * math.pi)


def _left_normal(u: Point, v: Point) -> Point:
    """Unit normal of u->v on its left (into the free space)."""
    return _unit(u[1] - v[1], v[0] - u[0])


def _bisector(u: Point, v: Point, w: Point) -> tuple[Point, float]:
    """Unit bisector at v into the free space (on the left of u->v->w) and half the angle."""
    b = _unit(w[0] - v[0], w[1] - v[1])
    a = _unit(u[0] - v[0], u[1] - v[1])
    angle = math.atan2(b[0] * a[1] - b[1] * a[0], b[0] * a[0] + b[1] * a[1]) % (2 * math.pi)
    half = angle / 2
    c, s = math.cos(half), math.sin(half)
    return (b[0] * c - b[1] * s, b[0] * s + b[1] * c), half


def _layer_clashes(rings: list[list[Point]], offsets: list[list[Point]],
                   free: ShPolygon, fixed: dict[Point, Point] | None = None,
                   ) -> tuple[set[tuple[int, int]], set[tuple[int, int]],
                              set[tuple[int, int]]]:
    """Wall vertices whose spur or offset edge leaves the free space or meets another's, or
    whose quad is not convex (the first set), and those whose quad is convex but turns less
    than QUAD_TURN somewhere (the second; the third: the deeper spur of such a quad when it is
    LOPSIDED times deeper than the other, shrunk alone). Edges along a throat, between two ``fixed``
    vertices, are the throat's own."""
    fixed = fixed or {}
    segs: list[tuple[Point, Point]] = []
    owner: list[tuple[tuple[int, int], ...]] = []
    for i, (ring, off) in enumerate(zip(rings, offsets)):
        n = len(ring)
        for k in range(n):
            if off[k] != ring[k]:
                segs.append((ring[k], off[k]))
                owner.append(((i, k),))
            if not (ring[k] in fixed and ring[(k + 1) % n] in fixed):
                segs.append((off[k], off[(k + 1) % n]))
                owner.append(((i, k), (i, (k + 1) % n)))
    lines = shapely.linestrings([[a, b] for a, b in segs])
    bad: set[tuple[int, int]] = set()
    shallow: set[tuple[int, int]] = set()
    lopsided: set[tuple[int, int]] = set()
    for i, (ring, off) in enumerate(zip(rings, offsets)):
        n = len(ring)
        for k in range(n):
            if ring[k] in fixed and ring[(k + 1) % n] in fixed:
                continue
            quad = [ring[k], ring[(k + 1) % n], off[(k + 1) % n], off[k]]
            turn = min(_turn(quad[j - 1], quad[j], quad[(j + 1) % 4]) for j in range(4))
            if turn <= 1e-6:
                bad.update({(i, k), (i, (k + 1) % n)})  # not strictly convex: shallower
            elif turn <= QUAD_TURN:
                # a spur much deeper than its neighbour (a corner's, beside a short wall)
                # makes the quad nearly a triangle however both shrink: the deeper one alone
                d0, d1 = _depth(off[k], quad[0], quad[1]), _depth(off[(k + 1) % n], quad[0],
                                                                  quad[1])
                if d0 > LOPSIDED * d1:
                    lopsided.add((i, k))
                elif d1 > LOPSIDED * d0:
                    lopsided.add((i, (k + 1) % n))
                else:
                    shallow.update({(i, k), (i, (k + 1) % n)})
    shapely.prepare(free)  # one index for all the segments (and every round of _layer)
    # covers(free, lines), not covered_by(lines, free): only a prepared *first* argument is used
    hit = np.flatnonzero(~shapely.covers(free, lines)).tolist()
    tree = shapely.STRtree(lines)
    # layers that meet without crossing (two spurs at their floors across a gap of exactly
    # twice the floor: a pillar 0.9 m off a wall, clearance 0.3) leave Delaunay a sliver of no
    # width between them, and segment recovery gives up: count edges that near as a clash
    x0, y0, x1, y1 = free.bounds
    near = CLASH_NEAR * max(x1 - x0, y1 - y0, 1.0)
    # (not where a throat's fixed spur ends on such an edge: the throat's cells are made for
    # it, and shrinking the other layer there thinned a pillar's cell to no progress)
    pinned = set(fixed) | set(fixed.values())
    left, right = tree.query(lines, predicate="intersects")
    crossing = set(zip(left.tolist(), right.tolist()))
    left, right = tree.query(lines, predicate="dwithin", distance=near)
    for a, b in zip(left.tolist(), right.tolist()):
        if a < b and not set(segs[a]) & set(segs[b]) and (
                (a, b) in crossing or not (set(segs[a]) | set(segs[b])) & pinned):
            hit += [a, b]
    # a spur that clashes is shortened alone: the offset edges at its end move with it, and
    # shortening their other ends too would thin a whole run of quads beside one crossing
    spurs = {owner[j][0] for j in hit if len(owner[j]) == 1}
    bad |= spurs
    for j in hit:
        if len(owner[j]) == 2 and not spurs & set(owner[j]):
            bad.update(owner[j])
    return bad, shallow - bad, lopsided - bad


#: Layer edges (of different wall vertices) nearer than this fraction of the map's extent clash.
CLASH_NEAR = 1e-7
#: A quad that turns too little is shrunk at its deeper spur alone when that spur is this many
#: times deeper than the other.
LOPSIDED = 1.25


def _depth(p: Point, a: Point, b: Point) -> float:
    """Distance of p from the line a-b."""
    return abs(_turn(a, b, p)) * math.dist(b, p)


def _unit(x: float, y: float) -> Point:
    n = math.hypot(x, y)
    return (x / n, y / n)


#: Walls of a free space from which ``_RayCaster.reach`` intersects a ray with the walls near it
#: only (below, one GEOS call on all of them is as fast).
NEAR_WALLS = 300


class _RayCaster:
    """Distances along rays from wall vertices to the walls of one free space.

    Exactly what intersecting the ray with the whole boundary gives (GEOS snaps where a ray
    grazes a wall, and then the grazed wall counts as hit), but that costs a pass over every
    wall per ray. When a caller only needs to know whether a wall is nearer than ``beyond``
    (the layer depth is ``min(cap, reach / 2.5)``), a short ray is enough: if no wall but the
    ones through the ray's start comes within ``1e-6 far`` of it, and those leave it at an angle,
    no snapping can make a hit nearer than ``beyond`` and the answer is ``far``.
    """

    def __init__(self, free: ShPolygon) -> None:
        x0, y0, x1, y1 = free.bounds
        self.far = 2 * math.hypot(x1 - x0, y1 - y0)
        self.boundary = free.boundary
        # GEOS's snapping tolerance grows with the coordinates' magnitude: far from the origin
        # (relative to the map's size) the short ray may not be enough
        self.short_ok = max(abs(x0), abs(y0), abs(x1), abs(y1)) <= 1e3 * self.far
        self.segments = np.concatenate([np.stack([c[:-1], c[1:]], axis=1) for c in
                                        (shapely.get_coordinates(r) for r in
                                         (free.exterior, *free.interiors))])
        self.lines = shapely.linestrings(self.segments)
        self.tree = shapely.STRtree(self.lines)
        # the walls that hold the boundary's extreme coordinates: GEOS's snapping tolerance (if
        # it has to snap) follows the inputs' envelope, which these keep that of every wall
        ends = self.segments.reshape(-1, 2)
        self.extremes = sorted({int(k) // 2 for k in (ends[:, 0].argmin(), ends[:, 0].argmax(),
                                                      ends[:, 1].argmin(), ends[:, 1].argmax())})
        self.ends = [np.ascontiguousarray(self.segments[:, i, j]) for i in (0, 1) for j in (0, 1)]

    def reach(self, q: Point, m: Point, *, beyond: float = math.inf) -> float:
        """Distance from q along m to the next wall (the ray starts just off q), or ``far``
        when no wall is nearer than ``beyond``."""
        far = self.far
        if self.short_ok and beyond < far and self._clear(q, m, beyond * (1 + 1e-6)):
            return far
        end = (q[0] + far * m[0], q[1] + far * m[1])
        ray = shapely.LineString([q, end])
        best = far
        # on a large map, the ray against the walls near it only, not a pass over every wall
        walls = (self.boundary if len(self.segments) < NEAR_WALLS
                 else shapely.multilinestrings(self.lines[self._near(q, end, 2e-6 * far)]))
        for x, y in shapely.get_coordinates(ray.intersection(walls)):
            d = math.hypot(x - q[0], y - q[1])
            if d > 1e-6 * far:  # not the wall the ray starts on (a cut point is a hair off it)
                best = min(best, d)
        return best

    def _near(self, q: Point, end: Point, pad: float) -> list[int]:
        """The walls that may come within ``pad / 2`` of the segment q-end (a superset: those
        whose ends straddle its line within ``pad`` and whose span along it overlaps it), and
        the walls in ``extremes``. A wall farther than 1e-6 far meets no part of the ray,
        snapped or not: intersecting the ray with these alone is intersecting it with all."""
        length = math.hypot(end[0] - q[0], end[1] - q[1])
        ux, uy = (end[0] - q[0]) / length, (end[1] - q[1]) / length
        ax, ay = self.ends[0] - q[0], self.ends[1] - q[1]
        bx, by = self.ends[2] - q[0], self.ends[3] - q[1]
        sa, sb = ay * ux - ax * uy, by * ux - bx * uy  # across the ray
        ta, tb = ax * ux + ay * uy, bx * ux + by * uy  # along it
        keep = ((np.minimum(sa, sb) <= pad) & (np.maximum(sa, sb) >= -pad)
                & (np.maximum(ta, tb) >= -pad) & (np.minimum(ta, tb) <= length + pad))
        keep[self.extremes] = True
        return np.flatnonzero(keep).tolist()

    def _clear(self, q: Point, m: Point, length: float) -> bool:
        """No wall within ``1e-6 far`` of the ray's first ``length`` but those through q, and
        those at an angle of more than half a degree to the ray."""
        margin = 1e-6 * self.far
        reach = length + margin
        short = shapely.LineString([q, (q[0] + reach * m[0], q[1] + reach * m[1])])
        near = self.tree.query(short, predicate="dwithin", distance=margin)
        a, b = self.segments[near, 0], self.segments[near, 1]
        d = b - a
        norm = np.hypot(d[:, 0], d[:, 1])
        t = np.clip(((q[0] - a[:, 0]) * d[:, 0] + (q[1] - a[:, 1]) * d[:, 1]) / norm ** 2, 0, 1)
        off = np.hypot(a[:, 0] + t * d[:, 0] - q[0], a[:, 1] + t * d[:, 1] - q[1])
        sin = np.abs(d[:, 0] * m[1] - d[:, 1] * m[0]) / norm
        return bool(((off <= 1e-10 * self.far) & (sin > 0.01)).all())


def _wall_pieces(coords: list[Point], step: float, cuts: set[Point],
                 tol: float) -> list[tuple[Point, Point]]:
    """The edges of a closed ring, cut at the points of ``cuts`` on them, then into pieces of at
    most ``step``."""
    pieces: list[tuple[Point, Point]] = []
    for a, b in itertools.pairwise(coords):
        on = sorted((c for c in cuts if _on_segment(c, a, b, tol)), key=lambda c: math.dist(a, c))
        stops = [a, *on, b]
        for p, q in itertools.pairwise(stops):
            length = math.dist(p, q)
            n = max(1, math.ceil(length / step - 1e-9)) if math.isfinite(step) else 1
            ends = [p] + [(p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n)
                          for k in range(1, n)] + [q]
            pieces.extend(itertools.pairwise(ends))
    return pieces


def _lattice(free: ShPolygon, step: float) -> set[Point]:
    """Interior points on a triangular lattice of spacing ``step``, kept a third of it off walls."""
    x0, y0, x1, y1 = free.bounds
    rows = np.arange(y0 + step / 2, y1, step * math.sqrt(3) / 2)
    pts = []
    for r, y in enumerate(rows):
        xs = np.arange(x0 + (step / 2 if r % 2 else step), x1, step)
        pts.append(np.stack([xs, np.full(len(xs), y)], axis=1))
    if not pts:
        return set()
    grid = np.vstack(pts)
    inside = shapely.contains_xy(free, grid[:, 0], grid[:, 1])
    grid = grid[inside]
    far = shapely.distance(free.boundary, shapely.points(grid)) >= step / 3
    return {(float(x) + 0.05 * step * _jitter((x, y)), float(y) + 0.05 * step * _jitter((y, x)))
            for x, y in grid[far]}


class _VertexPool:
    """Vertices shared by index, so that neighbouring cells hold identical coordinates."""

    def __init__(self) -> None:
        self.points: list[Point] = []
        self.index: dict[Point, int] = {}

    def add(self, p: Point) -> int:
        key = (float(p[0]), float(p[1]))
        if key not in self.index:
            self.index[key] = len(self.points)
            self.points.append(key)
        return self.index[key]

    def cycle(self, ring: Sequence[Point]) -> list[int]:
        ids = [self.add(p) for p in ring]
        if signed_area([self.points[k] for k in ids]) < 0:
            ids.reverse()
        return ids


def _inside_any(cells: list[list[int]], pool: _VertexPool,
                regions: Sequence[Polygon]) -> frozenset[int]:
    """Indices of the cells whose centroid lies in one of ``regions``."""
    if not regions:
        return frozenset()
    polys = [ShPolygon(r) for r in regions]
    tree = shapely.STRtree(polys)
    points = shapely.points([centroid([pool.points[k] for k in c]) for c in cells])
    hit, _ = tree.query(points, predicate="within")
    return frozenset(hit.tolist())


def _merge(cells: list[list[int]], pool: _VertexPool, limit: float | None,
           keep: frozenset[int] = frozenset(),
           frozen: frozenset[int] = frozenset()) -> list[list[int]]:
    """Hertel-Mehlhorn: drop shared edges, longest first, while the union stays convex.

    The union must turn strictly at every vertex another cell also uses: a straight vertex there
    would put a face in line with a neighbour's face, and when either is an exit face the exit
    line's own barrier forbids crossing it (S_l = 0, or infeasible with a clearance). A vertex
    in ``keep`` (the goal) never joins two of its cells; a cell in ``frozen`` joins none.
    """
    pts = pool.points
    alive: dict[int, list[int]] = dict(enumerate(cells))
    owner: dict[tuple[int, int], int] = {}
    users: dict[int, set[int]] = {}
    for c, cyc in alive.items():
        for a, b in zip(cyc, cyc[1:] + cyc[:1]):
            owner[(a, b)] = c
            users.setdefault(a, set()).add(c)
    diagonals = sorted({(min(a, b), max(a, b)) for (a, b) in owner if (b, a) in owner},
                       key=lambda e: (-math.dist(pts[e[0]], pts[e[1]]), e))
    for a, b in diagonals:
        p, q = owner.get((a, b)), owner.get((b, a))
        if p is None or q is None or p == q or p in frozen or q in frozen:
            continue
        if keep and keep & set(alive[p]) & set(alive[q]):
            continue
        merged = _join(alive[p], alive[q], a, b)
        if merged is None:
            continue
        shared = {v for v in (a, b) if users[v] - {p, q}}
        if not _convex_at(merged, pts, (a, b), strict=shared):
            continue
        if limit is not None and diameter([pts[k] for k in merged]) > limit:
            continue
        for cyc in (alive[p], alive[q]):
            for u, v in zip(cyc, cyc[1:] + cyc[:1]):
                owner.pop((u, v), None)
                users[u].discard(p if cyc is alive[p] else q)
        del alive[q]
        alive[p] = merged
        for u, v in zip(merged, merged[1:] + merged[:1]):
            owner[(u, v)] = p
            users[u].add(p)
    return list(alive.values())


def _join(p: list[int], q: list[int], a: int, b: int) -> list[int] | None:
    """Union of two ccw cycles sharing the single edge a->b (in p) and b->a (in q)."""
    i = p.index(a)
    if p[(i + 1) % len(p)] != b:
        return None
    j = q.index(b)
    if q[(j + 1) % len(q)] != a:
        return None
    # walk p from b round to a, then q from a round to b (exclusive of the shared edge)
    p_walk = [p[(i + 1 + k) % len(p)] for k in range(len(p))]  # b ... a
    q_walk = [q[(j + 1 + k) % len(q)] for k in range(len(q))]  # a ... b
    merged = p_walk + q_walk[1:-1]
    return merged if len(set(merged)) == len(merged) else None


def _convex_at(cycle: list[int], pts: list[Point], at: tuple[int, int], *,
               strict: set[int]) -> bool:
    """Convex at the vertices ``at``; strictly (no straight angle) at those in ``strict``."""
    n = len(cycle)
    for k, v in enumerate(cycle):
        if v in at:
            turn = _turn(pts[cycle[k - 1]], pts[v], pts[cycle[(k + 1) % n]])
            if turn < (MERGE_TURN if v in strict else -_COLLINEAR):
                return False
    return True


def _turn(u: Point, v: Point, w: Point) -> float:
    """Sine of the turn at v (positive: left, as a ccw polygon turns)."""
    ax, ay, bx, by = v[0] - u[0], v[1] - u[1], w[0] - v[0], w[1] - v[1]
    norm = math.hypot(ax, ay) * math.hypot(bx, by)
    return (ax * by - ay * bx) / norm if norm > 0 else 0.0


def _drop_redundant(cells: list[list[int]], pool: _VertexPool,
                    keep: frozenset[int]) -> list[list[int]]:
    """Remove vertices that are straight (180 degrees) in every cell that has them."""
    pts = pool.points
    straight_in: dict[int, int] = {}
    used_in: dict[int, int] = {}
    for cell in cells:
        n = len(cell)
        for k, v in enumerate(cell):
            used_in[v] = used_in.get(v, 0) + 1
            if abs(_turn(pts[cell[k - 1]], pts[v], pts[cell[(k + 1) % n]])) <= _COLLINEAR:
                straight_in[v] = straight_in.get(v, 0) + 1
    drop = {v for v, count in straight_in.items() if count == used_in[v] and v not in keep}
    return [[v for v in cell if v not in drop] for cell in cells]


def _ordered(cells: list[list[int]], pool: _VertexPool) -> list[list[int]]:
    """Cells row by row (south to north, then west to east); each starts at its SW-most vertex."""
    pts = pool.points

    def start(cell: list[int]) -> list[int]:
        k = min(range(len(cell)), key=lambda i: (pts[cell[i]][1], pts[cell[i]][0]))
        return cell[k:] + cell[:k]

    def key(cell: list[int]) -> tuple[float, float]:
        c = centroid([pts[v] for v in cell])
        return (round(c[1], 6), round(c[0], 6))

    return [start(c) for c in sorted(cells, key=key)]


# --- goal split -----------------------------------------------------------------------------

def split_goal(cells: Sequence[Polygon], goal: Point, tol: float) -> list[Polygon]:
    """Make the goal a vertex of every cell containing it (paper, Section II-E).

    Cells that already have the goal as a vertex are left as they are. A cell holding the goal
    inside or on an edge is cut by rays from the goal into pieces whose angle at the goal is at
    most ``MAX_GOAL_WEDGE``; pieces replace the cell in place, each listed from the goal on.
    """
    g = (float(goal[0]), float(goal[1]))
    holders = [i for i, c in enumerate(cells) if _covers(c, g, tol)]
    if all(g in cells[i] for i in holders):
        return list(cells)
    out: list[Polygon] = []
    for i, cell in enumerate(cells):
        if i not in holders or g in cell:
            out.append(cell)
            continue
        out.extend(_wedges(_ccw(cell), g, tol))
    return out


def _covers(cell: Polygon, p: Point, tol: float) -> bool:
    """p within ``tol`` of the cell; a point beyond its bounding box (plus tol) is not."""
    xs, ys = [v[0] for v in cell], [v[1] for v in cell]
    if not (min(xs) - tol <= p[0] <= max(xs) + tol and min(ys) - tol <= p[1] <= max(ys) + tol):
        return False  # the box is the cheap test: a building floor has thousands of cells
    return bool(ShPolygon(cell).distance(shapely.Point(p)) <= tol)


def _ccw(cell: Polygon) -> Polygon:
    return cell if signed_area(cell) > 0 else (cell[0],) + tuple(reversed(cell[1:]))


def _wedges(cell: Polygon, g: Point, tol: float) -> list[Polygon]:
    """Fan a convex ccw cell from g (inside it or on its boundary) into convex wedges at g."""
    ring = list(cell)
    n = len(ring)
    on_edge = next((k for k in range(n) if _on_segment(g, ring[k], ring[(k + 1) % n], tol)), None)
    if on_edge is not None:  # g on the boundary: the ring starts and ends at g (a 180 degree vertex)
        ring = ring[on_edge + 1:] + ring[:on_edge + 1]
        angles = [_angle(g, ring[k], ring[k + 1]) for k in range(len(ring) - 1)]
        return [(g,) + tuple(ring[a:b + 1]) for a, b in _fan(angles, closed=False)]
    angles = [_angle(g, ring[k], ring[(k + 1) % n]) for k in range(n)]
    pieces = []
    for a, b in _fan(angles, closed=True):
        pieces.append((g,) + tuple(ring[(a + k) % n] for k in range(b - a + 1)))
    return pieces


def _fan(angles: list[float], *, closed: bool) -> list[tuple[int, int]]:
    """Group consecutive wedge angles into runs of total at most MAX_GOAL_WEDGE.

    Returns (first, last) vertex positions of each run; for a closed fan, positions may exceed
    ``len(angles)`` and wrap. Tries every start of a closed fan and keeps the fewest runs, then the
    smallest largest run.
    """
    n = len(angles)
    starts = range(n) if closed else range(1)
    best: tuple[int, float, list[tuple[int, int]]] | None = None
    for s in starts:
        runs, first, total = [], s, 0.0
        for k in range(s, s + n):
            a = angles[k % n]
            if total > 0 and total + a > MAX_GOAL_WEDGE:
                runs.append((first, k))
                first, total = k, 0.0
            total += a
        runs.append((first, s + n))
        widest = max(sum(angles[k % n] for k in range(a, b)) for a, b in runs)
        if best is None or (len(runs), widest) < (best[0], best[1]):
            best = (len(runs), widest, runs)
    assert best is not None
    return best[2]


def _angle(g: Point, p: Point, q: Point) -> float:
    a = math.atan2(p[1] - g[1], p[0] - g[0])
    b = math.atan2(q[1] - g[1], q[0] - g[0])
    return (b - a) % (2 * math.pi)


def _on_segment(p: Point, a: Point, b: Point, tol: float) -> bool:
    return p != a and p != b and bool(
        shapely.LineString([a, b]).distance(shapely.Point(p)) <= tol)


# --- corners --------------------------------------------------------------------------------

def _corners(cells: list[Polygon], ids: list[tuple[int, ...]],
             neighbors: tuple[tuple[int | None, ...], ...],
             points: tuple[Point, ...]) -> tuple[tuple[tuple[int, Point], ...], ...]:
    """Reflex corners of the free space, per cell that touches them at a vertex alone (lp.md)."""
    angle_sum: dict[int, float] = {}
    walls: dict[int, list[tuple[float, float]]] = {}
    for cell, cell_ids, nbrs in zip(cells, ids, neighbors):
        n = len(cell)
        for k, v in enumerate(cell_ids):
            angle_sum[v] = angle_sum.get(v, 0.0) + _interior_angle(cell[k - 1], cell[k],
                                                                   cell[(k + 1) % n])
            for face in (k - 1, k):  # the two faces at vertex k
                if nbrs[face % n] is None:
                    walls.setdefault(v, []).append(outward_normal(cell, face % n))
    bisector: dict[int, Point] = {}
    for v, normals in walls.items():
        if len(normals) == 2 and angle_sum[v] > math.pi * (1 + 1e-9):
            mx, my = -(normals[0][0] + normals[1][0]), -(normals[0][1] + normals[1][1])
            norm = math.hypot(mx, my)
            if norm > 1e-12:
                bisector[v] = (mx / norm, my / norm)
    out = []
    for cell, cell_ids, nbrs in zip(cells, ids, neighbors):
        n = len(cell)
        row = tuple((k, bisector[v]) for k, v in enumerate(cell_ids)
                    if v in bisector and nbrs[k] is not None and nbrs[(k - 1) % n] is not None)
        out.append(row)
    return tuple(out)


def _interior_angle(u: Point, v: Point, w: Point) -> float:
    """Interior angle at v of a ccw convex polygon, in (0, pi]."""
    a = math.atan2(u[1] - v[1], u[0] - v[0])
    b = math.atan2(w[1] - v[1], w[0] - v[0])
    return (a - b) % (2 * math.pi)


# --- small helpers --------------------------------------------------------------------------

def outward_normal(cell: Polygon, face: int) -> tuple[float, float]:
    """Outward unit normal of face ``face`` of a ccw cell."""
    (x0, y0), (x1, y1) = cell[face], cell[(face + 1) % len(cell)]
    dx, dy = x1 - x0, y1 - y0
    norm = math.hypot(dx, dy)
    return (dy / norm, -dx / norm)
