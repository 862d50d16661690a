"""What a map reader returns (``grid``, ``dxf``, ``geojson`` import this, not the package)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from shapely.geometry.base import BaseGeometry

Kind = Literal["grid", "dxf", "geojson"]


@dataclass(frozen=True, slots=True)
class Source:
    """A raw free space read from a file, with what the header and the plot say about it."""

    kind: Kind
    name: str                     # the file name
    free: BaseGeometry            # mission frame, m
    describe: str                 # one line: what the file is
    unit_m: float                 # a pixel (grid) or 0 (drawing): sets the default tolerance
    notes: tuple[str, ...] = ()   # warnings to print
    backdrop: Any = None          # for --plot: the grid (values, extent, transform) or outlines
