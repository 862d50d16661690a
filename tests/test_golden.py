"""The shipped missions plan as they did when their golden summaries were written
(``tools/make_golden.py``): same cells, landmarks, exits and, cell by cell, the same optimum.

A change here is a change users see (new cells, new routes, different gains): regenerate the
summaries with the tool only after reviewing why.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import make_golden


@pytest.mark.parametrize("name", make_golden.NAMES)
def test_plan_matches_its_golden_summary(name: str) -> None:
    golden = json.loads((make_golden.GOLDEN / f"{name}.json").read_text(encoding="utf-8"))
    now = make_golden.summary(name)
    assert now["landmarks"] == golden["landmarks"]
    assert now["objective"] == golden["objective"]
    assert now["lp"] == golden.get("lp", "weighted")
    assert len(now["cells"]) == len(golden["cells"])
    for c, g in zip(now["cells"], golden["cells"]):
        for key in ("vertices", "landmark_ids", "neighbors", "exit"):
            assert c[key] == g[key], f"cell {g['id']}: {key}"
        # lp.md: the optimum is unique; HiGHS reaches it to about its tolerance (1e-9)
        assert math.isclose(c["lp_objective"], g["lp_objective"], rel_tol=1e-7, abs_tol=1e-8), \
            f"cell {g['id']}: optimum {c['lp_objective']} != {g['lp_objective']}"
        assert ("progress_best" in c) == ("progress_best" in g), f"cell {g['id']}: objective"
        if "progress_best" in g:  # progress mode: the optimum is the pair (S_l*, sum S_b)
            assert math.isclose(c["progress_best"], g["progress_best"], rel_tol=1e-7,
                                abs_tol=1e-8), f"cell {g['id']}: S_l*"
