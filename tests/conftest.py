"""Named small missions, mission-file helpers, and the fixtures of the reference LP.

The missions are plain dicts (what YAML gives), so each test can mutate a copy. ``spec_lp`` and
``certificate`` come from ``reference_lp.py``, a test-only implementation of lp.md written from the
spec text, not from ``lpmav.plan.lp``.
"""
from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import yaml
from reference_lp import (_normals, assert_certificate, control, evaluate, lyapunov, spec_rows,
                          state_vertices, vertex_lp)

# --- named missions --------------------------------------------------------------------------

_V1 = {"order": 1, "max_speed": 1.0, "clearance": 0.1}
_V2 = {"order": 2, "max_speed": 1.0, "max_accel": 2.0, "clearance": 0.1}
_ROOM10 = [[0, 0], [10, 0], [10, 10], [0, 10]]
_PILLAR = [[4, 4], [6, 4], [6, 6], [4, 6]]
#: eight rectangles round the central pillar, counter-clockwise from the south-west corner
_RING_CELLS = [
    [[0, 0], [4, 0], [4, 4], [0, 4]], [[4, 0], [6, 0], [6, 4], [4, 4]],
    [[6, 0], [10, 0], [10, 4], [6, 4]], [[6, 4], [10, 4], [10, 6], [6, 6]],
    [[6, 6], [10, 6], [10, 10], [6, 10]], [[4, 6], [6, 6], [6, 10], [4, 10]],
    [[0, 6], [4, 6], [4, 10], [0, 10]], [[0, 4], [4, 4], [4, 6], [0, 6]],
]

MISSIONS: dict[str, dict[str, Any]] = {
    "square": {"lpmav": 1, "name": "square",
               "map": {"boundary": [[0, 0], [6, 0], [6, 6], [0, 6]]},
               "objective": {"goal": [3, 3]}, "vehicle": _V1},
    "l_room": {"lpmav": 1, "name": "l_room",
               "map": {"boundary": [[0, 0], [8, 0], [8, 4], [4, 4], [4, 8], [0, 8]]},
               "objective": {"goal": [7, 1]}, "vehicle": {**_V1, "clearance": 0.0}},
    "pillar": {"lpmav": 1, "name": "pillar",
               "map": {"boundary": [[0, 0], [10, 0], [10, 8], [0, 8]],
                       "obstacles": [[[4, 3], [6, 3], [6, 5], [4, 5]]]},
               "objective": {"goal": [9, 4]}, "vehicle": _V1},
    "corridor": {"lpmav": 1, "name": "corridor",
                 "map": {"boundary": [[0, 0], [24, 0], [24, 2], [0, 2]], "max_cell_size": 6.0},
                 "objective": {"goal": [23, 1]}, "vehicle": _V1},
    "patrol": {"lpmav": 1, "name": "patrol",
               "map": {"boundary": _ROOM10, "obstacles": [_PILLAR]},
               "objective": {"patrol": [[2, 2], [8, 2], [8, 8], [2, 8]]}, "vehicle": _V1},
    "ring": {"lpmav": 1, "name": "ring",
             "map": {"boundary": _ROOM10, "obstacles": [_PILLAR], "cells": _RING_CELLS},
             "objective": {"patrol_cells": [0, 1, 2, 3, 4, 5, 6, 7]}, "vehicle": _V1},
    "ring_goal": {"lpmav": 1, "name": "ring_goal",
                  "map": {"boundary": _ROOM10, "obstacles": [_PILLAR], "cells": _RING_CELLS},
                  "objective": {"goal": [9, 9]}, "vehicle": _V1},
}
MISSIONS["square2"] = {**MISSIONS["square"], "name": "square2", "vehicle": _V2}
MISSIONS["pillar2"] = {**MISSIONS["pillar"], "name": "pillar2", "vehicle": _V2}
MISSIONS["ring2"] = {**MISSIONS["ring"], "name": "ring2", "vehicle": _V2,
                     "controller": {"c_b": [0.5, 1.0], "c_v": [0.05, 1.0], "c_dyn": 1.0}}


def mission(name: str, **changes: Any) -> dict[str, Any]:
    """A deep copy of a named mission, top-level keys replaced by ``changes``."""
    data = copy.deepcopy(MISSIONS[name])
    data.update(copy.deepcopy(changes))
    return data


def write_mission(directory: Path, data: dict[str, Any] | str, name: str = "m.yaml") -> Path:
    """Write a mission dict (or raw YAML text) to ``directory/name``; returns the path."""
    path = directory / name
    text = data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False)
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture
def missions() -> SimpleNamespace:
    """``missions.get(name, **changes)``, ``missions.write(dir, data)`` and ``missions.names``."""
    return SimpleNamespace(get=mission, write=write_mission, names=tuple(MISSIONS))


def pytest_report_header(config: pytest.Config) -> list[str]:
    """Versions that decide the numbers (shapely's conftest does the same)."""
    import importlib.metadata as md

    import highspy  # noqa: F401
    import scipy
    import shapely

    line = (f"numpy {np.__version__}, scipy {scipy.__version__}, shapely {shapely.__version__} "
            f"(GEOS {shapely.geos_version_string}), highspy {md.version('highspy')}")
    return [line]


@pytest.fixture(scope="session")
def spec_lp() -> SimpleNamespace:
    """The independent reading of lp.md: rows, vertex LP, evaluation at the vertices of X."""
    return SimpleNamespace(rows=spec_rows, vertex_lp=vertex_lp, evaluate=evaluate,
                           state_vertices=state_vertices, control=control, lyapunov=lyapunov,
                           normals=_normals)


@pytest.fixture(scope="session")
def certificate() -> Callable[..., None]:
    """``certificate(cell, params, K1, K2, S_b, S_l)`` asserts lp.md at every vertex of X."""
    return assert_certificate
