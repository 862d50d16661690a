"""Clean a raw free space (shapely, map-frame metres): specks, narrow gaps, one region, simplified.

Pure: geometry in, geometry and counts out. The steps, in order:

1. *specks*: obstacles (holes of the free space) smaller than ``min_area_m2`` are sensor noise and
   are dropped (the free space is filled over them);
2. *gaps*: every passage narrower than ``min_gap_m`` is closed. This is a morphological closing of
   the obstacles (an opening of the free space) by a disc of diameter ``min_gap_m``; a round
   closing alone would also round every inside corner of the walls by up to 0.41 of the radius,
   and a mitred one (which keeps corners exact) closes diagonal gaps up to sqrt(2) wider than
   asked, so the closed set is their intersection: what both close. That is exact on the walls
   and closes a gap iff it is narrower than ``min_gap_m`` (up to the disc's polygonal
   approximation, 0.2 % of the radius). Openings in walls thinner than the disc, which the
   closing leaves open (discs reach in from both sides), are plugged where the disc centres'
   free space is not connected through them (``_plugs``);
3. *region*: the free region containing the given points (the goal or the patrol waypoints), or
   the largest; the others are dropped;
4. *simplify*: Douglas-Peucker within ``tolerance_m`` keeping the topology, then an opening by
   0.1 mm so that no two walls touch (mission.md: obstacles do not touch each other or the
   boundary).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.affinity
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry import Point as ShPoint
from shapely.geometry.base import BaseGeometry

from ..errors import MapError

Point = tuple[float, float]
#: Walls closer than this (m) after simplification are opened apart (mission.md: obstacles apart).
SEPARATION_M = 1e-4
#: Main wall directions within this (degrees) of the map's axes are taken as the axes.
AXES_DEG = 1.0
_MITRE = {"join_style": "mitre", "mitre_limit": 10.0}


@dataclass(frozen=True, slots=True)
class CleanOptions:
    """Lengths in m, areas in m^2. ``clearance_m`` is the vehicle's, for the goal check."""

    min_gap_m: float
    tolerance_m: float
    min_area_m2: float
    clearance_m: float


@dataclass(frozen=True, slots=True)
class Cleaned:
    """The kept free region and what was taken away, for the header comment and the plot."""

    free: Polygon
    specks: tuple[Polygon, ...]        # obstacles dropped as noise
    closed: tuple[Polygon, ...]        # gaps closed (now obstacle)
    dropped: tuple[Polygon, ...]       # free regions not kept
    vertices_before: int
    vertices_after: int


def polygons(geom: BaseGeometry) -> list[Polygon]:
    """The polygons of a geometry (a Polygon, a MultiPolygon or a collection), non-empty ones."""
    if isinstance(geom, Polygon):
        return [geom] if not geom.is_empty else []
    if hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in polygons(g)]
    return []


def vertex_count(geom: BaseGeometry) -> int:
    """Vertices of the rings of a (multi)polygon, each ring's closing vertex not counted."""
    return sum(len(r.coords) - 1 for p in polygons(geom) for r in (p.exterior, *p.interiors))


def clean(free: BaseGeometry, options: CleanOptions, points: Sequence[Point], *,
          source: str) -> Cleaned:
    """The cleaned free region containing ``points`` (or the largest). Raises MapError."""
    raw = [q for p in polygons(free)
           for q in (polygons(shapely.make_valid(p)) if not p.is_valid else [p])]
    raw = [q for p in raw for q in polygons(p.simplify(0)) if q.area > 0]
    if not raw:
        raise MapError(source, "no free space in the map (every pixel or shape is an obstacle)")
    before = sum(vertex_count(p) for p in raw)
    unspecked, specks = _drop_specks(raw, options.min_area_m2)
    opened, closed = close_gaps(unspecked, options.min_gap_m)
    regions = polygons(opened)
    if not regions:
        raise MapError(source, f"no free region is wider than --min-gap {options.min_gap_m:g} m; "
                       "lower --min-gap")
    keep = _region(regions, points, unspecked, closed, options, source)
    dropped = tuple(r for r in regions if r is not keep and r.area >= options.min_area_m2)
    near = keep.buffer(options.min_gap_m)
    closed = [p for p in closed if near.intersects(p)]
    simple = keep.simplify(options.tolerance_m, preserve_topology=True)
    simple = separate(rectify(simple, options.tolerance_m, raw=keep), points)
    return Cleaned(free=simple, specks=tuple(specks), closed=tuple(closed), dropped=dropped,
                   vertices_before=before, vertices_after=vertex_count(simple))


def _drop_specks(raw: list[Polygon], min_area: float) -> tuple[list[Polygon], list[Polygon]]:
    kept, specks = [], []
    for p in raw:
        holes = [Polygon(h) for h in p.interiors]
        small = [h for h in holes if h.area < min_area]
        specks += small
        kept.append(Polygon(p.exterior, [h.exterior for h in holes if h.area >= min_area])
                    if small else p)
    return kept, specks


def close_gaps(regions: list[Polygon], min_gap: float) -> tuple[BaseGeometry, list[Polygon]]:
    """Free space with every passage narrower than ``min_gap`` closed, and the closed pieces."""
    free = shapely.union_all(regions)
    if min_gap <= 0:
        return free, []
    r = min_gap / 2.0
    minx, miny, maxx, maxy = free.bounds
    world = shapely.box(minx, miny, maxx, maxy).buffer(2.0 * min_gap, **_MITRE)
    walls = world.difference(free)
    mitred = walls.buffer(r, **_MITRE).buffer(-r, **_MITRE)
    # 16 segments a quarter: the disc's polygon is within 0.2 % of its radius
    rounded = walls.buffer(r, quad_segs=16).buffer(-r, quad_segs=16)
    added = mitred.intersection(rounded).difference(walls).intersection(free)
    # the two closings meet the walls on slightly different polygons: keep only real pieces
    floor = (min_gap / 100.0) ** 2
    pieces = [p for p in polygons(added) if p.area > floor and _thickness(p) > min_gap / 200.0]
    pieces += _plugs(free, r, floor)
    if not pieces:
        return free, []
    return free.difference(shapely.union_all(pieces)), pieces


def _plugs(free: BaseGeometry, r: float, floor: float) -> list[Polygon]:
    """Plugs for openings in thin walls that a disc of radius ``r`` cannot pass.

    The closing above fills what no disc reaches; in a doorway narrower than the disc through a
    wall thinner than it, discs poke in from both sides and reach every point, yet none passes.
    Passage is connectivity of the eroded free space (the disc centres): where the dilations of
    two of its components overlap, the overlap is the opening, and it is closed.
    """
    centres = polygons(free.buffer(-r, quad_segs=16))
    if len(centres) < 2:
        return []
    reach = [c.buffer(r, quad_segs=16) for c in centres]
    tree = shapely.STRtree(reach)
    left, right = tree.query(reach, predicate="intersects")
    overlaps = [reach[i].intersection(reach[j]) for i, j in zip(left.tolist(), right.tolist())
                if i < j]
    if not overlaps:
        return []
    plugs = shapely.union_all(overlaps).intersection(free)
    return [p for p in polygons(plugs) if p.area > floor]


def _thickness(p: Polygon) -> float:
    return float(2.0 * p.area / max(p.length, 1e-12))


def _region(regions: list[Polygon], points: Sequence[Point], unspecked: list[Polygon],
            closed: list[Polygon], options: CleanOptions, source: str) -> Polygon:
    if not points:
        return max(regions, key=lambda p: p.area)
    tree = shapely.STRtree(regions)
    found: list[int] = []
    for k, pt in enumerate(points):
        hits = [int(i) for i in tree.query(ShPoint(pt), predicate="covered_by")]
        if not hits:
            raise MapError(source, _why_not_free(pt, k, len(points), unspecked, closed, options))
        found.append(hits[0])
        clear = regions[hits[0]].exterior.distance(ShPoint(pt))
        clear = min([clear] + [ShPoint(pt).distance(h) for h in regions[hits[0]].interiors])
        if clear < options.clearance_m:
            raise MapError(source, f"{_what(pt, k, len(points))} is {clear:.2f} m from a wall; "
                           f"the vehicle needs {options.clearance_m:g} m (--clearance): move it")
    if len(set(found)) > 1:
        a = found.index(found[-1]) if found[0] != found[-1] else found.index(
            next(f for f in found if f != found[0]))
        raise MapError(source, f"{_what(points[a], a, len(points))} is not connected to "
                       f"{_what(points[0], 0, len(points))} (a wall or a gap narrower than "
                       f"--min-gap {options.min_gap_m:g} m lies between them)")
    return regions[found[0]]


def _what(pt: Point, k: int, n: int) -> str:
    name = "goal" if n == 1 else f"waypoint {k + 1}"
    return f"{name} [{pt[0]:g}, {pt[1]:g}]"


def _why_not_free(pt: Point, k: int, n: int, unspecked: list[Polygon], closed: list[Polygon],
                  options: CleanOptions) -> str:
    p = ShPoint(pt)
    what = _what(pt, k, n)
    if any(c.covers(p) for c in closed):
        return (f"{what} is in a passage narrower than --min-gap {options.min_gap_m:g} m (closed "
                "as too narrow for the vehicle); move it or lower --min-gap")
    if any(r.covers(p) for r in unspecked):
        return (f"{what} is in a region narrower than --min-gap {options.min_gap_m:g} m; move "
                "it or lower --min-gap")
    return f"{what} is in an obstacle (occupied or unknown space); move it into the free space"


def rectify(free: Polygon, tolerance: float, *, max_angle_deg: float = 3.0,
            raw: BaseGeometry | None = None) -> Polygon:
    """Walls nearly along the floor's two main directions made exactly straight and square.

    The main directions are the length-weighted mean of the edge angles modulo 90 degrees (a
    floor's walls are mostly at right angles), the map's own axes when within AXES_DEG. An edge
    within ``max_angle_deg`` of one of them whose ends differ across it by at most ``tolerance``
    is put on one line, at the mean of its ends; a vertex between two such edges of the two
    directions becomes their exact corner. A short diagonal that simplification cut across such
    a corner is put back to the corner when the ``raw`` outline passes within ``tolerance`` of
    it. The result is returned only if it is a valid polygon of the same holes; else ``free``.
    """
    rings = [np.asarray(r.coords)[:-1] for r in (free.exterior, *free.interiors)]
    edges = np.concatenate([np.roll(r, -1, axis=0) - r for r in rings])
    length = np.hypot(edges[:, 0], edges[:, 1])
    four = 4.0 * np.arctan2(edges[:, 1], edges[:, 0])
    theta = math.atan2(float((length * np.sin(four)).sum()),
                       float((length * np.cos(four)).sum())) / 4.0
    # again from the edges near those directions only (diagonals pull the mean)
    near = np.abs(np.angle(np.exp(1j * (four - 4.0 * theta)))) <= 4.0 * math.radians(max_angle_deg)
    if near.any():
        theta = math.atan2(float((length * np.sin(four))[near].sum()),
                           float((length * np.cos(four))[near].sum())) / 4.0
    if abs(theta) < math.radians(AXES_DEG):
        theta = 0.0    # square to the map's own axes, as SLAM maps and drawings usually are
    c, s = math.cos(theta), math.sin(theta)
    outline = None if raw is None else shapely.affinity.rotate(
        raw.boundary, -theta, origin=(0.0, 0.0), use_radians=True)
    fixed = [_rectify_ring(r @ np.array([[c, -s], [s, c]]), tolerance, max_angle_deg, outline)
             @ np.array([[c, s], [-s, c]]) for r in rings]
    out = Polygon(fixed[0], fixed[1:]).simplify(0)
    if (not isinstance(out, Polygon) or not out.is_valid
            or len(out.interiors) != len(free.interiors)):
        return free
    return out


def _rectify_ring(r: np.ndarray, tolerance: float, max_angle_deg: float,
                  outline: BaseGeometry | None) -> np.ndarray:
    """One ring in the frame of the main directions (x, y): snap near-axis edges."""
    nxt = np.roll(r, -1, axis=0)
    d = nxt - r
    slope = math.tan(math.radians(max_angle_deg))
    horizontal = (np.abs(d[:, 1]) <= slope * np.abs(d[:, 0])) & (np.abs(d[:, 1]) <= tolerance)
    vertical = (np.abs(d[:, 0]) <= slope * np.abs(d[:, 1])) & (np.abs(d[:, 0]) <= tolerance)
    out = r.copy()
    n = len(r)
    for axis, snap in ((1, horizontal), (0, vertical)):
        # a run of consecutive snapped edges lies on one line: its ends' mean, by length
        runs = _runs(snap)
        for start, count in runs:
            idx = [(start + k) % n for k in range(count + 1)]
            w = np.array([np.hypot(*d[i]) for i in idx[:-1]])
            mid = np.array([(r[i, axis] + r[(i + 1) % n, axis]) / 2 for i in idx[:-1]])
            out[idx, axis] = float((w * mid).sum() / max(w.sum(), 1e-12))
    if outline is not None:
        _square_corners(out, horizontal, vertical, tolerance, outline)
    return out


def _square_corners(r: np.ndarray, horizontal: np.ndarray, vertical: np.ndarray,
                    tolerance: float, outline: BaseGeometry) -> None:
    """Put back the corners cut by short diagonals between a horizontal and a vertical edge."""
    n = len(r)
    straight = horizontal | vertical
    for i in range(n):
        before, after = (i - 1) % n, (i + 1) % n
        if straight[i] or not (straight[before] and straight[after]):
            continue
        if horizontal[before] == horizontal[after]:
            continue
        a, b = r[i], r[after]
        if math.hypot(*(b - a)) > 6.0 * tolerance:
            continue
        corner = (np.array([b[0], a[1]]) if horizontal[before] else np.array([a[0], b[1]]))
        if outline.distance(ShPoint(corner)) <= tolerance:
            r[i] = corner
            r[after] = corner


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal cyclic runs of True: (first index, length)."""
    n = len(flags)
    if flags.all():
        return [(0, n)]
    runs = []
    k = 0
    start = int(np.argmin(flags))      # a False: runs do not wrap past it
    while k < n:
        i = (start + k) % n
        if flags[i]:
            j = k
            while j < n and flags[(start + j) % n]:
                j += 1
            runs.append((i, j - k))
            k = j
        else:
            k += 1
    return runs


def separate(free: BaseGeometry, points: Sequence[Point]) -> Polygon:
    """Open the free space by SEPARATION_M so no two walls touch; the piece with ``points``."""
    opened = polygons(free.buffer(-SEPARATION_M, **_MITRE).buffer(SEPARATION_M, **_MITRE))
    if not opened:
        return Polygon()
    if points:
        for p in opened:
            if p.buffer(SEPARATION_M).covers(ShPoint(points[0])):
                return p
    return max(opened, key=lambda p: p.area)


def suggested_tolerance(free: Polygon, limit: int, tolerance: float) -> float:
    """A tolerance (m) that would bring the vertex count near ``limit``: a hint for the error."""
    n = vertex_count(free)
    return tolerance * max(2.0, math.sqrt(n / max(limit, 1)))


def as_multipolygon(polys: Sequence[Polygon]) -> MultiPolygon:
    """A MultiPolygon of polygons (for plotting)."""
    return MultiPolygon([p for p in polys if not p.is_empty])
