"""One plan's passes share what they computed (``planner._Memo``): a pass takes an earlier pass's
meshes, cells' LP answers and, when its cells are the same, its outcome. What the user gets must
be what planning every pass from scratch gives: the same table, the same exit-3 message."""
from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from lpmav.errors import CellInfeasible, PlanInfeasible
from lpmav.gains import to_dict
from lpmav.mission import parse
from lpmav.plan import planner
from lpmav.plan.geometry import decompose
from lpmav.plan.lp import CellSolution
from lpmav.plan.parallel import Pool
from lpmav.plan.route import route

_spec = importlib.util.spec_from_file_location(
    "gen_ragged", Path(__file__).resolve().parent.parent / "tools" / "gen_ragged.py")
assert _spec is not None and _spec.loader is not None
gen_ragged = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_ragged)


class _Forgetful(dict):  # type: ignore[type-arg]
    """A memo that keeps nothing: every pass computed from scratch."""

    def __setitem__(self, key: Any, value: Any) -> None:
        pass


def _outcome(mission: Any) -> tuple[str, Any]:
    try:
        result = planner.plan(mission)
    except PlanInfeasible as e:
        return "exit 3", (str(e), e.notes, e.summary, e.n_cells)
    table = to_dict(result.table)
    for cell in table["cells"]:
        cell.pop("solve_s")
    return "ok", (json.dumps(table, sort_keys=True), result.notes, result.timings.passes)


@pytest.mark.parametrize("seed, step, clearance, expected", [
    (1, 1.0, 0.3, "ok"),       # refined: two passes
    # doors of 0.85 m hold no 0.45 m clearance: re-split three times, the last rounds' cells
    # those of the round before
    (10, 2.0, 0.45, "exit 3"),
])
def test_the_memo_changes_nothing_the_user_sees(seed: int, step: float, clearance: float,
                                                expected: str,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    mission = parse(gen_ragged.ragged_floor(seed, step=step, gaps=False, clearance=clearance),
                    source="r.yaml")
    remembered = _outcome(mission)
    assert remembered[0] == expected
    real = planner._Memo
    monkeypatch.setattr(planner, "_Memo", lambda: real(meshes=_Forgetful(),
                                                       outcomes=_Forgetful(),
                                                       passes=_Forgetful()))
    assert _outcome(mission) == remembered


def test_a_pass_that_meets_a_cell_again_takes_its_answer_under_its_new_id() -> None:
    mission = parse(gen_ragged.ragged_floor(1, step=2.0, gaps=False), source="r.yaml")
    dec = decompose(mission)
    specs = planner.cell_specs(dec, route(mission, dec))[:6]
    params = planner.lp_params(mission)
    memo = planner._Memo()
    timing: dict[str, float] = {}
    with Pool(1) as pool:
        first = planner._solve(specs, params, list(range(6)), pool, None, timing, memo)
        assert (memo.solved, memo.reused) == (6, 0)
        again = planner._solve(specs[::-1], params, list(range(10, 16)), pool, None, timing,
                               memo)
        assert (memo.solved, memo.reused) == (6, 6)
        assert again == first[::-1]  # the same gains, objects and all
        # a failure names the cell it is now: a clearance no cell holds makes them all fail
        tight = replace(params, clearance=5.0)
        failed = planner._solve(specs[:2], tight, [0, 1], pool, None, timing, memo)
        renamed = planner._solve(specs[:2], tight, [7, 8], pool, None, timing, memo)
    assert all(isinstance(o, CellSolution) for o in first)
    assert [type(o) for o in failed] == [CellInfeasible, CellInfeasible]
    assert [o.cell for o in renamed] == [7, 8]  # type: ignore[union-attr]
    assert [str(o).split(":", 1)[1] for o in renamed] == \
        [str(o).split(":", 1)[1] for o in failed]
    assert memo.solved == 8
