"""End to end: ``lpmav fly`` against the mock autopilot, judged from the mock's ``--truth``.

Each test flies with ``sitl_mock.harness.Launcher`` (lpmav and the mock as subprocesses, bounded
waits) and judges the flight from the truth file, not from what lpmav believes: every airborne
point inside the world's free space (the union of its cells, to 1e-6 m; walls are judged, not the
clearance band, which a velocity-tracking lag may enter), and where and how the flight ended.
lpmav's output is used only for what it must report. Timing: the harness's docstring (scenarios
about lpmav's wall-clock timeouts fly at ``SLOW`` speedup, the others at ``FAST``).
"""
from __future__ import annotations

import re
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from lpmav import cli
from lpmav.log import replay
from lpmav.mission import PatrolCells
from sitl_mock.harness import (GOAL_M, MISSIONS, SLOW, STILL_M_S, Flight, Launcher,
                               goal_distance, still_after)
from sitl_mock.judge import laps, min_clearance, stop

#: building entrances (mission.md, building.yaml)
ENTRANCES = ((1.5, 1.5), (1.5, 14.5), (12.0, 1.5))


def assert_goal_reached(flight: Flight, *, landed: bool = False) -> None:
    """Exit 0 on "goal reached", and the truth agrees: no wall touched, at the goal, still, and
    holding in the air (or, ``landed``, on the floor, after descending on the final approach's
    position target: the autopilot's LAND began below 0.5 m)."""
    assert flight.status == 0, flight.out
    assert "done: goal reached" in flight.out
    min_clearance(flight.truth, flight.world)
    assert goal_distance(flight.truth, flight.world) < GOAL_M, flight.summary()
    assert flight.truth.speed[-1] < STILL_M_S, flight.summary()
    if landed:
        assert flight.lines[-1].startswith("done: goal reached; landed")
        assert flight.truth.up[-1] == 0.0 and flight.truth.mode[-1] == "LAND"
        assert "land: descending on the position target at the goal" in flight.out, flight.out
        k = flight.truth.mode.index("LAND")
        assert flight.truth.up[k] < 0.5, f"LAND began at {flight.truth.up[k]:.2f} m"
    else:
        assert flight.truth.up[-1] > 1.0, "still airborne, holding"
    print(flight.summary())


# --- nominal flights ----------------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("at", ENTRANCES, ids=("south-west", "north-west", "south"))
def test_building_from_each_entrance(launch: Launcher, tables: dict[str, Path],
                                     at: tuple[float, float]) -> None:
    """ArduPilot flies the building from each of its three entrances to the exit point."""
    flight = launch(MISSIONS / "building.yaml", tables["building"], at=at).finish(timeout=60)
    assert_goal_reached(flight)
    assert flight.truth.mode[-1] == "LOITER"


@pytest.fixture(scope="module")
def px4_flight(tables: dict[str, Path], tmp_path_factory: pytest.TempPathFactory
               ) -> Iterator[Flight]:
    """The building flown by PX4 from the north-west entrance, with a flight log."""
    launcher = Launcher(tmp_path_factory.mktemp("px4"))
    try:
        yield launcher(MISSIONS / "building.yaml", tables["building"], flavor="px4",
                       at=ENTRANCES[1], log=True).finish(timeout=60)
    finally:
        launcher.close()


@pytest.mark.e2e
def test_building_px4(px4_flight: Flight) -> None:
    """PX4 (OFFBOARD) flies the building to the exit point and holds there in Hold."""
    assert_goal_reached(px4_flight)
    assert px4_flight.truth.mode[-1] == "LOITER"   # the mock's name of PX4 Hold


@pytest.mark.e2e
def test_flight_log_replays_identically(px4_flight: Flight,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """``lpmav replay LOG --check``: the logged commands are what the controller computes."""
    assert px4_flight.log is not None and px4_flight.log.stat().st_size > 0
    assert cli.main(["replay", str(px4_flight.log), "--check"]) == 0
    print(capsys.readouterr().out)


@pytest.mark.e2e
def test_deformed_world_with_the_original_gains(launch: Launcher, tables: dict[str, Path]) -> None:
    """The mock flies in the building with its office block rotated 10 degrees; lpmav flies the
    gains of the original building."""
    flight = launch(MISSIONS / "building.obstacle-rotated.yaml", tables["building"],
                    at=ENTRANCES[2]).finish(timeout=60)
    assert_goal_reached(flight)


@pytest.mark.e2e
@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_patrol_lap(launch: Launcher, tables: dict[str, Path], flavor: str) -> None:
    """Order 2 (acceleration setpoints): the patrol completes a lap of its cycle round the
    central obstacle."""
    world = MISSIONS / "patrol.yaml"
    flight = launch(world, tables["patrol"], flavor=flavor, at=(2.0, 2.0),
                    fly=("--laps", "1")).finish(timeout=60)
    assert flight.status == 0, flight.out
    assert "done: completed 1 lap(s)" in flight.out
    min_clearance(flight.truth, flight.world)
    objective = flight.world.objective
    assert isinstance(objective, PatrolCells)
    air = flight.truth.up > 1e-3
    assert laps(flight.truth.cell[air].tolist(), objective.cells) >= 1
    assert flight.truth.mode[-1] == "LOITER" and flight.truth.speed[-1] < 0.1
    print(flight.summary())


# --- faults ----------------------------------------------------------------------------------

@pytest.mark.e2e
def test_packet_loss(launch: Launcher, tables: dict[str, Path]) -> None:
    """20 % of the packets lost each way (commands and acks too): the goal is still reached
    safely, and the vehicle lands there (--on-goal land)."""
    flight = launch(MISSIONS / "building.yaml", tables["building"], mock=("--loss", "0.2"),
                    fly=("--on-goal", "land")).finish(timeout=90)
    assert_goal_reached(flight, landed=True)


@pytest.mark.e2e
def test_lossy_link_lives_on_every_message(launch: Launcher, tables: dict[str, Path]) -> None:
    """35 % loss each way in real time (--speedup 1): the autopilot's 1 Hz heartbeats are lost
    three in a row about every 25 s, which ended such flights as "heartbeat lost" while
    telemetry kept coming at 20 Hz; the link is judged by every message, so the flight goes on."""
    flight = launch(MISSIONS / "building.yaml", tables["building"], at=ENTRANCES[2], speedup=1,
                    mock=("--loss", "0.35"), fly=("--on-goal", "land")).finish(timeout=120)
    assert "link lost" not in flight.out, flight.out
    assert_goal_reached(flight, landed=True)


@pytest.mark.e2e
def test_autopilot_killed_mid_flight(launch: Launcher, tables: dict[str, Path]) -> None:
    """The autopilot dies in flight: lpmav aborts on the silent link, asks for LOITER saying so
    at every try (it was silent for 31 s), then says why it failed (nothing heard), quoting no
    STATUSTEXT from before ("Takeoff to 1.5 m"); the warning is in the log's events."""
    run = launch(MISSIONS / "building.yaml", tables["building"], log=True)
    run.wait_line(r"^cell: cell \d+ \(from", timeout=40)
    stop(run.mock)
    t_kill = time.monotonic()
    status = run.fly.wait(timeout=60)
    lines = run._drain()
    out = "\n".join(lines)
    assert status == 1, out
    assert re.search(r"link lost: nothing from the autopilot for 3\.\d s: abort", out), out
    asks = [ln for ln in lines if ln.startswith("asking for LOITER again")]
    assert len(asks) == 9 and all("nothing heard for" in ln for ln in asks), out
    recovery = [ln for ln in lines if "recovery incomplete" in ln]
    assert recovery and "nothing heard from the autopilot" in recovery[0], out
    assert "Takeoff" not in recovery[0] and time.monotonic() - t_kill < 45
    assert run.log is not None
    events = [e for e in replay.read(run.log).events if e.kind == "recovery"]
    assert events and events[0].level == "warning" and "LOITER" in events[0].text


STUCK_ROOM = """lpmav: 1
name: stuck
frame: enu
map:
  boundary: [[0, 0], [16, 0], [16, 12], [0, 12]]
  obstacles:
    - [[7, 5], [8, 5], [8, 7], [7, 7]]
  cells: auto
objective:
  goal: [11, 6]
vehicle: {order: 1, max_speed: 1.0, altitude: 1.5, clearance: 0.3}
controller: {c_b: 0.2, c_v: 0.1}
"""


def _stuck_table(tmp_path: Path) -> tuple[Path, Path, tuple[float, float], int]:
    """A cell whose gains make no progress (the planner's progress floor never writes one, so the
    table is edited: the start cell's K1 zeroed, its S_l 0, as a vehicle that cannot follow its
    field would look): (gains, world, start, the cell's id)."""
    import json

    from lpmav import gains as gains_mod
    from lpmav.onboard.control import Controller

    mission_path = tmp_path / "stuck.yaml"
    mission_path.write_text(STUCK_ROOM, encoding="utf-8")
    gains_path, world = tmp_path / "stuck.gains.json", tmp_path / "stuck.world.yaml"
    assert cli.main(["plan", str(mission_path), "-o", str(gains_path),
                     "--export-cells", str(world)]) == 0
    start = (3.0, 1.0)
    table = gains_mod.load(gains_path)
    ids = Controller(table, period_s=0.05).step(
        {i: (x - start[0], y - start[1]) for i, (x, y) in enumerate(table.landmarks)}).cell
    assert ids is not None
    data = json.loads(gains_path.read_text(encoding="utf-8"))
    cell = data["cells"][ids]
    cell["K1"] = [[0.0] * len(row) for row in cell["K1"]]
    cell["slack"]["S_l"] = 0.0
    if cell.get("margins"):
        cell["margins"]["exit_time_s"] = None
    gains_path.write_text(json.dumps(data), encoding="utf-8")
    return gains_path, world, start, ids


@pytest.mark.e2e
def test_watchdog_holds_then_aborts_in_a_cell_without_progress(launch: Launcher,
                                                               tmp_path: Path) -> None:
    """The vehicle stays inside a cell without progress (``_stuck_table``); past max(2 x the
    cell's expected exit, 15 s) the watchdog says so, holds position for --stall-patience, then
    aborts to LOITER (exit 1), a stall event in the log."""
    gains_path, world, start, ids = _stuck_table(tmp_path)
    run = launch(world, gains_path, at=start, log=True, fly=("--stall-patience", "3"))
    flight = run.finish(timeout=90)
    assert flight.status == 1, flight.out
    stall = re.search(rf"^stall: no progress in cell {ids} for (\d+) s; expected exit \(no "
                      r"certified time\) (\d+) s: holding; abort in 3 s$", flight.out, re.MULTILINE)
    assert stall and int(stall.group(1)) >= max(2 * int(stall.group(2)), 15), flight.out
    assert flight.lines[-1].startswith(f"aborted: no progress in cell {ids}"), flight.out
    assert flight.truth.mode[-1] == "LOITER"
    assert flight.log is not None
    events = [e for e in replay.read(flight.log).events if e.kind == "stall"]
    assert len(events) == 1 and events[0].level == "warning"
    min_clearance(flight.truth, flight.world)


@pytest.mark.e2e
def test_watchdog_on_stall_land_lands_without_on_abort_land(launch: Launcher,
                                                            tmp_path: Path) -> None:
    """``--on-stall land`` alone (``--on-abort`` left at its default, hold): the stall is said and
    recorded, and the vehicle lands (the mock's truth: LAND, down on the ground), exit 1."""
    gains_path, world, start, ids = _stuck_table(tmp_path)
    run = launch(world, gains_path, at=start, log=True, fly=("--on-stall", "land"))
    flight = run.finish(timeout=90)
    assert flight.status == 1, flight.out
    assert re.search(rf"^stall: no progress in cell {ids} for \d+ s; expected exit \(no "
                     r"certified time\) \d+ s: landing \(--on-stall land\)$", flight.out,
                     re.MULTILINE), flight.out
    assert re.search(r"^land: landing$", flight.out, re.MULTILINE), flight.out
    assert flight.lines[-1].startswith(f"aborted: no progress in cell {ids}"), flight.out
    assert "LAND" in set(flight.truth.mode), set(flight.truth.mode)
    assert flight.truth.up[-1] < 0.05, f"not landed: {flight.summary()}"
    assert flight.log is not None
    events = [e for e in replay.read(flight.log).events if e.kind == "stall"]
    assert len(events) == 1 and events[0].level == "warning"
    min_clearance(flight.truth, flight.world)


@pytest.mark.e2e
def test_latency(launch: Launcher, tables: dict[str, Path]) -> None:
    """100 ms of latency each way (wall clock, so 0.4 s of vehicle time at --speedup 4): the
    goal is still reached safely."""
    flight = launch(MISSIONS / "building.yaml", tables["building"],
                    mock=("--latency", "100")).finish(timeout=90)
    assert_goal_reached(flight)


@pytest.mark.e2e
def test_fix_blackout_hovers_then_resumes(launch: Launcher, tables: dict[str, Path]) -> None:
    """A 2 s blackout of the camera: lpmav hovers on stale fixes, the vehicle holds still, then
    lpmav resumes and reaches the goal."""
    t0, wall_s = 2.0, 2.0
    run = launch(MISSIONS / "building.yaml", tables["building"], speedup=SLOW,
                 mock=("--fix-blackout", f"{t0:g},{wall_s * SLOW:g}"),
                 fly=("--lost-timeout", "4"))
    flight = run.finish(timeout=60)
    assert_goal_reached(flight)
    hover = re.search(r"fixes (stale|lost): hovering", flight.out)
    resume = re.search(r"fixes back after ([0-9.]+) s: resuming", flight.out)
    assert hover and resume and hover.start() < resume.start(), flight.out
    assert 1.0 < float(resume.group(1)) < wall_s + 0.5
    truth = flight.truth
    start = truth.takeoff_t + t0
    end = start + wall_s * SLOW
    # lpmav notices after its 0.3 s fix timeout (0.6 s of vehicle time), the vehicle then brakes
    held = truth.between(start + 2.0, end)
    assert truth.speed[truth.between(start - 1.0, start)].max() > 0.3, "moving before"
    assert truth.speed[held].max() < STILL_M_S, "holds still during the blackout"
    assert truth.speed[truth.between(end, end + 4.0)].max() > 0.2, "resumes after it"
    print(f"blackout: still (< {STILL_M_S} m/s) {still_after(truth, start):.2f} s (vehicle) "
          f"after it began; max speed in its last {wall_s * SLOW - 2.0:g} s "
          f"{truth.speed[held].max():.4f} m/s; lpmav resumed after {resume.group(1)} s")


@pytest.mark.e2e
def test_link_cut_stops_the_vehicle_and_aborts(launch: Launcher, tables: dict[str, Path]) -> None:
    """A 5 s link cut: ArduPilot stops by GUID_TIMEOUT (3 s after the last setpoint), lpmav
    aborts when nothing has come from the autopilot for --link-timeout (3 s) and, once the link
    is back, leaves the vehicle in LOITER."""
    t0, wall_s = 2.0, 5.0
    run = launch(MISSIONS / "building.yaml", tables["building"], speedup=SLOW,
                 mock=("--link-cut", f"{t0:g},{wall_s * SLOW:g}"))
    flight = run.finish(timeout=60)
    assert flight.status == 1, flight.out
    assert re.search(r"link lost: nothing from the autopilot for [0-9.]+ s: abort", flight.out), \
        flight.out
    assert flight.lines[-1].startswith("aborted: link lost")
    print(flight.summary())
    truth = flight.truth
    cut = truth.takeoff_t + t0
    min_clearance(truth, flight.world)
    assert truth.speed[truth.between(cut + 2.5, cut + 2.9)].min() > 0.3, "flies its last setpoint"
    assert truth.speed[truth.between(cut + 3.0 + 1.0, cut + wall_s * SLOW)].max() < 0.02
    print(f"link cut: still (< {STILL_M_S} m/s) {still_after(truth, cut):.2f} s (vehicle) after "
          "it began")
    assert set(truth.mode[int(np.searchsorted(truth.t, cut)):]) <= {"GUIDED", "LOITER"}
    assert truth.mode[-1] == "LOITER" and truth.armed[-1] and truth.up[-1] > 1.0


@pytest.mark.e2e
@pytest.mark.parametrize("flavor, mode", [("ardupilot", "LOITER"), ("px4", "POSCTL")])
def test_pilot_takes_over(launch: Launcher, tables: dict[str, Path], flavor: str,
                          mode: str) -> None:
    """The pilot flips the mode switch mid-flight: lpmav stops sending, says so, exits 1, and the
    vehicle stays in the pilot's mode."""
    t0 = 3.0 if flavor == "ardupilot" else 5.0   # PX4 climbs on the setpoint stream: slower
    flight = launch(MISSIONS / "building.yaml", tables["building"], flavor=flavor,
                    mock=("--pilot-mode", f"{t0:g},{mode}")).finish(timeout=60)
    assert flight.status == 1, flight.out
    assert f"pilot took over (mode {mode})" in flight.out
    print(flight.summary())
    truth = flight.truth
    min_clearance(truth, flight.world)
    switch = truth.takeoff_t + t0
    assert truth.speed[truth.between(switch - 0.3, switch)].min() > 0.2, "switched mid-flight"
    assert truth.modes_from(switch + 0.02) == {mode}
    assert truth.speed[-1] < STILL_M_S and truth.armed[-1] and truth.up[-1] > 1.0


@pytest.mark.e2e
@pytest.mark.parametrize("flavor, why", [("ardupilot", "PreArm: Hardware safety switch"),
                                         ("px4", "Preflight Fail: Press safety button first")],
                         ids=("ardupilot", "px4"))
def test_arming_denied(launch: Launcher, tables: dict[str, Path], flavor: str, why: str) -> None:
    """The autopilot refuses to arm: lpmav gives up after --arm-timeout with the reason, exit 1;
    the refusal, retried every second, is said once (PX4 repeated one line 31 times)."""
    flight = launch(MISSIONS / "building.yaml", tables["building"], flavor=flavor,
                    mock=("--deny-arm",), fly=("--arm-timeout", "4")).finish(timeout=30,
                                                                           settle_s=0.1)
    assert flight.status == 1, flight.out
    assert flight.lines[-1].startswith("aborted: arming refused") and why in flight.lines[-1]
    said = [ln for ln in flight.lines if ln.startswith("arming: arming refused")]
    assert len(said) == 1 and why in said[0] and "retrying every second" in said[0], flight.out
    assert re.search(r"arming refused [3-9] times in 4 s", flight.lines[-1]), flight.lines[-1]
    assert not flight.truth.armed.any() and not flight.truth.up.any()
    print(flight.summary())


@pytest.mark.e2e
@pytest.mark.parametrize("flavor", ["ardupilot", "px4"])
def test_sigterm_hovers_and_holds(launch: Launcher, tables: dict[str, Path], flavor: str) -> None:
    """SIGTERM mid-flight ends like Ctrl-C: hover, switch to the holding mode, exit 0."""
    run = launch(MISSIONS / "building.yaml", tables["building"], flavor=flavor)
    run.wait_line(r"^airborne:", timeout=30)
    time.sleep(1.0)
    run.fly.send_signal(signal.SIGTERM)
    flight = run.finish(timeout=60)
    assert flight.status == 0, flight.out
    assert "stopped by operator" in flight.lines[-1]
    print(flight.summary())
    truth = flight.truth
    min_clearance(truth, flight.world)
    assert goal_distance(truth, flight.world) > 1.0, "stopped on the way"
    assert truth.mode[-1] == "LOITER" and truth.speed[-1] < STILL_M_S
    assert truth.armed[-1] and truth.up[-1] > 1.0
