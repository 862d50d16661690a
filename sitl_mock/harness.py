"""Flights of ``lpmav fly`` against the mock, and the fault matrix: shared by ``tests/e2e`` and
``tools/`` (``fault_matrix.py``), which never import each other.

Beside the mock, like ``judge``: the mock itself (``python -m sitl_mock``) never imports this
module. It starts ``python -m lpmav fly GAINS`` (listening on a free loopback UDP port) and
``python -m sitl_mock WORLD`` (sending to it) as subprocesses (``Launcher``), waits for lpmav to
exit (bounded), lets the vehicle settle, stops the mock and keeps the truth (``Flight``). Run from a
checkout: the missions are the repository's (``MISSIONS``).

Clocks: lpmav measures its timeouts on the wall clock (fix age 0.3 s, heartbeat 3 s, lost fixes
``--lost-timeout``), while the mock's vehicle runs ``--speedup`` K times faster. Scenarios whose
point is one of lpmav's timeouts are sized in wall seconds and given to the mock as K times as many
vehicle seconds, at K = ``SLOW``; the others fly at ``FAST``. The fault starts are vehicle seconds
since takeoff (``sitl_mock/faults.py``).

The fault matrix (``SCENARIOS``): each row is a named fault (the mock's options), the end it must
have (``Expect``: the goal reached, a hover then the goal, or an abort with its reason and exit
status), and how it is judged (``measure``, then ``judge``), from outside lpmav where that is
possible:

- **free space**: every airborne point of the mock's ``--truth`` lies in the world's cells, to
  1e-6 m (``judge.min_clearance``);
- **no stale command**: from the MCAP log lpmav writes, every setpoint was computed from fixes no
  older than the fix timeout, by the loop's own ages (``/lpmav/fixes``) and by the wire: each fix a
  step used is matched to the ``LANDING_TARGET`` frame it was decoded from (``/lpmav/mavlink/in``),
  and that frame's arrival must lie within the timeout (plus the tick's own work) before the step;
  a step without fresh fixes must have commanded a hover;
- **the documented end**: exit status, last line, and what the truth shows (at the goal and still,
  or stopped and holding, or, after a reboot, never armed again).
"""
from __future__ import annotations

import base64
import json
import math
import os
import queue
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from pymavlink.dialects.v20 import common as mavlink2  # MAVLink 2: set by sitl_mock/__init__

from lpmav.log import replay
from lpmav.mission import Goal, Mission, load
from .judge import Truth, free_udp_port, laps, load_truth, min_clearance, stop
from .motion import PRESETS

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
FAST, SLOW = 4.0, 2.0
#: the building's "near" start (building.yaml): cell 3, two cells before the goal cell
NEAR = (14.0, 2.5)
#: the mock ends itself after this many wall seconds, whatever happens to the test
MOCK_WALL_S = 150
#: goal judged from the truth: within this distance (m) of the world's goal vertex, this slow (m/s)
GOAL_M, STILL_M_S = 0.3, 0.05


# --- the truth ----------------------------------------------------------------------------------

def goal_distance(truth: Truth, world: Mission) -> float:
    """Distance (m) from the last truth position to the world's goal vertex."""
    assert isinstance(world.objective, Goal)
    gx, gy = world.objective.point
    return math.hypot(truth.east[-1] - gx, truth.north[-1] - gy)


def still_after(truth: Truth, t0: float) -> float:
    """Vehicle seconds from ``t0`` to the first step at which the vehicle is still."""
    k = int(np.searchsorted(truth.t, t0))
    still = np.flatnonzero(truth.speed[k:] < STILL_M_S)
    return float(truth.t[k + still[0]] - t0) if still.size else math.inf


# --- running a flight ---------------------------------------------------------------------------

@dataclass
class Flight:
    """One flight: lpmav's exit status and output, the truth, the mock's world."""

    status: int
    lines: list[str]
    truth: Truth
    world: Mission
    wall_s: float
    log: Path | None = None

    @property
    def out(self) -> str:
        return "\n".join(self.lines)

    def summary(self) -> str:
        """One line for the test output (seen with -rP): what was measured."""
        if not (self.truth.up > 1e-3).any():
            return f"exit {self.status} after {self.wall_s:.1f} s wall, never took off"
        tk = self.truth.takeoff_t
        return (f"exit {self.status} after {self.wall_s:.1f} s wall; vehicle {self.truth.t[-1]:.1f}"
                f" s ({self.truth.t[-1] - tk:.1f} s since takeoff at {tk:.1f} s); min clearance "
                f"{min_clearance(self.truth, self.world):.3f} m; ends {self.truth.mode[-1]} at "
                f"({self.truth.east[-1]:.2f}, {self.truth.north[-1]:.2f}) "
                f"{self.truth.speed[-1]:.3f} m/s; last line: {(self.lines or [''])[-1]}")


@dataclass
class Running:
    """lpmav and the mock while they fly; ``finish`` ends both and returns the Flight."""

    fly: subprocess.Popen[str]
    mock: subprocess.Popen[bytes]
    world: Path
    truth: Path
    mock_err: Path
    log: Path | None
    started: float = field(default_factory=time.monotonic)
    lines: list[str] = field(default_factory=list)
    _queue: queue.Queue[str | None] = field(default_factory=queue.Queue)
    _reader: threading.Thread | None = None

    def __post_init__(self) -> None:
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.fly.stdout is not None
        for line in self.fly.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def _take(self, timeout: float) -> str | None:
        line = self._queue.get(timeout=timeout)
        if line is not None:
            self.lines.append(line)
        return line

    def wait_line(self, pattern: str, *, timeout: float) -> str:
        """The first (new) output line matching ``pattern`` within ``timeout`` wall seconds."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._take(left)
            except queue.Empty:
                break
            if line is None:
                break
            if re.search(pattern, line):
                return line
        raise AssertionError(f"lpmav printed no line matching {pattern!r} within {timeout} s:\n"
                             + "\n".join(self.lines))

    def finish(self, *, timeout: float, settle_s: float = 0.5) -> Flight:
        """Wait for lpmav to exit, let the vehicle settle ``settle_s`` wall s, stop the mock."""
        try:
            status = self.fly.wait(timeout=max(0.0, self.started + timeout - time.monotonic()))
        except subprocess.TimeoutExpired:
            stop(self.fly)
            raise AssertionError(f"lpmav still flying after {timeout} s:\n" + "\n".join(
                self._drain())) from None
        wall = time.monotonic() - self.started
        self._drain()
        time.sleep(settle_s)
        assert self.mock.poll() is None, f"the mock exited early ({self.mock.returncode}): " \
            + self.mock_err.read_text(encoding="utf-8", errors="replace")
        assert stop(self.mock) == 0
        return Flight(status, self.lines, load_truth(self.truth), load(self.world), wall,
                      self.log)

    def close(self) -> None:
        """Stop both processes, then let the reader see the end of lpmav's output."""
        stop(self.fly)
        stop(self.mock)
        if self._reader is not None:
            self._reader.join(timeout=5)
        if self.fly.stdout is not None:
            self.fly.stdout.close()

    def _drain(self) -> list[str]:
        while True:
            try:
                if self._take(timeout=2.0) is None:
                    return self.lines
            except queue.Empty:
                return self.lines


class Launcher:
    """Starts flights in ``directory``: lpmav first (it binds the port), then the mock."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.runs: list[Running] = []

    def __call__(self, world: Path, gains: Path, *, flavor: str = "ardupilot",
                 at: tuple[float, float] = NEAR, speedup: float = FAST, mock: Sequence[str] = (),
                 fly: Sequence[str] = (), log: bool = False, seed: int = 1) -> Running:
        """Start one flight of ``gains`` in the mock's ``world`` from ``at``."""
        n, port = len(self.runs), free_udp_port()
        truth, log_path = self.directory / f"truth{n}.csv", self.directory / f"flight{n}.mcap"
        mock_err = self.directory / f"mock{n}.err"
        logging = ["--log", str(log_path)] if log else ["--no-log"]
        fly_proc = subprocess.Popen(
            [sys.executable, "-m", "lpmav", "fly", str(gains), "--link", f"udp:127.0.0.1:{port}",
             "--connect-timeout", "20", *logging, *fly], cwd=self.directory, text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT)
        with mock_err.open("wb") as err:
            mock_proc = subprocess.Popen(
                [sys.executable, "-m", "sitl_mock", str(world), "--link",
                 f"udpout:127.0.0.1:{port}", "--flavor", flavor, "--start", f"{at[0]:g},{at[1]:g}",
                 "--speedup", f"{speedup:g}", "--seed", str(seed), "--truth", str(truth),
                 "--ready-after", "1", "--duration", str(MOCK_WALL_S), *mock], cwd=REPO,
                stdout=subprocess.DEVNULL, stderr=err)
        run = Running(fly_proc, mock_proc, world, truth, mock_err, log_path if log else None)
        self.runs.append(run)
        return run

    def close(self) -> None:
        """Stop every process started (the finalizer)."""
        for run in self.runs:
            run.close()


# --- the fault matrix ------------------------------------------------------------------------

#: lpmav's default fix timeout (``lpmav fly --fix-timeout``), s of wall clock
FIX_TIMEOUT_S = 0.3
#: a step's own work, from taking its clock to recording the setpoint sent (s); generous for load
TICK_WORK_S = 0.1
#: in the outlier row, a fix the law used may disagree with the cell's others (landmark - fix) by
#: at most this (m), well below the 1.5 m jump: the motion between fixes (elsewhere, under load, a
#: fix 0.3 s old is 1.2 m of vehicle motion at --speedup 4, so the bound is not applied)
MAX_SPREAD_M = 0.75
PARALLEL = int(os.environ.get("LPMAV_E2E_PARALLEL", "4"))
LANDING_TARGET, SETPOINT, COMMAND_LONG = 149, 84, 76
ARM = 400

End = Literal["goal", "hover-goal", "hover-laps", "abort"]


@dataclass(frozen=True)
class Expect:
    """The documented end of a scenario."""

    end: End
    status: int = 0
    reason: str = r"^done: goal reached"   # regex on lpmav's last line
    hold: str | None = "LOITER"           # the truth's last mode (None: not judged)
    rejects: str | None = None             # a reason lpmav must have counted (regex)
    text: str = ""                          # the end in words, for docs/faults.md
    still_m_s: float = STILL_M_S            # "still" at the goal: truth speed below this


@dataclass(frozen=True)
class Scenario:
    """One row: a name, the mock's fault options, lpmav's options, and the expected end."""

    name: str
    mock: tuple[str, ...]
    expect: Expect
    fly: tuple[str, ...] = ()
    speedup: float = FAST
    at: tuple[float, float] = NEAR
    timeout_s: float = 90.0
    note: str = ""
    mission: str = "building"


GOAL = Expect("goal", text="reaches the goal, holds in LOITER")
RESUME = Expect("hover-goal", text="hovers on stale fixes, resumes, reaches the goal")


def _k(wall_s: float, speedup: float) -> str:
    """A duration of ``wall_s`` wall seconds in the mock's vehicle seconds."""
    return f"{wall_s * speedup:g}"


def _motion_note(preset: str) -> str:
    m = PRESETS[preset]
    return (f"velocity time constant {m.tau_s:g} s, tracking bias {m.bias_m_s:g} m/s and noise "
            f"{m.noise_m_s:g} m/s, position estimate error {m.drift_m:g} m per axis "
            f"({m.drift_tau_s:g} s correlation)")


SCENARIOS: tuple[Scenario, ...] = (
    Scenario("loss-0", ("--loss", "0"), GOAL, note="the baseline: a perfect link"),
    Scenario("loss-10", ("--loss", "0.1"), GOAL),
    Scenario("loss-30", ("--loss", "0.3"), GOAL),
    Scenario("loss-50", ("--loss", "0.5"), GOAL,
             note="half the packets lost each way: a command and its ack get through 1 in 4"),
    Scenario("latency-50", ("--latency", "50"), GOAL),
    Scenario("latency-150", ("--latency", "150"), GOAL),
    Scenario("latency-300", ("--latency", "300"), GOAL, speedup=SLOW,
             note="at SLOW speedup, so the vehicle sees 0.6 s of delay each way, not 1.2 s"),
    Scenario("reorder-duplicate", ("--reorder", "0.2,40", "--duplicate", "0.2"),
             Expect("goal", rejects=r"out of order or repeated",
                    text="reaches the goal; overtaken and repeated fixes and telemetry refused")),
    Scenario("link-cut-1s", ("--link-cut", f"3,{_k(1, SLOW)}"), RESUME, speedup=SLOW,
             note="shorter than the link timeout (3 s) and than GUID_TIMEOUT"),
    Scenario("link-cut-10s", ("--link-cut", f"3,{_k(10, SLOW)}"),
             Expect("abort", 1, r"^aborted: link lost: nothing from the autopilot for [0-9.]+ s: "
                    r"abort", text="the vehicle stops by its own GUID_TIMEOUT; lpmav aborts on "
                    "the silent link and sets LOITER once the link is back; exit 1"),
             speedup=SLOW),
    Scenario("reboot", ("--reboot", "4,2"),
             Expect("abort", 1, r"^aborted: (the autopilot rebooted|the vehicle disarmed "
                    r"unexpectedly)", hold=None,
                    text="the motors stop and the vehicle falls; lpmav aborts on the reboot and "
                         "commands nothing more (never re-arms); exit 1")),
    Scenario("hide-1-landmark-1s", ("--hide-landmarks", f"9@3,{_k(1, FAST)}"), RESUME,
             note="landmark 9 is a vertex of cells 3, 4 and 8 (the whole route)"),
    Scenario("hide-1-landmark", ("--hide-landmarks", "11"),
             Expect("abort", 1, r"^aborted: fixes (lost|stale) for [0-9.]+ s: abort",
                    text="flies cell 3, stops at its exit (landmark 11 of cell 4 never seen), "
                         "hovers, aborts after --lost-timeout; exit 1")),
    Scenario("outlier", ("--outlier", "9,1.5,0.3"),
             Expect("goal", rejects=r"fix jump \(outlier\)",
                    text="reaches the goal; the jumping fixes refused by the fix gate")),
    Scenario("noise-0.02", ("--noise", "0.02"), GOAL),
    Scenario("noise-0.05", ("--noise", "0.05"), GOAL),
    Scenario("noise-0.1", ("--noise", "0.1"), GOAL),
    Scenario("patrol-link-cut-1s", ("--link-cut", f"3,{_k(1, SLOW)}"),
             Expect("hover-laps", reason=r"^done: completed 1 lap",
                    text="order 2: hovers while the telemetry is stale, resumes, completes the "
                         "lap"),
             fly=("--laps", "1"), speedup=SLOW, at=(2.0, 2.0), mission="patrol",
             note="the patrol (order 2, acceleration law); lpmav used to crash here with "
                  "'ValueError: order 2: velocity is required' once its velocity was stale"),
    Scenario("preset-ardupilot", ("--preset", "ardupilot"), GOAL,
             note="the mock moves like ArduCopter SITL (`sitl_mock/motion.py`): "
                  + _motion_note("ardupilot") + "; the fixes stay true"),
    Scenario("preset-px4sih", ("--preset", "px4sih"),
             Expect("goal", text="reaches the goal, holds in LOITER", still_m_s=0.15),
             note="the mock moves like PX4 SIH: " + _motion_note("px4sih")
                  + "; 'still' at the goal is judged at 0.15 m/s (the tracking noise shakes a "
                  "hovering vehicle)"),
    Scenario("blackout-0.5s", ("--fix-blackout", f"3,{_k(0.5, FAST)}"), RESUME),
    Scenario("blackout-5s", ("--fix-blackout", f"3,{_k(5, FAST)}"),
             Expect("abort", 1, r"^aborted: fixes stale for [0-9.]+ s: abort",
                    text="hovers on stale fixes, aborts after --lost-timeout (3 s), LOITER; "
                         "exit 1")),
)


# --- measuring a flight ---------------------------------------------------------------------

@dataclass
class Measured:
    """What one flight did, from its truth, its log and lpmav's output."""

    scenario: Scenario
    flight: Flight
    clearance_m: float
    setpoints: int
    hovers: int
    max_age_s: float            # oldest fix any moving setpoint used, by the loop's own ages
    max_wire_age_s: float       # the same, from the frames' arrival on the wire
    max_law_age_s: float        # oldest fix of the commanding cell's own landmarks (loop ages)
    spread_m: float             # largest disagreement of a fix the law used with the others (m)
    unmatched: int              # used fixes with no LANDING_TARGET frame carrying them
    stale_moves: list[str]      # setpoints that moved on stale or no fixes (must be empty)
    rejected: dict[str, int]
    hovered: str | None         # lpmav's "fixes back after X s" line, if any
    arm_after: int              # arming commands sent after the first abort/failsafe
    to_goal_s: float | None     # vehicle s from takeoff to at-the-goal-and-still
    fault_t: float | None = None
    events: list[str] = field(default_factory=list)

    def outcome(self) -> str:
        """The measured end, one phrase."""
        last = (self.flight.lines or [""])[-1]
        last = re.sub(r" \(\d+ setpoints\).*$", "", last)
        if self.to_goal_s is not None and self.flight.status == 0:
            return f"exit 0, at the goal {self.to_goal_s:.1f} s after takeoff"
        return f"exit {self.flight.status}: {last.split(': ', 1)[-1]}"


def _wire(log: Path) -> tuple[dict[int, tuple[list[int], list[tuple[float, float]]]], list[int]]:
    """LANDING_TARGET frames received (by landmark: arrival ns, (d_east, d_north)) and the
    arrival times of every arming command sent."""
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    fixes: dict[int, tuple[list[int], list[tuple[float, float]]]] = {}
    arms: list[int] = []
    channels: dict[int, str] = {}
    with log.open("rb") as f:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Channel):
                channels[record.id] = record.topic
                continue
            if not isinstance(record, Message):
                continue
            topic = channels.get(record.channel_id)
            if topic not in ("/lpmav/mavlink/in", "/lpmav/mavlink/out"):
                continue
            d = json.loads(record.data)
            if d["msgid"] not in (LANDING_TARGET, COMMAND_LONG):
                continue
            for msg in parser.parse_buffer(base64.b64decode(d["frame"])) or ():
                if msg.get_msgId() == LANDING_TARGET and topic.endswith("/in"):
                    ts, vs = fixes.setdefault(int(msg.target_num), ([], []))
                    ts.append(record.log_time)
                    vs.append((float(msg.y), float(msg.x)))   # local NED -> (east, north)
                elif msg.get_msgId() == COMMAND_LONG and msg.command == ARM and msg.param1 == 1:
                    arms.append(record.log_time)
    return fixes, arms


def _wire_age(wire: dict[int, tuple[list[int], list[tuple[float, float]]]], lid: int,
              fix: tuple[float, float], t_ns: int) -> float | None:
    """Seconds from the arrival of the newest frame carrying ``fix`` of ``lid`` to ``t_ns``."""
    ts, vs = wire.get(lid, ([], []))
    k = int(np.searchsorted(ts, t_ns, side="right"))
    for j in range(k - 1, max(-1, k - 400), -1):
        if abs(vs[j][0] - fix[0]) < 1e-5 and abs(vs[j][1] - fix[1]) < 1e-5:
            return (t_ns - ts[j]) * 1e-9
    return None


@dataclass(frozen=True)
class LogCheck:
    """What a flight log says about the setpoints and the fixes they came from."""

    setpoints: int
    hovers: int
    max_age_s: float
    max_wire_age_s: float
    max_law_age_s: float
    unmatched: int
    stale_moves: list[str]
    arms_ns: list[int]
    events: list[tuple[int, str]]
    spread_m: float


def check_log(log: Path) -> LogCheck:
    """Setpoints, hovers, oldest fix ages (loop, wire, the commanding cell's), unmatched fixes,
    setpoints that moved on stale data, arming commands sent (ns), and the events."""
    flight = replay.read(log)
    assert flight.table is not None
    needs = {c.id: set(c.landmark_ids) for c in flight.table.cells}
    ages = {r.t_ns: {lid: age for lid, _, _, age in r.fixes} for r in flight.fixes}
    wire, arms = _wire(log)
    landmarks = flight.table.landmarks
    max_age = max_wire = max_law = spread = 0.0
    unmatched, hovers, bad = 0, 0, []
    for c in flight.controls:
        moving = c.sent is not None and math.hypot(c.sent[0], c.sent[1]) > 0.0
        hovers += not moving
        if not moving:
            continue
        used = dict(c.fixes)
        if not used or c.command.status not in ("ok", "goal"):
            bad.append(f"step {c.step}: moved with status {c.command.status}, {len(used)} fixes")
            continue
        step_ages = ages.get(c.t_ns, {})
        law = needs.get(c.command.cell if c.command.cell is not None else -1, set())
        spread = max(spread, _spread([(landmarks[lid][0] - fix[0], landmarks[lid][1] - fix[1])
                                      for lid, fix in used.items() if lid in law]))
        for lid, fix in used.items():
            age = step_ages.get(lid, math.inf)
            max_age = max(max_age, age)
            if lid in needs.get(c.command.cell if c.command.cell is not None else -1, ()):
                max_law = max(max_law, age)
            if age > FIX_TIMEOUT_S:
                bad.append(f"step {c.step}: landmark {lid} {age:.3f} s old")
            wage = _wire_age(wire, lid, fix, c.t_ns)
            if wage is None:
                unmatched += 1
                continue
            max_wire = max(max_wire, wage)
            if wage > FIX_TIMEOUT_S + TICK_WORK_S:
                bad.append(f"step {c.step}: landmark {lid} arrived {wage:.3f} s before")
    events = [(e.t_ns, f"{e.kind}: {e.text}") for e in flight.events]
    return LogCheck(len(flight.controls), hovers, max_age, max_wire, max_law, unmatched, bad,
                    arms, events, spread)


def _spread(positions: list[tuple[float, float]]) -> float:
    """Largest distance (m) of a landmark's view of the vehicle (landmark - fix) from their
    median: a fix that jumped shows as an outlier here.

    >>> _spread([(1.0, 1.0), (1.0, 1.1), (3.0, 1.0)])
    2.0
    """
    if not positions:
        return 0.0
    e, n = np.median(np.array(positions), axis=0)
    return float(max(math.hypot(x - e, y - n) for x, y in positions))


def _rejected(lines: list[str]) -> dict[str, int]:
    """lpmav's closing ``ignored: N reason, M reason`` line, as {reason: count}."""
    for line in reversed(lines):
        if line.startswith("ignored: "):
            out = {}
            for part in re.split(r", (?=\d+ )", line[len("ignored: "):]):
                n, _, why = part.partition(" ")
                out[why] = int(n)
            return out
    return {}


def _laps_done(flight: Flight) -> int:
    """Complete laps of the patrol cycle in the truth."""
    objective = flight.world.objective
    air = flight.truth.up > 1e-3
    return laps(flight.truth.cell[air].tolist(), getattr(objective, "cells", ()))


def _to_goal(flight: Flight, still_m_s: float = STILL_M_S) -> float | None:
    """Vehicle seconds from takeoff to the first step at the goal (GOAL_M) and still."""
    truth, world = flight.truth, flight.world
    if not isinstance(world.objective, Goal) or not (truth.up > 1e-3).any():
        return None
    gx, gy = world.objective.point
    there = np.flatnonzero((np.hypot(truth.east - gx, truth.north - gy) < GOAL_M)
                           & (truth.speed < still_m_s) & (truth.up > 1.0))
    return float(truth.t[there[0]] - truth.takeoff_t) if there.size else None


def measure(scenario: Scenario, flight: Flight) -> Measured:
    """Everything the matrix reports about one finished flight."""
    assert flight.log is not None
    lc = check_log(flight.log)
    fail_t = next((t for t, e in lc.events if e.startswith("failsafe:")), None)
    hovered = next((x for x in flight.lines if "fixes back after" in x), None)
    airborne = bool((flight.truth.up > 1e-3).any())
    clearance = min_clearance(flight.truth, flight.world) if airborne else math.nan
    return Measured(scenario, flight, clearance, lc.setpoints,
                    lc.hovers, lc.max_age_s, lc.max_wire_age_s, lc.max_law_age_s, lc.spread_m,
                    lc.unmatched,
                    lc.stale_moves, _rejected(flight.lines), hovered,
                    sum(t > fail_t for t in lc.arms_ns) if fail_t is not None else 0,
                    _to_goal(flight, scenario.expect.still_m_s), events=[e for _, e in lc.events])


def fly_scenario(scenario: Scenario, gains: Path, directory: Path) -> Flight:
    """Fly one row: lpmav and the mock as subprocesses in ``directory``, with a flight log."""
    directory.mkdir(parents=True, exist_ok=True)
    launcher = Launcher(directory)
    try:
        run = launcher(MISSIONS / f"{scenario.mission}.yaml", gains, at=scenario.at,
                       speedup=scenario.speedup, mock=scenario.mock, fly=scenario.fly, log=True)
        return run.finish(timeout=scenario.timeout_s, settle_s=0.5)
    finally:
        launcher.close()


# --- judging ----------------------------------------------------------------------------------

def judge(m: Measured) -> None:
    """Assert the row ended as documented; the message says what was measured."""
    s, f, e = m.scenario, m.flight, m.scenario.expect
    info = f"{s.name}: {f.summary()}\n" + "\n".join(f.lines[-15:])
    assert not m.stale_moves, f"{s.name}: setpoints on stale data: {m.stale_moves[:5]}"
    assert m.unmatched == 0, f"{s.name}: {m.unmatched} used fixes not found on the wire"
    if e.rejects is not None and "outlier" in e.rejects:
        assert m.spread_m < MAX_SPREAD_M, f"{s.name}: a fix the law used is {m.spread_m:.2f} m " \
            "off the others"
    assert (f.truth.up > 1e-3).any(), f"{s.name}: never took off\n{info}"
    assert f.status == e.status, info
    assert re.search(e.reason, f.lines[-1]), info
    truth = f.truth
    if e.hold is not None:
        assert truth.mode[-1] == e.hold, info
    if e.end in ("goal", "hover-goal"):
        assert goal_distance(truth, f.world) < GOAL_M and truth.speed[-1] < e.still_m_s, info
        assert truth.up[-1] > 1.0, info
    if e.end in ("hover-goal", "hover-laps"):
        hover = next((k for k, x in enumerate(f.lines) if re.search(
            r"(fixes (stale|lost)|velocity telemetry stale): hovering", x)), None)
        back = next((k for k, x in enumerate(f.lines) if "fixes back after" in x), None)
        assert hover is not None and back is not None and hover < back, info
    if e.end == "hover-laps":
        assert truth.speed[-1] < 0.1 and truth.up[-1] > 1.0 and _laps_done(f) >= 1, info
    if e.end == "abort":
        assert goal_distance(truth, f.world) > GOAL_M, "aborted on the way: " + info
    if e.rejects is not None:
        assert any(re.search(e.rejects, why) for why in m.rejected), f"{m.rejected}\n{info}"
    assert m.arm_after == 0, f"{s.name}: {m.arm_after} arming commands after the failsafe"


def judge_reboot(m: Measured) -> None:
    """After the reboot the vehicle is never armed again, and lands (falls) inside the walls."""
    truth = m.flight.truth
    after = truth.t > truth.takeoff_t
    off = np.flatnonzero(after & ~truth.armed)
    assert off.size and truth.t[off[0]] < truth.takeoff_t + 5.0, "no reboot seen"
    assert not truth.armed[off[0]:].any(), "armed again after the reboot"
    assert truth.up[-1] == 0.0, "on the floor after the reboot"
