"""GeoJSON: one Polygon or MultiPolygon (holes = obstacles) -> free space in a local metric frame.

Coordinates are taken as they are (metres of a projected or local frame) unless they are
longitude/latitude: a ``crs`` naming EPSG:4326 / CRS84, or, with no ``crs``, every coordinate
within [-180, 180] x [-90, 90] and the whole extent under 0.5 degrees (a building; a metric floor
plan is metres across, not fractions of a degree). Lon/lat needs ``--origin-latlon LAT,LON``: the
origin of a local east/north tangent plane on the WGS84 ellipsoid, heights 0.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from ..errors import MapError
from . import Source

WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
_LONLAT_CRS = ("4326", "CRS84", "crs84")


def read_source(path: Path, *, origin_latlon: tuple[float, float] | None) -> Source:
    """Read a GeoJSON file into a raw free space (metres)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise MapError(path.name, "file does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MapError(path.name, f"not a readable JSON file ({e})") from None
    return parse(data, path.name, origin_latlon=origin_latlon)


def parse(data: Any, source: str, *, origin_latlon: tuple[float, float] | None) -> Source:
    """A Source from parsed GeoJSON (pure)."""
    geometry, where = _one_polygon(data, source)
    polys = _polygons(geometry, where, source)
    lonlat = _is_lonlat(data, polys)
    if lonlat and origin_latlon is None:
        raise MapError(source, f"{where}: coordinates are longitude/latitude; give "
                       "--origin-latlon LAT,LON (the origin of a local east/north plane, e.g. "
                       "a corner of the building)")
    if not lonlat and origin_latlon is not None:
        raise MapError(source, "--origin-latlon: the coordinates are already metres "
                       "(not longitude/latitude)")
    if lonlat:
        assert origin_latlon is not None
        polys = [[enu(ring, origin_latlon) for ring in rings] for rings in polys]
    shapes = [Polygon(rings[0], rings[1:]) for rings in polys]
    free = MultiPolygon(shapes) if len(shapes) > 1 else shapes[0]
    frame = (f"local tangent plane at {origin_latlon[0]:g}, {origin_latlon[1]:g}" if lonlat
             and origin_latlon else "metres as given")
    holes = sum(len(p.interiors) for p in shapes)
    return Source(kind="geojson", name=source, free=free, unit_m=0.0,
                  describe=f"GeoJSON {geometry['type']} at {where}, {len(shapes)} polygon(s) "
                           f"with {holes} hole(s), {frame}",
                  backdrop=[Polygon(p.exterior) for p in shapes]
                  + [Polygon(h) for p in shapes for h in p.interiors])


def _one_polygon(data: Any, source: str) -> tuple[dict[str, Any], str]:
    if not isinstance(data, dict) or "type" not in data:
        raise MapError(source, "expected a GeoJSON object (FeatureCollection, Feature or geometry)")
    if data["type"] == "FeatureCollection":
        found = [(f.get("geometry"), f"features[{i}]")
                 for i, f in enumerate(data.get("features") or [])
                 if isinstance(f, dict) and isinstance(f.get("geometry"), dict)
                 and f["geometry"].get("type") in ("Polygon", "MultiPolygon")]
        if len(found) != 1:
            raise MapError(source, f"expected exactly one Polygon or MultiPolygon feature, found "
                           f"{len(found)}" + (" (merge them into one MultiPolygon)"
                                              if found else ""))
        return found[0]  # type: ignore[return-value]
    if data["type"] == "Feature":
        geometry = data.get("geometry")
        if not isinstance(geometry, dict):
            raise MapError(source, "geometry: expected a Polygon or MultiPolygon")
        return geometry, "geometry"
    return data, "geometry"


def _polygons(geometry: dict[str, Any], where: str, source: str) -> list[list[list[tuple[float, float]]]]:
    kind = geometry.get("type")
    coords = geometry.get("coordinates")
    if kind == "Polygon":
        raw = [coords]
    elif kind == "MultiPolygon" and isinstance(coords, list):
        raw = coords
    else:
        raise MapError(source, f"{where}: expected a Polygon or MultiPolygon, got {kind!r}")
    out = []
    for i, rings in enumerate(raw):
        if not isinstance(rings, list) or not rings:
            raise MapError(source, f"{where}.coordinates[{i}]: expected a list of rings")
        out.append([_ring(r, f"{where}.coordinates[{i}]", source) for r in rings])
    return out


def _ring(ring: Any, where: str, source: str) -> list[tuple[float, float]]:
    try:
        pts = [(float(p[0]), float(p[1])) for p in ring]
    except (TypeError, ValueError, IndexError):
        raise MapError(source, f"{where}: expected [x, y] positions") from None
    if len(pts) < 4 or not all(math.isfinite(v) for p in pts for v in p):
        raise MapError(source, f"{where}: expected a closed ring of at least 4 finite positions")
    return pts


def _is_lonlat(data: Any, polys: Sequence[Sequence[Sequence[tuple[float, float]]]]) -> bool:
    crs = json.dumps(data.get("crs")) if isinstance(data, dict) and "crs" in data else None
    if crs is not None:
        return any(code in crs for code in _LONLAT_CRS)
    xs = [p[0] for rings in polys for r in rings for p in r]
    ys = [p[1] for rings in polys for r in rings for p in r]
    inside = max(map(abs, xs)) <= 180.0 and max(map(abs, ys)) <= 90.0
    return inside and max(max(xs) - min(xs), max(ys) - min(ys)) < 0.5


def enu(ring: Sequence[tuple[float, float]], origin: tuple[float, float]) -> list[tuple[float, float]]:
    """Lon/lat (degrees) -> east/north metres in the tangent plane at ``origin`` = (lat, lon).

    >>> [round(v, 3) for v in enu([(0.001, 0.0)], (0.0, 0.0))[0]]
    [111.319, 0.0]
    """
    lon = np.radians([p[0] for p in ring])
    lat = np.radians([p[1] for p in ring])
    lat0, lon0 = math.radians(origin[0]), math.radians(origin[1])
    x, y, z = _ecef(lat, lon)
    x0, y0, z0 = _ecef(np.array([lat0]), np.array([lon0]))
    dx, dy, dz = x - x0, y - y0, z - z0
    east = -math.sin(lon0) * dx + math.cos(lon0) * dy
    north = (-math.sin(lat0) * math.cos(lon0) * dx - math.sin(lat0) * math.sin(lon0) * dy
             + math.cos(lat0) * dz)
    return [(float(e), float(n)) for e, n in zip(east, north)]


def _ecef(lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    e2 = WGS84_F * (2.0 - WGS84_F)
    n = WGS84_A / np.sqrt(1.0 - e2 * np.sin(lat) ** 2)
    return (n * np.cos(lat) * np.cos(lon), n * np.cos(lat) * np.sin(lon),
            n * (1.0 - e2) * np.sin(lat))
