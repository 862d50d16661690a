"""Every malformed-mission class exits 2 with one ``error: FILE: KEY.PATH: ...`` line (mission.md,
issue 2), through the real command line; infeasible plans exit 3 and write no table."""
from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import pytest
from conftest import MISSIONS

from lpmav import cli, gains
from lpmav import mission as mission_mod
from lpmav.errors import MissionError

Mutation = Callable[[dict[str, Any]], Any]


def _set(path: str, value: Any) -> Mutation:
    """Set ``a.b[2].c`` to value (lists by index)."""
    def mutate(d: dict[str, Any]) -> None:
        keys = path.replace("]", "").replace("[", ".").split(".")
        node: Any = d
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return mutate


def _drop(path: str) -> Mutation:
    def mutate(d: dict[str, Any]) -> None:
        *head, last = path.split(".")
        node: Any = d
        for k in head:
            node = node[k]
        del node[last]
    return mutate


def _both(*mutations: Mutation) -> Mutation:
    def mutate(d: dict[str, Any]) -> None:
        for m in mutations:
            m(d)
    return mutate


_BOWTIE = [[0, 0], [6, 0], [0, 6], [6, 6]]
_RING = MISSIONS["ring"]["map"]["cells"]

# (base mission, mutation, key path, expected substring of the problem)
CASES: list[tuple[str, str, Mutation, str, str]] = [
    ("unknown top key", "square", _set("nmae", "x"), "nmae", "unknown key (did you mean 'name'?)"),
    ("unknown nested key", "square", _set("vehicle.max_sped", 1.0), "vehicle.max_sped",
     "unknown key (did you mean 'max_speed'?)"),
    ("unknown key, no near match", "square", _set("map.zzz", 1), "map.zzz",
     "unknown key (expected one of: boundary, obstacles, cells, max_cell_size)"),
    ("missing required key", "square", _drop("vehicle.order"), "vehicle.order",
     "required key is missing"),
    ("missing objective", "square", _drop("objective"), "objective", "required key is missing"),
    ("order 2 needs max_accel", "square", _set("vehicle.order", 2), "vehicle.max_accel",
     "required key is missing"),
    ("wrong version", "square", _set("lpmav", 2), "lpmav",
     "format version 2 is not supported (this lpmav reads format 1)"),
    ("version as string", "square", _set("lpmav", "1"), "lpmav",
     "expected the format version 1, got a string '1'"),
    ("wrong frame", "square", _set("frame", "ned"), "frame", "expected 'enu'"),
    ("bad name", "square", _set("name", "my mission"), "name", "expected a name of letters"),
    ("speed is a string", "square", _set("vehicle.max_speed", "fast"), "vehicle.max_speed",
     "expected a number, got a string 'fast'"),
    ("speed is a boolean", "square", _set("vehicle.max_speed", True), "vehicle.max_speed",
     "expected a number, got a boolean (true)"),
    ("zero speed", "square", _set("vehicle.max_speed", 0), "vehicle.max_speed",
     "expected a number > 0, got 0"),
    ("negative accel", "square", _both(_set("vehicle.order", 2), _set("vehicle.max_accel", -1.0)),
     "vehicle.max_accel", "expected a number > 0, got -1.0"),
    ("negative clearance", "square", _set("vehicle.clearance", -0.1), "vehicle.clearance",
     "expected a number >= 0, got -0.1"),
    ("NaN speed", "square", _set("vehicle.max_speed", math.nan), "vehicle.max_speed",
     "expected a finite number, got nan"),
    ("infinite coordinate", "square", _set("map.boundary[1][0]", math.inf), "map.boundary[1][0]",
     "expected a finite number, got inf"),
    ("order 3", "square", _set("vehicle.order", 3), "vehicle.order",
     "expected 1 or 2, got the number 3"),
    ("rate not positive", "square", _set("controller", {"c_b": -0.5}), "controller.c_b",
     "expected a number > 0, got -0.5"),
    ("rate of wrong length", "square", _set("controller", {"c_v": [0.1, 0.2]}), "controller.c_v",
     "order 1: expected a number or [c0], got a list of 2"),
    ("order 2 rate of wrong length", "square",
     _both(_set("vehicle.order", 2), _set("vehicle.max_accel", 1.0),
           _set("controller", {"c_b": [0.5]})),
     "controller.c_b", "order 2: expected [c0, c1] or a number c meaning [c, c], got a list of 1"),
    ("zero weight", "square", _set("controller", {"w_l": 0}), "controller.w_l",
     "expected a number > 0, got 0"),
    # mission.md: which keys go with which objective
    ("w_l with objective progress", "square",
     _set("controller", {"objective": "progress", "w_l": 5.0}), "controller.w_l",
     "used only with objective: weighted"),
    ("w_b with objective progress", "square",
     _set("controller", {"objective": "progress", "w_b": 2.0}), "controller.w_b",
     "used only with objective: weighted"),
    ("progress_share with weighted", "square",
     _set("controller", {"objective": "weighted", "progress_share": 0.5}),
     "controller.progress_share", "used only with objective: progress"),
    ("progress_share beside w_l", "square", _set("controller", {"w_l": 5.0, "progress_share": 0.5}),
     "controller.progress_share", ("used only with objective: progress (this mission's "
      "objective is weighted, since it sets w_b or w_l)")),
    ("unknown objective", "square", _set("controller", {"objective": "fastest"}),
     "controller.objective", "expected progress or weighted, got a string 'fastest'"),
    ("share of 0", "square", _set("controller", {"progress_share": 0}),
     "controller.progress_share", "expected a share in (0, 1], got 0"),
    ("share above 1", "square", _set("controller", {"progress_share": 1.5}),
     "controller.progress_share", "expected a share in (0, 1], got 1.5"),
    ("share not a number", "square", _set("controller", {"progress_share": "half"}),
     "controller.progress_share", "expected a number, got a string 'half'"),
    ("goal of wrong length", "square", _set("objective.goal", [1, 2, 3]), "objective.goal",
     "expected a point [east, north], got a list of 3"),
    ("goal not a list", "square", _set("objective.goal", "centre"), "objective.goal",
     "expected a list, got a string 'centre'"),
    ("two objectives", "square", _set("objective.patrol", [[1, 1], [5, 5]]), "objective",
     "expected exactly one of goal, patrol, patrol_cells; found goal, patrol"),
    ("map not a mapping", "square", _set("map", [1, 2]), "map", "expected a mapping of keys"),
    ("polygon too short", "square", _set("map.boundary", [[0, 0], [1, 1]]), "map.boundary",
     "expected a polygon of at least 3 vertices, got 2"),
    ("self-intersecting boundary", "square", _set("map.boundary", _BOWTIE), "map.boundary",
     "polygon is self-intersecting"),
    ("self-intersecting obstacle", "pillar",
     _set("map.obstacles[0]", [[4, 3], [6, 5], [6, 3], [4, 5]]), "map.obstacles[0]",
     "polygon is self-intersecting"),
    ("zero-area polygon", "square", _set("map.boundary", [[0, 0], [3, 0], [6, 0]]),
     "map.boundary", "polygon has zero area"),
    ("repeated vertex", "square", _set("map.boundary", [[0, 0], [6, 0], [6, 0], [6, 6], [0, 6]]),
     "map.boundary[2]", "repeated vertex [6.0, 0.0]: remove it"),
    ("obstacle outside", "pillar", _set("map.obstacles[0]", [[14, 3], [16, 3], [16, 5], [14, 5]]),
     "map.obstacles[0]", "is not inside map.boundary"),
    ("obstacle crossing the boundary", "pillar",
     _set("map.obstacles[0]", [[9, 3], [11, 3], [11, 5], [9, 5]]), "map.obstacles[0]",
     "is not inside map.boundary"),
    ("obstacle touching the boundary", "pillar",
     _set("map.obstacles[0]", [[8, 3], [10, 3], [10, 5], [8, 5]]), "map.obstacles[0]",
     "touches map.boundary"),
    ("obstacles overlapping", "pillar",
     _set("map.obstacles", [[[4, 3], [6, 3], [6, 5], [4, 5]], [[5, 4], [7, 4], [7, 6], [5, 6]]]),
     "map.obstacles[1]", "overlaps map.obstacles[0]"),
    ("obstacles touching", "pillar",
     _set("map.obstacles", [[[4, 3], [6, 3], [6, 5], [4, 5]], [[6, 3], [7, 3], [7, 5], [6, 5]]]),
     "map.obstacles[1]", "touches map.obstacles[0]"),
    ("non-convex explicit cell", "ring",
     _set("map.cells", [[[0, 0], [6, 0], [6, 4], [4, 4], [4, 6], [0, 6]]] + _RING[2:7]),
     "map.cells[0]", "cell is not convex (at vertex 3, [4.0, 4.0])"),
    ("overlapping explicit cells", "ring",
     _set("map.cells[1]", [[3, 0], [6, 0], [6, 4], [3, 4]]), "map.cells[1]", "overlaps map.cells[0]"),
    ("cell over the obstacle", "ring", _set("map.cells[1]", [[4, 0], [6, 0], [6, 5], [4, 5]]),
     "map.cells[1]", "extends outside the free space"),
    ("cells do not cover", "ring", _set("map.cells", _RING[:7]), "map.cells",
     "cells do not cover the free space: 8 m^2 uncovered"),
    ("T-junction", "ring",
     _set("map.cells", [[[0, 0], [6, 0], [6, 4], [0, 4]]] + _RING[2:7]
          + [[[0, 4], [4, 4], [4, 6], [0, 6]]]),
     "map.cells[0]", "(a T-junction)"),
    ("max_cell_size with explicit cells", "ring", _set("map.max_cell_size", 3.0),
     "map.max_cell_size", "only for 'cells: auto'"),
    ("goal outside the boundary", "square", _set("objective.goal", [7, 3]), "objective.goal",
     "[7.0, 3.0] is not in the free space (outside map.boundary)"),
    ("goal in an obstacle", "pillar", _set("objective.goal", [5, 4]), "objective.goal",
     "[5.0, 4.0] is not in the free space (inside map.obstacles[0])"),
    ("goal within clearance", "square", _set("objective.goal", [0.05, 3]), "objective.goal",
     "is 0.05 m from a wall, closer than vehicle.clearance 0.1 m"),
    ("waypoint outside", "patrol", _set("objective.patrol[1]", [11, 2]), "objective.patrol[1]",
     "[11.0, 2.0] is not in the free space (outside map.boundary)"),
    ("waypoints all in one cell", "ring", _both(_drop("objective.patrol_cells"),
                                                _set("objective.patrol", [[1, 1], [2, 2]])),
     "objective.patrol", "every waypoint is in cell 0"),
    ("waypoint back in a visited cell", "ring",
     _both(_drop("objective.patrol_cells"), _set("objective.patrol", [[1, 1], [8, 1], [1, 2], [8, 8]])),
     "objective.patrol[2]", "waypoint is in cell 0 again; a patrol visits each cell once"),
    ("waypoint unreachable without a repeat", "ring",
     _both(_drop("objective.patrol_cells"),
           _set("objective.patrol", [[1, 1], [8, 1], [5, 1], [9, 9]])),
     "objective.patrol[1]",
     "cannot reach it from waypoint 0 (every route crosses a cell of the patrol twice)"),
    ("patrol too short", "ring",
     _both(_drop("objective.patrol_cells"), _set("objective.patrol", [[1, 1], [5, 1]])),
     "objective.patrol", "the patrol cycle has only 2 cells"),
    ("patrol_cells not adjacent", "ring", _set("objective.patrol_cells", [0, 2, 4]),
     "objective.patrol_cells[1]", "cell 2 does not share a face with cell 0 before it"),
    ("patrol_cells out of range", "ring", _set("objective.patrol_cells", [0, 1, 9]),
     "objective.patrol_cells[2]", "cell 9 does not exist (cells are 0..7)"),
    ("patrol_cells repeated", "ring", _set("objective.patrol_cells", [0, 1, 0]),
     "objective.patrol_cells[2]", "cell 0 appears twice"),
    ("patrol_cells with auto cells", "patrol",
     _both(_drop("objective.patrol"), _set("objective.patrol_cells", [0, 1, 2])),
     "objective.patrol_cells", "needs explicit map.cells"),
]


def _run(tmp_path, capsys, text: str) -> tuple[int, list[str]]:  # type: ignore[no-untyped-def]
    path = tmp_path / "m.yaml"
    path.write_text(text, encoding="utf-8")
    status = cli.main(["plan", str(path)])
    err = capsys.readouterr().err
    return status, err.splitlines()


def _assert_one_error(status: int, lines: list[str], path: str, problem: str) -> None:
    assert status == 2
    assert len(lines) == 1, lines
    line = lines[0]
    assert "Traceback" not in line
    prefix = f"error: m.yaml: {path}: "
    assert line.startswith(prefix), line
    assert problem in line[len(prefix):], line


@pytest.mark.parametrize("what, base, mutate, path, problem", CASES, ids=[c[0] for c in CASES])
def test_malformed_mission_exits_2_with_key_path(what, base, mutate, path, problem, tmp_path,
                                                 capsys, missions):
    data = missions.get(base)
    mutate(data)
    status, lines = _run(tmp_path, capsys, _yaml(data))
    _assert_one_error(status, lines, path, problem)
    assert not (tmp_path / f"{data.get('name', 'x')}.gains.json").exists()


def _yaml(data: dict[str, Any]) -> str:
    import yaml
    return yaml.safe_dump(data, sort_keys=False)


YAML_CASES = [
    ("syntax error", "lpmav: 1\nname: [square\nmap: {}\n", "line 3, column 4",
     "YAML syntax error"),
    ("duplicate key", "lpmav: 1\nname: a\nname: b\n", "line 3, column 1",
     "duplicate key 'name'"),
    ("tab indentation", "lpmav: 1\nmap:\n\tboundary: []\n", "line 3, column 1",
     "YAML syntax error"),
    ("not a mapping", "- 1\n- 2\n", "", "expected a mapping of keys for the file, got a list of 2"),
    ("empty file", "", "", "expected a mapping of keys for the file, got nothing (null)"),
    ("NaN as YAML", _yaml(MISSIONS["square"]).replace("max_speed: 1.0", "max_speed: .nan"),
     "vehicle.max_speed", "expected a finite number"),
    ("non-string key", "lpmav: 1\n1: 2\n", "", "keys must be names, got 1"),
]


@pytest.mark.parametrize("what, text, path, problem", YAML_CASES, ids=[c[0] for c in YAML_CASES])
def test_malformed_yaml_exits_2_with_line(what, text, path, problem, tmp_path, capsys):
    status, lines = _run(tmp_path, capsys, text)
    assert status == 2 and len(lines) == 1, lines
    prefix = f"error: m.yaml: {path}: " if path else "error: m.yaml: "
    assert lines[0].startswith(prefix) and problem in lines[0], lines[0]


def test_missing_file_exits_2(tmp_path, capsys):
    status = cli.main(["plan", str(tmp_path / "nope.yaml")])
    lines = capsys.readouterr().err.splitlines()
    assert status == 2 and lines == ["error: nope.yaml: No such file or directory"]


def test_parse_names_the_source_and_path():
    """The pure parser raises MissionError with the facts as attributes (STYLE.md, errors)."""
    data = copy.deepcopy(MISSIONS["square"])
    data["vehicle"]["max_speed"] = -1
    with pytest.raises(MissionError) as info:
        mission_mod.parse(data, source="office.yaml")
    e = info.value
    assert (e.source, e.path, e.exit_status) == ("office.yaml", "vehicle.max_speed", 2)
    assert str(e) == "office.yaml: vehicle.max_speed: expected a number > 0, got -1"


def test_closed_ring_and_defaults_are_accepted(missions):
    """A ring closed GIS-style (first point repeated) is a polygon; defaults per mission.md."""
    data = missions.get("square")
    data["map"]["boundary"] = data["map"]["boundary"] + [data["map"]["boundary"][0]]
    del data["vehicle"]["clearance"]
    m = mission_mod.parse(data, source="s.yaml")
    assert len(m.boundary) == 4
    assert (m.vehicle.altitude, m.vehicle.clearance) == (1.5, 0.0)
    assert (m.controller.c_b, m.controller.c_v, m.controller.c_dyn) == ((0.5,), (0.1,), 1.0)
    two = mission_mod.parse(missions.get("square2"), source="s.yaml")
    assert (two.controller.c_b, two.controller.c_v) == ((0.5, 1.0), (0.05, 1.0))
    data = missions.get("square2", controller={"c_b": 0.7})
    assert mission_mod.parse(data, source="s.yaml").controller.c_b == (0.7, 0.7)


def test_door_goal_on_a_wall_is_allowed_without_clearance(missions):
    """mission.md: with clearance 0, a goal on a wall (a door) is allowed."""
    data = missions.get("square", objective={"goal": [6, 3]})
    data["vehicle"]["clearance"] = 0.0
    mission_mod.parse(data, source="s.yaml")


# --- infeasible plans -------------------------------------------------------------------------

def test_infeasible_plan_exits_3_and_writes_no_table(tmp_path, capsys, missions):
    """An explicit 24 m cell at c_v 0.1, max_speed 1: every infeasible cell named, with a remedy."""
    data = missions.get("corridor")
    del data["map"]["max_cell_size"]
    # explicit cells are the user's: the planner never refines them
    data["map"]["cells"] = [[[0, 0], [23, 0], [23, 1], [23, 2], [0, 2]],
                            [[23, 0], [24, 0], [24, 2], [23, 2], [23, 1]]]
    path = tmp_path / "corridor.yaml"
    path.write_text(_yaml(data), encoding="utf-8")
    status = cli.main(["plan", str(path)])
    err = capsys.readouterr().err.splitlines()
    assert status == 3
    assert err[0].startswith("error: ") and "infeasible; the gain table was not written" in err[0]
    cells = [line for line in err[1:] if line.startswith("  cell ")]
    assert cells and all(": infeasible: " in line for line in cells)
    assert any("progress (CLF)" in line and "max_cell_size" in line for line in cells)
    assert "Traceback" not in "\n".join(err)
    assert not (tmp_path / "corridor.gains.json").exists()
    assert list(tmp_path.iterdir()) == [path]


def test_auto_cells_too_large_are_refined_with_a_warning(tmp_path, capsys, missions):
    """Auto cells too long for c_v 0.1 at 1 m/s: re-planned smaller, and the user is told."""
    data = missions.get("corridor")
    del data["map"]["max_cell_size"]
    path = tmp_path / "corridor.yaml"
    path.write_text(_yaml(data), encoding="utf-8")
    assert cli.main(["plan", str(path), "-q"]) == 0
    err = capsys.readouterr().err
    assert "note: re-planned with cells <= " in err and "infeasible at the map's own" in err
    table = gains.load(tmp_path / "corridor.gains.json")
    assert max(c.depth_m or 0 for c in table.cells) <= 10.0  # max_speed / c_v[0]


def test_infeasible_plan_keeps_an_existing_table(tmp_path, capsys, missions):
    """A failed re-plan must not leave a stale or half-written table under the output name."""
    out = tmp_path / "out.json"
    out.write_text("previous", encoding="utf-8")
    data = missions.get("square", vehicle={"order": 1, "max_speed": 1.0, "clearance": 2.5})
    data["objective"] = {"goal": [3, 3]}
    path = tmp_path / "s.yaml"
    path.write_text(_yaml(data), encoding="utf-8")
    assert cli.main(["plan", str(path), "-o", str(out)]) == 3
    assert "safety (CBF)" in capsys.readouterr().err
    assert out.read_text(encoding="utf-8") == "previous"


@pytest.mark.parametrize("controller, objective, share, weights", [
    (None, "progress", 0.5, (None, None)),
    ({}, "progress", 0.5, (None, None)),
    ({"c_v": 0.2}, "progress", 0.5, (None, None)),
    ({"progress_share": 0.8}, "progress", 0.8, (None, None)),
    ({"w_l": 5.0}, "weighted", None, (1.0, 5.0)),
    ({"w_b": 2.0}, "weighted", None, (2.0, 1.0)),
    ({"objective": "weighted"}, "weighted", None, (1.0, 1.0)),
    ({"objective": "progress", "progress_share": 1}, "progress", 1.0, (None, None)),
])
def test_default_objective_rule(controller, objective, share, weights, missions):
    """mission.md: weighted where w_b or w_l is given (missions written for the paper's LP keep
    working), else progress; progress_share 0.5 by default. What an objective does not use is
    None, as in a gain table (gains.md)."""
    data = missions.get("square")
    if controller is not None:
        data["controller"] = controller
    c = mission_mod.parse(data, source="m.yaml").controller
    assert (c.objective, c.progress_share, (c.w_b, c.w_l)) == (objective, share, weights)
