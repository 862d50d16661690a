"""Write the golden summaries of the shipped missions' plans (tests/golden/NAME.json).

    python tools/make_golden.py              # rewrite them; review the diff (git diff tests/golden)

A summary keeps what any correct planner must reproduce (lp.md): the cells, their landmarks and
exits, and each cell's optimal objective. Not ``K1`` or the individual slacks, which are not
unique; in progress mode (lp.md) the optimum is the pair ``progress_best`` (stage A's S_l*) and
``lp_objective`` (stage B's sum S_b). ``tests/test_golden.py`` plans the missions again and
compares.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lpmav import gains, mission
from lpmav.plan import planner as plan

NAMES = ("building", "office", "patrol", "lroom", "lroom_patrol")
GOLDEN = ROOT / "tests" / "golden"


def summary(name: str) -> dict[str, Any]:
    """What is unique in the plan of ``missions/NAME.yaml``."""
    table = gains.to_dict(plan.plan(mission.load(ROOT / "missions" / f"{name}.yaml")).table)
    keep = ("id", "vertices", "landmark_ids", "neighbors", "exit", "lp_objective",
            "progress_best")
    return {"mission": table["mission"], "order": table["order"], "objective": table["objective"],
            "lp": table["params"]["objective"], "landmarks": table["landmarks"],
            "cells": [{k: c[k] for k in keep if k in c} for c in table["cells"]]}


def main() -> None:
    GOLDEN.mkdir(exist_ok=True)
    for name in NAMES:
        path = GOLDEN / f"{name}.json"
        path.write_text(json.dumps(summary(name), indent=1) + "\n", encoding="utf-8")
        print(f"wrote {path.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
