"""The mock's world: its cells, their landmarks and neighbours, and what a camera sees.

A world is a mission file with explicit cells (mission.md, "Landmarks and deformed worlds"), read
with ``lpmav.mission`` and nothing else from lpmav. Positions are mission-frame metres: x east,
y north. Landmark ids are numbered by ``lpmav.mission.landmarks`` (first appearance, file order),
the numbering the gain table uses, so a deformed world keeps the ids of the original.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from lpmav.errors import MissionError
from lpmav.mission import Mission, landmarks, load

Point = tuple[float, float]
Polygon = tuple[Point, ...]

#: Tolerance (m) of the point-in-cell test, so a point on a shared face is in both cells.
_ON_EDGE_M = 1e-9


class WorldError(Exception):
    """A world file cannot be used by the mock. ``str`` is one line naming the file."""

    exit_status = 2


@dataclass(frozen=True, slots=True)
class World:
    """A world: cells (file order), landmarks by id, and the vehicle limits of the file.

    ``cell_landmarks[i]`` are the landmark ids of cell ``i`` in its file order;
    ``neighbours[i]`` are the cells sharing a whole edge with cell ``i``, ascending.
    """

    name: str
    cells: tuple[Polygon, ...]
    landmarks: tuple[Point, ...]
    cell_landmarks: tuple[tuple[int, ...], ...]
    neighbours: tuple[tuple[int, ...], ...]
    order: int
    max_speed: float
    max_accel: float | None
    altitude: float


def load_world(path: str | Path) -> World:
    """Read a world file. Raises WorldError with a one-line message naming the file."""
    try:
        mission = load(path)
    except MissionError as e:
        raise WorldError(str(e)) from None
    return from_mission(mission)


def from_mission(mission: Mission) -> World:
    """Build a World from a checked mission with explicit cells. Raises WorldError."""
    if mission.cells is None:
        raise WorldError(f"{mission.source or mission.name}: map.cells: a world needs explicit "
                         "cells; write one with `lpmav plan MISSION.yaml --export-cells WORLD.yaml`")
    positions, per_cell = landmarks(mission.cells)
    points = tuple((float(x), float(y)) for x, y in positions)
    vehicle = mission.vehicle
    return World(name=mission.name, cells=mission.cells, landmarks=points,
                 cell_landmarks=per_cell, neighbours=neighbours(per_cell), order=vehicle.order,
                 max_speed=vehicle.max_speed, max_accel=vehicle.max_accel,
                 altitude=vehicle.altitude)


def neighbours(cell_landmarks: Sequence[Sequence[int]]) -> tuple[tuple[int, ...], ...]:
    """Cells sharing an edge (a pair of consecutive landmark ids), per cell.

    >>> neighbours([(0, 1, 2, 3), (1, 4, 5, 2), (4, 6, 5)])
    ((1,), (0, 2), (1,))
    """
    by_edge: dict[frozenset[int], list[int]] = {}
    for index, ids in enumerate(cell_landmarks):
        for a, b in zip(ids, tuple(ids[1:]) + tuple(ids[:1])):
            by_edge.setdefault(frozenset((a, b)), []).append(index)
    found: list[set[int]] = [set() for _ in cell_landmarks]
    for cells in by_edge.values():
        for i in cells:
            found[i].update(c for c in cells if c != i)
    return tuple(tuple(sorted(s)) for s in found)


def contains(polygon: Polygon, point: Point) -> bool:
    """Whether a convex polygon (either orientation) holds ``point``, edges included.

    >>> contains(((0, 0), (1, 0), (1, 1), (0, 1)), (1.0, 0.5))
    True
    >>> contains(((0, 0), (0, 1), (1, 1), (1, 0)), (1.5, 0.5))
    False
    """
    signs = set()
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1]):
        cross = (bx - ax) * (point[1] - ay) - (by - ay) * (point[0] - ax)
        scale = math.hypot(bx - ax, by - ay)
        if abs(cross) > _ON_EDGE_M * max(scale, 1.0):
            signs.add(cross > 0)
    return len(signs) <= 1


def cell_of(world: World, point: Point) -> int | None:
    """The first cell (file order) holding ``point``, or None outside the free space."""
    for index, polygon in enumerate(world.cells):
        if contains(polygon, point):
            return index
    return None


def nearest_cell(world: World, point: Point) -> int:
    """The cell holding ``point``, else the cell whose boundary is closest to it."""
    inside = cell_of(world, point)
    if inside is not None:
        return inside
    distances = [_distance_to_boundary(polygon, point) for polygon in world.cells]
    return distances.index(min(distances))


def visible_landmarks(world: World, point: Point, *, range_m: float | None = None
                      ) -> tuple[int, ...]:
    """Landmark ids a downward camera at ``point`` reports, ascending.

    Without ``range_m``: the landmarks of the cell the vehicle is in (the nearest cell when it is
    outside every cell) and of that cell's neighbours. With ``range_m``: every landmark within that
    horizontal distance, regardless of cells.
    """
    if range_m is not None:
        return tuple(i for i, (x, y) in enumerate(world.landmarks)
                     if math.hypot(x - point[0], y - point[1]) <= range_m)
    cell = nearest_cell(world, point)
    ids: set[int] = set(world.cell_landmarks[cell])
    for other in world.neighbours[cell]:
        ids.update(world.cell_landmarks[other])
    return tuple(sorted(ids))


def centroid(polygon: Polygon) -> Point:
    """Area centroid of a simple polygon (either orientation).

    >>> centroid(((0, 0), (2, 0), (2, 1), (0, 1)))
    (1.0, 0.5)
    """
    area2 = cx = cy = 0.0
    for (ax, ay), (bx, by) in zip(polygon, polygon[1:] + polygon[:1]):
        cross = ax * by - bx * ay
        area2 += cross
        cx += (ax + bx) * cross
        cy += (ay + by) * cross
    if abs(area2) < 1e-12:
        n = len(polygon)
        return (sum(p[0] for p in polygon) / n, sum(p[1] for p in polygon) / n)
    return (cx / (3.0 * area2), cy / (3.0 * area2))


def _distance_to_boundary(polygon: Polygon, point: Point) -> float:
    return min(_segment_distance(a, b, point) for a, b in zip(polygon, polygon[1:] + polygon[:1]))


def _segment_distance(a: Point, b: Point, p: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    s = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy)
                                              / length2))
    return math.hypot(a[0] + s * dx - p[0], a[1] + s * dy - p[1])
