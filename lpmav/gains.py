"""Gain table (gains.md, format 1): values, pure ``to_dict``/``from_dict``, and file ``load``/``save``.

On the onboard path: imports neither scipy nor shapely.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import GainsError
from .polygon import Point, convex, signed_area
from .rates import Rates

FORMAT = 1
Matrix = tuple[tuple[float, ...], ...]


@dataclass(frozen=True, slots=True)
class FaceExit:
    """Leave through face ``face`` into cell ``next``."""

    face: int
    next: int


@dataclass(frozen=True, slots=True)
class GoalExit:
    """Converge to the goal ``goal`` (ENU m), a vertex of this cell."""

    goal: Point


Exit = FaceExit | GoalExit


@dataclass(frozen=True, slots=True)
class GoalObjective:
    """Point stabilisation at ``point`` (ENU m)."""

    point: Point


@dataclass(frozen=True, slots=True)
class PatrolObjective:
    """A patrol around the cells ``cycle``, in order."""

    cycle: tuple[int, ...]


TableObjective = GoalObjective | PatrolObjective


@dataclass(frozen=True, slots=True)
class Params:
    """The LP's rates, objective and weights (``lpmav.rates.Rates``: the mission's, as planned),
    and the limits the loop enforces (m, m/s, m/s^2)."""

    rates: Rates
    u_max: float
    v_max: float | None
    altitude: float
    clearance: float


@dataclass(frozen=True, slots=True)
class CellMargins:
    """Certified margins (extra key ``margins``): see ``lpmav.plan.lp.Margins``."""

    wall_m: float | None
    progress_m: float | None
    exit_time_s: float | None


@dataclass(frozen=True, slots=True)
class CellGains:
    """One cell of the table. ``neighbors`` is ``(face, cell)`` pairs in face order."""

    id: int
    vertices: tuple[Point, ...]
    neighbors: tuple[tuple[int, int], ...]
    exit: Exit
    landmark_ids: tuple[int, ...]
    K1: Matrix
    K2: Matrix
    S_b: tuple[float, ...]
    S_l: float
    objective: float
    margins: CellMargins | None = None
    depth_m: float | None = None
    corners: tuple[tuple[int, Point], ...] = ()
    lp_objective: float | None = None
    solve_s: float | None = None
    progress_best: float | None = None


@dataclass(frozen=True, slots=True)
class GainTable:
    """What the vehicle needs: landmarks by id, and each cell's gains (gains.md)."""

    mission: str
    frame: str
    order: int
    params: Params
    objective: TableObjective
    landmarks: tuple[Point, ...]
    cells: tuple[CellGains, ...]
    lpmav_version: str | None = None


def load(path: str | Path) -> GainTable:
    """Read a gain table file. Raises GainsError naming the file."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > MAX_BYTES:
            raise GainsError(path.name, "", f"file is {size} bytes; at most {MAX_BYTES} allowed")
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise GainsError(path.name, "", f"not UTF-8 text ({e.reason})") from None
    except OSError as e:
        raise GainsError(path.name, "", e.strerror or str(e)) from None
    try:
        data = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as e:
        raise GainsError(path.name, f"line {e.lineno}, column {e.colno}",
                         f"not valid JSON: {e.msg}") from None
    except (ValueError, RecursionError) as e:
        raise GainsError(path.name, "", f"not valid JSON: {e}") from None
    return from_dict(data, source=path.name)


def save(table: GainTable, path: str | Path) -> None:
    """Write a gain table (full-precision floats), atomically: a reader never sees half a file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(dumps(to_dict(table)), encoding="utf-8")
    tmp.replace(path)


def dumps(data: Mapping[str, Any]) -> str:
    """The JSON text of a table's ``to_dict``: one line per top-level key, landmark and cell.

    Each line comes from json's C encoder (``indent=`` runs the pure-Python one, four times
    slower on a table of thousands of cells); floats are written in full precision either way.
    """
    def enc(value: object) -> str:
        return json.dumps(value, allow_nan=False)

    lines = []
    for key, value in data.items():
        if key in ("landmarks", "cells") and value:
            items = ",\n  ".join(map(enc, value))
            lines.append(f"{enc(key)}: [\n  {items}\n ]")
        else:
            lines.append(f"{enc(key)}: {enc(value)}")
    return "{\n " + ",\n ".join(lines) + "\n}\n"


MAX_BYTES = 512 * 1024 * 1024
#: Bounds on what a table may hold (those of mission files): beyond them it is not a floor plan.
MAX_CELLS = 50_000
MAX_LANDMARKS = 200_000


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number a gain table may hold")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    # json keeps the last of two equal keys; a table with two "K1" must not fly either silently
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def to_dict(table: GainTable) -> dict[str, Any]:
    """The JSON-ready form of gains.md (pure)."""
    p = table.params
    r = p.rates
    objective: dict[str, Any] = (
        {"goal": list(table.objective.point)} if isinstance(table.objective, GoalObjective)
        else {"patrol": list(table.objective.cycle)})
    out: dict[str, Any] = {
        "lpmav_gains": FORMAT,
        "mission": table.mission,
        "frame": table.frame,
        "order": table.order,
        "params": {"c_b": list(r.c_b), "c_v": list(r.c_v), "c_dyn": r.c_dyn,
                   "objective": r.objective, "progress_share": r.progress_share, "w_b": r.w_b,
                   "w_l": r.w_l, "u_max": p.u_max, "v_max": p.v_max, "altitude": p.altitude,
                   "clearance": p.clearance},
        "objective": objective,
        "landmarks": [list(q) for q in table.landmarks],
        "cells": [_cell_dict(c) for c in table.cells],
    }
    if table.lpmav_version is not None:
        out["lpmav_version"] = table.lpmav_version
    return out


def _cell_dict(c: CellGains) -> dict[str, Any]:
    exit_: dict[str, Any] = ({"face": c.exit.face, "next": c.exit.next}
                             if isinstance(c.exit, FaceExit) else {"goal": list(c.exit.goal)})
    d: dict[str, Any] = {
        "id": c.id,
        "vertices": [list(v) for v in c.vertices],
        "neighbors": {str(f): n for f, n in c.neighbors},
        "exit": exit_,
        "landmark_ids": list(c.landmark_ids),
        "K1": [list(r) for r in c.K1],
        "K2": [list(r) for r in c.K2],
        "slack": {"S_b": list(c.S_b), "S_l": c.S_l},
    }
    if c.progress_best is not None:
        d["progress_best"] = c.progress_best
    d["objective"] = c.objective
    if c.margins is not None:
        d["margins"] = {"wall_m": c.margins.wall_m, "progress_m": c.margins.progress_m,
                        "exit_time_s": c.margins.exit_time_s}
    if c.depth_m is not None:
        d["depth_m"] = c.depth_m
    if c.corners:
        d["corners"] = [[k, list(m)] for k, m in c.corners]
    if c.lp_objective is not None:
        d["lp_objective"] = c.lp_objective
    if c.solve_s is not None:
        d["solve_s"] = c.solve_s
    return d


# --- reading ----------------------------------------------------------------------------------

class _Reader:
    """Typed access to plain data with GainsError at the key path."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, at: str, problem: str) -> GainsError:
        return GainsError(self.source, at, problem)

    def mapping(self, v: object, at: str) -> Mapping[str, Any]:
        if not isinstance(v, Mapping):
            raise self.fail(at, "expected an object")
        return v

    def key(self, m: Mapping[str, Any], k: str, at: str) -> Any:
        if k not in m:
            raise self.fail(f"{at}.{k}" if at else k, "required key is missing")
        return m[k]

    def list(self, v: object, at: str, n: int | None = None, *,
             most: int | None = None) -> Sequence[Any]:
        if not isinstance(v, list):
            raise self.fail(at, "expected a list")
        if n is not None and len(v) != n:
            raise self.fail(at, f"expected a list of {n}, got {len(v)}")
        if most is not None and len(v) > most:
            raise self.fail(at, f"{len(v)} entries; at most {most} allowed")
        return v

    def number(self, v: object, at: str, *, positive: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not _finite(v):
            raise self.fail(at, "expected a finite number")
        if positive and not v > 0:
            raise self.fail(at, "expected a number > 0")
        return float(v)

    def optional(self, v: object, at: str) -> float | None:
        return None if v is None else self.number(v, at)

    def integer(self, v: object, at: str, upper: int) -> int:
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < upper:
            raise self.fail(at, f"expected an integer in 0..{upper - 1}")
        return v

    def point(self, v: object, at: str) -> Point:
        x, y = self.list(v, at, 2)
        return (self.number(x, f"{at}[0]"), self.number(y, f"{at}[1]"))

    def matrix(self, v: object, at: str, rows: int, cols: int) -> Matrix:
        out = []
        for i, row in enumerate(self.list(v, at, rows)):
            r = self.list(row, f"{at}[{i}]", cols)
            out.append(tuple(self.number(x, f"{at}[{i}][{j}]") for j, x in enumerate(r)))
        return tuple(out)


def from_dict(data: object, *, source: str = "") -> GainTable:
    """Check and read the plain data of a gain table (pure). Raises GainsError."""
    rd = _Reader(source)
    top = rd.mapping(data, "")
    version = top.get("lpmav_gains")
    if version != FORMAT or isinstance(version, bool):
        if "lpmav_gains" not in top:
            raise rd.fail("lpmav_gains", "required key is missing: is this a gain table?")
        raise rd.fail("lpmav_gains", f"format {version!r} is not supported (this lpmav reads "
                      f"format {FORMAT}); re-run lpmav plan")
    order = rd.key(top, "order", "")
    if order not in (1, 2) or isinstance(order, bool):
        raise rd.fail("order", "expected 1 or 2")
    frame = rd.key(top, "frame", "")
    if frame != "enu":
        raise rd.fail("frame", "expected 'enu'")
    name = rd.key(top, "mission", "")
    if not isinstance(name, str):
        raise rd.fail("mission", "expected a string")
    params = _params(rd, rd.mapping(rd.key(top, "params", ""), "params"), order)
    landmarks = tuple(rd.point(p, f"landmarks[{i}]") for i, p in enumerate(
        rd.list(rd.key(top, "landmarks", ""), "landmarks", most=MAX_LANDMARKS)))
    ids = _landmark_ids(rd, landmarks)
    raw_cells = rd.list(rd.key(top, "cells", ""), "cells", most=MAX_CELLS)
    if not raw_cells:
        raise rd.fail("cells", "expected at least one cell")
    cells = tuple(_cell(rd, c, i, order, len(landmarks), len(raw_cells))
                  for i, c in enumerate(raw_cells))
    _check_cells(rd, cells, ids)
    objective = _objective(rd, rd.mapping(rd.key(top, "objective", ""), "objective"), cells)
    version_str = top.get("lpmav_version")
    return GainTable(mission=name, frame=frame, order=order, params=params, objective=objective,
                     landmarks=landmarks, cells=cells,
                     lpmav_version=version_str if isinstance(version_str, str) else None)


def _params(rd: _Reader, p: Mapping[str, Any], order: int) -> Params:
    def rates(key: str) -> tuple[float, ...]:
        vals = rd.list(rd.key(p, key, "params"), f"params.{key}", order)
        return tuple(rd.number(v, f"params.{key}[{i}]", positive=True) for i, v in enumerate(vals))

    v_max = rd.optional(p.get("v_max"), "params.v_max")
    if order == 2 and (v_max is None or v_max <= 0):
        raise rd.fail("params.v_max", "order 2: expected the velocity bound > 0")
    # tables written before the progress objective have no "objective": they are weighted
    objective = p.get("objective", "weighted")
    if objective not in ("progress", "weighted"):
        raise rd.fail("params.objective", "expected 'progress' or 'weighted'")
    weighted = objective == "weighted"

    def weight(key: str) -> float | None:
        if weighted:
            return rd.number(rd.key(p, key, "params"), f"params.{key}", positive=True)
        if p.get(key) is not None:
            raise rd.fail(f"params.{key}", "expected null with objective 'progress'")
        return None

    share = None
    if not weighted:
        share = rd.number(rd.key(p, "progress_share", "params"), "params.progress_share",
                          positive=True)
        if share > 1:
            raise rd.fail("params.progress_share", "expected a share in (0, 1]")
    elif p.get("progress_share") is not None:
        raise rd.fail("params.progress_share", "expected null with objective 'weighted'")
    return Params(rates=Rates(c_b=rates("c_b"), c_v=rates("c_v"),
                              c_dyn=rd.number(p.get("c_dyn", 1.0), "params.c_dyn", positive=True),
                              w_b=weight("w_b"), w_l=weight("w_l"), objective=objective,
                              progress_share=share),
                  u_max=rd.number(rd.key(p, "u_max", "params"), "params.u_max", positive=True),
                  v_max=v_max,
                  altitude=rd.number(p.get("altitude", 1.5), "params.altitude", positive=True),
                  clearance=rd.number(p.get("clearance", 0.0), "params.clearance"))


def _cell(rd: _Reader, raw: object, i: int, order: int, n_landmarks: int, n_cells: int) -> CellGains:
    at = f"cells[{i}]"
    c = rd.mapping(raw, at)
    if rd.key(c, "id", at) != i or isinstance(c["id"], bool):
        raise rd.fail(f"{at}.id", f"expected {i} (cells are listed in id order)")
    vertices = tuple(rd.point(v, f"{at}.vertices[{k}]")
                     for k, v in enumerate(rd.list(rd.key(c, "vertices", at), f"{at}.vertices")))
    k = len(vertices)
    if k < 3 or signed_area(vertices) <= 0:
        raise rd.fail(f"{at}.vertices", "expected a counter-clockwise polygon of >= 3 vertices")
    nb = rd.mapping(rd.key(c, "neighbors", at), f"{at}.neighbors")
    neighbors = []
    for face, cell in nb.items():
        # canonical decimal only: "01" and "1" would be one face twice
        if not (isinstance(face, str) and face.isdigit() and face.isascii() and int(face) < k
                and str(int(face)) == face):
            raise rd.fail(f"{at}.neighbors", f"key {face!r} is not a face index 0..{k - 1}")
        neighbors.append((int(face), rd.integer(cell, f"{at}.neighbors.{face}", n_cells)))
    ids = tuple(rd.integer(v, f"{at}.landmark_ids[{j}]", max(n_landmarks, 1))
                for j, v in enumerate(rd.list(rd.key(c, "landmark_ids", at), f"{at}.landmark_ids")))
    if not ids:
        raise rd.fail(f"{at}.landmark_ids", "expected at least one landmark")
    exit_ = _exit(rd, rd.mapping(rd.key(c, "exit", at), f"{at}.exit"), at, k, n_cells,
                  dict(neighbors))
    K1 = rd.matrix(rd.key(c, "K1", at), f"{at}.K1", 2, 2 * len(ids))
    K2 = rd.matrix(rd.key(c, "K2", at), f"{at}.K2", 2, 2) if order == 2 else ()
    if order == 1 and rd.list(rd.key(c, "K2", at), f"{at}.K2") != []:
        raise rd.fail(f"{at}.K2", "order 1: expected []")
    slack = rd.mapping(rd.key(c, "slack", at), f"{at}.slack")
    s_b = tuple(rd.number(v, f"{at}.slack.S_b[{j}]")
                for j, v in enumerate(rd.list(rd.key(slack, "S_b", f"{at}.slack"), f"{at}.slack.S_b")))
    margins = None
    if c.get("margins") is not None:
        m = rd.mapping(c["margins"], f"{at}.margins")
        margins = CellMargins(*(rd.optional(m.get(key), f"{at}.margins.{key}")
                                for key in ("wall_m", "progress_m", "exit_time_s")))
    corners = tuple((rd.integer(q[0], f"{at}.corners[{j}][0]", k), rd.point(q[1], f"{at}.corners[{j}][1]"))
                    for j, q in enumerate(rd.list(c.get("corners", []), f"{at}.corners"))
                    if rd.list(q, f"{at}.corners[{j}]", 2))
    return CellGains(
        id=i, vertices=vertices, neighbors=tuple(sorted(neighbors)), exit=exit_, landmark_ids=ids,
        K1=K1, K2=K2, S_b=s_b, S_l=rd.number(rd.key(slack, "S_l", f"{at}.slack"), f"{at}.slack.S_l"),
        objective=rd.number(rd.key(c, "objective", at), f"{at}.objective"), margins=margins,
        depth_m=rd.optional(c.get("depth_m"), f"{at}.depth_m"), corners=corners,
        lp_objective=rd.optional(c.get("lp_objective"), f"{at}.lp_objective"),
        solve_s=rd.optional(c.get("solve_s"), f"{at}.solve_s"),
        progress_best=rd.optional(c.get("progress_best"), f"{at}.progress_best"))


def _exit(rd: _Reader, e: Mapping[str, Any], at: str, k: int, n_cells: int,
          neighbors: dict[int, int]) -> Exit:
    if "goal" in e:
        return GoalExit(rd.point(e["goal"], f"{at}.exit.goal"))
    face = rd.integer(rd.key(e, "face", f"{at}.exit"), f"{at}.exit.face", k)
    nxt = rd.integer(rd.key(e, "next", f"{at}.exit"), f"{at}.exit.next", n_cells)
    if neighbors.get(face) != nxt:
        raise rd.fail(f"{at}.exit", f"face {face} does not lead to cell {nxt} (see neighbors)")
    return FaceExit(face, nxt)


def _objective(rd: _Reader, o: Mapping[str, Any], cells: tuple[CellGains, ...]) -> TableObjective:
    if "goal" in o:
        return GoalObjective(rd.point(o["goal"], "objective.goal"))
    if "patrol" in o:
        cycle = tuple(rd.integer(c, f"objective.patrol[{j}]", len(cells))
                      for j, c in enumerate(rd.list(o["patrol"], "objective.patrol")))
        if len(set(cycle)) != len(cycle) or len(cycle) < 2:
            raise rd.fail("objective.patrol", "expected a cycle of distinct cell ids")
        return PatrolObjective(cycle)
    raise rd.fail("objective", "expected 'goal' or 'patrol'")


def _finite(v: float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer of hundreds of digits
        return False


def _landmark_ids(rd: _Reader, landmarks: tuple[Point, ...]) -> dict[Point, int]:
    """Landmark id by position; two landmarks at one position would make the cells ambiguous."""
    ids: dict[Point, int] = {}
    for i, p in enumerate(landmarks):
        if p in ids:
            raise rd.fail(f"landmarks[{i}]", f"{list(p)} is also landmark {ids[p]}; landmarks "
                          "are distinct points")
        ids[p] = i
    return ids


def _check_cells(rd: _Reader, cells: tuple[CellGains, ...], ids: dict[Point, int]) -> None:
    """What the controller relies on: each cell a convex polygon of landmarks, each neighbour
    across a face holding that same face, and each goal exit at a vertex of its cell."""
    edges: dict[tuple[int, int], int] = {}
    for c in cells:
        at = f"cells[{c.id}]"
        for k, v in enumerate(c.vertices):
            if v not in ids:
                raise rd.fail(f"{at}.vertices[{k}]", f"{list(v)} is not a landmark (the "
                              "controller locates cells by their vertex landmarks)")
        if len(set(c.vertices)) != len(c.vertices):
            raise rd.fail(f"{at}.vertices", "a vertex is repeated; expected distinct vertices")
        if not convex(c.vertices):
            raise rd.fail(f"{at}.vertices", "expected a convex polygon (cells are convex)")
        if len(set(c.landmark_ids)) != len(c.landmark_ids):
            raise rd.fail(f"{at}.landmark_ids", "expected distinct landmark ids")
        if isinstance(c.exit, GoalExit) and c.exit.goal not in c.vertices:
            raise rd.fail(f"{at}.exit.goal", f"{list(c.exit.goal)} is not a vertex of the cell")
        ring = [ids[v] for v in c.vertices]
        for k, a in enumerate(ring):
            edges[(a, ring[(k + 1) % len(ring)])] = c.id
    for c in cells:
        ring = [ids[v] for v in c.vertices]
        for face, other in c.neighbors:
            a, b = ring[face], ring[(face + 1) % len(ring)]
            if edges.get((b, a)) != other:
                raise rd.fail(f"cells[{c.id}].neighbors.{face}", f"cell {other} does not share "
                              f"face {face} ({list(c.vertices[face])} to "
                              f"{list(c.vertices[(face + 1) % len(ring)])})")
