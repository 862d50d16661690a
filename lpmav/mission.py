"""Mission files (mission.md, format 1): values, a pure ``parse`` and a ``load`` that reads YAML.

``parse`` checks structure and types, without shapely (``sitl_mock`` reads worlds with it); the
geometric checks (simple polygons, tiling, goal in the free space, thickness) are
``lpmav.plan.mapcheck.check``, which the planner's callers run (``mapcheck.load`` does both).
Positions are ENU metres in the mission frame.
"""
from __future__ import annotations

import contextlib
import difflib
import gc
import math
import re
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from .errors import MissionError
from .rates import DEFAULT_PROGRESS_SHARE, Rates
from .polygon import Point, Polygon, signed_area

#: Bounds on what a file may ask for; beyond them planning would take minutes or gigabytes.
MAX_FILE_BYTES = 64 * 1024 * 1024
MAX_VERTICES = 200_000
MAX_CELLS = 50_000
#: Coordinates beyond this (m) are not an indoor floor plan and lose float precision in the LP.
MAX_COORD_M = 1.0e6
#: Physical ranges of the vehicle and controller numbers: outside them a file describes no indoor
#: multirotor, and HiGHS meets coefficients it cannot scale (it then fails or does not stop).
MAX_SPEED_M_S = 100.0
MAX_ACCEL_M_S2 = 100.0
MAX_ALTITUDE_M = 100.0
RATE_RANGE = (1e-6, 1e3)        # c_b, c_v, c_dyn, 1/s
WEIGHT_RANGE = (1e-6, 1e6)      # w_b, w_l
#: Polygons thinner than this (m; twice the area over the perimeter) are slivers, not rooms.
MIN_THICKNESS_M = 1e-3


@dataclass(frozen=True, slots=True)
class Goal:
    """Point stabilisation at ``point`` (ENU m)."""

    point: Point


@dataclass(frozen=True, slots=True)
class Patrol:
    """A cycle through waypoints (ENU m), visited in order."""

    waypoints: tuple[Point, ...]


@dataclass(frozen=True, slots=True)
class PatrolCells:
    """A cycle of explicit cell indices."""

    cells: tuple[int, ...]


Objective = Goal | Patrol | PatrolCells


@dataclass(frozen=True, slots=True)
class Vehicle:
    """Vehicle limits: speeds in m/s, accelerations in m/s^2, lengths in m."""

    order: int
    max_speed: float
    max_accel: float | None
    altitude: float
    clearance: float


@dataclass(frozen=True, slots=True)
class Mission:
    """A checked mission. ``cells`` is None for ``cells: auto``; explicit cells are as in the file."""

    name: str
    boundary: Polygon
    obstacles: tuple[Polygon, ...]
    cells: tuple[Polygon, ...] | None
    max_cell_size: float | None
    objective: Objective
    vehicle: Vehicle
    controller: Rates
    source: str = ""


_TOP_KEYS = ("lpmav", "name", "frame", "map", "objective", "vehicle", "controller")
_MAP_KEYS = ("boundary", "obstacles", "cells", "max_cell_size")
_OBJECTIVE_KEYS = ("goal", "patrol", "patrol_cells")
_VEHICLE_KEYS = ("order", "max_speed", "max_accel", "altitude", "clearance")
_CONTROLLER_KEYS = ("c_b", "c_v", "c_dyn", "objective", "progress_share", "w_b", "w_l")
OBJECTIVES = ("progress", "weighted")
_DEFAULT_RATES = {1: ((0.5,), (0.1,)), 2: ((0.5, 1.0), (0.05, 1.0))}


def load(path: str | Path) -> Mission:
    """Read and check a mission file. Raises MissionError naming the file."""
    path = Path(path)
    source = path.name
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise MissionError(source, "", f"file is {size} bytes; at most {MAX_FILE_BYTES} allowed")
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise MissionError(source, "", f"not UTF-8 text ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise MissionError(source, "", e.strerror or str(e)) from None
    with _gc_paused():
        return parse(parse_yaml(text, source), source=source)


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cycle collector: a large floor is hundreds of thousands of small lists, none in
    a cycle, and the collector's passes over them cost a third of the load (superlinearly)."""
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def parse_yaml(text: str, source: str) -> object:
    """Parse YAML text strictly (duplicate keys are errors). Raises MissionError with the line."""
    try:
        return yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        what = " ".join(s for s in (e.context, e.problem) if s) or "malformed YAML"
        raise MissionError(source, where, f"YAML syntax error: {_one_line(what)}") from None
    except yaml.reader.ReaderError as e:  # a control character, or bytes that are not text
        raise MissionError(source, f"character {e.position + 1}", f"not YAML text: {e.reason} "
                           f"({e.character!r})") from None
    except yaml.YAMLError as e:
        raise MissionError(source, "", f"YAML error: {_one_line(str(e))}") from None
    except RecursionError:
        raise MissionError(source, "", "YAML nested too deeply") from None


def _one_line(text: str) -> str:
    """Error text on one line (the CLI's ``error:`` line), whitespace runs collapsed."""
    return " ".join(text.split())


def parse(data: object, *, source: str = "") -> Mission:
    """Check a mission given as plain data (what YAML produced). Raises MissionError.

    Pure: tests call it with dicts. The geometric checks are ``lpmav.plan.mapcheck.check``.
    """
    top = _mapping(data, "", source)
    _reject_unknown(top, _TOP_KEYS, "", source)
    _check_version(top, source)
    name = _require(top, "name", "", source)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", name):
        raise MissionError(source, "name", "expected a name of letters, digits, '_', '-', '.' "
                           "(at most 64, used in file names)")
    frame = top.get("frame", "enu")
    if frame != "enu":
        raise MissionError(source, "frame", f"expected 'enu' (the only frame of format 1), got {frame!r}")
    vehicle = _vehicle(_mapping(_require(top, "vehicle", "", source), "vehicle", source), source)
    controller = _controller(top.get("controller", {}), vehicle.order, source)
    map_ = _mapping(_require(top, "map", "", source), "map", source)
    _reject_unknown(map_, _MAP_KEYS, "map", source)
    _check_raw_size(map_, source)  # before reading any vertex: YAML aliases can multiply lists
    boundary = _polygon(_require(map_, "boundary", "map", source), "map.boundary", source)
    obstacles_raw = map_.get("obstacles", [])
    if obstacles_raw is None:
        obstacles_raw = []
    obstacles = tuple(_polygon(o, f"map.obstacles[{i}]", source)
                      for i, o in enumerate(_sequence(obstacles_raw, "map.obstacles", source)))
    cells, max_cell_size = _cells(map_, source)
    _check_size(boundary, obstacles, cells, source)
    if max_cell_size is not None:
        _check_cell_count(boundary, max_cell_size, source)
    objective = _objective(_require(top, "objective", "", source), cells is not None, source)
    mission = Mission(name=name, boundary=boundary, obstacles=obstacles, cells=cells,
                      max_cell_size=max_cell_size, objective=objective, vehicle=vehicle,
                      controller=controller, source=source)
    return mission


def landmarks(cells: Sequence[Sequence[Point]]) -> tuple[tuple[Point, ...], tuple[tuple[int, ...], ...]]:
    """Number the distinct vertices of ``cells`` (mission.md: first appearance, file order).

    Returns the landmark positions, indexed by id, and each cell's vertex ids in its own order.

    >>> landmarks([[(0, 0), (1, 0), (1, 1)], [(1, 0), (2, 0), (1, 1)]])
    (((0, 0), (1, 0), (1, 1), (2, 0)), ((0, 1, 2), (1, 3, 2)))
    """
    ids: dict[Point, int] = {}
    per_cell = []
    for cell in cells:
        row = []
        for vertex in cell:
            key = (vertex[0], vertex[1])
            if key not in ids:
                ids[key] = len(ids)
            row.append(ids[key])
        per_cell.append(tuple(row))
    return tuple(ids), tuple(per_cell)


# --- YAML -----------------------------------------------------------------------------------

class _StrictLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """SafeLoader that rejects duplicate keys and reads 1e-3 as a number (YAML 1.2 floats).

    Built on libyaml's parser when PyYAML has it (ten times faster on large floors).
    """


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode,
                       deep: bool = False) -> dict[Any, Any]:
    seen: set[object] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        seen.add(key)
    return dict(loader.construct_mapping(node, deep=deep))


_FLOAT_TAG, _INT_TAG = "tag:yaml.org,2002:float", "tag:yaml.org,2002:int"
#: Plain decimals whose meaning is the same in PyYAML and in Python's float()/int(): no "_",
#: no sexagesimal, no base prefix, no leading zero of an octal.
_PLAIN_FLOAT = re.compile(r"[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")
_PLAIN_INT = re.compile(r"[-+]?(?:0|[1-9][0-9]*)\Z")


def _construct_sequence(loader: yaml.SafeLoader, node: yaml.SequenceNode) -> Any:
    """A sequence of plain numbers (a point) built directly, ten times faster than PyYAML's
    constructor machinery on a large floor's hundred thousand points; anything else as usual."""
    values = node.value
    if 0 < len(values) <= 4:
        out: list[float | int] = []
        for v in values:
            if type(v) is not yaml.ScalarNode or v.style:  # plain: None, or "" from libyaml
                break
            if v.tag == _FLOAT_TAG and _PLAIN_FLOAT.match(v.value):
                out.append(float(v.value))
            elif v.tag == _INT_TAG and _PLAIN_INT.match(v.value):
                out.append(int(v.value))
            else:
                break
        else:
            return out
    return loader.construct_yaml_seq(node)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG,
                              _construct_sequence)
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


# --- structure and types --------------------------------------------------------------------

def _reject_unknown(table: Mapping[str, object], allowed: Collection[str], at: str,
                    source: str) -> None:
    for key in table:
        if not isinstance(key, str):
            raise MissionError(source, at, f"keys must be names, got {key!r}")
    if unknown := sorted(set(table) - set(allowed)):
        near = difflib.get_close_matches(unknown[0], allowed, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else f" (expected one of: {', '.join(allowed)})"
        # a key from the file goes into the error line: quoted unless it is a plain name
        key = unknown[0] if re.fullmatch(r"[\w.-]+", unknown[0]) else repr(unknown[0])
        raise MissionError(source, f"{at}.{key}" if at else key, f"unknown key{hint}")


def _require(table: Mapping[str, object], key: str, at: str, source: str) -> object:
    if key not in table:
        raise MissionError(source, f"{at}.{key}" if at else key, "required key is missing")
    return table[key]


def _mapping(value: object, at: str, source: str) -> Mapping[str, object]:
    if not isinstance(value, Mapping):
        what = "the file" if not at else at
        raise MissionError(source, at, f"expected a mapping of keys for {what}, got {_kind(value)}")
    return value


def _sequence(value: object, at: str, source: str) -> Sequence[object]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise MissionError(source, at, f"expected a list, got {_kind(value)}")
    return value


def _kind(value: object) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        shown = value if len(value) <= 40 else value[:37] + "..."
        return f"a string {shown!r}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, Sequence):
        return f"a list of {len(value)}"
    return type(value).__name__


def _number(value: object, at: str, source: str, *, positive: bool = False,
            nonnegative: bool = False, within: tuple[float, float] | None = None,
            unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionError(source, at, f"expected a number, got {_kind(value)}")
    try:
        x = float(value)
    except OverflowError:  # a YAML integer of hundreds of digits
        raise MissionError(source, at, "expected a finite number, got an integer too large "
                           "for a float") from None
    if not math.isfinite(x):
        raise MissionError(source, at, f"expected a finite number, got {value!r}")
    if positive and not x > 0:
        raise MissionError(source, at, f"expected a number > 0, got {value!r}")
    if nonnegative and x < 0:
        raise MissionError(source, at, f"expected a number >= 0, got {value!r}")
    if within is not None and x > within[1]:
        raise MissionError(source, at, f"expected at most {within[1]:g}{unit}, got {x:g}")
    if within is not None and x < within[0]:
        raise MissionError(source, at, f"expected at least {within[0]:g}{unit}, got {x:g}")
    return x


def _point(value: object, at: str, source: str) -> Point:
    if type(value) is list and len(value) == 2:  # the common case, without building key paths
        east, north = value
        if (type(east) is float or type(east) is int) and (type(north) is float
                                                         or type(north) is int):
            try:
                e, n = float(east), float(north)
            except OverflowError:
                pass  # an integer too large: the checks below say so
            else:
                if abs(e) <= MAX_COORD_M and abs(n) <= MAX_COORD_M:  # False for nan, inf
                    return (e, n)
    seq = _sequence(value, at, source)
    if len(seq) != 2:
        raise MissionError(source, at, f"expected a point [east, north], got a list of {len(seq)}")
    east, north = (_number(v, f"{at}[{i}]", source) for i, v in enumerate(seq))
    if max(abs(east), abs(north)) > MAX_COORD_M:
        raise MissionError(source, at, f"coordinate beyond {MAX_COORD_M:g} m; expected metres "
                           "in a local frame")
    return (east, north)


def _plain_point(v: object) -> bool:
    """Whether ``_point`` takes its fast path (then no key path is needed)."""
    if type(v) is not list or len(v) != 2:
        return False
    e, n = v
    return ((type(e) is float and abs(e) <= MAX_COORD_M) or (type(e) is int and -MAX_COORD_M
                                                             <= e <= MAX_COORD_M)) and (
        (type(n) is float and abs(n) <= MAX_COORD_M) or (type(n) is int and -MAX_COORD_M
                                                         <= n <= MAX_COORD_M))


def _polygon(value: object, at: str, source: str) -> Polygon:
    seq = _sequence(value, at, source)
    if len(seq) > MAX_VERTICES:
        raise MissionError(source, at, f"{len(seq)} vertices; at most {MAX_VERTICES} allowed")
    points = [_point(v, at, source) if _plain_point(v) else _point(v, f"{at}[{i}]", source)
              for i, v in enumerate(seq)]
    if len(points) >= 2 and points[0] == points[-1]:
        points.pop()  # a closed ring as GIS tools write it: the repeated first point is implied
    if len(points) < 3:
        raise MissionError(source, at, f"expected a polygon of at least 3 vertices, got {len(points)}")
    for i, (p, q) in enumerate(zip(points, points[1:] + points[:1])):
        if p == q:
            raise MissionError(source, f"{at}[{(i + 1) % len(points)}]",
                               f"repeated vertex {list(p)}: remove it")
    return tuple(points)


def _check_version(top: Mapping[str, object], source: str) -> None:
    version = _require(top, "lpmav", "", source)
    if isinstance(version, bool) or not isinstance(version, int):
        raise MissionError(source, "lpmav", f"expected the format version 1, got {_kind(version)}")
    if version != 1:
        raise MissionError(source, "lpmav", f"format version {version} is not supported "
                           "(this lpmav reads format 1)")


def _vehicle(table: Mapping[str, object], source: str) -> Vehicle:
    _reject_unknown(table, _VEHICLE_KEYS, "vehicle", source)
    order = _require(table, "order", "vehicle", source)
    if isinstance(order, bool) or order not in (1, 2):
        raise MissionError(source, "vehicle.order", f"expected 1 or 2, got {_kind(order)}")
    assert isinstance(order, int)
    max_speed = _number(_require(table, "max_speed", "vehicle", source), "vehicle.max_speed",
                        source, positive=True, within=(0.0, MAX_SPEED_M_S), unit=" m/s")
    max_accel = None
    if order == 2 or "max_accel" in table:
        max_accel = _number(_require(table, "max_accel", "vehicle", source), "vehicle.max_accel",
                            source, positive=True, within=(0.0, MAX_ACCEL_M_S2), unit=" m/s^2")
    altitude = _number(table.get("altitude", 1.5), "vehicle.altitude", source, positive=True,
                       within=(0.0, MAX_ALTITUDE_M), unit=" m")
    clearance = _number(table.get("clearance", 0.0), "vehicle.clearance", source, nonnegative=True)
    return Vehicle(order, max_speed, max_accel, altitude, clearance)


def _rates(value: object, order: int, at: str, source: str) -> tuple[float, ...]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        c = _number(value, at, source, positive=True, within=RATE_RANGE, unit=" 1/s")
        return (c,) * order
    seq = _sequence(value, at, source) if not isinstance(value, (int, float)) else None
    if seq is None or len(seq) != order:
        shape = "a number or [c0]" if order == 1 else "[c0, c1] or a number c meaning [c, c]"
        raise MissionError(source, at, f"order {order}: expected {shape}, got {_kind(value)}")
    return tuple(_number(v, f"{at}[{i}]", source, positive=True, within=RATE_RANGE, unit=" 1/s")
                 for i, v in enumerate(seq))


def _controller(value: object, order: int, source: str) -> Rates:
    table = _mapping(value if value is not None else {}, "controller", source)
    _reject_unknown(table, _CONTROLLER_KEYS, "controller", source)
    c_b0, c_v0 = _DEFAULT_RATES[order]
    c_b = _rates(table["c_b"], order, "controller.c_b", source) if "c_b" in table else c_b0
    c_v = _rates(table["c_v"], order, "controller.c_v", source) if "c_v" in table else c_v0
    scalars = {key: _number(table.get(key, 1.0), f"controller.{key}", source, positive=True,
                            within=RATE_RANGE if key == "c_dyn" else WEIGHT_RANGE,
                            unit=" 1/s" if key == "c_dyn" else "")
               for key in ("c_dyn", "w_b", "w_l")}
    objective = _lp_objective(table, source)
    share = DEFAULT_PROGRESS_SHARE
    if "progress_share" in table:
        if objective != "progress":
            raise MissionError(source, "controller.progress_share", "used only with objective: "
                               "progress (this mission's objective is weighted"
                               + (", since it sets w_b or w_l)" if "objective" not in table
                                  else ")"))
        share = _number(table["progress_share"], "controller.progress_share", source)
        if not 0 < share <= 1:
            raise MissionError(source, "controller.progress_share",
                               f"expected a share in (0, 1], got {share:g}")
    weighted = objective == "weighted"
    return Rates(c_b=c_b, c_v=c_v, c_dyn=scalars["c_dyn"],
                 w_b=scalars["w_b"] if weighted else None, w_l=scalars["w_l"] if weighted else None,
                 objective=objective, progress_share=None if weighted else share)


def _lp_objective(table: Mapping[str, object], source: str) -> str:
    """mission.md: the explicit ``objective``, else weighted where w_b or w_l is given, else
    progress."""
    weights = [key for key in ("w_b", "w_l") if key in table]
    if "objective" not in table:
        return "weighted" if weights else "progress"
    value = table["objective"]
    if value not in OBJECTIVES:
        raise MissionError(source, "controller.objective",
                           f"expected progress or weighted, got {_kind(value)}")
    if value == "progress" and weights:
        raise MissionError(source, f"controller.{weights[0]}", "used only with objective: "
                           "weighted (remove it, or set objective: weighted)")
    return str(value)


def _cells(map_: Mapping[str, object], source: str) -> tuple[tuple[Polygon, ...] | None, float | None]:
    raw = map_.get("cells", "auto")
    size = map_.get("max_cell_size")
    if raw == "auto" or raw is None:
        if size is None:
            return None, None
        return None, _number(size, "map.max_cell_size", source, positive=True)
    if size is not None:
        raise MissionError(source, "map.max_cell_size", "only for 'cells: auto'; explicit cells "
                           "are used as given")
    if isinstance(raw, str):
        raise MissionError(source, "map.cells", f"expected 'auto' or a list of polygons, got {raw!r}")
    seq = _sequence(raw, "map.cells", source)
    if not seq:
        raise MissionError(source, "map.cells", "expected 'auto' or a non-empty list of polygons")
    if len(seq) > MAX_CELLS:
        raise MissionError(source, "map.cells", f"{len(seq)} cells; at most {MAX_CELLS} allowed")
    return tuple(_polygon(c, f"map.cells[{i}]", source) for i, c in enumerate(seq)), None


def _raw_len(value: object) -> int:
    return len(value) if isinstance(value, Sequence) and not isinstance(value, (str, bytes)) else 0


def _check_raw_size(map_: Mapping[str, object], source: str) -> None:
    """Count the vertices a map asks for from list lengths alone (each is O(1)).

    A YAML alias repeats a list by reference, so a small file can hold a list of a million
    polygons of a million vertices each; reading it vertex by vertex would never end.
    """
    total = _raw_len(map_.get("boundary"))
    for key in ("obstacles", "cells"):
        polygons = map_.get(key)
        if _raw_len(polygons) > MAX_CELLS:
            raise MissionError(source, f"map.{key}", f"{_raw_len(polygons)} polygons; at most "
                               f"{MAX_CELLS} allowed")
        if isinstance(polygons, Sequence) and not isinstance(polygons, (str, bytes)):
            total += sum(_raw_len(p) for p in polygons)
    if total > MAX_VERTICES:
        raise MissionError(source, "map", f"{total} vertices in all; at most {MAX_VERTICES} "
                           "allowed")


def _check_cell_count(boundary: Polygon, max_cell_size: float, source: str) -> None:
    """``max_cell_size`` may not ask for more than MAX_CELLS cells.

    A cell of diameter d has at most the area of a disc of diameter d, so the floor needs at
    least ``area / (pi d^2 / 4)`` cells: a lower bound, whatever the decomposition.
    """
    area = abs(signed_area(boundary))
    at_least = area / (math.pi * max_cell_size ** 2 / 4.0)
    if at_least > MAX_CELLS:
        smallest = math.sqrt(area / MAX_CELLS * 4.0 / math.pi)
        raise MissionError(source, "map.max_cell_size", f"{max_cell_size:g} m would split the "
                           f"floor ({area:.4g} m^2) into more than {at_least:.3g} cells; at most "
                           f"{MAX_CELLS} allowed: use at least {smallest:.3g} m")


def check_thickness(mission: Mission) -> None:
    """No sliver polygons: twice the area over the perimeter (a strip's width) >= MIN_THICKNESS_M.

    Runs after mapcheck, which names zero-area and self-intersecting polygons first.
    """
    named = [("map.boundary", mission.boundary)]
    named += [(f"map.obstacles[{i}]", o) for i, o in enumerate(mission.obstacles)]
    named += [(f"map.cells[{i}]", c) for i, c in enumerate(mission.cells or ())]
    for at, poly in named:
        perimeter = sum(math.hypot(q[0] - p[0], q[1] - p[1])
                        for p, q in zip(poly, poly[1:] + poly[:1]))
        thickness = 2.0 * abs(signed_area(poly)) / perimeter
        if thickness < MIN_THICKNESS_M:
            raise MissionError(mission.source, at, f"a sliver: {thickness:.3g} m thick (twice "
                               f"its area over its perimeter); at least {MIN_THICKNESS_M:g} m "
                               "expected (remove it or widen it)")


def _check_size(boundary: Polygon, obstacles: tuple[Polygon, ...],
                cells: tuple[Polygon, ...] | None, source: str) -> None:
    total = len(boundary) + sum(map(len, obstacles)) + sum(map(len, cells or ()))
    if total > MAX_VERTICES:
        raise MissionError(source, "map", f"{total} vertices in all; at most {MAX_VERTICES} allowed")


def _objective(value: object, explicit: bool, source: str) -> Objective:
    table = _mapping(value, "objective", source)
    _reject_unknown(table, _OBJECTIVE_KEYS, "objective", source)
    given = [k for k in _OBJECTIVE_KEYS if k in table]
    if len(given) != 1:
        found = ", ".join(given) if given else "none"
        raise MissionError(source, "objective", f"expected exactly one of goal, patrol, "
                           f"patrol_cells; found {found}")
    key = given[0]
    if key == "goal":
        return Goal(_point(table["goal"], "objective.goal", source))
    seq = _sequence(table[key], f"objective.{key}", source)
    if len(seq) > MAX_CELLS:
        raise MissionError(source, f"objective.{key}", f"{len(seq)} entries; at most "
                           f"{MAX_CELLS} allowed")
    if key == "patrol":
        if len(seq) < 2:
            raise MissionError(source, "objective.patrol", "expected at least 2 waypoints")
        return Patrol(tuple(_point(p, f"objective.patrol[{i}]", source) for i, p in enumerate(seq)))
    if not explicit:
        raise MissionError(source, "objective.patrol_cells", "needs explicit map.cells (auto cell "
                           "ids are the planner's); use objective.patrol with waypoints")
    ids = []
    for i, c in enumerate(seq):
        if isinstance(c, bool) or not isinstance(c, int):
            raise MissionError(source, f"objective.patrol_cells[{i}]",
                               f"expected a cell index, got {_kind(c)}")
        ids.append(c)
    if len(ids) < 3:
        raise MissionError(source, "objective.patrol_cells", "expected a cycle of at least 3 cells")
    return PatrolCells(tuple(ids))
