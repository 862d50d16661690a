"""Geometric checks of a mission (mission.md): polygons, obstacles, explicit cells, goal, waypoints.

Each check raises MissionError at the key path of the first thing it finds wrong. Lengths are
compared with a tolerance relative to the map's extent (``tolerances``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import LinearRing
from shapely.geometry import Point as ShPoint
from shapely.geometry import Polygon as ShPolygon

from ..errors import MissionError
from ..freespace import cells_union
from ..mission import Goal, Mission, Patrol, PatrolCells, check_thickness
from ..mission import load as load_unchecked
from ..polygon import Point, Polygon, signed_area


@dataclass(frozen=True, slots=True)
class Tolerances:
    """``length`` in m and ``area`` in m^2 below which two things count as the same."""

    length: float
    area: float


def tolerances(boundary: Polygon) -> Tolerances:
    """Tolerances for a map, relative to the boundary's extent."""
    xs, ys = zip(*boundary)
    extent = max(max(xs) - min(xs), max(ys) - min(ys), 1.0)
    return Tolerances(length=1e-9 * extent, area=1e-9 * extent * extent)


def free_space(boundary: Polygon, obstacles: Sequence[Polygon]) -> ShPolygon:
    """The free space: the boundary minus the obstacles (a valid shapely polygon)."""
    return ShPolygon(boundary, [list(o) for o in obstacles])


def load(path: str | Path) -> Mission:
    """Read a mission file and run every check of mission.md on it. Raises MissionError."""
    mission = load_unchecked(path)
    check(mission)
    return mission


def check(mission: Mission) -> None:
    """Run every geometric check of mission.md on a structurally valid mission (``parse``'s)."""
    src = mission.source
    tol = tolerances(mission.boundary)
    check_polygon(mission.boundary, "map.boundary", src, tol)
    outer = ShPolygon(mission.boundary)
    for i, obstacle in enumerate(mission.obstacles):
        check_polygon(obstacle, f"map.obstacles[{i}]", src, tol)
        poly = ShPolygon(obstacle)
        if not outer.contains(poly) or outer.exterior.distance(poly) <= tol.length:
            what = "touches" if outer.contains(poly) else "is not inside"
            raise MissionError(src, f"map.obstacles[{i}]", f"{what} map.boundary; obstacles must "
                               "lie strictly inside the boundary")
    _check_obstacles_apart(mission.obstacles, src, tol)
    free = free_space(mission.boundary, mission.obstacles)
    if mission.cells is not None:
        check_cells(mission.cells, free, src, tol)
    objective = mission.objective
    if isinstance(objective, Goal):
        _check_goal(objective.point, free, mission, tol)
    elif isinstance(objective, Patrol):
        for i, waypoint in enumerate(objective.waypoints):
            if free.distance(ShPoint(waypoint)) > tol.length:
                raise MissionError(src, f"objective.patrol[{i}]",
                                   f"{list(waypoint)} is not in the free space{_where(waypoint, mission)}")
    elif isinstance(objective, PatrolCells):
        n = len(mission.cells or ())
        seen: set[int] = set()
        for i, c in enumerate(objective.cells):
            if not 0 <= c < n:
                raise MissionError(src, f"objective.patrol_cells[{i}]",
                                   f"cell {c} does not exist (cells are 0..{n - 1})")
            if c in seen:
                raise MissionError(src, f"objective.patrol_cells[{i}]",
                                   f"cell {c} appears twice; a patrol visits each cell once")
            seen.add(c)
    check_thickness(mission)  # after the checks above, which name degenerate polygons first


def check_polygon(polygon: Polygon, at: str, source: str, tol: Tolerances) -> None:
    """A polygon must be simple (no self-intersection) and enclose an area."""
    ring = LinearRing(polygon)
    # collinear vertices make a degenerate ring, which GEOS also calls not simple: say zero area
    if not ring.is_simple and shapely.MultiPoint(polygon).convex_hull.area > tol.area:
        raise MissionError(source, at, "polygon is self-intersecting")
    area = abs(signed_area(polygon))
    if area <= tol.area:
        raise MissionError(source, at, f"polygon has zero area ({area:.3g} m^2): are its vertices "
                           "collinear?")


def check_cells(cells: Sequence[Polygon], free: ShPolygon, source: str, tol: Tolerances) -> None:
    """Explicit cells: convex, inside the free space, no overlaps, cover it, no T-junctions.

    Whether the cells stay inside the free space is asked of their union once: the area it has
    outside bounds every cell's, and a cell's own difference with a free space of thousands of
    holes costs as much as the holes (quadratic on a building floor). Only when the union is out
    are the cells asked one by one, to name the first.
    """
    # every ring built and tested at once (shapely's vectorised calls); a cell that fails is
    # checked again alone, in order, for its error
    sizes = np.fromiter((len(c) for c in cells), dtype=np.int64, count=len(cells))
    coords = np.array([p for c in cells for p in c], dtype=float)
    rings = shapely.linearrings(coords, indices=np.repeat(np.arange(len(cells)), sizes))
    simple = shapely.is_simple(rings)
    for i, cell in enumerate(cells):
        if not simple[i] or abs(signed_area(cell)) <= tol.area:
            check_polygon(cell, f"map.cells[{i}]", source, tol)
        if (k := reflex_vertex(cell)) is not None:
            raise MissionError(source, f"map.cells[{i}]",
                               f"cell is not convex (at vertex {k}, {list(cell[k])})")
    polys = shapely.polygons(rings)
    union = shapely.union_all(polys)
    if union.difference(free).area > tol.area:
        for i, poly in enumerate(polys):
            outside = poly.difference(free)
            if outside.area > tol.area:
                raise MissionError(source, f"map.cells[{i}]", f"extends outside the free space "
                                   f"({outside.area:.3g} m^2 over a wall or obstacle, near "
                                   f"{_near(outside)})")
    tree = shapely.STRtree(polys)
    left, right = tree.query(polys, predicate="intersects")
    pair = left < right
    left, right = left[pair], right[pair]
    overlaps = shapely.area(shapely.intersection(polys[left], polys[right]))
    for i, j in zip(left[overlaps > tol.area].tolist(), right[overlaps > tol.area].tolist()):
        overlap = polys[i].intersection(polys[j]).area
        raise MissionError(source, f"map.cells[{j}]", f"overlaps map.cells[{i}] "
                           f"({overlap:.3g} m^2 near {_near(polys[i].intersection(polys[j]))})")
    missing = free.difference(union)
    if missing.area > tol.area:
        raise MissionError(source, "map.cells", f"cells do not cover the free space: "
                           f"{missing.area:.3g} m^2 uncovered near {_near(missing)}")
    _check_t_junctions(cells, source, tol)


def reflex_vertex(polygon: Polygon) -> int | None:
    """Index of the first vertex where a simple polygon turns against its orientation, if any.

    Collinear vertices (180 degrees) are allowed: neighbours may need them to share whole edges.
    """
    sign = 1.0 if signed_area(polygon) > 0 else -1.0
    n = len(polygon)
    for k in range(n):  # plain floats: numpy on a 4-vertex array costs more than it computes
        (ax, ay), (bx, by), (cx, cy) = polygon[k - 1], polygon[k], polygon[(k + 1) % n]
        px, py, qx, qy = bx - ax, by - ay, cx - bx, cy - by
        # sin of the turn angle: a relative test, so tiny and huge cells are judged alike
        if sign * (px * qy - py * qx) < -1e-9 * math.hypot(px, py) * math.hypot(qx, qy):
            return k
    return None


def _check_t_junctions(cells: Sequence[Polygon], source: str, tol: Tolerances) -> None:
    """Every vertex near another cell's edge must be an endpoint of that edge, exactly."""
    starts, ends, owner, index = [], [], [], []
    for i, cell in enumerate(cells):
        for k, p in enumerate(cell):
            starts.append(p)
            ends.append(cell[(k + 1) % len(cell)])
            owner.append(i)
            index.append(k)
    edges = shapely.linestrings(np.stack([np.asarray(starts), np.asarray(ends)], axis=1))
    points = shapely.points(np.asarray(starts))
    tree = shapely.STRtree(edges)
    pt_idx, edge_idx = tree.query(points, predicate="dwithin", distance=tol.length)
    for p, e in zip(pt_idx.tolist(), edge_idx.tolist()):
        if owner[p] == owner[e]:
            continue
        v, a, b = starts[p], starts[e], ends[e]
        if v == a or v == b:
            continue
        i, j = owner[p], owner[e]
        near = [w for w in (a, b) if max(abs(w[0] - v[0]), abs(w[1] - v[1])) <= 1e3 * tol.length]
        if near:
            raise MissionError(source, f"map.cells[{i}]", f"vertex {index[p]} {list(v)} almost "
                               f"equals vertex {list(near[0])} of map.cells[{j}]; shared vertices "
                               "must be written identically")
        raise MissionError(source, f"map.cells[{j}]", f"vertex {list(v)} of map.cells[{i}] lies "
                           f"inside edge {index[e]} of map.cells[{j}] (a T-junction): add it to "
                           f"map.cells[{j}] as a vertex so neighbours share whole edges")


def _check_obstacles_apart(obstacles: Sequence[Polygon], source: str, tol: Tolerances) -> None:
    if len(obstacles) < 2:
        return
    polys = [ShPolygon(o) for o in obstacles]
    tree = shapely.STRtree(polys)
    left, right = tree.query(polys, predicate="dwithin", distance=tol.length)
    for i, j in zip(left.tolist(), right.tolist()):
        if i < j:
            # sharing an edge or a point is touching; only a common area is overlapping
            what = "overlaps" if polys[i].intersection(polys[j]).area > tol.area else "touches"
            raise MissionError(source, f"map.obstacles[{j}]", f"{what} map.obstacles[{i}]; "
                               "merge them into one obstacle or keep them apart")


def _check_goal(goal: Point, free: ShPolygon, mission: Mission, tol: Tolerances) -> None:
    src, point = mission.source, ShPoint(goal)
    if free.distance(point) > tol.length:
        raise MissionError(src, "objective.goal",
                           f"{list(goal)} is not in the free space{_where(goal, mission)}")
    clearance = mission.vehicle.clearance
    wall = free.boundary.distance(point)
    if clearance > 0 and wall < clearance - tol.length:
        raise MissionError(src, "objective.goal", f"{list(goal)} is {wall:.3g} m from a wall, "
                           f"closer than vehicle.clearance {clearance:g} m")


def _where(p: Point, mission: Mission) -> str:
    point = ShPoint(p)
    if not ShPolygon(mission.boundary).covers(point):
        return " (outside map.boundary)"
    for i, obstacle in enumerate(mission.obstacles):
        if ShPolygon(obstacle).contains(point):
            return f" (inside map.obstacles[{i}])"
    return ""


def _near(geometry: shapely.Geometry) -> str:
    c = geometry.representative_point()
    return f"[{c.x:.3f}, {c.y:.3f}]"



# --- narrow places (issue 14) -------------------------------------------------------------------

#: What the planner's promise adds to twice the clearance (README, "What the planner promises"):
#: where every passage is at least 2 * clearance + PASSAGE_MARGIN wide and the free space shrunk
#: by the clearance is connected, auto cells plan.
PASSAGE_MARGIN = 0.1


@dataclass(frozen=True, slots=True)
class NarrowPlace:
    """A place of the free space narrower than the promise needs: ``width`` (m) across, at
    ``at``; ``kind`` "passage" (the free space shrunk by the clearance is cut or pinched there)
    or "gap" (a place cells fail in, too narrow for the clearance: a crack, a slot beside a
    cabinet)."""

    width: float
    at: Point
    kind: str

    def text(self, clearance: float, margin: float = PASSAGE_MARGIN) -> str:
        x, y = self.at
        if self.kind == "passage":
            return (f"passage {self.width:.2f} m wide at ({x:.2f}, {y:.2f}) is narrower than "
                    f"2 x clearance + {margin:g} m = {2 * clearance + margin:.2f} m")
        return (f"gap {self.width:.2f} m wide at ({x:.2f}, {y:.2f}) is narrower than "
                f"2 x clearance + {margin:g} m = {2 * clearance + margin:.2f} m: no cell there "
                "can hold the clearance from both its sides; widen it or make it part of the "
                "wall (map.boundary or map.obstacles)")


def narrow_places(free: ShPolygon, clearance: float, *, margin: float = PASSAGE_MARGIN,
                  cells: Sequence[Polygon] = ()) -> list[NarrowPlace]:
    """Where the free space breaks the promise: passages narrower than ``2 clearance + margin``
    (the free space shrunk by the clearance is cut there, or pinched to less than ``margin``),
    and, among ``cells`` (usually those that failed), the ones lying in a place that narrow.

    Widths are measured at the narrow place as twice its distance to the nearest wall (exact
    across a passage between parallel walls). Sorted narrowest first.
    """
    if clearance <= 0:
        return []
    walls = free.boundary
    out: list[NarrowPlace] = []
    shrunk = free.buffer(-clearance)
    parts = _parts(shrunk)
    if len(parts) > 1:  # cut: the narrowest link between each part and the largest one
        parts.sort(key=lambda g: -g.area)
        main = parts[0]
        for part in parts[1:]:
            a, b = shapely.ops.nearest_points(part, main)
            mid = ShPoint((a.x + b.x) / 2, (a.y + b.y) / 2)
            out.append(NarrowPlace(2 * walls.distance(mid), (mid.x, mid.y), "passage"))
    for part in parts:  # pinched: where the shrunk free space is thinner than the margin
        thick = part.buffer(-margin / 2)
        pieces = _parts(thick)
        if len(pieces) < 2:
            continue
        necks = part.difference(thick.buffer(margin / 2 * (1 + 1e-6)))
        for neck in _parts(necks):
            near = sum(1 for p in pieces if p.distance(neck) <= margin * 0.51)
            if near >= 2:
                c = neck.representative_point()
                out.append(NarrowPlace(2 * walls.distance(c), (c.x, c.y), "passage"))
    for cell in cells:
        # narrow where no point within clearance + margin of the cell is half the promised
        # width from the walls; its width is the one at the cell itself
        around = _widest_point(free, walls, cell, clearance + margin)
        at = _widest_point(free, walls, cell, 0.0)
        if around is None or at is None or around[0] >= 2 * clearance + margin:
            continue
        if not any(math.dist(at[1], p.at) < 2 * clearance for p in out):
            out.append(NarrowPlace(at[0], at[1], "gap"))
    return sorted(out, key=lambda p: p.width)


def _parts(geometry: shapely.Geometry) -> list[ShPolygon]:
    if geometry.is_empty:
        return []
    return [g for g in getattr(geometry, "geoms", [geometry]) if g.area > 0]


def _widest_point(free: ShPolygon, walls: shapely.Geometry, cell: Polygon,
                  reach: float) -> tuple[float, Point] | None:
    """The free width around a cell: twice the largest distance to a wall over the free space
    within ``reach`` of the cell (a grid of points), and where. A cell beside a wide place
    reaches into it; one in a crack or a slot does not."""
    region = free.intersection(ShPolygon(cell).buffer(reach) if reach > 0 else ShPolygon(cell))
    if region.is_empty:
        return None
    x0, y0, x1, y1 = region.bounds
    h = max(reach, math.sqrt(region.area)) / 6
    xs, ys = np.meshgrid(np.arange(x0, x1 + h, h), np.arange(y0, y1 + h, h))
    pts = shapely.points(xs.ravel(), ys.ravel())
    pts = pts[shapely.covers(region, pts)]
    pts = np.concatenate([pts, [region.representative_point()]])
    d = shapely.distance(walls, pts)
    k = int(np.argmax(d))
    return 2 * float(d[k]), (float(shapely.get_x(pts[k])), float(shapely.get_y(pts[k])))


@dataclass(frozen=True, slots=True)
class BandGap:
    """A point of cell ``cell`` at least the clearance from every wall but outside the cell's
    safe set (lp.md: some barrier ``h < 0``), by ``depth`` m: the deepest such point sampled."""

    cell: int
    at: Point
    depth: float
    wall_distance: float


def band_gaps(cells: Sequence[Polygon], neighbors: Sequence[Sequence[int | None]],
              corners: Sequence[Sequence[tuple[int, Point]]], clearance: float, *,
              step: float = 0.05) -> list[BandGap]:
    """Where "clear of the walls" does not imply "inside the cell's safe set": per cell, the
    deepest point (a grid of spacing ``step`` and points along every face) that is at least
    ``clearance`` from the walls (the free space's boundary: the union of the cells') while one
    of the cell's barriers is negative (its wall faces moved in by the clearance, its corner
    barriers at the clearance from their corners). lp.md promises nothing there: a vehicle that
    starts or enters a cell at such a point may come within less than the clearance of a wall.
    Near a reflex corner some depth is unavoidable: a corner barrier is a line, the band it
    approximates a disc (``clearance * (1 - cos 45 deg)`` at a square corner). Deepest first."""
    if clearance <= 0:
        return []
    walls = cells_union(cells).boundary
    out = []
    for i, (cell, nbrs, cell_corners) in enumerate(zip(cells, neighbors, corners)):
        rows = []
        n = len(cell)
        for k, nbr in enumerate(nbrs):
            if nbr is None:
                (x0, y0), (x1, y1) = cell[k], cell[(k + 1) % n]
                length = math.hypot(x1 - x0, y1 - y0)
                nx, ny = (y1 - y0) / length, (x0 - x1) / length
                rows.append((nx, ny, nx * x0 + ny * y0 - clearance))
        for k, (mx, my) in cell_corners:
            rows.append((-mx, -my, -(mx * cell[k][0] + my * cell[k][1]) - clearance))
        if not rows:
            continue
        poly = ShPolygon(cell)
        x0, y0, x1, y1 = poly.bounds
        gx, gy = np.meshgrid(np.arange(x0, x1 + step, step), np.arange(y0, y1 + step, step))
        pts = [np.column_stack([gx.ravel(), gy.ravel()])]
        for k in range(n):
            a, b = np.asarray(cell[k]), np.asarray(cell[(k + 1) % n])
            m = max(2, int(np.linalg.norm(b - a) / step) + 2)
            pts.append(a + np.linspace(0.0, 1.0, m)[:, None] * (b - a))
        P = np.concatenate(pts)
        P = P[shapely.intersects_xy(poly, P[:, 0], P[:, 1])]
        if len(P) == 0:
            continue
        R = np.asarray(rows)
        h = np.min(R[:, 2][None, :] - P @ R[:, :2].T, axis=1)  # each barrier's h, the least
        d = shapely.distance(walls, shapely.points(P))
        bad = (d >= clearance) & (h < 0)
        if bad.any():
            j = int(np.argmin(np.where(bad, h, np.inf)))
            out.append(BandGap(i, (float(P[j, 0]), float(P[j, 1])), float(-h[j]), float(d[j])))
    return sorted(out, key=lambda g: -g.depth)
