"""Cell graph and routing: each cell's exit toward the goal, or around a patrol cycle (paper II-F).

Distances are along the cell graph: from a cell's centroid to the midpoint of a shared face and on
to the neighbour's centroid. Exits follow a shortest-path tree, so routing is loop-free.
"""
from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from ..errors import MissionError
from ..gains import Exit, FaceExit, GoalExit
from .geometry import Decomposition
from ..mission import Goal, Mission, Patrol, PatrolCells
from ..polygon import Point, centroid


@dataclass(frozen=True, slots=True)
class Routing:
    """Exits per cell, the patrol cycle (empty for a goal) and the goal (None for a patrol).

    ``distance[i]`` is cell i's route length to the goal (or onto the cycle, 0 on it); any exit
    to a neighbour with a smaller distance keeps the routing loop-free.
    """

    exits: tuple[Exit, ...]
    cycle: tuple[int, ...]
    goal: Point | None
    distance: tuple[float, ...] = ()

    def alternatives(self, dec: Decomposition, cell: int) -> list[FaceExit]:
        """Other loop-free exits of a cell, best route first (none for goal and cycle cells)."""
        here = self.distance[cell]
        current = self.exits[cell]
        if not isinstance(current, FaceExit) or here == 0.0:
            return []
        centroids = _Centroids(dec)
        options = []
        for n, w in _edges(dec, centroids, cell):
            if self.distance[n] < here and n != current.next:
                face = face_between(dec, cell, n)
                assert face is not None
                options.append((self.distance[n] + w, FaceExit(face, n)))
        return [e for _, e in sorted(options, key=lambda t: (t[0], t[1].next))]


def route(mission: Mission, dec: Decomposition) -> Routing:
    """Exit of every cell for the mission's objective. Raises MissionError for a bad patrol."""
    objective = mission.objective
    if isinstance(objective, Goal):
        goal = (float(objective.point[0]), float(objective.point[1]))
        exits, distance = _goal_exits(dec, goal)
        return Routing(exits, (), goal, distance)
    if isinstance(objective, PatrolCells):
        cycle = _checked_cycle(dec, objective.cells, mission.source)
    else:
        assert isinstance(objective, Patrol)
        cycle = _waypoint_cycle(dec, objective.waypoints, mission.source)
    exits, distance = _patrol_exits(dec, cycle)
    return Routing(exits, cycle, None, distance)


def face_between(dec: Decomposition, a: int, b: int) -> int | None:
    """The face of cell ``a`` shared with cell ``b`` (the longest, if several), or None."""
    faces = [f for f, n in enumerate(dec.neighbors[a]) if n == b]
    if not faces:
        return None
    cell = dec.cells[a]
    return max(faces, key=lambda f: (math.dist(cell[f], cell[(f + 1) % len(cell)]), -f))


def _midpoint(dec: Decomposition, cell: int, face: int) -> Point:
    poly = dec.cells[cell]
    (x0, y0), (x1, y1) = poly[face], poly[(face + 1) % len(poly)]
    return ((x0 + x1) / 2, (y0 + y1) / 2)


class _Centroids:
    """Cell centroids computed on first use (routing looks at a few cells at a time)."""

    def __init__(self, dec: Decomposition) -> None:
        self.dec = dec
        self.cache: dict[int, Point] = {}

    def __getitem__(self, i: int) -> Point:
        if i not in self.cache:
            self.cache[i] = centroid(self.dec.cells[i])
        return self.cache[i]


def _edges(dec: Decomposition, centroids: Sequence[Point] | _Centroids,
           a: int) -> Iterable[tuple[int, float]]:
    for b in sorted({n for n in dec.neighbors[a] if n is not None}):
        face = face_between(dec, a, b)
        assert face is not None
        m = _midpoint(dec, a, face)
        yield b, math.dist(centroids[a], m) + math.dist(m, centroids[b])


def _dijkstra(dec: Decomposition, sources: dict[int, float],
              blocked: frozenset[int] = frozenset()) -> tuple[dict[int, float], dict[int, int]]:
    """Shortest distances from any source (with its start cost); ``prev`` points toward a source."""
    centroids = [centroid(c) for c in dec.cells]
    dist = dict(sources)
    prev: dict[int, int] = {}
    heap = [(d, c) for c, d in sources.items()]
    heapq.heapify(heap)
    done: set[int] = set()
    while heap:
        d, a = heapq.heappop(heap)
        if a in done:
            continue
        done.add(a)
        for b, w in _edges(dec, centroids, a):
            if b in blocked or b in done:
                continue
            if d + w < dist.get(b, math.inf):
                dist[b] = d + w
                prev[b] = a
                heapq.heappush(heap, (d + w, b))
    return dist, prev


def _goal_exits(dec: Decomposition, goal: Point) -> tuple[tuple[Exit, ...], tuple[float, ...]]:
    goal_cells = {i: math.dist(centroid(c), goal) for i, c in enumerate(dec.cells) if goal in c}
    if not goal_cells:
        raise MissionError("", "objective.goal", "the goal is not a vertex of any cell")
    dist, prev = _dijkstra(dec, goal_cells)
    exits: list[Exit] = []
    for i in range(len(dec.cells)):
        if i in goal_cells:
            exits.append(GoalExit(goal))
        elif i in prev:
            face = face_between(dec, i, prev[i])
            assert face is not None
            exits.append(FaceExit(face, prev[i]))
        else:
            raise MissionError("", "map", f"cell {i} is not connected to the goal")
    return tuple(exits), tuple(dist[i] for i in range(len(dec.cells)))


def _patrol_exits(dec: Decomposition,
                  cycle: tuple[int, ...]) -> tuple[tuple[Exit, ...], tuple[float, ...]]:
    on_cycle = {c: 0.0 for c in cycle}
    dist, prev = _dijkstra(dec, on_cycle)
    successor = {c: cycle[(k + 1) % len(cycle)] for k, c in enumerate(cycle)}
    exits: list[Exit] = []
    for i in range(len(dec.cells)):
        nxt = successor.get(i, prev.get(i))
        if nxt is None:
            raise MissionError("", "map", f"cell {i} is not connected to the patrol cycle")
        face = face_between(dec, i, nxt)
        assert face is not None
        exits.append(FaceExit(face, nxt))
    return tuple(exits), tuple(dist[i] for i in range(len(dec.cells)))


def _checked_cycle(dec: Decomposition, cells: tuple[int, ...], source: str) -> tuple[int, ...]:
    for k, a in enumerate(cells):
        b = cells[(k + 1) % len(cells)]
        if face_between(dec, a, b) is None:
            raise MissionError(source, f"objective.patrol_cells[{(k + 1) % len(cells)}]",
                               f"cell {b} does not share a face with cell {a} before it")
    return cells


def _cell_of(dec: Decomposition, p: Point) -> int | None:
    """Lowest-numbered cell that contains p (on its boundary counts)."""
    for i, cell in enumerate(dec.cells):
        n = len(cell)
        if all((cell[(k + 1) % n][0] - cell[k][0]) * (p[1] - cell[k][1])
               - (cell[(k + 1) % n][1] - cell[k][1]) * (p[0] - cell[k][0]) >= -1e-9
               for k in range(n)):
            return i
    return None


def _waypoint_cycle(dec: Decomposition, waypoints: tuple[Point, ...], source: str) -> tuple[int, ...]:
    """Join the waypoints' cells by shortest routes into one simple cycle of cells."""
    stops: list[tuple[int, int]] = []  # (waypoint index, cell)
    for i, w in enumerate(waypoints):
        c = _cell_of(dec, w)
        if c is None:
            raise MissionError(source, f"objective.patrol[{i}]", "waypoint is in no cell")
        if not stops or stops[-1][1] != c:
            stops.append((i, c))
    if len(stops) > 1 and stops[-1][1] == stops[0][1]:
        stops.pop()
    if len({c for _, c in stops}) != len(stops):
        i, c = next((i, c) for k, (i, c) in enumerate(stops) if c in {cc for _, cc in stops[:k]})
        raise MissionError(source, f"objective.patrol[{i}]", f"waypoint is in cell {c} again; "
                           "a patrol visits each cell once (drop or move this waypoint)")
    if len(stops) == 1:
        raise MissionError(source, "objective.patrol", f"every waypoint is in cell {stops[0][1]}; "
                           "spread the waypoints round an obstacle or across several cells")
    cycle: list[int] = [stops[0][1]]
    for k, (i, a) in enumerate(stops):
        j, b = stops[(k + 1) % len(stops)]
        later = frozenset(c for _, c in stops) - {a, b}
        blocked = (frozenset(cycle) - {a, b}) | later
        _, prev = _dijkstra(dec, {b: 0.0}, blocked)
        if a not in prev and a != b:
            why = ("the route back would cross a cell of the patrol twice"
                   if k == len(stops) - 1 else "every route crosses a cell of the patrol twice")
            raise MissionError(source, f"objective.patrol[{j}]",
                               f"cannot reach it from waypoint {i} ({why})")
        node = prev[a]
        leg = []
        while node != b:
            leg.append(node)
            node = prev[node]
        cycle.extend(leg)
        if k < len(stops) - 1:
            cycle.append(b)
    if len(cycle) < 3:
        raise MissionError(source, "objective.patrol", f"the patrol cycle has only {len(cycle)} "
                           f"cells ({', '.join(map(str, cycle))}); a patrol needs at least 3: add "
                           "waypoints round an obstacle")
    return tuple(cycle)
