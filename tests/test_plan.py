"""Planning missions end to end: every cell certified against lp.md, optimal by an independent
vertex LP, the table as gains.md says, and ``lpmav plan``'s files."""
from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from conftest import MISSIONS

from lpmav import cli, gains, mission
from lpmav.plan import planner as plan
from lpmav.gains import FaceExit, GainTable, GoalExit, GoalObjective, PatrolObjective
from lpmav.plan.geometry import decompose

MISSION_DIR = Path(__file__).resolve().parents[1] / "missions"
SHIPPED = sorted(p for p in MISSION_DIR.glob("*.yaml") if p.name.count(".") == 1)
WORLDS = sorted(p for p in MISSION_DIR.glob("*.yaml") if p.name.count(".") > 1)


def lp_view(table: GainTable, cell: gains.CellGains) -> tuple[SimpleNamespace, SimpleNamespace]:
    """The LP data of one table cell, read from the table alone (gains.md), for conftest's
    independent lp.md."""
    nbr = dict(cell.neighbors)
    k = len(cell.vertices)
    spec = SimpleNamespace(
        vertices=cell.vertices, landmarks=tuple(table.landmarks[i] for i in cell.landmark_ids),
        exit_face=cell.exit.face if isinstance(cell.exit, FaceExit) else None,
        goal_vertex=cell.vertices.index(cell.exit.goal) if isinstance(cell.exit, GoalExit) else None,
        wall=tuple(j not in nbr for j in range(k)), corners=cell.corners)
    p = table.params
    params = SimpleNamespace(order=table.order, rates=p.rates, u_max=p.u_max, v_max=p.v_max,
                             clearance=p.clearance)
    return spec, params


def assert_table_certified(table: GainTable, certificate, spec_lp) -> None:  # type: ignore[no-untyped-def]
    """Each cell: lp.md holds at every vertex of X, slacks tight, and the optimum is the vertex
    LP's."""
    for c in table.cells:
        spec, params = lp_view(table, c)
        certificate(spec, params, c.K1, c.K2, c.S_b, c.S_l)
        ref = spec_lp.vertex_lp(spec, params)
        assert ref.status == "optimal", f"cell {c.id}"
        assert c.objective == pytest.approx(ref.objective, rel=1e-7, abs=1e-8), f"cell {c.id}"
        if table.params.rates.objective == "progress":  # lp.md: the pair (S_l*, stage B's sum S_b)
            assert c.progress_best == pytest.approx(ref.progress_best, rel=1e-7, abs=1e-8)
            share = table.params.rates.progress_share
            assert c.S_l <= share * c.progress_best + 1e-7, f"cell {c.id}"
        else:
            assert c.progress_best is None


def assert_table_shapes(table: GainTable) -> None:
    """gains.md: keys, shapes and slack-vector lengths, from the JSON form."""
    d = json.loads(json.dumps(gains.to_dict(table)))
    assert d["lpmav_gains"] == 1 and d["frame"] == "enu" and d["order"] == table.order
    assert set(d["params"]) >= {"c_b", "c_v", "c_dyn", "objective", "progress_share", "w_b",
                                "w_l", "u_max", "v_max",
                                "altitude", "clearance"}
    assert len(d["params"]["c_b"]) == len(d["params"]["c_v"]) == table.order
    assert (d["params"]["v_max"] is None) == (table.order == 1)
    for i, c in enumerate(d["cells"]):
        k, m = len(c["vertices"]), len(c["landmark_ids"])
        assert c["id"] == i and m == k  # landmarks are the cell's own vertices
        for v, lid in zip(c["vertices"], c["landmark_ids"]):
            assert d["landmarks"][lid] == v
        assert all(f.isdigit() and int(f) < k for f in c["neighbors"])
        for f, other in c["neighbors"].items():  # the same edge, reversed, in the other cell
            ov = d["cells"][other]["vertices"]
            a, b = c["vertices"][int(f)], c["vertices"][(int(f) + 1) % k]
            j = ov.index(b)
            assert ov[(j + 1) % len(ov)] == a, (i, f)
            assert d["cells"][other]["neighbors"][str(j)] == i, (i, f)
        assert len(c["K1"]) == 2 and all(len(r) == 2 * m for r in c["K1"])
        assert c["K2"] == [] if table.order == 1 else (len(c["K2"]), len(c["K2"][0])) == (2, 2)
        face_exit = "face" in c["exit"]
        if face_exit:
            assert c["neighbors"][str(c["exit"]["face"])] == c["exit"]["next"]
        else:
            assert c["exit"]["goal"] in c["vertices"]
        n_corners = len(c.get("corners", []))
        assert len(c["slack"]["S_b"]) == k - face_exit + n_corners + 4 * (table.order == 2)
        s = c["slack"]
        p = d["params"]
        if p["objective"] == "progress":  # gains.md: stage B's sum S_b, and S_l*
            assert p["w_b"] is None and p["w_l"] is None and 0 < p["progress_share"] <= 1
            assert c["objective"] == pytest.approx(sum(s["S_b"]), abs=1e-12)
            assert c["progress_best"] <= 0
        else:
            assert p["progress_share"] is None and "progress_best" not in c
            assert c["objective"] == pytest.approx(
                p["w_b"] * sum(s["S_b"]) + p["w_l"] * s["S_l"], abs=1e-12)
        assert all(x <= 0 for x in s["S_b"]) and s["S_l"] <= 0


class _Planned(dict):  # type: ignore[type-arg]
    """Named missions, each planned once on first use (a failure stays with its own test)."""

    def __missing__(self, name: str) -> plan.PlanResult:
        data = json.loads(json.dumps(MISSIONS[name]))
        self[name] = result = plan.plan(mission.parse(data, source=f"{name}.yaml"))
        return result


@pytest.fixture(scope="module")
def planned() -> _Planned:
    return _Planned()


@pytest.mark.parametrize("name", list(MISSIONS))
def test_named_mission_plans_certified(name, planned, certificate, spec_lp):
    result = planned[name]
    table = result.table
    assert table.mission == name and len(table.cells) == len(result.decomposition.cells)
    assert_table_shapes(table)
    assert_table_certified(table, certificate, spec_lp)
    clearance = MISSIONS[name]["vehicle"]["clearance"]
    for c, corners in zip(table.cells, result.decomposition.corners):
        assert c.corners == (corners if clearance > 0 else ())  # lp.md: only with a clearance
        assert c.margins is not None and c.depth_m is not None and c.depth_m > 0


@pytest.mark.parametrize("name", list(MISSIONS))
def test_goal_cells_and_patrols_in_the_table(name, planned):
    table = planned[name].table
    if isinstance(table.objective, GoalObjective):
        goal_cells = [c for c in table.cells if isinstance(c.exit, GoalExit)]
        assert goal_cells and all(c.exit.goal == table.objective.point for c in goal_cells)
        assert all(table.objective.point in c.vertices for c in goal_cells)
        for c in goal_cells:  # lp.md: the goal is an equilibrium
            g = c.vertices.index(c.exit.goal)
            assert c.S_l == pytest.approx(0.0, abs=1e-8)
            assert c.S_b[g - 1 if g else len(c.vertices) - 1] == pytest.approx(0.0, abs=1e-8)
            assert c.S_b[g] == pytest.approx(0.0, abs=1e-8)
    else:
        assert isinstance(table.objective, PatrolObjective)
        assert table.objective.cycle == planned[name].routing.cycle
        assert not any(isinstance(c.exit, GoalExit) for c in table.cells)


@pytest.mark.parametrize("name", ["square", "pillar", "corridor", "patrol", "l_room"])
def test_exported_cells_replan_to_the_same_table(name, planned):
    """An auto mission exported as explicit cells plans to the same cells, exits and optima."""
    result = planned[name]
    data = plan.export_cells(mission.parse(json.loads(json.dumps(MISSIONS[name]))),
                             result.decomposition)
    again = plan.plan(mission.parse(yaml.safe_load(yaml.safe_dump(data)), source="w.yaml")).table
    assert again.landmarks == result.table.landmarks
    assert [c.vertices for c in again.cells] == [c.vertices for c in result.table.cells]
    assert [c.exit for c in again.cells] == [c.exit for c in result.table.cells]
    assert [c.objective for c in again.cells] == pytest.approx(
        [c.objective for c in result.table.cells], abs=1e-8)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_missions_plan_certified(path, certificate, spec_lp):
    """STYLE.md: every mission in missions/ is planned by the test suite."""
    table = plan.plan(mission.load(path)).table
    assert_table_shapes(table)
    assert_table_certified(table, certificate, spec_lp)


@pytest.mark.parametrize("path", WORLDS, ids=[p.name for p in WORLDS])
def test_shipped_worlds_match_their_mission(path):
    """mission.md: a world has the same explicit cells (count, vertex count) as its mission."""
    world = mission.load(path)
    base = mission.load(path.with_name(path.name.split(".")[0] + ".yaml"))
    cells = decompose(base).numbered
    assert world.cells is not None
    assert [len(c) for c in world.cells] == [len(c) for c in cells]


# --- the command line -------------------------------------------------------------------------

def _write(tmp_path: Path, name: str, filename: str = "file.yaml") -> Path:
    path = tmp_path / filename
    path.write_text(yaml.safe_dump(MISSIONS[name], sort_keys=False), encoding="utf-8")
    return path


def test_cli_writes_file_name_gains_json_beside_the_mission(tmp_path, capsys):
    """interfaces.md: default beside the mission, the mission *file's* name with .gains.json
    (two files with the same ``name:`` must not overwrite one table)."""
    path = _write(tmp_path, "pillar")
    other = _write(tmp_path, "pillar", "pillar2.yaml")
    assert cli.main(["plan", str(other), "-q"]) == 0
    assert (tmp_path / "pillar2.gains.json").exists()
    assert cli.main(["plan", str(path)]) == 0
    out = tmp_path / "file.gains.json"
    assert not (tmp_path / "pillar.gains.json").exists()
    table = gains.load(out)
    assert table.mission == "pillar" and table.cells
    stdout = capsys.readouterr().out
    assert stdout.startswith(f"pillar: {len(table.cells)} cells, {len(table.landmarks)} landmarks")
    assert f"wrote {out}" in stdout


def test_cli_output_option_and_quiet(tmp_path, capsys):
    path = _write(tmp_path, "square")
    out = tmp_path / "sub.json"
    assert cli.main(["plan", str(path), "-o", str(out), "-q"]) == 0
    captured = capsys.readouterr()
    assert captured.out == ""
    assert gains.load(out).mission == "square"
    assert not (tmp_path / "square.gains.json").exists()


def test_cli_warns_when_clearance_is_zero(tmp_path, capsys):
    path = _write(tmp_path, "l_room")
    assert cli.main(["plan", str(path), "-q"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert any(line.startswith("warning: vehicle.clearance is 0") for line in err)


def test_cli_plot_writes_a_png(tmp_path, capsys):
    path = _write(tmp_path, "ring")
    png = tmp_path / "ring.png"
    assert cli.main(["plan", str(path), "--plot", str(png), "-q"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 5000


@pytest.mark.parametrize("name", ["pillar", "patrol", "ring2"])
def test_cli_export_cells_matches_the_table(name, tmp_path, capsys):
    """--export-cells: an explicit-cell mission that loads, with the table's landmark numbering."""
    path = _write(tmp_path, name)
    cells_path = tmp_path / "cells.yaml"
    out = tmp_path / "t.json"
    assert cli.main(["plan", str(path), "-o", str(out), "--export-cells", str(cells_path),
                     "-q"]) == 0
    table = gains.load(out)
    world = mission.load(cells_path)
    assert world.cells is not None and len(world.cells) == len(table.cells)
    dec = decompose(world)
    assert dec.landmarks == table.landmarks
    assert dec.landmark_ids == tuple(c.landmark_ids for c in table.cells)
    assert dec.cells == tuple(c.vertices for c in table.cells)
    # the exported world is itself a mission: planning it gives the same table
    out2 = tmp_path / "t2.json"
    assert cli.main(["plan", str(cells_path), "-o", str(out2), "-q"]) == 0
    again = gains.load(out2)
    assert [c.exit for c in again.cells] == [c.exit for c in table.cells]
    assert again.objective == table.objective
