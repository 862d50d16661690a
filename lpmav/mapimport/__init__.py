"""``lpmav import``: missions from the maps people have (ROS occupancy grids, DXF, GeoJSON).

Each reader turns its file into a raw free space (shapely, mission-frame metres); ``clean``
removes specks, closes gaps narrower than the vehicle, keeps one region and simplifies it; and
``mission_data`` writes a format-1 mission (mission.md) with ``cells: auto``. Reading files
happens in ``read_*``; everything after is pure.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from ..errors import MapError, MissionError
from .clean import Cleaned, CleanOptions, clean, vertex_count

Point = tuple[float, float]
Kind = Literal["grid", "dxf", "geojson"]
#: Default margin (m) added to twice the clearance for --min-gap.
GAP_MARGIN_M = 0.2


@dataclass(frozen=True, slots=True)
class ImportOptions:
    """What the user asked for; None means the per-source default (``resolve``)."""

    goal: Point | None = None
    patrol: tuple[Point, ...] = ()
    min_gap_m: float | None = None
    tolerance_m: float | None = None
    min_area_m2: float | None = None
    clearance_m: float = 0.25
    max_speed_m_s: float = 1.0
    max_cell_size_m: float | None = None
    name: str | None = None
    unknown_free: bool = False
    free_thresh: float | None = None
    occupied_thresh: float | None = None
    layers: tuple[str, ...] | None = None
    scale: float | None = None
    origin_latlon: tuple[float, float] | None = None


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


@dataclass(frozen=True, slots=True)
class Imported:
    """The mission (plain data for YAML), its header comment and the cleaning record."""

    data: dict[str, Any]
    header: str
    cleaned: Cleaned
    source: Source
    options: CleanOptions
    notes: tuple[str, ...] = field(default=())


def kind_of(path: Path) -> Kind:
    """The kind of map a file is, from its suffix."""
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return "grid"
    if suffix == ".dxf":
        return "dxf"
    if suffix in (".geojson", ".json"):
        return "geojson"
    raise MapError(path.name, "expected a ROS map_server map.yaml, a .dxf floor plan or a "
                   ".geojson polygon")


def read(path: Path, options: ImportOptions) -> Source:
    """Read a map file into a raw free space. Raises MapError."""
    kind = kind_of(path)
    if kind == "grid":
        from .grid import read_source
        return read_source(path, unknown_free=options.unknown_free,
                           free_thresh=options.free_thresh, occupied_thresh=options.occupied_thresh)
    if kind == "dxf":
        from .dxf import read_source as read_dxf
        return read_dxf(path, layers=options.layers, scale=options.scale)
    from .geojson import read_source as read_geojson
    return read_geojson(path, origin_latlon=options.origin_latlon)


def resolve(source: Source, options: ImportOptions) -> CleanOptions:
    """The cleaning options, defaults filled in for the source (grids: pixels; drawings: mm)."""
    pixel = source.unit_m
    min_gap = options.min_gap_m
    if min_gap is None:
        min_gap = 2.0 * options.clearance_m + GAP_MARGIN_M
    tolerance = options.tolerance_m
    if tolerance is None:
        tolerance = 1.5 * pixel if pixel > 0 else 0.005
    min_area = options.min_area_m2
    if min_area is None:
        min_area = 16.0 * pixel * pixel if pixel > 0 else 0.0
    return CleanOptions(min_gap_m=min_gap, tolerance_m=tolerance, min_area_m2=min_area,
                        clearance_m=options.clearance_m)


def import_map(source: Source, options: ImportOptions) -> Imported:
    """Clean a source's free space and make the mission. Raises MapError."""
    from ..mission import MAX_VERTICES

    copts = resolve(source, options)
    points: Sequence[Point] = (options.goal,) if options.goal is not None else options.patrol
    cleaned = clean(source.free, copts, points, source=source.name)
    if cleaned.free.is_empty:
        raise MapError(source.name, "no free region is left after cleaning; lower --min-gap")
    if cleaned.vertices_after > MAX_VERTICES:
        raise MapError(source.name, f"the free space has {cleaned.vertices_after} vertices after "
                       f"simplification; a mission allows {MAX_VERTICES}: raise --tolerance "
                       f"(now {copts.tolerance_m:g} m) or --min-area")
    goal = options.goal
    if goal is None and not options.patrol:
        goal = _deepest_point(cleaned.free)
    name = options.name or _name(source.name)
    data = mission_data(cleaned.free, name=name, goal=goal, patrol=options.patrol,
                        options=options)
    header = header_text(source, cleaned, copts, options, chosen_goal=goal
                         if options.goal is None and not options.patrol else None)
    return Imported(data=data, header=header, cleaned=cleaned, source=source, options=copts,
                    notes=source.notes)


def _name(file_name: str) -> str:
    import re
    stem = Path(file_name).stem
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", stem).lstrip("_.-")[:64]
    return name or "imported"


def _deepest_point(free: Polygon) -> Point:
    """The point farthest from every wall (a goal where none is given)."""
    from shapely.ops import polylabel
    p = polylabel(free, tolerance=0.01)
    return (round(p.x, 2), round(p.y, 2))


def _ring(coords: Any, digits: int) -> list[list[float]]:
    pts = [[round(float(x), digits) + 0.0, round(float(y), digits) + 0.0]
           for x, y in list(coords)[:-1]]
    out = [p for i, p in enumerate(pts) if p != pts[i - 1]]
    return out


def mission_data(free: Polygon, *, name: str, goal: Point | None, patrol: Sequence[Point],
                 options: ImportOptions, digits: int = 4) -> dict[str, Any]:
    """A format-1 mission (plain data) of a free region: boundary, obstacles, ``cells: auto``."""
    from shapely.geometry.polygon import orient
    free = orient(free, sign=1.0)
    map_: dict[str, Any] = {"boundary": _ring(free.exterior.coords, digits)}
    holes = sorted((_ring(h.coords, digits) for h in free.interiors),
                   key=lambda r: (min(p[1] for p in r), min(p[0] for p in r)))
    if holes:
        map_["obstacles"] = holes
    map_["cells"] = "auto"
    if options.max_cell_size_m is not None:
        map_["max_cell_size"] = options.max_cell_size_m
    objective: dict[str, Any] = ({"goal": [goal[0], goal[1]]} if goal is not None
                                 else {"patrol": [[p[0], p[1]] for p in patrol]})
    return {"lpmav": 1, "name": name, "frame": "enu", "map": map_, "objective": objective,
            "vehicle": {"order": 1, "max_speed": options.max_speed_m_s, "altitude": 1.5,
                        "clearance": options.clearance_m}}


def header_text(source: Source, cleaned: Cleaned, copts: CleanOptions, options: ImportOptions,
                *, chosen_goal: Point | None) -> str:
    """The comment at the top of the mission: where it came from and what was simplified."""
    area = sum(p.area for p in cleaned.closed)
    lines = [f"Imported by 'lpmav import' from {source.name}: {source.describe}.",
             f"Kept the free region of {cleaned.free.area:.1f} m^2"
             + (f"; dropped {len(cleaned.dropped)} other region(s) of "
                f"{sum(p.area for p in cleaned.dropped):.1f} m^2" if cleaned.dropped else "")
             + ".",
             (f"Dropped {len(cleaned.specks)} speck(s) smaller than {copts.min_area_m2:g} m^2; "
              f"closed {len(cleaned.closed)} gap(s) and notch(es) narrower than "
              f"{copts.min_gap_m:g} m ({area:.2f} m^2) (--min-area, --min-gap)."),
             (f"Walls simplified within {copts.tolerance_m:g} m (--tolerance): "
              f"{cleaned.vertices_before} -> {cleaned.vertices_after} vertices, "
              f"{len(cleaned.free.interiors)} obstacle(s).")]
    if chosen_goal is not None:
        lines.append(f"No --goal given: the goal is the point farthest from the walls, "
                     f"[{chosen_goal[0]:g}, {chosen_goal[1]:g}].")
    lines += list(source.notes)
    return "".join(f"# {line}\n" for line in lines)


def yaml_text(imported: Imported) -> str:
    """The mission file's text: the header comment, then the mission in flow-style vertices."""
    import yaml
    body = yaml.safe_dump(imported.data, sort_keys=False, default_flow_style=None, width=100)
    return imported.header + str(body)


def check(imported: Imported, out_name: str) -> None:
    """The written mission must load as it is (mission.md checks); raise MapError if not."""
    from .. import mission
    try:
        mission.parse(imported.data, source=out_name)
    except MissionError as e:
        raise MapError(imported.source.name, f"the imported mission does not pass the mission "
                       f"checks ({e}); try a larger --tolerance or --min-gap") from None


def vertices(imported: Imported) -> int:
    """Vertices written (boundary and obstacles)."""
    return vertex_count(imported.cleaned.free)


__all__ = [
    "ImportOptions",
    "Imported",
    "Source",
    "check",
    "import_map",
    "kind_of",
    "math",
    "read",
    "resolve",
    "yaml_text",
]
