"""Routing (mission.md, paper II-F): goal routes are loop-free and reach the goal through real
faces; patrol cycles visit each cell once through shared faces and every other cell joins them."""
from __future__ import annotations

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point as ShPoint
from shapely.geometry import Polygon as ShPolygon
from test_geometry import rooms

from lpmav import mission as mission_mod
from lpmav.errors import MissionError
from lpmav.gains import FaceExit, GoalExit
from lpmav.plan.geometry import decompose
from lpmav.plan.route import route

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _assert_exits_cross_their_face(dec, routing) -> None:  # type: ignore[no-untyped-def]
    for i, e in enumerate(routing.exits):
        if isinstance(e, FaceExit):
            assert dec.neighbors[i][e.face] == e.next, f"cell {i}: face {e.face} is not to {e.next}"
            cell, other = dec.cells[i], dec.cells[e.next]
            a, b = cell[e.face], cell[(e.face + 1) % len(cell)]
            k = other.index(b)
            assert other[(k + 1) % len(other)] == a, f"cell {i}: face {e.face} not shared whole"


def _follow(routing, start: int, stop) -> list[int]:  # type: ignore[no-untyped-def]
    """Cells visited from ``start`` until ``stop(cell)``; fails on a loop."""
    path, cell = [start], start
    while not stop(cell):
        e = routing.exits[cell]
        assert isinstance(e, FaceExit), f"cell {cell}: no way on"
        cell = e.next
        assert cell not in path, f"loop {path + [cell]}"
        path.append(cell)
    return path


def _assert_goal_routing(m, dec, routing) -> None:  # type: ignore[no-untyped-def]
    g = tuple(map(float, m.objective.point))
    assert routing.goal == g and routing.cycle == ()
    for i, e in enumerate(routing.exits):
        # mission.md: every cell that has the goal as a vertex exits to the goal
        assert isinstance(e, GoalExit) == (g in dec.cells[i]), f"cell {i}"
        if isinstance(e, GoalExit):
            assert e.goal == g
    _assert_exits_cross_their_face(dec, routing)
    for i in range(len(dec.cells)):
        _follow(routing, i, lambda c: isinstance(routing.exits[c], GoalExit))


@SETTINGS
@given(data=rooms())
def test_goal_routes_are_loop_free_and_reach_the_goal(data):
    m = mission_mod.parse(data, source="room.yaml")
    dec = decompose(m)
    _assert_goal_routing(m, dec, route(m, dec))


@pytest.mark.parametrize("name", ["square", "l_room", "pillar", "corridor", "ring_goal"])
def test_named_goal_routes(name, missions):
    m = mission_mod.parse(missions.get(name), source=f"{name}.yaml")
    dec = decompose(m)
    _assert_goal_routing(m, dec, route(m, dec))


def test_corridor_routes_head_down_the_corridor(missions):
    """Shortest routes: from every cell of a corridor the route runs east to the goal's end,
    never doubling back by more than a fraction of a cell."""
    m = mission_mod.parse(missions.get("corridor"), source="corridor.yaml")
    dec = decompose(m)
    routing = route(m, dec)
    x = [ShPolygon(c).centroid.x for c in dec.cells]
    for i in range(len(dec.cells)):
        path = _follow(routing, i, lambda c: isinstance(routing.exits[c], GoalExit))
        furthest = -1e9
        for c in path:
            assert x[c] > furthest - 0.5, f"route from cell {i} doubles back at cell {c}: {path}"
            furthest = max(furthest, x[c])
        assert x[path[-1]] >= x[i] - 0.5


def _assert_patrol(dec, routing) -> None:  # type: ignore[no-untyped-def]
    cycle = routing.cycle
    assert routing.goal is None
    assert len(cycle) >= 3 and len(set(cycle)) == len(cycle), cycle
    for k, c in enumerate(cycle):
        nxt = cycle[(k + 1) % len(cycle)]
        e = routing.exits[c]
        assert isinstance(e, FaceExit) and e.next == nxt, f"cycle cell {c} does not exit to {nxt}"
    _assert_exits_cross_their_face(dec, routing)
    on = set(cycle)
    for i in range(len(dec.cells)):
        if i not in on:
            _follow(routing, i, lambda c: c in on)


@pytest.mark.parametrize("name", ["patrol", "ring", "ring2"])
def test_named_patrol_cycles(name, missions):
    m = mission_mod.parse(missions.get(name), source=f"{name}.yaml")
    dec = decompose(m)
    routing = route(m, dec)
    _assert_patrol(dec, routing)
    if name.startswith("ring"):
        assert routing.cycle == tuple(range(8))


def test_patrol_waypoints_are_visited_in_order(missions):
    """The cycle passes through the waypoints' cells in the order the waypoints are given."""
    m = mission_mod.parse(missions.get("patrol"), source="patrol.yaml")
    dec = decompose(m)
    routing = route(m, dec)
    _assert_patrol(dec, routing)
    holders = []
    for w in m.objective.waypoints:
        holders.append({i for i, c in enumerate(dec.cells)
                        if ShPolygon(c).distance(ShPoint(w)) <= 1e-9})
    positions = [min(routing.cycle.index(c) for c in h if c in routing.cycle) for h in holders]
    start = positions.index(min(positions))
    rotated = positions[start:] + positions[:start]
    assert rotated == sorted(rotated)


@SETTINGS
@given(data=rooms(), radius=st.floats(0.4, 0.8))
def test_patrol_round_an_obstacle(data, radius):
    """Waypoints at the four corners round an obstacle: when they form a cycle, it is valid."""
    if not data["map"]["obstacles"]:
        event("no obstacle")
        return
    xs, ys = zip(*data["map"]["obstacles"][0])
    x0, x1, y0, y1 = min(xs) - radius, max(xs) + radius, min(ys) - radius, max(ys) + radius
    data["objective"] = {"patrol": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}
    m = mission_mod.parse(data, source="room.yaml")
    dec = decompose(m)
    try:
        routing = route(m, dec)
    except MissionError as e:
        event("no cycle")
        assert e.path.startswith("objective.patrol"), str(e)
        return
    event("cycle")
    _assert_patrol(dec, routing)


def test_waypoints_in_one_cell_are_an_error(missions):
    data = missions.get("ring")
    data["objective"] = {"patrol": [[1, 1], [3, 3], [2, 1]]}
    m = mission_mod.parse(data, source="ring.yaml")
    with pytest.raises(MissionError) as info:
        route(m, decompose(m))
    assert info.value.path == "objective.patrol" and "every waypoint is in cell 0" in str(info.value)


def test_patrol_cells_not_adjacent_are_an_error(missions):
    data = missions.get("ring", objective={"patrol_cells": [0, 1, 3, 2]})
    m = mission_mod.parse(data, source="ring.yaml")
    with pytest.raises(MissionError) as info:
        route(m, decompose(m))
    assert info.value.path == "objective.patrol_cells[2]"
    assert str(info.value) == ("ring.yaml: objective.patrol_cells[2]: cell 3 does not share a "
                               "face with cell 1 before it")


def test_patrol_cells_must_close_the_cycle(missions):
    """The last cell must be adjacent to the first as well."""
    data = missions.get("ring", objective={"patrol_cells": [0, 1, 2, 3]})
    m = mission_mod.parse(data, source="ring.yaml")
    with pytest.raises(MissionError) as info:
        route(m, decompose(m))
    assert info.value.path == "objective.patrol_cells[0]"
    assert "cell 0 does not share a face with cell 3 before it" in str(info.value)
