"""Cells tile the free space exactly (areas, overlaps, convexity, whole shared edges), landmark
numbering (mission.md), explicit-cell reorientation and lp.md's corner barriers."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, Phase, example, given, reject, settings
from hypothesis import strategies as st
from shapely.geometry import LineString
from shapely.geometry import Point as ShPoint
from shapely.geometry import Polygon as ShPolygon

from lpmav import mission as mission_mod
from lpmav.errors import MissionError
from lpmav.plan.geometry import decompose
from lpmav.plan.planner import export_cells

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
MARGIN = 1.0  # m kept free along the boundary; obstacles live in slots inside it
SLOT = 3.0    # m, one obstacle per slot, with a gap to the slot's edge: obstacles never touch


# --- strategies: valid rooms built directly -------------------------------------------------

def _r(x: float) -> float:
    return round(x, 3) + 0.0


@st.composite
def obstacle_in(draw: st.DrawFn, x0: float, y0: float, gap: float) -> list[list[float]]:
    """A rectangle, triangle, convex polygon or L-shape inside slot [x0, x0+SLOT]^2, gap m in."""
    lo, hi = gap, SLOT - gap
    kind = draw(st.sampled_from(["rect", "triangle", "convex", "L"]))
    if kind in ("rect", "L"):
        a, b = sorted(draw(st.lists(st.floats(lo, hi), min_size=2, max_size=2, unique=True)))
        c, d = sorted(draw(st.lists(st.floats(lo, hi), min_size=2, max_size=2, unique=True)))
        if b - a < 0.4 or d - c < 0.4:
            a, b, c, d = lo, hi, lo, hi
        ring = [(a, c), (b, c), (b, d), (a, d)]
        if kind == "L":  # cut the north-east quarter-ish corner
            fx, fy = draw(st.floats(0.3, 0.7)), draw(st.floats(0.3, 0.7))
            mx, my = a + fx * (b - a), c + fy * (d - c)
            ring = [(a, c), (b, c), (b, my), (mx, my), (mx, d), (a, d)]
    else:
        n = 3 if kind == "triangle" else draw(st.integers(4, 7))
        steps = sorted(draw(st.lists(st.integers(0, 11), min_size=n, max_size=n, unique=True)))
        r, c0 = (hi - lo) / 2, (lo + hi) / 2
        ring = [(c0 + r * math.cos(math.radians(30 * s + 7)), c0 + r * math.sin(math.radians(30 * s + 7)))
                for s in steps]
    return [[_r(x0 + x), _r(y0 + y)] for x, y in ring]


@st.composite
def rooms(draw: st.DrawFn, gap: float = 0.5) -> dict:
    """A rectangular, chamfered or L-shaped room with up to 3 obstacles and a goal; obstacles
    keep ``gap`` m inside their slots, so they are at least 2 gap apart and MARGIN + gap off
    the walls."""
    W = float(draw(st.integers(7, 16)))
    H = float(draw(st.integers(7, 13)))
    kind = draw(st.sampled_from(["rect", "chamfer", "L"]))
    cut = None
    if kind == "rect":
        boundary = [[0, 0], [W, 0], [W, H], [0, H]]
    elif kind == "chamfer":
        c = _r(draw(st.floats(0.2, 0.9)))
        boundary = [[c, 0], [W - c, 0], [W, c], [W, H - c], [W - c, H], [c, H], [0, H - c], [0, c]]
    else:
        cw, ch = float(draw(st.integers(2, int(W) // 2))), float(draw(st.integers(2, int(H) // 2)))
        cut = (W - cw, H - ch)
        boundary = [[0, 0], [W, 0], [W, H - ch], [W - cw, H - ch], [W - cw, H], [0, H]]
    nx, ny = int((W - 2 * MARGIN) // SLOT), int((H - 2 * MARGIN) // SLOT)
    slots = [(MARGIN + i * SLOT, MARGIN + j * SLOT) for i in range(nx) for j in range(ny)]
    if cut is not None:  # keep slots (and a margin) clear of the cut-away corner
        slots = [(x, y) for x, y in slots if x + SLOT + MARGIN <= cut[0] or y + SLOT + MARGIN <= cut[1]]
    count = min(len(slots), draw(st.sampled_from([0, 1, 1, 2, 2, 3])))
    chosen = (draw(st.lists(st.sampled_from(slots), min_size=count, max_size=count, unique=True))
              if count else [])
    obstacles = [draw(obstacle_in(x, y, gap)) for x, y in chosen]
    free = ShPolygon(boundary, obstacles)
    where = draw(st.sampled_from(["inside", "inside", "wall", "vertex"]))
    if where == "inside":
        goal = [_r(draw(st.floats(0.05, 0.95)) * W), _r(draw(st.floats(0.05, 0.95)) * H)]
        if not free.contains(ShPoint(goal)):
            goal = [W / 2, 0.5]
    elif where == "wall":
        goal = [_r(draw(st.floats(1.0, W - 1.0))), 0.0]  # a door in the south wall
    else:
        goal = list(boundary[draw(st.integers(0, len(boundary) - 1))])
    size = draw(st.one_of(st.none(), st.floats(3.0, 9.0)))
    data = {"lpmav": 1, "name": "room",
            "map": {"boundary": boundary, "obstacles": obstacles},
            "objective": {"goal": goal}, "vehicle": {"order": 1, "max_speed": 1.0}}
    if size is not None:
        data["map"]["max_cell_size"] = _r(size)
    return data


# --- independent checks -----------------------------------------------------------------------

def _turns(cell) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Sine of the turn at each vertex (positive: left)."""
    P = np.asarray(cell, float)
    a = P - np.roll(P, 1, axis=0)
    b = np.roll(P, -1, axis=0) - P
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return cross / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


def _first_appearance(cells) -> tuple[list, list]:  # type: ignore[no-untyped-def]
    """mission.md: distinct vertices numbered in the order they first appear, cells in order."""
    ids: dict = {}
    rows = []
    for cell in cells:
        rows.append([ids.setdefault(tuple(v), len(ids)) for v in cell])
    return list(ids), rows


def assert_tiles(m: mission_mod.Mission, dec, free: ShPolygon, *, limit: float | None) -> None:  # type: ignore[no-untyped-def]
    """The cells are convex, ccw, inside the free space, cover it without overlap, and meet along
    whole edges."""
    tol = 1e-9 * max(1.0, math.sqrt(free.area))
    polys = [ShPolygon(c) for c in dec.cells]
    assert sum(p.area for p in polys) == pytest.approx(free.area, rel=1e-9)
    for i, (cell, p) in enumerate(zip(dec.cells, polys)):
        assert p.is_valid and p.area > 0, f"cell {i} degenerate"
        assert shapely.is_ccw(p.exterior), f"cell {i} not counter-clockwise"
        assert _turns(cell).min() >= -1e-9, f"cell {i} not convex"
        assert p.difference(free).area <= tol, f"cell {i} leaves the free space"
        if limit is not None:
            diam = max(math.dist(a, b) for a in cell for b in cell)
            assert diam <= limit * (1 + 1e-9), f"cell {i}: diameter {diam} > {limit}"
    tree = shapely.STRtree(polys)
    left, right = tree.query(polys, predicate="intersects")
    for i, j in zip(left.tolist(), right.tolist()):
        if i < j:
            assert polys[i].intersection(polys[j]).area <= tol, f"cells {i} and {j} overlap"
    assert free.difference(shapely.union_all(polys)).area <= tol * 10
    edges = [(i, LineString([c[k], c[(k + 1) % len(c)]]), c[k], c[(k + 1) % len(c)])
             for i, c in enumerate(dec.cells) for k in range(len(c))]
    etree = shapely.STRtree([e[1] for e in edges])
    for i, cell in enumerate(dec.cells):
        for v in cell:
            for e in etree.query(ShPoint(v), predicate="dwithin", distance=tol).tolist():
                j, _, a, b = edges[e]
                assert j == i or v in (a, b), \
                    f"vertex {v} of cell {i} inside an edge {a}-{b} of cell {j} (T-junction)"


def _straight_vertices_are_private(dec) -> None:  # type: ignore[no-untyped-def]
    """geometry._merge: a vertex another cell also uses is a strict corner of every cell."""
    users: dict = {}
    for i, cell in enumerate(dec.cells):
        for v in cell:
            users.setdefault(v, set()).add(i)
    for i, cell in enumerate(dec.cells):
        for k, t in enumerate(_turns(cell)):
            if abs(t) <= 1e-9:
                assert users[cell[k]] == {i}, \
                    f"cell {i}: straight vertex {cell[k]} also used by cells {users[cell[k]] - {i}}"


def _reflex_corners(m: mission_mod.Mission) -> dict:
    """Reflex corners of the free space -> unit bisector into it (lp.md), from the map alone."""
    out = {}
    rings = [(m.boundary, True)] + [(o, False) for o in m.obstacles]
    for ring, is_boundary in rings:
        P = [tuple(map(float, p)) for p in ring]
        ccw = ShPolygon(P).exterior.is_ccw
        for k, q in enumerate(P):
            a, b = P[k - 1], P[(k + 1) % len(P)]
            turn = (q[0] - a[0]) * (b[1] - q[1]) - (q[1] - a[1]) * (b[0] - q[0])
            convex_in_ring = (turn > 0) == ccw
            # obstacle: its convex vertices are reflex for the free space; boundary: its reflex ones
            if convex_in_ring != is_boundary and abs(turn) > 1e-12:
                u = np.subtract(q, a) / math.dist(q, a) + np.subtract(q, b) / math.dist(q, b)
                out[q] = tuple(u / np.linalg.norm(u))
    return out


def assert_corners(m: mission_mod.Mission, dec, free: ShPolygon) -> None:  # type: ignore[no-untyped-def]
    """lp.md: a corner barrier exactly at each reflex free-space corner a cell touches at a vertex
    alone (neither of its faces there lies on a wall)."""
    reflex = _reflex_corners(m)
    walls = free.boundary
    for i, cell in enumerate(dec.cells):
        n = len(cell)

        def on_wall(face: int, cell=cell, n: int = n) -> bool:  # type: ignore[no-untyped-def]
            a, b = cell[face], cell[(face + 1) % n]
            return walls.distance(ShPoint((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)) <= 1e-9

        expected = {k for k, q in enumerate(cell)
                    if q in reflex and not on_wall((k - 1) % n) and not on_wall(k)}
        got = dict(dec.corners[i])
        assert set(got) == expected, f"cell {i}: corners {sorted(got)} != {sorted(expected)}"
        for k, mq in got.items():
            assert mq == pytest.approx(reflex[cell[k]], abs=1e-9)


def assert_landmarks(dec) -> None:  # type: ignore[no-untyped-def]
    """Ids by first appearance in the planner's output order, before reorientation."""
    points, rows = _first_appearance(dec.numbered)
    assert list(dec.landmarks) == points
    for i, cell in enumerate(dec.cells):
        assert len(dec.landmark_ids[i]) == len(cell)
        assert sorted(dec.landmark_ids[i]) == sorted(rows[i])
        assert [dec.landmarks[k] for k in dec.landmark_ids[i]] == list(cell)


# --- properties -----------------------------------------------------------------------------

def _decompose(m: mission_mod.Mission):  # type: ignore[no-untyped-def]
    """decompose, setting aside rooms it cannot triangulate (see test_valid_room_is_planned)."""
    try:
        return decompose(m)
    except MissionError as e:
        if "could not triangulate" not in str(e):
            raise
        reject()


def _free(m: mission_mod.Mission) -> ShPolygon:
    return ShPolygon(m.boundary, [list(o) for o in m.obstacles])


@SETTINGS
@given(data=rooms())
def test_auto_cells_tile_the_free_space(data):
    """Random rooms with holes: exact tiling, convex cells, whole shared edges, max_cell_size;
    the goal is a vertex of every cell containing it; neighbours are across whole faces."""
    m = mission_mod.parse(data, source="room.yaml")
    dec = _decompose(m)
    free = _free(m)
    assert_tiles(m, dec, free, limit=m.max_cell_size)
    g = tuple(map(float, m.objective.point))
    holders = [i for i, c in enumerate(dec.cells) if ShPolygon(c).distance(ShPoint(g)) <= 1e-9]
    assert holders
    for i in holders:
        assert g in dec.cells[i], f"cell {i} contains the goal but not as a vertex"
    for i, cell in enumerate(dec.cells):
        n = len(cell)
        for j, other in enumerate(dec.neighbors[i]):
            a, b = cell[j], cell[(j + 1) % n]
            if other is None:
                mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
                assert free.boundary.distance(ShPoint(mid)) <= 1e-9, f"cell {i} face {j}: no wall"
                continue
            oc = dec.cells[other]
            k = oc.index(b)
            assert oc[(k + 1) % len(oc)] == a and dec.neighbors[other][k] == i


@SETTINGS
@given(data=rooms())
def test_landmarks_corners_and_export(data):
    """mission.md numbering; lp.md corners exactly at reflex corners touched at a vertex alone;
    an exported world re-numbers identically (same cells, same ids, same neighbours)."""
    m = mission_mod.parse(data, source="room.yaml")
    dec = _decompose(m)
    assert_landmarks(dec)
    assert_corners(m, dec, _free(m))
    world = mission_mod.parse(export_cells(m, dec), source="world.yaml")
    again = decompose(world)
    assert again.cells == dec.cells
    assert again.landmarks == dec.landmarks
    assert again.landmark_ids == dec.landmark_ids
    assert again.neighbors == dec.neighbors


NO_SHRINK = settings(SETTINGS, phases=[Phase.explicit, Phase.generate])


@NO_SHRINK
@given(data=rooms())
@example(data={"lpmav": 1, "name": "room",
               "map": {"boundary": [[0, 0], [9.0, 0], [9.0, 12.0], [0, 12.0]],
                       "obstacles": [[[5.891, 9.421], [4.579, 8.891], [4.507, 8.378],
                                      [5.109, 7.579]]], "max_cell_size": 4.909},
               "objective": {"goal": [9.0, 0]}, "vehicle": {"order": 1, "max_speed": 1.0}})
def test_shared_vertices_are_strict_corners(data):
    """geometry._merge: no cell has a face in line with the next at a vertex another cell uses."""
    m = mission_mod.parse(data, source="room.yaml")
    _straight_vertices_are_private(_decompose(m))


# --- named missions and explicit cells --------------------------------------------------------

@pytest.mark.parametrize("name", ["square", "l_room", "pillar", "corridor", "patrol", "ring"])
def test_named_missions_tile(name, missions):
    m = mission_mod.parse(missions.get(name), source=f"{name}.yaml")
    dec = decompose(m)
    free = ShPolygon(m.boundary, [list(o) for o in m.obstacles])
    assert_tiles(m, dec, free, limit=m.max_cell_size)
    assert_corners(m, dec, free)
    assert_landmarks(dec)


def test_explicit_clockwise_cells_keep_vertex_0_first(missions):
    """mission.md: orientation is free; the planner stores ccw, keeping vertex 0 first, and
    numbers landmarks in the file's order (before reorientation)."""
    data = missions.get("ring")
    cw = [[c[0]] + c[1:][::-1] for c in data["map"]["cells"]]
    cw[3] = data["map"]["cells"][3]  # one stays counter-clockwise
    data["map"]["cells"] = cw
    dec = decompose(mission_mod.parse(data, source="ring.yaml"))
    original = missions.get("ring")["map"]["cells"]
    for i, cell in enumerate(dec.cells):
        assert [list(v) for v in cell] == [[float(x) for x in v] for v in original[i]]
    points, rows = _first_appearance([[tuple(map(float, v)) for v in c] for c in cw])
    assert list(dec.landmarks) == points
    # cell 0 was written (0,0),(0,4),(4,4),(4,0): ids 0,1,2,3; stored ccw as 0,3,2,1
    assert dec.landmark_ids[0] == (0, 3, 2, 1)
    for i in range(len(cw)):
        assert sorted(dec.landmark_ids[i]) == sorted(rows[i])


def test_explicit_corners_round_the_pillar(missions):
    """The ring's diagonal cells touch the pillar's corners at a vertex alone: one corner each,
    bisector pointing away from the pillar."""
    m = mission_mod.parse(missions.get("ring"), source="ring.yaml")
    dec = decompose(m)
    expected = {0: ((4.0, 4.0), (-1, -1)), 2: ((6.0, 4.0), (1, -1)), 4: ((6.0, 6.0), (1, 1)),
                6: ((4.0, 6.0), (-1, 1))}
    for i, cell in enumerate(dec.cells):
        if i in expected:
            (k, mq), = dec.corners[i]
            q, d = expected[i]
            assert cell[k] == q
            assert mq == pytest.approx(tuple(np.array(d) / math.sqrt(2)))
        else:
            assert dec.corners[i] == ()


def test_goal_inside_an_explicit_cell_splits_it(missions):
    """Section II-E: the goal becomes a vertex of every cell containing it; the others stay."""
    data = missions.get("ring_goal", objective={"goal": [2.0, 1.0]})
    dec = decompose(mission_mod.parse(data, source="ring.yaml"))
    holders = [c for c in dec.cells if (2.0, 1.0) in c]
    assert len(holders) >= 2  # a 90-ish degree limit per piece means at least two
    assert sum(ShPolygon(c).area for c in holders) == pytest.approx(16.0)
    assert len(dec.cells) == 7 + len(holders)
    free = ShPolygon(data["map"]["boundary"], data["map"]["obstacles"])
    m = mission_mod.parse(data, source="ring.yaml")
    assert_tiles(m, dec, free, limit=None)
    assert_landmarks(dec)


@pytest.mark.parametrize("goal", [[7.25, 0.0], [0.0, 0.0], [11.0, 5.5]])
def test_goal_on_a_wall_or_corner(goal):
    """mission.md: with clearance 0 a goal on a wall (a door) is allowed. (This used to hang:
    geometry._layer gave the spurs near such a goal zero length.)"""
    data = {"lpmav": 1, "name": "door", "map": {"boundary": [[0, 0], [11, 0], [11, 11], [0, 11]]},
            "objective": {"goal": goal}, "vehicle": {"order": 1, "max_speed": 1.0}}
    m = mission_mod.parse(data, source="door.yaml")
    dec = decompose(m)
    assert_tiles(m, dec, _free(m), limit=None)
    g = tuple(map(float, goal))
    assert all(g in c for c in dec.cells if ShPolygon(c).distance(ShPoint(g)) <= 1e-9)


_PILLAR_3M = {"lpmav": 1, "name": "room",
              "map": {"boundary": [[0, 0], [10, 0], [10, 10], [0, 10]],
                      "obstacles": [[[4, 4], [6, 4], [6, 6], [4, 6]]], "max_cell_size": 3.0},
              "objective": {"goal": [5, 2]}, "vehicle": {"order": 1, "max_speed": 1.0}}
_CHAMFERED = {"lpmav": 1, "name": "room",
              "map": {"boundary": [[0.2, 0], [12.8, 0], [13.0, 0.2], [13.0, 9.8], [12.8, 10.0],
                                   [0.2, 10.0], [0, 9.8], [0, 0.2]],
                      "obstacles": [[[7.778, 6.458], [7.542, 4.778], [8.646, 4.309]]]},
              "objective": {"goal": [0.65, 0.5]}, "vehicle": {"order": 1, "max_speed": 1.0}}


@pytest.mark.parametrize("data", [_PILLAR_3M, _CHAMFERED], ids=["pillar-3m", "chamfered"])
def test_valid_room_is_planned(data, tmp_path, capsys):
    from lpmav import cli
    path = tmp_path / "room.yaml"
    path.write_text(json.dumps(data), encoding="utf-8")
    status = cli.main(["plan", str(path), "-q"])
    err = capsys.readouterr().err
    assert status == 0, err


# --- clear of the walls implies inside the cell's safe set (issue 14) --------------------------

def _deepest_gap(m: mission_mod.Mission) -> float:
    from lpmav.plan.mapcheck import band_gaps
    dec = decompose(m)
    gaps = band_gaps(dec.cells, dec.neighbors, dec.corners, m.vehicle.clearance, step=0.02)
    return gaps[0].depth if gaps else 0.0


def test_band_gaps_measure_a_cell_that_runs_past_a_wall_end() -> None:
    """Two explicit cells around a reflex corner (0, 0): the upper cell's wall face
    (-1, 0)-(0, 0) ends there, but the cell runs on along its line to x = 1 (its face (0, 0)-
    (1, 0) is shared with the cell below, whose wall x = 0 turns down at the corner). Points of
    that shared face with x >= c are c or more from every wall yet violate the upper cell's
    barrier y >= c by c: a vehicle entering from below there is promised nothing."""
    c = 0.3
    # free space: an L around the corner (0, 0); wall y = 0 for x <= 0, wall x = 0 for y <= 0
    lower = ((-1.0, 0.0), (0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 1.0))
    right = ((0.0, -1.0), (1.0, -1.0), (1.0, 0.0), (0.0, 0.0))
    from lpmav.plan.geometry import build
    from lpmav.plan.mapcheck import band_gaps
    dec = build([lower, right])
    gaps = band_gaps(dec.cells, dec.neighbors, dec.corners, c, step=0.01)
    upper = next(g for g in gaps if dec.cells[g.cell] == dec.cells[0])
    # by hand: the deepest such points are on the shared face, y = 0, c <= x <= 1 - c
    assert upper.depth == pytest.approx(c, abs=0.011)
    assert upper.wall_distance >= c
    walls = shapely.union_all([ShPolygon(lower), ShPolygon(right)]).boundary
    assert walls.distance(ShPoint(upper.at)) == pytest.approx(upper.wall_distance)


_MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.mark.parametrize("name", ["building", "office", "patrol", "lroom", "lroom_patrol"])
def test_shipped_cells_clear_of_the_walls_are_in_their_safe_sets(name: str) -> None:
    """Within every cell, a point at least the clearance from every wall is inside the cell's
    safe set, up to what lp.md's corner barriers leave at a square corner (a line where the
    band is a disc: clearance * (1 - cos 45 deg) = 0.29 clearances). Measured: 0.25-0.29."""
    m = mission_mod.load(_MISSIONS / f"{name}.yaml")
    c = m.vehicle.clearance
    assert _deepest_gap(m) <= c * (1 - math.cos(math.pi / 4)) + 0.005


def test_imported_cells_clear_of_the_walls_are_in_their_safe_sets() -> None:
    """A ragged floor's doors: a throat's taper ran from a jamb's corner 1.5 clearances along
    the jamb, narrowed by one, and the jamb face's band reached 0.43 clearances into it (0.13 m
    of 0.3); at 45 degrees (one clearance along, one across) it leaves the square corner's
    remainder on both sides of the taper. Measured: 0.082 m; the imported DXF floor 0.072 m of
    0.25 (was 0.10 m at (8.37, 3.15))."""
    from lpmav import mapimport
    dxf = _MISSIONS / "maps" / "floor_plan.dxf"
    options = mapimport.ImportOptions(goal=(21.0, 12.0))
    imported = mapimport.import_map(mapimport.read(dxf, options), options)
    m = mission_mod.parse(imported.data, source="floor.yaml")
    assert _deepest_gap(m) <= m.vehicle.clearance * (1 - math.cos(math.pi / 4)) + 0.005
    import importlib.util
    spec = importlib.util.spec_from_file_location(
        "gen_ragged", Path(__file__).resolve().parent.parent / "tools" / "gen_ragged.py")
    assert spec is not None and spec.loader is not None
    gen_ragged = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen_ragged)
    m = mission_mod.parse(gen_ragged.ragged_floor(4, width=16.0, height=12.0, gaps=False),
                          source="floor.yaml")
    c = m.vehicle.clearance
    assert _deepest_gap(m) <= c * (1 - math.cos(math.pi / 4)) + 0.005
