"""Auto cells on ragged walls (issue 14): the generator's floors and the boundary layer along them."""
from __future__ import annotations

import importlib.util
import math
import random
from pathlib import Path

import pytest
from shapely.geometry import Point as ShPoint
from shapely.geometry import Polygon as ShPolygon

from lpmav.plan.geometry import LAYER_FLOOR, build, decompose, outward_normal
from lpmav.mission import parse
from lpmav.plan.planner import plan
from lpmav.sim.closedloop import default_starts, nominal_world, simulate_many

_spec = importlib.util.spec_from_file_location(
    "gen_ragged", Path(__file__).resolve().parent.parent / "tools" / "gen_ragged.py")
assert _spec is not None and _spec.loader is not None
gen_ragged = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_ragged)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_generated_floors_have_the_features_of_real_ones(seed: int) -> None:
    mission = gen_ragged.ragged_floor(seed)
    assert 100 <= gen_ragged.vertex_count(mission) <= 500
    rings = [mission["map"]["boundary"], *mission["map"]["obstacles"]]
    free = ShPolygon(rings[0], rings[1:])
    assert free.is_valid
    edges = [math.dist(r[k], r[(k + 1) % len(r)]) for r in rings for k in range(len(r))]
    assert sum(1 for e in edges if e <= 0.2) >= 8  # door jambs and the crack's sides
    # ragged: consecutive edges of long walls turn by a pixel's worth, not exactly 0
    turns = [abs(math.remainder(math.atan2(c[1] - b[1], c[0] - b[0])
                                - math.atan2(b[1] - a[1], b[0] - a[0]), 2 * math.pi))
             for r in rings for a, b, c in zip(r, r[1:] + r[:1], r[2:] + r[:2])]
    assert sum(1 for t in turns if 0 < t < math.radians(10)) >= 50
    # a thin gap below the clearance: the cabinet 0.05-0.25 m off the west wall
    cabinet = min((ShPolygon(o) for o in mission["map"]["obstacles"]),
                  key=lambda p: p.bounds[0])
    assert 0.0 < ShPolygon(rings[0]).exterior.distance(cabinet) < 0.3
    assert gen_ragged.ragged_floor(seed) == mission  # reproducible


def _ragged_room(seed: int) -> dict:
    """An 8 m x 4 m room whose south wall is traced with +-1 pixel runs of about 0.3 m."""
    rng = random.Random(seed)
    south = [[round(x * 0.05, 2), rng.choice([-0.05, 0.0, 0.05])]
             for x in range(6, 160, 6)]
    boundary = [[0.0, 0.0], *south, [8.0, 0.0], [8.0, 4.0], [0.0, 4.0]]
    return {"lpmav": 1, "name": f"ragged-room-{seed}", "frame": "enu",
            "map": {"boundary": boundary, "cells": "auto"},
            "objective": {"goal": [7.0, 3.0]},
            "vehicle": {"order": 1, "max_speed": 1.0, "clearance": 0.3}}


@pytest.mark.parametrize("seed", [1, 2])
def test_layer_along_a_ragged_wall_keeps_its_depth(seed: int) -> None:
    """Every cell on the ragged south wall reaches LAYER_FLOOR clearances into the room: the
    short, nearly collinear wall edges no longer thin the layer (they made 0.1-0.25 m quads)."""
    mission = parse(_ragged_room(seed), source="room.yaml")
    dec = decompose(mission)
    clearance = mission.vehicle.clearance
    for cell, nbrs in zip(dec.cells, dec.neighbors):
        on_south = [k for k, n in enumerate(nbrs) if n is None
                    and max(abs(cell[k][1]), abs(cell[(k + 1) % len(cell)][1])) <= 0.051
                    and 0.5 < cell[k][0] < 7.5]
        if on_south:
            depth = max(y for _, y in cell)
            assert depth >= LAYER_FLOOR * clearance * 0.95, (cell, depth)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6, 7, 8])
def test_ragged_room_plans_with_defaults_and_every_start_reaches_the_goal(seed: int) -> None:
    """The room's corners (a ragged wall's 0.3 m edges turning 10-30 degrees beside a room
    corner) made layer cells 0.14 m deep (their spurs met), infeasible with clearance 0.3 (at
    most 0.18-0.23 m): 7 of these 8 seeds failed to plan. The short edges' vertices now lose
    their spurs to the corner's cell (``geometry._absorbed``). Seed 6's last edge before the
    south-east corner turns away (a reflex vertex): along the bisector of its chord to the next
    kept vertex, that vertex's spur leaned 45 degrees over the cell beside it, 0.29 m deep, no
    point of it clear of the band (a start 0.252 m from the wall); it now keeps its own
    bisector, turned only as far as the chord's quad needs (``geometry._own_spur``)."""
    mission = parse(_ragged_room(seed), source="room.yaml")
    result = plan(mission)
    for c in result.table.cells:
        if c.exit.__class__.__name__ == "FaceExit":
            assert c.S_l <= -0.01 * 1.0  # every non-goal cell makes certified progress
    world = nominal_world(result.table)
    starts = default_starts(world, mission.vehicle.clearance)
    runs = simulate_many(result.table, world, starts)
    assert all(r.success for r in runs), {r.outcome for r in runs}
    assert min(r.min_clearance_m for r in runs) >= mission.vehicle.clearance - 1e-6


def _plan_and_fly(seed: int, width: float = 16.0, height: float = 12.0,
                  step: float = 1.0, vertices: tuple[int, int] = (100, 500)) -> None:
    """A 16 m x 12 m generated floor (no thin gaps): plan with clearance 0.3, max_speed 1 and the
    controller's defaults; every non-goal cell makes certified progress; the closed loop reaches
    the goal from a start in every cell, and no run that starts clear enters the band (the sim's
    judge fails such a run)."""
    data = gen_ragged.ragged_floor(seed, width=width, height=height, step=step, gaps=False)
    assert vertices[0] <= gen_ragged.vertex_count(data) <= vertices[1]
    mission = parse(data, source="floor.yaml")
    result = plan(mission)
    for c in result.table.cells:
        if c.exit.__class__.__name__ == "FaceExit":
            assert c.S_l <= -0.01 * 1.0
    world = nominal_world(result.table)
    starts = default_starts(world, 0.3, count=1, seed=seed)
    # every start is in its cell's certified safe set (lp.md: each barrier h >= 0), checked
    # here from the cells' wall faces and corner barriers, not with the sim's own code
    dec = build(world.cells)
    for p in starts:
        i = next(k for k, c in enumerate(world.cells) if ShPolygon(c).covers(ShPoint(p)))
        cell = dec.cells[i]
        for k, nbr in enumerate(dec.neighbors[i]):
            if nbr is None:
                n = outward_normal(cell, k)
                assert n[0] * (p[0] - cell[k][0]) + n[1] * (p[1] - cell[k][1]) <= -0.3, (p, i)
        for k, m in dec.corners[i]:
            assert m[0] * (p[0] - cell[k][0]) + m[1] * (p[1] - cell[k][1]) >= 0.3, (p, i)
    runs = simulate_many(result.table, world, starts)
    assert all(r.success for r in runs), {(tuple(r.start), r.outcome) for r in runs
                                         if not r.success}
    assert min(r.min_clearance_m for r in runs) >= 0.3 - 1e-6


def test_generated_floor_plans_and_every_start_reaches_the_goal() -> None:
    _plan_and_fly(4)


def test_generated_floor_seed_1_plans_and_every_start_reaches_the_goal() -> None:
    """Its run from (11.06, 5.38) entered the band: that point is 0.34 m from a pillar's corner
    but 0.27 m from the line of its cell's wall face (a 5 cm piece of the pillar's ragged side
    ending at that corner), outside the cell's safe set, where lp.md promises nothing. The sim
    now starts in the cells' safe sets (``default_starts``); such points remain in the cells."""
    _plan_and_fly(1)


@pytest.mark.parametrize("width, step, vertices", [(30.0, 2.0, (150, 200)),
                                                  (30.0, 0.6, (450, 600)),
                                                  (60.0, 1.0, (550, 700))])
def test_full_floors_with_pillars_by_the_corridor_plan_and_fly(
        width: float, step: float, vertices: tuple[int, int]) -> None:
    """Seed 2's floors: every passage at least 0.85 m (>= 2 x 0.3 + 0.1), so they must plan.
    The 30 m floor with 2 m runs exited 3 on the wall cells beside a door (no exit rate works,
    depth 0.63 m): the corridor's pillars stand 0.9 m off its wall, where the pillar's layer
    and the wall's, both at their floor (0.45 m), met without crossing; Delaunay left the sliver
    between them no width, segment recovery gave up on the corridor and the whole map was
    decomposed again without door throats. Such layers now clash (``CLASH_NEAR``); and
    segment recovery no longer cuts a throat's taper where it joins the wall cell (that made a
    vertex on the throat's side which the throat lacks: a wall face in its LP)."""
    _plan_and_fly(2, width=width, height=18.0, step=step, vertices=vertices)


@pytest.mark.xfail(strict=True, reason=(
    "refined to cells <= 1.52 m, door throats are refused where the doorway (0.85 m) is wider "
    "than half the cell size: the refined map has none, and two wall cells beside jambs fail "
    "(S_l = -0.0046; no exit rate at all). Keeping throats at refined sizes (throat cell within "
    "the cell size) plans this floor (2,096 cells, all starts reached, min clearance 0.302 m) "
    "but made 67 of 1,318 starts time out on seed 4, 30 m: they chatter at a throat end's tip "
    "between the wall cell beside the jamb and the cell it exits into"))
def test_refined_floor_keeps_its_door_throats_and_plans() -> None:
    """Seed 2, 60 m, 0.5 m runs (1,271 vertices), refined to cells <= 1.52 m, keeps its door
    throats and plans; flown from every 8th cell's start (all 2,096 take 78 s)."""
    from lpmav.plan.geometry import door_throats
    from lpmav.plan.mapcheck import free_space, tolerances

    data = gen_ragged.ragged_floor(2, width=60.0, step=0.5, gaps=False)
    mission = parse(data, source="floor.yaml")
    free = free_space(mission.boundary, mission.obstacles)
    tol = tolerances(mission.boundary).length
    whole = door_throats(free, math.inf, mission.objective.point, tol, 0.3)[0]
    refined = door_throats(free, 1.5 / 2, mission.objective.point, tol, 0.3)[0]
    assert len(whole) >= 10 and len(refined) == len(whole)
    result = plan(mission)
    for c in result.table.cells:
        if c.exit.__class__.__name__ == "FaceExit":
            assert c.S_l <= -0.01 * 1.0
    world = nominal_world(result.table)
    starts = default_starts(world, 0.3, count=1, seed=2)[::8]
    runs = simulate_many(result.table, world, starts)
    assert all(r.success for r in runs), {(tuple(r.start), r.outcome) for r in runs
                                         if not r.success}
    assert min(r.min_clearance_m for r in runs) >= 0.3 - 1e-6


def test_thin_gaps_are_named_in_metres() -> None:
    """A floor with a crack 0.1 m wide and a cabinet 0.15 m off a wall (thin gaps below the
    clearance) fails with exit status 3, and the error says where, in metres: not only cell
    ids."""
    import re

    from lpmav.errors import PlanInfeasible
    data = gen_ragged.ragged_floor(2, gaps=True)
    with pytest.raises(PlanInfeasible) as failed:
        plan(parse(data, source="floor.yaml"))
    assert failed.value.exit_status == 3
    text = failed.value.summary
    places = re.findall(r"gap (\d+\.\d+) m wide at \((\d+\.\d+), (\d+\.\d+)\)", text)
    assert places, text
    for width, x, y in places:
        assert float(width) < 0.3  # the crack and the cabinet's slot, not a door
        near_crack = float(y) > 17.5
        near_cabinet = float(x) < 0.7
        assert near_crack or near_cabinet, (x, y)
