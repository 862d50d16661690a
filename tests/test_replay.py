"""``lpmav replay``: summary, --check, --csv, --plot, truncated logs, and logs of ``lpmav sim``."""
from __future__ import annotations

import csv
import dataclasses
import functools
import itertools
import json
import math
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader
from mcap.writer import Writer

from lpmav import gains, mission
from lpmav.log import recorder as log
from lpmav.plan import planner as plan
from lpmav.log import replay
from lpmav.sim import closedloop as sim
from lpmav.sim import simlog
from lpmav.onboard.control import Controller, ControllerConfig
from lpmav.errors import LogError

MISSION = {"lpmav": 1, "name": "t",
           "map": {"boundary": [[0, 0], [10, 0], [10, 8], [0, 8]],
                   "obstacles": [[[4, 3], [6, 3], [6, 5], [4, 5]]], "max_cell_size": 5},
           "objective": {"goal": [9, 7]},
           "vehicle": {"order": 1, "max_speed": 1.0, "clearance": 0.2},
           "controller": {"w_l": 5}}
T0 = 1_700_000_000_000_000_000
DT = 50_000_000
STALE = range(100, 120)  # steps with no fixes at all: 1 s
SILENT = range(110, 120)  # of which steps with no setpoint sent


@functools.cache
def table(order: int = 1) -> gains.GainTable:
    m = MISSION if order == 1 else {**MISSION, "vehicle": {"order": 2, "max_speed": 0.5,
                                                           "max_accel": 2.0, "clearance": 0.2}}
    return plan.plan(mission.parse(m, source="t.yaml")).table


@dataclasses.dataclass
class Flown:
    """What the synthetic flight did, to compare with what replay finds."""

    path: Path
    cells: list[int | None]
    positions: list[tuple[float, float]]
    sent_steps: list[int]


def fly(path: Path, steps: int = 400, *, alter: int | None = None,
        repeat_fixes: bool = False) -> Flown:
    """A real Controller on fixes from a moving point, with a 1 s blackout (hover, then silence),
    a mode change and a failsafe. ``alter``: record a wrong command at that step;
    ``repeat_fixes``: during the blackout, record the last fixes again with their growing age."""
    t = table()
    clock = [T0]
    ctl = Controller(t, 0.05)
    rec = log.Recorder(path, t, controller=ControllerConfig(), start_ns=T0, clock=lambda: clock[0],
                       metadata=log.flight_metadata(link="udp:127.0.0.1:14550", autopilot="px4",
                                                    argv=["lpmav", "fly"], start_ns=T0))
    p = (1.0, 1.0)
    flown = Flown(path, [], [], [])
    last: dict[int, tuple[float, float]] = {}
    for k in range(steps):
        clock[0] = now = T0 + k * DT
        fixes = {} if k in STALE else {i: (q[0] - p[0], q[1] - p[1])
                                       for i, q in enumerate(t.landmarks)}
        if fixes:
            rec.fixes(now, fixes, {i: 0.01 for i in fixes})
            last = fixes
        elif repeat_fixes:
            rec.fixes(now, last, {i: 0.01 + (k - STALE[0] + 1) * 0.05 for i in last})
        cmd = ctl.step(fixes)
        recorded = cmd if k != alter else dataclasses.replace(
            cmd, velocity=(cmd.velocity[0] + 1e-9, cmd.velocity[1]))
        sent = None if k in SILENT else (cmd.velocity[1], cmd.velocity[0], 0.0)
        rec.control(now, fixes, None, recorded, sent)
        rec.state(now, (p[0], p[1], 1.5), (cmd.velocity[0], cmd.velocity[1], 0.0),
                  (0.0, 0.0, 0.0), "OFFBOARD" if k < 300 else "HOLD", True)
        if k == STALE[0]:
            rec.event(now, "failsafe", "fixes stale: hovering", "warning")
        flown.cells.append(cmd.cell)
        flown.positions.append(p)
        if sent is not None:
            flown.sent_steps.append(k)
            rec.mavlink(now, "out", replay.SETPOINT_MSGID, 255, 190, bytes(65))
        p = (p[0] + cmd.velocity[0] * 0.05, p[1] + cmd.velocity[1] * 0.05)
    rec.close("pilot took over", level="warning")
    return flown


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Flown:
    return fly(tmp_path_factory.mktemp("flight") / "f.mcap")


def test_check_passes_on_a_recorded_flight(flown: Flown) -> None:
    result = replay.check(replay.read(flown.path))
    assert result.ok and result.steps == 400 and result.largest_difference == 0.0
    assert replay.format_check(result) == "check: 400 steps re-run: every command identical"


def test_check_fails_on_altered_commands(tmp_path: Path) -> None:
    """One step's velocity off by 1e-9: not identical, the first mismatch and the difference."""
    path = fly(tmp_path / "a.mcap", steps=60, alter=42).path
    result = replay.check(replay.read(path))
    assert not result.ok and result.differing_steps == 1
    assert result.first is not None and (result.first.step, result.first.field) == (42, "velocity")
    assert math.isclose(result.largest_difference, 1e-9, rel_tol=1e-3)
    text = replay.format_check(result)
    assert "1 of 60 steps differ" in text and "step 42" in text
    assert replay.report(path, check_commands=True)[1] == 1


def test_check_fails_on_a_rewritten_file(flown: Flown, tmp_path: Path) -> None:
    """Edit a recorded cell in the file itself (an independent writer): check reports it."""
    out = tmp_path / "edited.mcap"
    with open(flown.path, "rb") as f, open(out, "wb") as g:
        w = Writer(g)
        w.start()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        reader = NonSeekingReader(f)
        for schema, channel, m in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = w.register_schema(schema.name, schema.encoding,
                                                           schema.data)
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding,
                    schemas[schema.id] if schema is not None else 0)
            data = m.data
            if channel.topic == log.TOPIC_CONTROL:
                d = json.loads(data)
                if d["step"] == 7:
                    d["command"]["cell"] = 99
                    data = json.dumps(d).encode()
            w.add_message(channels[channel.id], m.log_time, data, m.publish_time)
        with open(flown.path, "rb") as f2:
            for a in NonSeekingReader(f2).iter_attachments():
                w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        with open(flown.path, "rb") as f3:
            for md in NonSeekingReader(f3).iter_metadata():
                w.add_metadata(md.name, md.metadata)
        w.finish()
    result = replay.check(replay.read(out))
    assert not result.ok and result.first is not None
    assert (result.first.step, result.first.field, result.first.recorded) == (7, "cell", 99)
    assert "cell differs" in replay.format_check(result)


def test_summary_of_a_flight(flown: Flown) -> None:
    flight = replay.read(flown.path)
    s = replay.summarize(flight)
    assert not s.truncated and s.outcome == "pilot took over" and s.kind == "fly"
    (r,) = s.runs
    assert r.steps == 400
    assert math.isclose(r.duration_s, 399 * 0.05)
    expected = sum(math.dist(a, b) for a, b in zip(flown.positions, flown.positions[1:]))
    assert math.isclose(r.distance_m, expected)
    order = [c for k, c in enumerate(flown.cells) if k == 0 or c != flown.cells[k - 1]]
    assert [v.cell for v in r.cells] == order
    assert math.isclose(sum(v.duration_s for v in r.cells), 399 * 0.05)
    assert r.setpoints == len(flown.sent_steps)
    assert math.isclose(r.worst_setpoint_gap_s, (SILENT[-1] + 1 - SILENT[0] + 1) * 0.05)
    assert math.isclose(r.worst_gap_at_s, (SILENT[0] - 1) * 0.05)
    assert 19 < r.setpoint_rate_hz < 20
    assert r.wire_setpoints == r.setpoints and r.wire_worst_gap_s == r.worst_setpoint_gap_s
    assert r.stale_steps == len(STALE) and r.stale_stretches == 1
    assert r.failsafes == ((STALE[0] * 0.05, "fixes stale: hovering"),)
    held = flown.cells[STALE[0]]
    assert held is not None
    dropped = {d.landmark for d in r.dropouts}
    assert dropped == replay._needed(flight.table)[held]
    assert all(math.isclose(d.duration_s, (len(STALE) + 1) * 0.05) for d in r.dropouts)
    assert math.isclose(r.min_clearance_m, _clearance(flight.table, flown.positions))
    text = replay.format_summary(s)
    for part in ("ended: pilot took over", "px4 over udp:127.0.0.1:14550", "failsafes: 5.0 s",
                 "fix dropouts:", "stale steps 20", "worst gap 0.550 s", "cells: "):
        assert part in text, part
    modes = [e.text for e in flight.events if e.kind == "mode"]
    assert modes == ["OFFBOARD", "OFFBOARD -> HOLD"]


def test_dropouts_from_fixes_recorded_again_with_their_age(tmp_path: Path) -> None:
    """A loop that records the latest fix of each landmark every step, with its age."""
    path = fly(tmp_path / "r.mcap", steps=140, repeat_fixes=True).path
    flight = replay.read(path)
    (r,) = replay.summarize(flight).runs
    assert r.dropouts and all(math.isclose(d.duration_s, (len(STALE) + 1) * 0.05)
                              for d in r.dropouts)


def _clearance(t: gains.GainTable, points: list[tuple[float, float]]) -> float:
    """Distance to the nearest wall face (faces without a neighbour), by hand."""
    walls = [(c.vertices[k], c.vertices[(k + 1) % len(c.vertices)])
             for c in t.cells for k in range(len(c.vertices)) if k not in dict(c.neighbors)]

    def dist(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        ab = (b[0] - a[0], b[1] - a[1])
        s = max(0.0, min(1.0, ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) /
                         (ab[0] ** 2 + ab[1] ** 2)))
        return math.dist(p, (a[0] + s * ab[0], a[1] + s * ab[1]))

    return min(dist(p, a, b) for p in points for a, b in walls)


def test_truncated_logs_read_and_check(flown: Flown, tmp_path: Path) -> None:
    """A log cut anywhere after its first chunk reads as truncated; its steps still check."""
    data = flown.path.read_bytes()
    previous = -1
    for fraction in (0.3, 0.55, 0.8, 0.97):
        cut = tmp_path / f"cut{fraction}.mcap"
        cut.write_bytes(data[:int(len(data) * fraction)])
        flight = replay.read(cut)
        assert flight.truncated and len(flight.controls) > previous
        previous = len(flight.controls)
        assert replay.check(flight).ok
        assert "TRUNCATED" in replay.format_summary(replay.summarize(flight))


def test_progress_is_reported(flown: Flown) -> None:
    calls: list[tuple[int, int]] = []
    replay.read(flown.path, progress=lambda done, total: calls.append((done, total)))
    size = flown.path.stat().st_size
    assert calls and calls[-1] == (size, size)
    assert all(a <= b for (a, _), (b, _) in itertools.pairwise(calls))


def test_csv_has_one_row_per_step_with_the_latest_state(flown: Flown, tmp_path: Path) -> None:
    out = tmp_path / "f.csv"
    assert replay.write_csv(replay.read(flown.path), out) == 400
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(replay.CSV_COLUMNS) and len(rows) == 400
    assert [r["cell"] for r in rows] == ["" if c is None else str(c) for c in flown.cells]
    assert float(rows[5]["east_m"]) == pytest.approx(flown.positions[5][0], rel=1e-5)
    assert float(rows[5]["north_m"]) == pytest.approx(flown.positions[5][1], rel=1e-5)
    assert float(rows[5]["t_s"]) == pytest.approx(0.25)
    assert rows[STALE[0]]["status"] == "stale" and rows[SILENT[0]]["sent_v_north_m_s"] == ""


def test_csv_names_units_and_keeps_east_before_north(flown: Flown, tmp_path: Path) -> None:
    """Every numeric column carries its unit; the setpoint sent (NED on the wire) comes out as
    east, north, up like every other vector; numbers have at most 6 significant digits."""
    out = tmp_path / "f.csv"
    replay.write_csv(replay.read(flown.path), out)
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    header = list(rows[0])
    unitless = {"run", "step", "cell", "status", "fixes", "mode", "armed"}
    assert all(c in unitless or c.endswith(("_m", "_m_s", "_m_s2", "_deg", "_s")) for c in header)
    for a, b in (("east", "north"), ("north", "up")):  # every vector in one order
        for i, name in enumerate(header):
            if a in name and name.replace(a, b) in header:
                assert i < header.index(name.replace(a, b)), name
    r = rows[5]
    # fly() sends (v_north, v_east, v_down) = (cmd north, cmd east, 0)
    assert r["sent_v_east_m_s"] == r["cmd_v_east_m_s"] and r["sent_v_north_m_s"] == r["cmd_v_north_m_s"]
    assert float(r["sent_v_up_m_s"]) == 0.0
    numbers = [v for row in rows for k, v in row.items() if k not in unitless and v]
    digits = [len(v.lstrip("-").split("e")[0].replace(".", "").lstrip("0")) for v in numbers]
    assert numbers and max(digits) <= 6
    assert float(r["heading_deg"]) == pytest.approx(90.0)  # FLU yaw 0 = facing east


def test_csv_of_an_order_2_flight_gives_u_in_m_s2(tmp_path: Path) -> None:
    t = table(2)
    rec = log.Recorder(tmp_path / "o2.mcap", t, controller=ControllerConfig(), start_ns=T0,
                       clock=lambda: T0, metadata={})
    ctl = Controller(t, 0.05)
    p = (1.0, 1.0)
    cmd = ctl.step({i: (q[0] - p[0], q[1] - p[1]) for i, q in enumerate(t.landmarks)}, (0.0, 0.0))
    rec.control(T0, {}, (0.0, 0.0), cmd, None)
    rec.close("done")
    out = tmp_path / "o2.csv"
    assert replay.write_csv(replay.read(tmp_path / "o2.mcap"), out) == 1
    header = out.read_text().splitlines()[0].split(",")
    assert header == list(replay.CSV_COLUMNS_ORDER2) and "u_east_m_s2" in header


def test_plot_writes_a_png(flown: Flown, tmp_path: Path) -> None:
    out = tmp_path / "f.png"
    from lpmav.plot import flight_figure

    def figure(flight: replay.FlightLog, summary: replay.Summary) -> str:
        flight_figure(flight, out, summary)
        return f"wrote {out}"
    text, status = replay.report(flown.path, figure=figure, csv_path=tmp_path / "f.csv")
    assert status == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "wrote" in text


@pytest.mark.parametrize("order", [1, 2])
def test_sim_log_round_trips_and_checks(order: int, tmp_path: Path) -> None:
    """``lpmav sim --log``: every run recorded, summarised per run, and --check identical."""
    t = table(order)
    world = sim.nominal_world(t)
    starts = sim.default_starts(world, t.params.clearance)[:3]
    options = sim.SimOptions(t_max_s=60.0, noise_m=0.01, seed=3)
    runs = sim.simulate_many(t, world, starts, options)  # without record: re-simulated
    path = tmp_path / "sim.mcap"
    counts = simlog.record_sim(path, t, world, runs, options, ["lpmav", "sim", "t.gains.json"])
    steps = sum(len(r.t) - 1 for r in runs)
    assert counts[log.TOPIC_CONTROL] == steps
    assert counts[log.TOPIC_STATE] == sum(len(r.t) for r in runs)
    flight = replay.read(path)
    assert flight.kind == "sim" and not flight.truncated
    assert flight.world_cells == world.cells
    s = replay.summarize(flight)
    assert [r.outcome for r in s.runs] == [r.outcome for r in runs]
    for got, run in zip(s.runs, runs):
        assert got.start == run.start
        assert math.isclose(got.duration_s, float(run.t[-1]))
        # the judge also measures the chords between samples: at most one step closer
        assert run.min_clearance_m - 1e-9 <= got.min_clearance_m <= run.min_clearance_m + 0.05
    result = replay.check(flight)
    assert result.ok and result.steps == steps
    assert f"{len(runs)} runs" in replay.format_summary(s)


def test_check_rebuilds_the_settings_the_runs_flew_with(tmp_path: Path) -> None:
    """Every setting of the simulated Controller is in the log, and --check flies with them: a
    goal tolerance and lag compensation other than the defaults still check identical."""
    t = table(1)
    world = sim.nominal_world(t)
    starts = sim.default_starts(world, t.params.clearance)[:2]
    options = sim.SimOptions(period_s=0.04, t_max_s=40.0, goal_tolerance_m=0.3,
                             response_time_s=0.6, lag_s=0.6)
    runs = sim.simulate_many(t, world, starts, options)
    path = tmp_path / "sim.mcap"
    simlog.record_sim(path, t, world, runs, options, ["lpmav", "sim", "t.gains.json"])
    flight = replay.read(path)
    assert replay.controller_config(flight) == options.controller_config()
    result = replay.check(flight)
    assert result.ok and result.steps == sum(len(r.t) - 1 for r in runs)


def test_not_a_log(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an MCAP file at all")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    other = tmp_path / "other.mcap"
    with open(other, "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    cases = [(junk, "junk.mcap: not an MCAP file"), (empty, "empty.mcap: not an MCAP file"),
             (tmp_path / "missing.mcap", "missing.mcap: No such file or directory"),
             (other, "other.mcap: not an lpmav log: no 'lpmav' metadata record")]
    for path, message in cases:
        with pytest.raises(LogError) as e:
            replay.read(path)
        assert str(e.value).startswith(message) and e.value.exit_status == 2


def test_csv_gives_the_final_approach_target_east_north_up(tmp_path: Path) -> None:
    """A setpoint with a position target (NED on the wire) comes out as target_east/north/up."""
    t = table()
    rec = log.Recorder(tmp_path / "a.mcap", t, controller=ControllerConfig(), start_ns=T0,
                       clock=lambda: T0,
                       metadata={})
    cmd = Controller(t, 0.05).step({i: (q[0] - 1.0, q[1] - 1.0) for i, q in enumerate(t.landmarks)})
    rec.control(T0, {}, None, cmd, (0.1, 0.2, 0.0), target=(3.0, 4.0, -1.5))
    rec.control(T0 + DT, {}, None, cmd, (0.1, 0.2, 0.0))
    rec.close("done")
    out = tmp_path / "a.csv"
    replay.write_csv(replay.read(tmp_path / "a.mcap"), out)
    with open(out, newline="") as f:
        first, second = list(csv.DictReader(f))
    assert (first["target_east_m"], first["target_north_m"], first["target_up_m"]) == \
        ("4", "3", "1.5")
    assert (first["sent_v_east_m_s"], first["sent_v_north_m_s"]) == ("0.2", "0.1")
    assert second["target_east_m"] == ""
