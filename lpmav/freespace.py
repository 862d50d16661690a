"""The free space of a world given by its cells: their union, one shapely geometry.

What ``lpmav sim`` judges a simulated flight against, what ``lpmav replay`` measures a logged
flight's clearance against, and what ``sitl_mock.judge`` holds the mock's truth to: one function,
so the three judge the same region. Imports shapely: the onboard path and the mock never import
this module (``lpmav.log.replay`` does so only when it measures).
"""
from __future__ import annotations

from collections.abc import Sequence

import shapely

from .polygon import Point


def cells_union(cells: Sequence[Sequence[Point]]) -> shapely.Geometry:
    """The union of the cells (each a ring of points, any orientation).

    >>> cells_union([[(0, 0), (2, 0), (2, 1), (0, 1)], [(2, 0), (3, 0), (3, 1), (2, 1)]]).area
    3.0
    """
    return shapely.union_all([shapely.Polygon(c) for c in cells])
