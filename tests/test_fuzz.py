"""Property-based fuzzing of what lpmav reads from files: missions (``lpmav plan``) and gain tables
(``gains.load``, ``lpmav sim``), through the real command line.

The outcome of every example is one of: a valid plan (exit 0, and the table it wrote loads and
tiles the mission's free space), a diagnosed infeasible plan (exit 3, each cell named), or exit 2
with exactly one ``error:`` line. Never a traceback, never a hang (each example runs under a hard
wall-clock limit), never a gain table the reader accepts but does not hold as written.

The counts are modest for CI. A long run, random rather than derandomized::

    LPMAV_FUZZ_EXAMPLES=2000 python -m pytest tests/test_fuzz.py -q -p no:cacheprovider

(``LPMAV_FUZZ_TIME_LIMIT`` sets the per-example limit in seconds, default 60.)
"""
from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import shapely
import yaml
from conftest import MISSIONS
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from lpmav import cli, gains, mission
from lpmav.plan import planner as plan
from lpmav.onboard.control import Controller
from lpmav.errors import GainsError

LONG = int(os.environ.get("LPMAV_FUZZ_EXAMPLES", "0") or 0)
TIME_LIMIT_S = float(os.environ.get("LPMAV_FUZZ_TIME_LIMIT", "60"))


def fuzz(ci_examples: int) -> Any:
    """Hypothesis settings: ``ci_examples`` derandomized in CI, LPMAV_FUZZ_EXAMPLES at random."""
    return settings(max_examples=LONG or ci_examples, deadline=None, derandomize=not LONG,
                    database=None, print_blob=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much])


class Hang(BaseException):
    """An example ran past TIME_LIMIT_S (a BaseException, so no ``except Exception`` eats it)."""


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise Hang in the main thread after ``seconds`` of wall clock."""
    def alarm(signum: int, frame: object) -> None:
        raise Hang(f"still running after {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``lpmav ARGV`` in this process: exit status, stdout, stderr. Any exception fails."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            time_limit(TIME_LIMIT_S):
        status = cli.main(argv)
    return status, out.getvalue(), err.getvalue()


def assert_one_error_line(err: str) -> None:
    """Exit 2: stderr is exactly one ``error:`` line."""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err


# --- values a file may hold -------------------------------------------------------------------

NASTY_NUMBERS = st.sampled_from([
    0, -1, 1, 0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-12, 1e12, 1e300, -1e300, 1.7976931348623157e308,
    math.nan, math.inf, -math.inf, 10 ** 400, -(10 ** 400), 2 ** 63, 2 ** 64 + 1, 0.5, 3,
])
VOCABULARY = ("lpmav", "name", "frame", "map", "boundary", "obstacles", "cells", "max_cell_size",
              "objective", "goal", "patrol", "patrol_cells", "vehicle", "order", "max_speed",
              "max_accel", "altitude", "clearance", "controller", "c_b", "c_v", "c_dyn", "w_b",
              "w_l", "auto", "enu")
LEAVES = st.one_of(
    st.none(), st.booleans(), st.integers(), NASTY_NUMBERS,
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
    st.sampled_from(VOCABULARY))
KEYS = st.one_of(st.sampled_from(VOCABULARY), st.text(max_size=6))
JUNK = st.recursive(LEAVES, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(KEYS, inner, max_size=5)), max_leaves=24)


def _paths(node: Any, at: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every key path into a plain-data tree (dict keys and list indices), the root first."""
    yield at
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, at + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, at + (i,))


def _parent(root: Any, path: tuple[Any, ...]) -> Any:
    node = root
    for k in path[:-1]:
        node = node[k]
    return node


@st.composite
def mutated(draw: st.DrawFn, base: Any) -> Any:
    """``base`` with 1 to 3 random edits: a value replaced, a key dropped or an unknown one added."""
    data = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(list(_paths(data))))
        what = draw(st.sampled_from(["replace", "replace", "number", "drop", "add"]))
        value = draw(NASTY_NUMBERS) if what == "number" else draw(JUNK)
        if not path:
            if what in ("replace", "number"):
                data = value
            continue
        parent, last = _parent(data, path), path[-1]
        if what == "drop":
            del parent[last]
        elif what == "add" and isinstance(parent, dict):
            parent[draw(KEYS)] = value
        elif what == "add":
            parent.insert(last, value)
        else:
            parent[last] = value
    return data


# --- degenerate polygons ----------------------------------------------------------------------

def ngon(n: int, r: float = 5.0, c: tuple[float, float] = (5.0, 5.0)) -> list[list[float]]:
    """A regular n-gon, counter-clockwise."""
    return [[c[0] + r * math.cos(2 * math.pi * k / n), c[1] + r * math.sin(2 * math.pi * k / n)]
            for k in range(n)]


@st.composite
def degenerate_polygons(draw: st.DrawFn, max_vertices: int) -> list[list[float]]:
    """Polygons a careless export writes: zero area, repeated vertices, collinear runs, slivers,
    spikes, tiny and huge scales, near-duplicates, thousands of vertices."""
    square = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]
    kind = draw(st.sampled_from(["zero_area", "repeat", "collinear", "sliver", "scale", "many",
                                 "near_duplicate", "spike", "reversed", "bowtie"]))
    if kind == "zero_area":
        n = draw(st.integers(3, 8))
        return [[float(k), 2.0 * k] for k in range(n)]
    if kind == "repeat":
        poly = copy.deepcopy(square)
        k = draw(st.integers(0, 3))
        poly.insert(draw(st.integers(0, 4)), list(poly[k]))
        return poly
    if kind == "collinear":
        m = draw(st.integers(1, max_vertices))
        run = [[10.0 * j / (m + 1), 0.0] for j in range(1, m + 1)]
        return [[0.0, 0.0], *run, *square[1:]]
    if kind == "sliver":
        width = 10.0 ** -draw(st.integers(0, 13))
        return [[0.0, 0.0], [10.0, 0.0], [10.0, width], [0.0, width]]
    if kind == "scale":
        s = 10.0 ** draw(st.integers(-12, 7))
        return [[x * s, y * s] for x, y in square]
    if kind == "many":
        return ngon(draw(st.integers(3, max_vertices)))
    if kind == "near_duplicate":
        eps = 10.0 ** -draw(st.integers(3, 15))
        return [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [eps, 10.0], [0.0, 10.0]]
    if kind == "spike":
        # a spike: a corridor narrowing to a point, up to 2 mm wide and 1 km long
        half = draw(st.sampled_from([0.001, 0.01, 0.1, 1.0]))
        far = draw(st.sampled_from([11.0, 20.0, 110.0, 1010.0]))
        return [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0 + half, 10.0], [5.0, far],
                [5.0 - half, 10.0], [0.0, 10.0]]
    if kind == "reversed":
        return square[::-1]
    return [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]


@st.composite
def degenerate_missions(draw: st.DrawFn, max_vertices: int = 400) -> dict[str, Any]:
    """A named mission with one polygon (boundary, an obstacle or a cell) made degenerate."""
    poly = draw(degenerate_polygons(max_vertices))
    where = draw(st.sampled_from(["boundary", "obstacle", "cell"]))
    if where == "boundary":
        data = copy.deepcopy(MISSIONS["square"])
        data["map"]["boundary"] = poly
        xs, ys = [p[0] for p in poly], [p[1] for p in poly]
        data["objective"] = {"goal": [sum(xs) / len(xs), sum(ys) / len(ys)]}
        data["vehicle"]["clearance"] = 0.0
    elif where == "obstacle":
        data = copy.deepcopy(MISSIONS["pillar"])
        scale = draw(st.sampled_from([0.1, 0.3]))
        data["map"]["obstacles"] = [[[1.0 + scale * x, 1.0 + scale * y] for x, y in poly]]
    else:
        data = copy.deepcopy(MISSIONS["ring_goal"])
        data["map"]["cells"][draw(st.integers(0, 7))] = [[0.4 * x, 0.4 * y] for x, y in poly]
    return data


# --- judging a plan ---------------------------------------------------------------------------

def assert_valid_plan(m: mission.Mission, table_path: Path) -> None:
    """Exit 0: the table loads, tiles the mission's free space, and its controller locates and
    commands every cell from exact fixes at the cell's centroid."""
    table = gains.load(table_path)
    free = shapely.Polygon(m.boundary, [list(o) for o in m.obstacles])
    cells = [shapely.Polygon(c.vertices) for c in table.cells]
    covered = shapely.union_all(cells)
    scale = max(free.area, 1e-12)
    assert abs(sum(c.area for c in cells) - free.area) <= 1e-6 * scale, "cells overlap or miss"
    assert free.symmetric_difference(covered).area <= 1e-6 * scale, "cells are not the floor"
    if isinstance(m.objective, mission.Goal):
        assert isinstance(table.objective, gains.GoalObjective)
        assert any(isinstance(c.exit, gains.GoalExit) for c in table.cells)
    ctl = Controller(table, 0.05)
    for c, poly in zip(table.cells, cells):
        p = poly.representative_point()
        fixes = {i: (table.landmarks[i][0] - p.x, table.landmarks[i][1] - p.y)
                 for i in c.landmark_ids}
        ctl.reset()
        cmd = ctl.step(fixes, (0.0, 0.0) if table.order == 2 else None)
        assert cmd.cell == c.id and cmd.status in ("ok", "goal"), (c.id, cmd)
        lim = table.params.u_max if table.order == 1 else table.params.v_max
        assert all(math.isfinite(v) and abs(v) <= lim + 1e-12 for v in cmd.velocity)


def check_plan(data: Any, *, text: str | None = None) -> int:
    """Write ``data`` (or raw YAML ``text``) and run ``lpmav plan``; judge the outcome."""
    with tempfile.TemporaryDirectory() as d:
        path, out = Path(d) / "m.yaml", Path(d) / "m.gains.json"
        if text is None:
            text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
        path.write_text(text, encoding="utf-8")
        status, _, err = run_cli(["plan", str(path), "-o", str(out), "-q"])
        assert "Traceback" not in err, err
        assert status in (0, 2, 3), f"exit {status}: {err}"
        if status == 2:
            assert_one_error_line(err)
            assert not out.exists()
        elif status == 3:
            first, *rest = err.splitlines()
            assert first.startswith("error: ") and ("infeasible" in first
                                                    or "without certified progress" in first), err
            # then indented lines: a summary, each failing cell, the planner's notes
            assert rest and all(line.startswith("  ") for line in rest), err
            assert any(line.startswith("  cell ") for line in rest), err
            assert not out.exists()
        else:
            assert_valid_plan(mission.load(path), out)
        return status


# --- missions ---------------------------------------------------------------------------------

@fuzz(60)
@given(data=st.one_of(JUNK, st.dictionaries(st.sampled_from(VOCABULARY[:7]), JUNK, max_size=7)))
def test_random_structures_are_refused_cleanly(data: Any) -> None:
    """Anything YAML can hold: exit 2 and one line (or, by luck, a plan)."""
    check_plan(data)


@fuzz(40)
@given(data=st.sampled_from(sorted(MISSIONS)).flatmap(lambda name: mutated(MISSIONS[name])))
def test_mutated_missions_plan_or_are_refused(data: Any) -> None:
    """A named mission with wrong types, NaN, infinities, huge and tiny numbers at any key."""
    check_plan(data)


@fuzz(40)
@given(data=degenerate_missions(max_vertices=3000 if LONG else 400))
@example(data={**copy.deepcopy(MISSIONS["square"]), "map": {"boundary": ngon(2000)},
               "objective": {"goal": [5.0, 5.0]}})
@example(data={**copy.deepcopy(MISSIONS["square"]),
               "map": {"boundary": [[0, 0], [4, 0], [4, 4], [0, 4]], "max_cell_size": 1e-3}})
def test_degenerate_polygons_plan_or_are_refused(data: Any) -> None:
    """Zero area, repeated vertices, collinear runs, slivers, spikes, thousands of vertices."""
    check_plan(data)


def _spike(half_width: float, tip: float) -> dict[str, Any]:
    """A 10 m room with a spike (a corridor narrowing to a point) up to y = ``tip``."""
    data = copy.deepcopy(MISSIONS["square"])
    data["map"] = {"boundary": [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [5.0 + half_width, 10.0],
                                [5.0, tip], [5.0 - half_width, 10.0], [0.0, 10.0]]}
    data["objective"] = {"goal": [5.0, 5.0]}
    data["vehicle"]["clearance"] = 0.0
    return data


def _corridor(length: float, width: float) -> dict[str, Any]:
    data = copy.deepcopy(MISSIONS["square"])
    data["map"] = {"boundary": [[0.0, 0.0], [length, 0.0], [length, width], [0.0, width]]}
    data["objective"] = {"goal": [length / 2, width / 2]}
    data["vehicle"]["clearance"] = 0.0
    return data


@pytest.mark.parametrize("data", [
    pytest.param(_spike(0.001, 20.0), id="spike-2mm-10m"),
    pytest.param(_spike(1.0, 1010.0), id="spike-2m-1km"),
    pytest.param(_spike(0.1, 110.0), id="spike-20cm-100m"),
    pytest.param(_corridor(100.0, 0.01), id="corridor-100m-1cm"),
    pytest.param(_spike(0.1, 1010.0), id="spike-20cm-1km"),
])
def test_slivers_plan_or_are_diagnosed(data: dict[str, Any]) -> None:
    """Slivers the fuzzer found once broke HiGHS (an undecided status, a hang, gains failing their
    certificate): now each plans, or exits 3 naming every unsolvable cell as a sliver, in bounded
    time."""
    status = check_plan(data)
    assert status in (0, 3)


_ALIAS_BOMB = """\
lpmav: 1
name: bomb
a: &a [[0, 0], [1, 0], [1, 1], [0, 1]]
"""


@pytest.mark.parametrize("text", [
    # YAML aliases: a few lines that ask for a billion vertices
    "lpmav: 1\nname: b\nvehicle: {order: 1, max_speed: 1}\nobjective: {goal: [1, 1]}\n"
    "map:\n  boundary: &p " + "[" + ", ".join(["[0, 0]"] * 1000) + "]\n"
    "  cells: &c [" + ", ".join(["*p"] * 1000) + "]\n",
    "lpmav: 1\nname: b\nvehicle: {order: 1, max_speed: 1}\nobjective: {goal: [1, 1]}\n"
    "map:\n  boundary: [[0,0],[4,0],[4,4],[0,4]]\n  obstacles: &o [" + ", ".join(
        ["[[1,1],[2,1],[2,2],[1,2]]"] * 100) + "]\n",
    "lpmav: 1\nname: b\nvehicle: {order: 1, max_speed: 1}\nmap: {boundary: [[0,0],[4,0],[4,4],[0,4]]}\n"
    "objective: {patrol: &w [" + ", ".join(["[1, 1]"] * 60000) + "]}\n",
    _ALIAS_BOMB, "", "---\n...\n", "[1, 2", "lpmav: 1\nlpmav: 1\n", "{? [a]: 1}", "!!python/object:os.system {}",
    ("lpmav: 1\nname: x\nmap: {boundary: [[0,0],[4,0],[4,4],[0,4]]}\nvehicle: {order: 1, max_speed: 1}\n"
     "objective: {goal: [1, 1]}\nvehicle: {order: 2}\n"),
    "lpmav: 1\nname: x\nmap: {boundary: [[0,0],[4,0],[4,4],[0,4]]}\nvehicle: {order: 1, "
    "max_speed: 1" + "0" * 500 + "}\nobjective: {goal: [1, 1]}\n",
], ids=["alias-bomb-cells", "alias-obstacles", "alias-patrol", "unknown-key", "empty", "only-markers",
        "unclosed", "duplicate", "complex-key", "python-tag", "duplicate-section", "500-digit-speed"])
def test_hostile_yaml_text(text: str) -> None:
    """Hand-written hostile files: alias bombs, tags, duplicates, syntax errors, huge integers."""
    assert check_plan(None, text=text) == 2


@fuzz(30)
@given(text=st.text(max_size=200))
def test_random_text_is_refused_cleanly(text: str) -> None:
    check_plan(None, text=text)


# --- gain tables ------------------------------------------------------------------------------

_TABLE_MISSIONS = ("square", "ring_goal", "ring2", "pillar2")


@pytest.fixture(scope="module")
def planned_tables() -> dict[str, dict[str, Any]]:
    """A few planned tables (order 1 and 2, goal and patrol), as plain data."""
    return {name: gains.to_dict(plan.plan(mission.parse(copy.deepcopy(MISSIONS[name]),
                                                        source=f"{name}.yaml")).table)
            for name in _TABLE_MISSIONS}


_KNOWN_OPTIONAL = {"lpmav_version"}
#: a drawn table prints as tens of kB; hypothesis warns, and warnings are errors here
LARGE_REPR = pytest.mark.filterwarnings("ignore:Generating overly large repr")


def assert_faithful(data: Any, table: gains.GainTable) -> None:
    """The table holds what the file says: every key the reader knows has the file's value."""
    def same(a: Any, b: Any, at: str) -> None:
        if isinstance(b, dict):
            assert isinstance(a, dict), at
            for k, v in b.items():
                if k in a:
                    same(a[k], v, f"{at}.{k}")
        elif isinstance(b, list):
            assert isinstance(a, list) and len(a) == len(b), at
            for i, (x, y) in enumerate(zip(a, b)):
                same(x, y, f"{at}[{i}]")
        elif isinstance(b, float | int) and not isinstance(b, bool):
            # a JSON number is a double: 2**64 + 1 in the file is the double 2**64
            assert isinstance(a, float | int) and not isinstance(a, bool) and float(a) == b, \
                f"{at}: file {a!r}, table {b!r}"
        else:
            assert a == b, f"{at}: file {a!r}, table {b!r}"

    out = gains.to_dict(table)
    for k in _KNOWN_OPTIONAL:
        out.pop(k, None)
    same(data, out, "")


def assert_flyable(table: gains.GainTable) -> None:
    """The controller accepts the table and commands each cell from exact fixes inside it."""
    ctl = Controller(table, 0.05)
    for c in table.cells:
        xs, ys = zip(*c.vertices)
        p = (sum(xs) / len(xs), sum(ys) / len(ys))
        fixes = {i: (table.landmarks[i][0] - p[0], table.landmarks[i][1] - p[1])
                 for i in set(c.landmark_ids) | {table.landmarks.index(v) for v in c.vertices}}
        ctl.reset()
        cmd = ctl.step(fixes, (0.0, 0.0) if table.order == 2 else None)
        assert all(math.isfinite(v) for v in cmd.velocity)


def check_table(data: Any, *, text: str | None = None) -> gains.GainTable | None:
    """Write the table and load it: GainsError, or a faithful, flyable table."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.gains.json"
        path.write_text(text if text is not None else json.dumps(data), encoding="utf-8")
        try:
            with time_limit(TIME_LIMIT_S):
                table = gains.load(path)
        except GainsError as e:
            assert e.exit_status == 2 and "\n" not in str(e)
            return None
    assert_faithful(data, table)
    assert_flyable(table)
    return table


@LARGE_REPR
@fuzz(150)
@given(data=st.data())
def test_mutated_tables_load_faithfully_or_are_refused(planned_tables: dict[str, Any],
                                                       data: st.DataObject) -> None:
    """A planned table with wrong types, NaN, infinities, huge numbers or edits at any key."""
    name = data.draw(st.sampled_from(_TABLE_MISSIONS))
    check_table(data.draw(mutated(planned_tables[name])))


@pytest.mark.parametrize("what, edit", [
    ("duplicate key", lambda t: t.replace('"order": ', '"order": 2, "order": ', 1)),
    ("NaN", lambda t: t.replace('"u_max": ', '"u_max": NaN, "x": ', 1)),
    ("huge integer", lambda t: t.replace('"order": 1', '"order": 1' + "0" * 400, 1)),
    ("deep nesting", lambda t: "[" * 100_000 + "]" * 100_000),
    ("face key 01", lambda t: t.replace('"neighbors": {"1":', '"neighbors": {"01":', 1)),
])
def test_hostile_table_text(planned_tables: dict[str, Any], what: str, edit: Any) -> None:
    text = edit(json.dumps(planned_tables["square"]))
    assert check_table(None, text=text) is None, what


@pytest.mark.parametrize("what, edit, problem", [
    ("vertex not a landmark", lambda d: d["cells"][0]["vertices"].__setitem__(0, [-1.0, -1.0]),
     "is not a landmark"),
    ("two landmarks at one point", lambda d: d["landmarks"].__setitem__(1, d["landmarks"][0]),
     "is also landmark 0"),
    ("non-convex cell", lambda d: d["cells"][0].update(vertices=[  # an L of ring landmarks
        [0.0, 0.0], [6.0, 0.0], [6.0, 4.0], [4.0, 4.0], [4.0, 6.0], [0.0, 6.0]]), "convex"),
    ("neighbour that does not share the face", lambda d: d["cells"][0]["neighbors"].update(
        {"0": 1}), "does not share face 0"),
    ("goal exit off the cell", lambda d: next(c for c in d["cells"] if "goal" in c["exit"])[
        "exit"].update(goal=[123.0, 456.0]), "is not a vertex of the cell"),
    ("repeated landmark id", lambda d: d["cells"][0]["landmark_ids"].__setitem__(
        1, d["cells"][0]["landmark_ids"][0]), "distinct landmark ids"),
    ("margins not a mapping", lambda d: d["cells"][0].update(margins=[1, 2]),
     "expected an object"),
])
def test_inconsistent_tables_are_refused(planned_tables: dict[str, Any], what: str, edit: Any,
                                         problem: str) -> None:
    """A table whose parts contradict each other would fly wrongly; the reader says where."""
    d = copy.deepcopy(planned_tables["ring_goal"])
    edit(d)
    with pytest.raises(GainsError, match=problem):
        gains.from_dict(d, source="t.gains.json")


@LARGE_REPR
@fuzz(12)
@given(data=st.data())
def test_sim_of_mutated_tables(planned_tables: dict[str, Any], data: st.DataObject) -> None:
    """``lpmav sim`` on a mutated table: it simulates (exit 0 or 1) or refuses it in one line."""
    name = data.draw(st.sampled_from(_TABLE_MISSIONS))
    table = data.draw(mutated(planned_tables[name]))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.gains.json"
        path.write_text(json.dumps(table), encoding="utf-8")
        status, _, err = run_cli(["sim", str(path), "--starts", "2", "--t-max", "5", "-q"])
    assert "Traceback" not in err
    assert status in (0, 1, 2), err
    if status == 2:
        assert_one_error_line(err)
