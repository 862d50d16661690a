"""Missions made by ``lpmav import`` fly on the mock autopilot: the DXF floor plan and the yard."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from lpmav import cli, gains, mission
from lpmav.plan import planner as plan

from sitl_mock.harness import Launcher

from .test_fly import assert_goal_reached

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tools"))
import gen_floor_drawings as drawings


def _planned(tmp: Path, source: str, goal: tuple[float, float]) -> tuple[Path, Path]:
    """Import, plan; the mock's world is the table's own (final, possibly refined) cells."""
    path, gains_path, world = tmp / "m.yaml", tmp / "m.gains.json", tmp / "m.world.yaml"
    assert cli.main(["import", str(REPO / "missions" / "maps" / source), "-o", str(path),
                     "--goal", f"{goal[0]},{goal[1]}"]) == 0
    m = mission.load(path)
    result = plan.plan(m)
    gains.save(result.table, gains_path)
    world.write_text(yaml.safe_dump(plan.export_cells(m, result.decomposition), sort_keys=False,
                                    default_flow_style=None), encoding="utf-8")
    return world, gains_path


@pytest.mark.e2e
@pytest.mark.parametrize("source, goal, start, fixes", [
    # the floor plan's refined cells have 379 landmarks: more than LANDING_TARGET.target_num
    # (uint8) can name, so that vehicle flies on pose fixes (indoor positioning)
    ("floor_plan.dxf", drawings.FLOOR_GOAL, drawings.FLOOR_STARTS[0], "pose"),
    ("yard.geojson", drawings.YARD_GOAL, drawings.YARD_STARTS[2], "mavlink")],
    ids=("dxf", "geojson"))
def test_imported_mission_flies(launch: Launcher, tmp_path: Path, source: str,
                                goal: tuple[float, float], start: tuple[float, float],
                                fixes: str) -> None:
    """ArduPilot (mock) flies from a far corner to the goal; the truth never touches a wall."""
    world, gains_path = _planned(tmp_path, source, goal)
    flight = launch(world, gains_path, at=start, fly=("--fixes", fixes)).finish(timeout=120)
    assert_goal_reached(flight)
