"""lpmav sim on the shipped missions and their deformed worlds, and the geometric judge itself."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lpmav import cli, gains, mission
from lpmav.freespace import cells_union
from lpmav.sim import closedloop as sim

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
WORLDS = {
    "building": ["walls-moved", "obstacle-enlarged", "obstacle-rotated"],
    "patrol": ["walls-moved", "obstacle-enlarged", "obstacle-rotated"],
}


@pytest.fixture(scope="module")
def tables(tmp_path_factory):
    """Every shipped mission planned once."""
    out = tmp_path_factory.mktemp("tables")
    paths = {}
    for name in ("building", "patrol", "office"):
        path = out / f"{name}.gains.json"
        assert cli.main(["plan", str(MISSIONS / f"{name}.yaml"), "-o", str(path), "-q"]) == 0
        paths[name] = path
    return paths


@pytest.mark.parametrize("name", ["building", "patrol", "office"])
def test_shipped_mission_succeeds_from_every_start(name, tables, capsys):
    starts = ["--starts", "60"] if name == "office" else []
    assert cli.main(["sim", str(tables[name]), "-q", *starts]) == 0
    out = capsys.readouterr().out
    assert "starts" in out and "min wall clearance" in out


@pytest.mark.parametrize("name,world", [(n, w) for n, ws in WORLDS.items() for w in ws])
def test_deformed_world_is_flown_with_the_original_gains(name, world, tables, capsys):
    """The paper's claim: the same gains work when walls move or the obstacle grows or turns."""
    path = MISSIONS / f"{name}.{world}.yaml"
    assert cli.main(["sim", str(tables[name]), "--world", str(path), "-q"]) == 0, \
        capsys.readouterr().out


def test_a_world_deformed_too_far_fails(tables, capsys):
    status = cli.main(["sim", str(tables["building"]), "--world",
                       str(MISSIONS / "building.far.yaml"), "-q", "--t-max", "120"])
    assert status == 1
    out = capsys.readouterr().out
    assert "reached the goal" in out


def test_world_that_does_not_match_the_table_is_a_clear_error(tables, capsys):
    status = cli.main(["sim", str(tables["building"]), "--world", str(MISSIONS / "patrol.yaml")])
    assert status == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "patrol.yaml: map.cells" in err[0] and "export-cells" in err[0]


def test_simulation_is_deterministic(tables):
    table = gains.load(tables["building"])
    world = sim.nominal_world(table)
    options = sim.SimOptions(noise_m=0.02, seed=7, t_max_s=60)
    a = sim.simulate(table, world, (1.5, 1.5), options)
    b = sim.simulate(table, world, (1.5, 1.5), options)
    assert a.outcome == b.outcome and np.array_equal(a.p, b.p)


def test_judge_flags_a_wall_crossing_between_samples():
    """The judge checks the chord between samples, not only the samples."""
    world = sim.World(landmarks=(), cells=(((0.0, 0.0), (4.0, 0.0), (4.0, 4.0), (0.0, 4.0)),
                                           ((4.0, 0.0), (8.0, 0.0), (8.0, 1.0), (4.0, 1.0))),
                      goal=None)
    # both samples are inside the free space, but the straight step between them cuts the
    # corner of the wall at (4, 1)-(4, 4)
    p = np.array([[3.9, 3.0], [4.5, 0.5]])
    verdict, _ = sim.judge(world, p, 0.0)
    assert verdict == "crossed a wall"
    ok, clearance = sim.judge(world, np.array([[1.0, 1.0], [2.0, 2.0]]), 0.0)
    assert ok is None and clearance == pytest.approx(1.0)


def test_judge_enforces_the_clearance_band_once_clear():
    world = sim.World(landmarks=(), cells=(((0.0, 0.0), (10.0, 0.0), (10.0, 10.0),
                                            (0.0, 10.0)),), goal=None)
    inside_then_out = np.array([[0.1, 5.0], [0.2, 5.0], [1.0, 5.0], [2.0, 5.0]])
    assert sim.judge(world, inside_then_out, 0.3)[0] is None  # started in the band, left it
    back_in = np.array([[2.0, 5.0], [1.0, 5.0], [0.25, 5.0]])
    assert sim.judge(world, back_in, 0.3)[0] == "entered the clearance band"


def test_default_starts_cover_every_cell_clear_of_the_band(tables):
    table = gains.load(tables["building"])
    world = sim.nominal_world(table)
    starts = sim.default_starts(world, table.params.clearance)
    covered = {sim._true_cell(world.cells, s, None, table) for s in starts}
    assert covered == set(range(len(table.cells)))
    free = cells_union(world.cells)
    import shapely
    assert min(free.boundary.distance(shapely.Point(s)) for s in starts) >= 0.3


def test_world_numbering_follows_the_export(tables, tmp_path):
    """An exported explicit-cell world numbers its landmarks exactly as the table does."""
    world_path = tmp_path / "office.world.yaml"
    assert cli.main(["plan", str(MISSIONS / "office.yaml"), "-o", str(tmp_path / "o.json"),
                     "--export-cells", str(world_path), "-q"]) == 0
    table = gains.load(tmp_path / "o.json")
    world = sim.deformed_world(table, mission.load(world_path))
    assert world.landmarks == table.landmarks


SITL_ROOM = Path(__file__).resolve().parent / "sitl" / "room.yaml"


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    """The SITL tests' room (c_b 0.2, clearance 0.3 m), planned once."""
    path = tmp_path_factory.mktemp("room") / "room.gains.json"
    assert cli.main(["plan", str(SITL_ROOM), "-o", str(path), "-q"]) == 0
    return gains.load(path)


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    """The shipped office floor (auto cells, clearance 0.25 m), planned once."""
    path = tmp_path_factory.mktemp("office") / "office.gains.json"
    assert cli.main(["plan", str(MISSIONS / "office.yaml"), "-o", str(path), "-q"]) == 0
    return gains.load(path)


def test_a_lagging_vehicle_needs_the_lag_compensation(office):
    """A first-order velocity lag (PX4 SIH-like, 1.3 s) takes the certified field's vehicle into
    the clearance band and onto the walls of the office's narrow cells; the controller's
    compensation for that response time keeps it off the walls and out of the band in all but a
    few starts (measured at the merge: 29 of 181 starts in the band, min -0.000 m, bare; 1 of 181,
    min 0.201 m, compensated)."""
    world = sim.nominal_world(office)
    starts = sim.default_starts(world, office.params.clearance, 150, 0)
    bare = sim.simulate_many(office, world, starts, sim.SimOptions(lag_s=1.3))
    fixed = sim.simulate_many(office, world, starts,
                              sim.SimOptions(lag_s=1.3, response_time_s=1.3))
    bare_bad = sum(r.outcome != "goal" for r in bare)
    fixed_bad = sum(r.outcome != "goal" for r in fixed)
    assert bare_bad >= 10 and min(r.min_clearance_m for r in bare) < 0.05
    assert fixed_bad <= bare_bad // 5
    assert min(r.min_clearance_m for r in fixed) > 0.1


def test_lag_zero_is_the_ideal_vehicle(room):
    world = sim.nominal_world(room)
    a = sim.simulate(room, world, (3.0, 6.0), sim.SimOptions())
    b = sim.simulate(room, world, (3.0, 6.0), sim.SimOptions(lag_s=0.0, response_time_s=0.0))
    assert a.outcome == b.outcome == "goal" and np.array_equal(a.p, b.p)
    lagging = sim.simulate(room, world, (3.0, 6.0), sim.SimOptions(lag_s=0.7), record=True)
    # from rest, one period of a first-order lag reaches 1 - exp(-dt / tau) of the command
    u = np.asarray(lagging.commands[0].velocity)
    assert lagging.v[1] == pytest.approx(u * (1 - np.exp(-0.05 / 0.7)), abs=1e-12)
    assert lagging.outcome == "goal"


def test_sim_log_with_the_compensation_replays_identically(room, tmp_path):
    from lpmav.log import replay
    from lpmav.sim import simlog
    world = sim.nominal_world(room)
    options = sim.SimOptions(lag_s=1.3, response_time_s=1.3, t_max_s=20.0)
    run = sim.simulate(room, world, (3.0, 6.0), options, record=True)
    path = tmp_path / "lag.mcap"
    simlog.record_sim(path, room, world, [run], options, ["lpmav", "sim"])
    result = replay.check(replay.read(path))
    assert result.steps == len(run.commands) and result.differing_steps == 0


def test_lag_on_an_order_2_table_is_a_clear_error(tables, capsys):
    assert cli.main(["sim", str(tables["patrol"]), "--lag", "0.7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "order 1" in err[0]
