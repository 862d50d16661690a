"""Gain tables (gains.md): to_dict/from_dict round trip, save/load at full precision, version check,
and malformed tables rejected at the key path."""
from __future__ import annotations

import copy
import json
import math
from typing import Any

import pytest
from conftest import MISSIONS
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lpmav import gains, mission
from lpmav.plan import planner as plan
from lpmav.errors import GainsError
from lpmav.rates import Rates
from lpmav.gains import (
    CellGains,
    CellMargins,
    FaceExit,
    GainTable,
    GoalExit,
    GoalObjective,
    Params,
    PatrolObjective,
)

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
positive = st.floats(min_value=1e-6, max_value=1e6, allow_nan=False)


@st.composite
def tables(draw: st.DrawFn) -> GainTable:
    """A structurally valid table: a strip of square cells, each linked to the next."""
    order = draw(st.sampled_from([1, 2]))
    n = draw(st.integers(1, 4))
    landmarks = tuple((float(x), float(y)) for x in range(n + 1) for y in (0, 1))
    cells = []
    goal = landmarks[2 * n + 1]
    for i in range(n):
        ids = (2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1)
        verts = tuple(landmarks[k] for k in ids)
        neighbors = tuple(sorted(([(1, i + 1)] if i + 1 < n else []) + ([(3, i - 1)] if i else [])))
        exit_: Any = FaceExit(1, i + 1) if i + 1 < n else GoalExit(goal)
        m = len(ids)
        K1 = tuple(tuple(draw(finite) for _ in range(2 * m)) for _ in range(2))
        K2 = tuple(tuple(draw(finite) for _ in range(2)) for _ in range(2)) if order == 2 else ()
        n_sb = (4 if isinstance(exit_, GoalExit) else 3) + (4 if order == 2 else 0)
        margins = draw(st.one_of(st.none(), st.builds(
            CellMargins, st.one_of(st.none(), finite), st.one_of(st.none(), finite),
            st.one_of(st.none(), finite))))
        corners = draw(st.lists(st.tuples(st.integers(0, 3), st.tuples(finite, finite)),
                                max_size=2))
        cells.append(CellGains(
            id=i, vertices=verts, neighbors=neighbors, exit=exit_, landmark_ids=ids, K1=K1,
            K2=K2, S_b=tuple(draw(finite) for _ in range(n_sb)), S_l=draw(finite),
            objective=draw(finite), margins=margins,
            depth_m=draw(st.one_of(st.none(), finite)), corners=tuple(corners),
            lp_objective=draw(st.one_of(st.none(), finite)),
            solve_s=draw(st.one_of(st.none(), finite)),
            progress_best=draw(st.one_of(st.none(), finite))))
    rates = st.tuples(*[positive] * order)
    progress = draw(st.booleans())  # gains.md: weights in weighted mode, a share in progress
    c_b, c_v, c_dyn = draw(rates), draw(rates), draw(positive)
    w_b = None if progress else draw(positive)
    w_l = None if progress else draw(positive)
    limits = dict(u_max=draw(positive),
                  v_max=draw(positive) if order == 2 else draw(st.one_of(st.none(), positive)),
                  altitude=draw(positive), clearance=draw(st.floats(0, 10)))
    params = Params(rates=Rates(c_b=c_b, c_v=c_v, c_dyn=c_dyn, w_b=w_b, w_l=w_l,
                                objective="progress" if progress else "weighted",
                                progress_share=draw(st.floats(0.01, 1.0)) if progress else None),
                    **limits)
    objective: Any = (GoalObjective(goal) if draw(st.booleans()) or n < 2
                      else PatrolObjective(tuple(range(n))))
    return GainTable(mission=draw(st.text(max_size=12)), frame="enu", order=order, params=params,
                     objective=objective, landmarks=landmarks, cells=tuple(cells),
                     lpmav_version=draw(st.one_of(st.none(), st.just("0.1.0"))))


@SETTINGS
@given(table=tables())
def test_from_dict_inverts_to_dict(table):
    assert gains.from_dict(gains.to_dict(table)) == table


@SETTINGS
@given(table=tables())
def test_to_dict_is_plain_json(table):
    """The dict survives json (no tuples-only or numpy values), with the gains.md key set."""
    d = gains.to_dict(table)
    assert gains.from_dict(json.loads(json.dumps(d))) == table
    assert {"lpmav_gains", "mission", "frame", "order", "params", "objective", "landmarks",
            "cells"} <= d.keys()
    for c in d["cells"]:
        assert {"id", "vertices", "neighbors", "exit", "landmark_ids", "K1", "K2", "slack",
                "objective"} <= c.keys()


@pytest.fixture(scope="module")
def planned() -> GainTable:
    """The ring patrol planned at order 2: K2, corners, margins, patrol objective."""
    return plan.plan(mission.parse(copy.deepcopy(MISSIONS["ring2"]), source="ring2.yaml")).table


def test_planned_table_round_trips(planned, tmp_path):
    assert gains.from_dict(gains.to_dict(planned)) == planned
    path = tmp_path / "ring2.gains.json"
    gains.save(planned, path)
    assert gains.load(path) == planned
    assert not (tmp_path / "ring2.gains.json.part").exists()


@SETTINGS
@given(table=tables())
def test_save_load_keeps_every_bit(table, tmp_path_factory):
    """Full-precision floats: every K1 entry comes back bit for bit."""
    path = tmp_path_factory.mktemp("g") / "t.gains.json"
    gains.save(table, path)
    back = gains.load(path)
    assert back == table
    for a, b in zip(table.cells, back.cells):
        assert [x.hex() for r in a.K1 for x in r] == [x.hex() for r in b.K1 for x in r]


def test_save_writes_no_nan(planned, tmp_path):
    """gains.md: plain JSON floats; NaN or Infinity would not be JSON."""
    bad = GainTable(**{**{f: getattr(planned, f) for f in planned.__slots__},
                       "landmarks": ((math.nan, 0.0),) + planned.landmarks[1:]})
    with pytest.raises(ValueError):
        gains.save(bad, tmp_path / "x.json")
    assert list(tmp_path.iterdir()) == []


# --- rejected tables --------------------------------------------------------------------------

def _table_dict(planned: GainTable) -> dict[str, Any]:
    return copy.deepcopy(gains.to_dict(planned))


def _cell0(d: dict[str, Any]) -> dict[str, Any]:
    return d["cells"][0]


BAD: list[tuple[str, Any, str, str]] = [
    ("unknown version", lambda d: d.update(lpmav_gains=2), "lpmav_gains",
     "format 2 is not supported (this lpmav reads format 1); re-run lpmav plan"),
    ("version as bool", lambda d: d.update(lpmav_gains=True), "lpmav_gains", "is not supported"),
    ("not a gain table", lambda d: d.pop("lpmav_gains"), "lpmav_gains",
     "required key is missing: is this a gain table?"),
    ("missing order", lambda d: d.pop("order"), "order", "required key is missing"),
    ("bad order", lambda d: d.update(order=3), "order", "expected 1 or 2"),
    ("bad frame", lambda d: d.update(frame="ned"), "frame", "expected 'enu'"),
    ("missing params", lambda d: d.pop("params"), "params", "required key is missing"),
    ("missing u_max", lambda d: d["params"].pop("u_max"), "params.u_max",
     "required key is missing"),
    ("c_b of wrong length", lambda d: d["params"].update(c_b=[0.5]), "params.c_b",
     "expected a list of 2, got 1"),
    ("unknown objective", lambda d: d["params"].update(objective="fastest"), "params.objective",
     "expected 'progress' or 'weighted'"),
    ("weighted with a share", lambda d: d["params"].update(objective="weighted", w_b=1.0,
                                                           w_l=5.0, progress_share=0.5),
     "params.progress_share", "expected null with objective 'weighted'"),
    ("progress with a weight", lambda d: d["params"].update(objective="progress", w_l=5.0,
                                                            progress_share=0.5),
     "params.w_l", "expected null with objective 'progress'"),
    ("progress without a share", lambda d: d["params"].update(objective="progress", w_b=None,
                                                              w_l=None, progress_share=None),
     "params.progress_share", "expected a finite number"),
    ("share above 1", lambda d: d["params"].update(objective="progress", w_b=None, w_l=None,
                                                   progress_share=1.5),
     "params.progress_share", "expected a share in (0, 1]"),
    ("order 2 without v_max", lambda d: d["params"].update(v_max=None), "params.v_max",
     "order 2: expected the velocity bound > 0"),
    ("landmark not a point", lambda d: d["landmarks"].__setitem__(1, [1.0]), "landmarks[1]",
     "expected a list of 2, got 1"),
    ("no cells", lambda d: d.update(cells=[]), "cells", "expected at least one cell"),
    ("cell ids out of order", lambda d: _cell0(d).update(id=5), "cells[0].id",
     "expected 0 (cells are listed in id order)"),
    ("clockwise vertices", lambda d: _cell0(d)["vertices"].reverse(), "cells[0].vertices",
     "expected a counter-clockwise polygon of >= 3 vertices"),
    ("K1 missing", lambda d: _cell0(d).pop("K1"), "cells[0].K1", "required key is missing"),
    ("K1 with one row", lambda d: _cell0(d).update(K1=_cell0(d)["K1"][:1]), "cells[0].K1",
     "expected a list of 2, got 1"),
    ("K1 row too short", lambda d: _cell0(d)["K1"][1].pop(), "cells[0].K1[1]",
     "expected a list of 8, got 7"),
    ("K1 entry a string", lambda d: _cell0(d)["K1"][0].__setitem__(3, "1"), "cells[0].K1[0][3]",
     "expected a finite number"),
    ("K2 wrong shape", lambda d: _cell0(d).update(K2=[[1.0, 0.0]]), "cells[0].K2",
     "expected a list of 2, got 1"),
    ("landmark id out of range", lambda d: _cell0(d)["landmark_ids"].__setitem__(0, 999),
     "cells[0].landmark_ids[0]", "expected an integer in 0.."),
    ("exit through a wall", lambda d: _cell0(d).update(exit={"face": 0, "next": 1}),
     "cells[0].exit", "face 0 does not lead to cell 1 (see neighbors)"),
    ("exit face out of range", lambda d: _cell0(d).update(exit={"face": 9, "next": 1}),
     "cells[0].exit.face", "expected an integer in 0..3"),
    ("exit without next", lambda d: _cell0(d).update(exit={"face": 1}), "cells[0].exit.next",
     "required key is missing"),
    ("neighbour face not an index", lambda d: _cell0(d).update(neighbors={"east": 1}),
     "cells[0].neighbors", "key 'east' is not a face index 0..3"),
    ("neighbour cell out of range", lambda d: _cell0(d)["neighbors"].update({"1": 99}),
     "cells[0].neighbors.1", "expected an integer in 0..7"),
    ("slack missing S_l", lambda d: _cell0(d)["slack"].pop("S_l"), "cells[0].slack.S_l",
     "required key is missing"),
    ("patrol of repeated cells", lambda d: d.update(objective={"patrol": [0, 1, 0]}),
     "objective.patrol", "expected a cycle of distinct cell ids"),
    ("no objective", lambda d: d.update(objective={}), "objective",
     "expected 'goal' or 'patrol'"),
]


@pytest.mark.parametrize("what, mutate, path, problem", BAD, ids=[b[0] for b in BAD])
def test_malformed_table_raises_gains_error_at_key_path(what, mutate, path, problem, planned):
    d = _table_dict(planned)
    mutate(d)
    with pytest.raises(GainsError) as info:
        gains.from_dict(d, source="t.gains.json")
    e = info.value
    assert (e.source, e.path) == ("t.gains.json", path), str(e)
    assert problem in e.problem, str(e)
    assert e.exit_status == 2


def test_load_rejects_bad_json_with_line(tmp_path):
    path = tmp_path / "t.gains.json"
    path.write_text('{"lpmav_gains": 1,\n "order": }\n', encoding="utf-8")
    with pytest.raises(GainsError) as info:
        gains.load(path)
    assert str(info.value).startswith("t.gains.json: line 2, column 11: not valid JSON")


def test_load_rejects_nan_constants(planned, tmp_path):
    """JSON has no NaN: a table with NaN in it is refused, not flown."""
    text = json.dumps(gains.to_dict(planned)).replace('"S_l": ', '"S_l": NaN, "x": ', 1)
    path = tmp_path / "t.gains.json"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(GainsError, match="NaN is not a number a gain table may hold"):
        gains.load(path)


def test_load_missing_file(tmp_path):
    with pytest.raises(GainsError, match="^nope.json: No such file or directory$"):
        gains.load(tmp_path / "nope.json")


def test_a_table_without_objective_reads_as_weighted(planned):
    """Tables written before the progress objective have no params.objective: weighted."""
    d = _table_dict(planned)
    d["params"].pop("objective")
    d["params"].pop("progress_share")
    d["params"].update(w_b=1.0, w_l=5.0)
    table = gains.from_dict(d)
    assert table.params.rates.objective == "weighted" and table.params.rates.progress_share is None
