"""Polygons as values: ``Point``, ``Polygon`` and the measures every layer uses (no shapely).

Vertices are ENU metres in the mission frame, counter-clockwise where a function says so.
``diameter`` and ``min_width`` use numpy (vectorised over vertex pairs); the rest is plain Python.

>>> square = ((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0))
>>> signed_area(square), centroid(square), round(diameter(square) ** 2, 12), min_width(square)
(2.0, (1.0, 0.5), 5.0, 1.0)
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Point = tuple[float, float]
Polygon = tuple[Point, ...]


def signed_area(poly: Sequence[Point]) -> float:
    """Shoelace area, positive for counter-clockwise vertices (m^2)."""
    s = 0.0
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        s += x0 * y1 - x1 * y0
    return 0.5 * s


def centroid(poly: Sequence[Point]) -> Point:
    """Area centroid of a simple polygon."""
    a = signed_area(poly)
    if a == 0:
        xs, ys = zip(*poly)
        return (sum(xs) / len(xs), sum(ys) / len(ys))
    cx = cy = 0.0
    n = len(poly)
    for k in range(n):
        (x0, y0), (x1, y1) = poly[k], poly[(k + 1) % n]
        w = x0 * y1 - x1 * y0
        cx += (x0 + x1) * w
        cy += (y0 + y1) * w
    return (cx / (6 * a), cy / (6 * a))


def diameter(poly: Sequence[Point]) -> float:
    """Largest distance between two vertices (m)."""
    pts = np.asarray(poly, dtype=float)
    diff = pts[:, None, :] - pts[None, :, :]
    return float(np.sqrt((diff ** 2).sum(axis=2)).max())


def min_width(poly: Sequence[Point]) -> float:
    """Width of a convex polygon (m): the least distance between two parallel lines enclosing it,
    attained with one line along an edge."""
    pts = np.asarray(poly, dtype=float)
    edges = np.roll(pts, -1, axis=0) - pts
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    keep = lengths > 0
    normals = np.stack([edges[keep, 1], -edges[keep, 0]], axis=1) / lengths[keep, None]
    offsets = np.einsum("ek,vk->ev", normals, pts) - np.einsum("ek,ek->e", normals,
                                                              pts[keep])[:, None]
    return float(np.abs(offsets).max(axis=1).min()) if len(normals) else 0.0


def convex(poly: Sequence[Point]) -> bool:
    """Counter-clockwise and convex, collinear vertices allowed, winding once round.

    >>> convex(((0, 0), (1, 0), (2, 0), (2, 1))), convex(((0, 0), (2, 0), (1, 0.1), (1, 1)))
    (True, False)
    """
    n, turning = len(poly), 0.0
    for k in range(n):
        (ax, ay), (bx, by), (cx, cy) = poly[k - 1], poly[k], poly[(k + 1) % n]
        ux, uy, wx, wy = bx - ax, by - ay, cx - bx, cy - by
        cross, dot = ux * wy - uy * wx, ux * wx + uy * wy
        # a relative test (the sine of the turn), as mapcheck.reflex_vertex
        if cross < -1e-9 * math.hypot(ux, uy) * math.hypot(wx, wy):
            return False
        turning += math.atan2(cross, dot)
    return abs(turning - 2 * math.pi) < 1e-6  # a pentagram turns left everywhere, twice round
