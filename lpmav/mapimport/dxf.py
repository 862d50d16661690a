"""DXF floor plans (ezdxf): closed shapes on the chosen layers -> boundary and obstacles, metres.

Read on the chosen layers (``--layers``; all layers with geometry when none is given, and the
listing is printed): closed LWPOLYLINE/POLYLINE, CIRCLE, closed SPLINE/ELLIPSE and HATCH
boundaries as closed shapes; LINE, ARC and open polylines are noded and polygonized into closed
shapes. Curves are flattened within 1 mm. The largest shape is the outer boundary; every other
shape is an obstacle (a wall, column or fixed furniture) and is subtracted from it. Units come
from the header's ``$INSUNITS`` (mm, cm, m, inch, foot) or ``--scale`` metres per drawing unit.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import shapely
from shapely.geometry import LineString, Polygon

from ..errors import MapError
from . import Source

#: $INSUNITS codes -> metres per unit (0 = unitless needs --scale).
INSUNITS_M = {1: 0.0254, 2: 0.3048, 4: 0.001, 5: 0.01, 6: 1.0, 14: 0.1}
FLATTEN_M = 0.001
_CLOSED = ("LWPOLYLINE", "POLYLINE", "CIRCLE", "ELLIPSE", "SPLINE", "HATCH", "SOLID")
_OPEN = ("LINE", "ARC", "LWPOLYLINE", "POLYLINE", "SPLINE", "ELLIPSE")


def read_source(path: Path, *, layers: Sequence[str] | None, scale: float | None) -> Source:
    """Read a DXF file into a raw free space (metres)."""
    from ezdxf.filemanagement import readfile
    from ezdxf.lldxf.const import DXFError

    try:
        doc = readfile(path)
    except FileNotFoundError:
        raise MapError(path.name, "file does not exist") from None
    except (OSError, DXFError) as e:
        raise MapError(path.name, f"not a readable DXF file ({' '.join(str(e).split())})") from None
    msp = doc.modelspace()
    counts = Counter(e.dxf.layer for e in msp if e.dxftype() in _CLOSED + _OPEN)
    listing = ", ".join(f"{name} ({n})" for name, n in sorted(counts.items()))
    if layers is not None:
        missing = [name for name in layers if name not in counts]
        if missing:
            raise MapError(path.name, f"--layers: no geometry on layer {missing[0]!r}; the file's "
                           f"layers: {listing or 'none'}")
    unit = _unit(doc.header.get("$INSUNITS", 0), scale, path.name)
    chosen = set(layers) if layers is not None else set(counts)
    closed, lines = shapes(e for e in msp if e.dxf.layer in chosen)
    polys = [shapely.affinity.scale(p, unit, unit, origin=(0, 0)) for p in closed + _polygonize(lines)]
    free, outlines = free_space(polys, path.name)
    notes = () if layers is not None else (
        f"read every layer ({listing}); choose with --layers",)
    return Source(kind="dxf", name=path.name, free=free, unit_m=0.0, notes=notes,
                  describe=f"DXF, layers {', '.join(sorted(chosen))}, {unit:g} m per unit, "
                           f"{len(polys)} closed shapes", backdrop=outlines)


def _unit(code: Any, scale: float | None, source: str) -> float:
    if scale is not None:
        return scale
    if code in INSUNITS_M:
        return INSUNITS_M[code]
    raise MapError(source, f"$INSUNITS is {code} (no length unit); give --scale, metres per "
                   "drawing unit (0.001 for millimetres)")


def shapes(entities: Iterable[Any]) -> tuple[list[Polygon], list[LineString]]:
    """Closed shapes and open lines of DXF entities, in drawing units."""
    from ezdxf import path as dxfpath

    closed: list[Polygon] = []
    lines: list[LineString] = []
    for e in entities:
        kind = e.dxftype()
        if kind == "HATCH":
            paths = list(dxfpath.from_hatch(e))
        elif kind in _CLOSED + _OPEN:
            paths = [dxfpath.make_path(e)]
        else:
            continue
        for p in paths:
            pts = [(v.x, v.y) for v in p.flattening(FLATTEN_M)]
            if len(pts) < 2:
                continue
            if _is_closed(e, p, pts) and len(pts) >= 3:
                poly = shapely.make_valid(Polygon(pts))
                closed += [g for g in _polys(poly) if g.area > 0]
            else:
                lines.append(LineString(pts))
    return closed, lines


def _is_closed(entity: Any, path: Any, pts: list[tuple[float, float]]) -> bool:
    kind = entity.dxftype()
    if kind in ("CIRCLE", "HATCH", "SOLID"):
        return True
    if kind in ("LWPOLYLINE", "POLYLINE") and entity.closed:
        return True
    return bool(path.is_closed) or pts[0] == pts[-1]


def _polys(geom: Any) -> list[Polygon]:
    from .clean import polygons
    return polygons(geom)


def _polygonize(lines: list[LineString]) -> list[Polygon]:
    if not lines:
        return []
    noded = shapely.union_all(lines)       # nodes the lines where they cross
    return list(shapely.polygonize([noded]).geoms)


def free_space(polys: Sequence[Polygon], source: str) -> tuple[Any, list[Polygon]]:
    """The largest shape minus every other: the free space; and the outlines (for --plot)."""
    if not polys:
        raise MapError(source, "no closed shape on the chosen layers (an outer wall is needed)")
    order = sorted(polys, key=lambda p: -p.area)
    outer = Polygon(order[0].exterior)
    rest = [p for p in order[1:] if p.intersects(outer)]
    free = outer.difference(shapely.union_all(rest)) if rest else outer
    return free, order
