"""The onboard loop's pure parts: the final approach, the progress watchdog, the certificate
monitor (lpmav.onboard.approach, lpmav.onboard.watchdog, lpmav.onboard.monitor)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from lpmav import cli, gains, mission
from lpmav.plan import planner as plan
from lpmav.onboard.approach import FinalApproach, approach_radius, wall_distance
from lpmav.onboard.monitor import MIN_TICKS, CertificateMonitor, rigid_residual
from lpmav.onboard.watchdog import FACTOR, FLOOR_S, GOAL_REGION, StallWatch

MISSIONS = Path(__file__).resolve().parents[1] / "missions"

ROOM = {"lpmav": 1, "name": "room", "frame": "enu",
        "map": {"boundary": [[0, 0], [16, 0], [16, 12], [0, 12]],
                "obstacles": [[[6.5, 4.5], [7.5, 4.5], [7.5, 7.5], [6.5, 7.5]]],
                "cells": "auto", "max_cell_size": 6.0},
        "objective": {"goal": [11, 6]},
        "vehicle": {"order": 1, "max_speed": 1.0, "altitude": 1.5, "clearance": 0.3},
        "controller": {"c_b": 0.2, "c_v": 0.1, "w_b": 1.0, "w_l": 20.0}}


@pytest.fixture(scope="module")
def room():
    return plan.plan(mission.parse(ROOM, source="room.yaml")).table


@pytest.fixture(scope="module")
def building():
    return plan.plan(mission.load(MISSIONS / "building.yaml")).table


def _fly_approach(table, start, v0, *, bias, tau_s=1.5, kp=0.95, dt=0.05, seconds=30.0,
                  noise_m=0.0):
    """A PX4-SIH-like vehicle: the autopilot's position loop (P ``kp``) plus the feed-forward
    sets a velocity, which the vehicle follows with a first-order lag ``tau_s``; its position
    estimate drifts by ``bias`` m/s on top. Returns the track and the setpoints."""
    import random
    rng = random.Random(3)
    a = FinalApproach(table)
    goal = table.objective.point
    cell = next(iter(a.goal_cells))
    p, v = list(start), list(v0)
    track, sps = [], []
    for k in range(int(seconds / dt)):
        fix = (goal[0] - p[0] + rng.gauss(0, noise_m), goal[1] - p[1] + rng.gauss(0, noise_m))
        sp = a.step(cell, fix, dt)
        assert sp is not None, f"the approach ended at {p} after {k * dt:.1f} s"
        target = (p[0] + sp.target_rel[0], p[1] + sp.target_rel[1])
        want = [kp * (target[i] - p[i]) + sp.velocity[i] for i in range(2)]
        v = [v[i] + (want[i] - v[i]) * dt / tau_s for i in range(2)]
        p = [p[i] + (v[i] + bias[i]) * dt for i in range(2)]
        track.append((k * dt, *p))
        sps.append((sp, target))
    return track, sps


def test_approach_radius_is_half_the_way_to_the_clearance_band(room):
    # the pillar's east face is 3.5 m from the goal (11, 6): 3.5 - 0.3 clearance, halved, > 1.5
    assert wall_distance(room, (11.0, 6.0)) == pytest.approx(3.5)
    assert approach_radius(room) == pytest.approx(1.5)
    assert approach_radius(room, 5.0) == pytest.approx((3.5 - 0.3) / 2)


def test_no_approach_on_a_patrol():
    table = plan.plan(mission.load(MISSIONS / "patrol.yaml")).table
    a = FinalApproach(table)
    assert a.radius_m == 0 and a.step(0, (0.1, 0.1), 0.05) is None


def test_approach_holds_a_drifting_slow_vehicle_on_the_goal(room):
    """The case of issue 15: PX4 SIH's lag and 0.15 m/s of drift held the certified field's
    vehicle ~1 m off the goal; the approach brings it within 10 cm in 15 s, then the trim within
    3 cm."""
    goal = room.objective.point
    start = (goal[0] - 1.4, goal[1] + 0.2)
    track, sps = _fly_approach(room, start, (0.35, 0.0), bias=(0.12, -0.09), seconds=40.0)
    late = [math.hypot(x - goal[0], y - goal[1]) for t, x, y in track if t > 30.0]
    assert max(late) < 0.03, max(late)
    within = next(t for t, x, y in track if math.hypot(x - goal[0], y - goal[1]) < 0.1)
    assert within < 15.0
    # the promises: never farther from the goal than the disc the walls allow, and the
    # reference never faster than the vehicle's speed limit
    assert max(math.hypot(x - goal[0], y - goal[1]) for _, x, y in track) < 2 * 1.5
    assert max(math.hypot(*sp.velocity) for sp, _ in sps) <= room.params.u_max + 1e-9
    assert all(math.dist(target, goal) <= 1.5 + 1e-9 for _, target in sps)


@pytest.mark.parametrize("tau_s, kp", [(0.2, 1.0), (0.7, 1.0), (1.5, 0.95)],
                         ids=["mock", "ardupilot", "px4"])
def test_feed_forward_never_runs_away(room, tau_s, kp):
    """A vehicle arriving faster than the reference overshoots it; the reference catches up, but
    the feed-forward stays the reference's own speed (a catch-up in the feed-forward fed the
    vehicle's speed back: 12 m/s within 0.3 s on the mock, out through a wall)."""
    goal = room.objective.point
    track, sps = _fly_approach(room, (goal[0] - 1.0, goal[1] - 1.0), (0.6, 0.6), bias=(0, 0),
                               tau_s=tau_s, kp=kp, noise_m=0.02)
    assert max(math.hypot(*sp.velocity) for sp, _ in sps) <= 0.5 + 1e-9
    assert max(math.hypot(x - goal[0], y - goal[1]) for _, x, y in track) < 1.5
    late = [math.hypot(x - goal[0], y - goal[1]) for t, x, y in track if t > 20.0]
    assert max(late) < 0.05


def test_without_the_trim_the_drift_would_hold_it_off(room, monkeypatch):
    """The trim is what removes the offset a proportional position loop leaves."""
    from lpmav.onboard import approach
    monkeypatch.setattr(approach, "TRIM_GAIN_PER_S", 0.0)
    goal = room.objective.point
    track, _ = _fly_approach(room, (goal[0] - 1.0, goal[1]), (0.3, 0.0), bias=(0.12, -0.09),
                             seconds=40.0)
    late = [math.hypot(x - goal[0], y - goal[1]) for t, x, y in track if t > 30.0]
    assert min(late) > 0.1  # bias / kp = 0.16 m


def test_approach_ends_outside_the_goal_cells_or_the_disc(room):
    a = FinalApproach(room)
    cell = next(iter(a.goal_cells))
    other = next(c.id for c in room.cells if c.id not in a.goal_cells)
    assert a.step(cell, (1.6, 0.0), 0.05) is None  # farther than the radius: not started
    assert a.step(cell, (1.4, 0.0), 0.05) is not None and a.active
    assert a.step(cell, (1.8, 0.0), 0.05) is not None  # within the exit hysteresis
    assert a.step(cell, (2.0, 0.0), 0.05) is None and not a.active
    assert a.step(cell, (1.0, 0.0), 0.05) is not None
    assert a.step(other, (1.0, 0.0), 0.05) is None and not a.active
    assert a.step(cell, None, 0.05) is None


def test_reference_waits_for_a_lagging_vehicle_and_never_stays_behind(room):
    a = FinalApproach(room)
    cell = next(iter(a.goal_cells))
    a.step(cell, (1.2, 0.0), 0.05)
    for _ in range(40):  # the vehicle does not move: the reference goes at most LAG_M ahead
        sp = a.step(cell, (1.2, 0.0), 0.05)
    assert sp is not None and 1.2 - 0.3 - 0.05 <= sp.reference_m <= 1.2 - 0.3 + 1e-9
    sp = a.step(cell, (0.4, 0.0), 0.05)  # it overshot the reference: the reference jumps
    assert sp is not None and sp.reference_m <= 0.4 + 1e-9


def test_watchdog_fires_once_per_visit_past_the_certified_exit(room):
    w = StallWatch(room)
    cell = next(c for c in room.cells if c.margins and c.margins.exit_time_s)
    allowed = max(FACTOR * cell.margins.exit_time_s, FLOOR_S)
    assert w.update(0.0, cell.id) is None
    assert w.update(allowed - 0.1, cell.id) is None
    assert w.update(allowed - 0.05, None) is None  # lost: the clock keeps running
    stall = w.update(allowed + 0.1, cell.id)
    assert stall is not None and stall.certified and stall.cell == cell.id
    assert stall.text == (f"no progress in cell {cell.id} for {allowed + 0.1:.0f} s; certified "
                          f"exit {cell.margins.exit_time_s:.0f} s")
    assert w.update(allowed + 5.0, cell.id) is None  # once
    nxt = cell.exit.next
    assert w.update(allowed + 6.0, nxt) is None  # a new cell, a new clock
    assert w.update(allowed + 6.0 + w.allowed_s(nxt if nxt not in w.goal_cells
                                                else GOAL_REGION) + 1, nxt) is not None


def test_watchdog_counts_the_goal_cells_as_one_region(room):
    w = StallWatch(room)
    goal_cells = sorted(w.goal_cells)
    assert len(goal_cells) > 1
    limit = w.allowed_s(GOAL_REGION)
    t = 0.0
    while t < limit - 1:  # wandering from goal cell to goal cell does not reset the clock
        assert w.update(t, goal_cells[int(t) % len(goal_cells)]) is None
        t += 0.5
    stall = w.update(limit + 0.5, goal_cells[0])
    assert stall is not None and stall.cell == GOAL_REGION and not stall.certified
    assert stall.text.startswith("no progress in the goal cells for")


def test_rigid_residual_ignores_rigid_motion_and_measures_deformation():
    model = [(0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)]
    c, s = math.cos(0.4), math.sin(0.4)
    moved = [(c * x - s * y + 7.0, s * x + c * y - 2.0) for x, y in model]
    assert rigid_residual(model, moved) < 1e-9
    bent = list(moved)
    bent[2] = (bent[2][0] + 0.8, bent[2][1])
    r = rigid_residual(model, bent)
    # the fit spreads one landmark's 0.8 m over all four: at least 3/4 of it is left on it
    assert 0.8 * 0.5 < r <= 0.8


@pytest.mark.parametrize("world, warned", [
    ("building", []), ("building.walls-moved", [13, 16]),
    ("building.obstacle-rotated", [1, 4, 13, 16]), ("building.far", [1, 4, 7, 13, 16])])
def test_monitor_against_the_shipped_worlds(building, world, warned):
    """The monitor in every cell, seen from its centre in each world (the deformed worlds keep
    the cells and the landmark numbering): silent in the nominal world; in the deformed ones it
    names the cells whose landmarks moved beyond their certified margin (walls moved: the two
    cells by the moved wall), and the cells round the far world's enlarged office block."""
    w = mission.load(MISSIONS / f"{world}.yaml")
    positions, per_cell = mission.landmarks(w.cells)
    mon = CertificateMonitor(building)
    exceeded = []
    for c, ids in zip(building.cells, per_cell):
        cx = sum(positions[i][0] for i in ids) / len(ids)
        cy = sum(positions[i][1] for i in ids) / len(ids)
        fixes = {i: (positions[i][0] - cx, positions[i][1] - cy) for i in c.landmark_ids}
        for _ in range(MIN_TICKS):  # a second in the cell
            check = mon.check(c.id, fixes)
            assert check is not None and check.landmarks == len(c.landmark_ids)
            if mon.first_excess(check):
                exceeded.append(c.id)
        assert not mon.first_excess(check)  # once per cell
    assert exceeded == warned


def _fly_through(mon, cells, positions, rng, noise):
    """Each cell crossed in 2 s (40 ticks) past its centre, with noisy fixes; the cells warned."""
    exceeded, raw = [], []
    for cid, ids in cells:
        cx = sum(positions[i][0] for i in ids) / len(ids)
        cy = sum(positions[i][1] for i in ids) / len(ids)
        for k in range(40):
            px, py = cx + 0.02 * (k - 20), cy + 0.01 * (k - 20)
            fixes = {i: (positions[i][0] - px + rng.normal(0, noise),
                         positions[i][1] - py + rng.normal(0, noise)) for i in ids}
            check = mon.check(cid, fixes)
            raw.append(rigid_residual([mon.landmarks[i] for i in ids], list(fixes.values()))
                       - (check.margin_m or 0.0))
            if mon.first_excess(check):
                exceeded.append(cid)
    return exceeded, max(raw)


@pytest.mark.parametrize("noise", [0.0, 0.02, 0.05])
def test_monitor_far_world_warns_in_the_same_cells_with_fix_noise(building, noise):
    w = mission.load(MISSIONS / "building.far.yaml")
    positions, _ = mission.landmarks(w.cells)
    cells = [(c.id, c.landmark_ids) for c in building.cells]
    exceeded, _ = _fly_through(CertificateMonitor(building), cells, positions,
                               np.random.default_rng(3), noise)
    assert exceeded == [1, 4, 7, 13, 16]


@pytest.fixture(scope="module")
def sitl_room(tmp_path_factory):
    path = tmp_path_factory.mktemp("room") / "room.gains.json"
    assert cli.main(["plan", str(Path(__file__).parent / "sitl" / "room.yaml"), "-o", str(path),
                     "-q"]) == 0
    return gains.load(path)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_monitor_is_silent_on_camera_noise_and_warns_on_a_larger_pillar(sitl_room, seed):
    """The SITL room: many cells have a certified margin of 0 m, so single ticks' residuals at
    2 cm camera noise exceed it; the monitor stays silent in the nominal room and still warns
    when the pillar is 0.1 m larger on every side (tests/sitl's deformed world)."""
    rng = np.random.default_rng(seed)
    table = sitl_room
    cells = [(c.id, c.landmark_ids) for c in table.cells]
    nominal = dict(enumerate(table.landmarks))
    exceeded, raw = _fly_through(CertificateMonitor(table), cells, nominal, rng, 0.02)
    assert exceeded == [] and raw > 0  # the single ticks alone would have warned

    def grow(p):
        x, y = p
        on = 6.5 <= x <= 7.5 and 4.5 <= y <= 7.5
        return ((x - 0.1 if x == 6.5 else x + 0.1 if x == 7.5 else x) if on else x,
                (y - 0.1 if y == 4.5 else y + 0.1 if y == 7.5 else y) if on else y)
    deformed = {i: grow(p) for i, p in nominal.items()}
    touched = [cid for cid, ids in cells if any(deformed[i] != nominal[i] for i in ids)]
    exceeded, _ = _fly_through(CertificateMonitor(table), cells, deformed, rng, 0.02)
    assert exceeded and set(exceeded) <= set(touched)


# --- what a new user hit in `lpmav fly` (issue 15, item 6) ----------------------------------

@pytest.mark.parametrize("link, says", [
    ("foo:bar", "--link foo:bar: expected udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT"),
    ("udp:127.0.0.1:99999", "--link udp:127.0.0.1:99999: expected udp:HOST:PORT with a port"),
    ("tcp:localhost", "--link tcp:localhost: expected tcp:HOST:PORT")])
def test_fly_bad_link_is_one_line_exit_2(tmp_path, capsys, room, link, says):
    from lpmav import cli, gains
    table = tmp_path / "room.gains.json"
    gains.save(room, table)
    assert cli.main(["fly", str(table), "--link", link, "--no-log"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {says}"), err


def test_fly_a_mission_says_plan_it_first(capsys):
    from lpmav import cli
    path = MISSIONS / "office.yaml"
    assert cli.main(["fly", str(path), "--link", "udp:127.0.0.1:21999", "--no-log"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [(f"error: {path}: this is a mission, not a gain table: run 'lpmav plan "
                    f"{path}' first and fly the .gains.json it writes")]


def test_fly_help_names_the_default_log(capsys):
    from lpmav import cli
    from lpmav.log import recorder as log
    with pytest.raises(SystemExit):
        cli.main(["fly", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "lpmav-YYYYMMDD-HHMMSS.mcap" in text
    assert log.default_path(0).name == "lpmav-19700101-000000.mcap"


def test_streams_not_heard_are_asked_for_again_until_they_come(building):
    """A SET_MESSAGE_INTERVAL lost through a lossy relay: every STREAM_RETRY_S the loop asks
    again for each stream it has not heard for that long, and stops once the stream arrives."""
    from types import SimpleNamespace

    from lpmav.onboard import fly

    asked: list[tuple[float, int]] = []
    now = [0.0]

    class Link:
        mav = SimpleNamespace(srcSystem=255, srcComponent=190)
        on_reject = None
        url = "fake"

        def set_message_interval(self, msg_id, hz):
            asked.append((now[0], msg_id))

    f = fly.Flight(building, Link(), clock=lambda: now[0], say=lambda *_: None)
    f._streams = {"LOCAL_POSITION_NED": (32, 20.0), "ATTITUDE": (30, 20.0)}
    f._request_streams(0.0, everything=True)
    for k in range(1, 41):  # 4 s at 10 Hz; ATTITUDE comes all the time, the position never
        now[0] = k / 10
        f.tm.seen_t["ATTITUDE"] = now[0]
        if now[0] - f._streams_asked >= fly.STREAM_RETRY_S:
            f._request_streams(now[0])
    position = [t for t, m in asked if m == 32]
    assert position == pytest.approx([0.0, 2.0, 4.0])
    assert [t for t, m in asked if m == 30] == [0.0]
    f.tm.seen_t["LOCAL_POSITION_NED"] = now[0] = 5.0
    f._request_streams(6.0)
    assert len([t for t, m in asked if m == 32]) == 3  # heard 1 s ago: not asked again
