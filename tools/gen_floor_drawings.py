"""Write the example drawings for ``lpmav import``: a DXF floor plan (ezdxf) and GeoJSON yards.

    python tools/gen_floor_drawings.py --out missions/maps

``floor_plan.dxf``: a 24 m x 14 m floor drawn in millimetres ($INSUNITS 4) on layers WALLS
(closed polylines: the inside face of the outer wall, partitions 150 mm thick with 900 mm
doorways), COLUMNS (circles of 250 mm radius), FURNITURE (a hatched counter) and TEXT.
``yard.geojson``: a 40 m x 25 m yard with a notch and three sheds (holes), in local metres;
``yard_lonlat.geojson``: the same yard in WGS84 longitude/latitude around ``YARD_ORIGIN``
(converted here by an ECEF -> geodetic inversion written independently of lpmav's).

``floor_truth()`` and ``yard_truth()`` return the exact free spaces (shapely, metres).
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import shapely
from shapely.geometry import Point, Polygon

FLOOR_OUTER = [(0.0, 0.0), (24.0, 0.0), (24.0, 14.0), (9.0, 14.0), (9.0, 10.0), (0.0, 10.0)]
# partitions (x0, y0, x1, y1) in metres: a wall at x = 8 with a doorway, a wall at y = 5
FLOOR_WALLS = [(8.0, 0.0, 8.15, 3.0), (8.0, 3.9, 8.15, 10.0),
               (8.15, 5.0, 14.0, 5.15), (14.9, 5.0, 24.0, 5.15)]
FLOOR_COLUMNS = [(12.0, 9.0), (18.0, 9.0), (18.0, 2.5)]
COLUMN_R = 0.25
FLOOR_COUNTER = [(2.0, 7.0), (5.0, 7.0), (5.0, 8.0), (2.0, 8.0)]
FLOOR_GOAL = (21.0, 12.0)
FLOOR_STARTS = ((2.0, 2.0), (4.0, 9.0), (12.0, 2.0), (15.0, 8.0))

YARD_OUTER = [(0.0, 0.0), (40.0, 0.0), (40.0, 25.0), (22.0, 25.0), (22.0, 18.0), (16.0, 18.0),
              (16.0, 25.0), (0.0, 25.0)]
YARD_SHEDS = [[(5.0, 5.0), (13.0, 5.0), (13.0, 11.0), (5.0, 11.0)],
              [(20.0, 6.0), (26.0, 4.0), (28.0, 10.0), (22.0, 12.0)],
              [(31.0, 15.0), (36.0, 15.0), (36.0, 21.0), (31.0, 21.0)]]
YARD_ORIGIN = (52.0116, 4.3571)     # lat, lon of the yard's (0, 0) corner
YARD_GOAL = (38.0, 23.0)
YARD_STARTS = ((2.0, 2.0), (18.0, 2.0), (3.0, 22.0), (30.0, 12.0))


def floor_truth() -> Polygon:
    """The floor's free space (m): the outer face minus partitions, columns and the counter."""
    walls = [shapely.box(*w) for w in FLOOR_WALLS]
    columns = [Point(c).buffer(COLUMN_R, quad_segs=256) for c in FLOOR_COLUMNS]
    return Polygon(FLOOR_OUTER).difference(shapely.union_all(walls + columns
                                                             + [Polygon(FLOOR_COUNTER)]))


def yard_truth() -> Polygon:
    """The yard's free space (m)."""
    return Polygon(YARD_OUTER, YARD_SHEDS)


def write_dxf(path: Path) -> None:
    """The floor plan in millimetres."""
    import ezdxf

    doc = ezdxf.new("R2010", setup=False)
    doc.header["$INSUNITS"] = 4
    for name, colour in (("WALLS", 7), ("COLUMNS", 1), ("FURNITURE", 3), ("TEXT", 5)):
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    mm = 1000.0
    msp.add_lwpolyline([(x * mm, y * mm) for x, y in FLOOR_OUTER], close=True,
                       dxfattribs={"layer": "WALLS"})
    for x0, y0, x1, y1 in FLOOR_WALLS:
        msp.add_lwpolyline([(x0 * mm, y0 * mm), (x1 * mm, y0 * mm), (x1 * mm, y1 * mm),
                            (x0 * mm, y1 * mm)], close=True, dxfattribs={"layer": "WALLS"})
    for x, y in FLOOR_COLUMNS:
        msp.add_circle((x * mm, y * mm), COLUMN_R * mm, dxfattribs={"layer": "COLUMNS"})
    hatch = msp.add_hatch(color=3, dxfattribs={"layer": "FURNITURE"})
    hatch.paths.add_polyline_path([(x * mm, y * mm) for x, y in FLOOR_COUNTER], is_closed=True)
    msp.add_text("Office floor 2", dxfattribs={"layer": "TEXT", "height": 300}).set_placement(
        (1000, 12500))
    doc.saveas(path)


def _geodetic(x: float, y: float, z: float) -> tuple[float, float]:
    """ECEF (m) -> latitude, longitude (degrees), by fixed-point iteration on the latitude."""
    a, f = 6378137.0, 1.0 / 298.257223563
    e2 = f * (2 - f)
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - e2))
    for _ in range(10):
        n = a / math.sqrt(1 - e2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - e2 * n / (n + h)))
    return math.degrees(lat), math.degrees(lon)


def _lonlat(e: float, n: float) -> tuple[float, float]:
    """East/north (m, height 0 at the origin's tangent plane) -> lon, lat (degrees)."""
    a, f = 6378137.0, 1.0 / 298.257223563
    e2 = f * (2 - f)
    lat0, lon0 = (math.radians(v) for v in YARD_ORIGIN)
    n0 = a / math.sqrt(1 - e2 * math.sin(lat0) ** 2)
    x0 = n0 * math.cos(lat0) * math.cos(lon0)
    y0 = n0 * math.cos(lat0) * math.sin(lon0)
    z0 = n0 * (1 - e2) * math.sin(lat0)
    # columns of the ENU -> ECEF rotation: east, north (up not needed: height 0 in the plane)
    ex, ey, ez = -math.sin(lon0), math.cos(lon0), 0.0
    nx, ny, nz = (-math.sin(lat0) * math.cos(lon0), -math.sin(lat0) * math.sin(lon0),
                  math.cos(lat0))
    lat, lon = _geodetic(x0 + e * ex + n * nx, y0 + e * ey + n * ny, z0 + e * ez + n * nz)
    return lon, lat


def yard_geojson(*, lonlat: bool) -> dict[str, object]:
    """The yard as a GeoJSON FeatureCollection, local metres or WGS84 lon/lat."""
    def ring(pts: list[tuple[float, float]]) -> list[list[float]]:
        closed = pts + pts[:1]
        if lonlat:
            return [[round(c, 10) for c in _lonlat(x, y)] for x, y in closed]
        return [[x, y] for x, y in closed]
    geometry = {"type": "Polygon", "coordinates": [ring(YARD_OUTER)]
                + [ring(s) for s in YARD_SHEDS]}
    return {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "yard"}, "geometry": geometry},
        {"type": "Feature", "properties": {"name": "gate"},
         "geometry": {"type": "Point", "coordinates": ring([(20.0, 0.0)])[0]}}]}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("missions/maps"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    write_dxf(args.out / "floor_plan.dxf")
    for name, lonlat in (("yard.geojson", False), ("yard_lonlat.geojson", True)):
        (args.out / name).write_text(json.dumps(yard_geojson(lonlat=lonlat), indent=1) + "\n",
                                     encoding="utf-8")
    print(f"wrote floor_plan.dxf, yard.geojson and yard_lonlat.geojson in {args.out}")


if __name__ == "__main__":
    main()
