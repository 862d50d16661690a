"""The onboard loop (``lpmav.onboard.fly.Flight``) driven without sockets or real time.

The flight gets a fake clock and a fake port (``lpmav.onboard.link.Port``): a kinematic vehicle
that follows the setpoints it is sent exactly and answers with the typed messages a link decodes
(``lpmav.onboard.messages``): heartbeats, positions and landmark fixes at their own rates, in
the mission frame. Its ``wait_readable`` moves the clock on to the next message it sends (or the
timeout), as a socket would wake the loop. Every setpoint is collected with its time, and a list
recorder collects what the flight logs. The whole flight (connect, ``--no-arm`` start, the rate
loop, the stop) runs in well under a second of real time.
"""
from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from lpmav import mission
from lpmav.onboard import messages as m
from lpmav.onboard.control import Command
from lpmav.onboard.fly import FIX_WAIT_S, PHASE_LAG_S, Flight, FlyOptions
from lpmav.onboard.frames import Origin
from lpmav.onboard.link import LinkStats, Sent
from lpmav.plan import planner as plan

from conftest import MISSIONS

AP = (1, 1)  # the autopilot's system and component
RATE_HZ = 20.0
PERIOD = 1.0 / RATE_HZ
#: The fake's fixes come this long after the loop's first tick would (s): the loop must lock on.
FIX_OFFSET_S = 0.013


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@dataclass
class FakeVehicle:
    """A vehicle behind a ``Port``: it flies each setpoint at once (velocity, or position with a
    proportional loop plus the feed-forward), hovers after ``hold_mode``, and sends no fixes
    in ``blackout`` (a (start, end) of its clock)."""

    table: Any
    clock: Clock
    start: tuple[float, float]
    blackout: tuple[float, float] = (math.inf, math.inf)
    url: str = "fake:autopilot"
    stats: LinkStats = field(default_factory=LinkStats)
    on_reject: Any = None
    target_system: int = 0
    target_component: int = 0
    origin: Origin = Origin()
    mav: Any = field(default_factory=lambda: SimpleNamespace(srcSystem=255, srcComponent=191))
    mode: str = "GUIDED"
    setpoints: list[tuple[float, str, tuple[float, ...]]] = field(default_factory=list)
    streams: list[int] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.p = [self.start[0], self.start[1], self.table.params.altitude]
        self.v = [0.0, 0.0, 0.0]
        self.target: tuple[str, tuple[float, ...], tuple[float, ...]] | None = None
        self.inbox: list[m.Message] = []
        t0 = self.clock.t
        self.due = {"HEARTBEAT": t0, "LOCAL_POSITION_NED": t0 + 0.004,
                    "LANDING_TARGET": t0 + FIX_OFFSET_S}
        self.every = {"HEARTBEAT": 1.0, "LOCAL_POSITION_NED": 0.05, "LANDING_TARGET": 0.05}

    # --- what the flight reads --------------------------------------------------------------

    def decoded(self, heading: Any = None) -> list[m.Message]:
        out, self.inbox = self.inbox, []
        return out

    def wait_readable(self, timeout_s: float) -> None:
        if self.inbox:
            return
        end = self.clock.t + max(0.0, timeout_s)
        kind = min(self.due, key=lambda k: self.due[k])
        if self.due[kind] > end:
            self._fly_to(end)
            return
        self._fly_to(self.due[kind])
        self.due[kind] += self.every[kind]
        self.inbox.extend(self._message(kind))

    def reject(self, reason: str, raw: bytes = b"") -> None:
        self.stats.count(reason)

    def _fly_to(self, t: float) -> None:
        dt = t - self.clock.t
        if self.target is not None and self.mode == "GUIDED":
            kind, p, v = self.target
            self.v = list(v) if kind == "velocity" else [
                v[i] + (p[i] - self.p[i]) for i in range(3)]
        elif self.mode != "GUIDED":
            self.v = [0.0, 0.0, 0.0]
        self.p = [self.p[i] + self.v[i] * dt for i in range(3)]
        self.clock.t = t

    def _message(self, kind: str) -> list[m.Message]:
        now = self.clock.t
        if kind == "HEARTBEAT":
            return [m.Heartbeat(*AP, "ardupilot", self.mode, True)]
        if kind == "LOCAL_POSITION_NED":
            return [m.LocalPosition(*AP, int(now * 1000), *self.p, *self.v)]
        if self.blackout[0] <= now < self.blackout[1]:
            return []
        return [m.LandmarkFix(*AP, i, q[0] - self.p[0], q[1] - self.p[1], now)
                for i, q in enumerate(self.table.landmarks)]

    # --- what the flight sends ----------------------------------------------------------------

    def heartbeat(self) -> None:
        pass

    def request_param(self, name: str) -> None:
        self.inbox.append(m.ParamValue(*AP, name, 1.0))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.streams.append(msg_id)

    def set_mode(self, flavor: str, name: str) -> None:
        self.mode = name
        self.inbox += [m.CommandAck(*AP, mav.MAV_CMD_DO_SET_MODE, mav.MAV_RESULT_ACCEPTED, 255, 191),
                       m.Heartbeat(*AP, "ardupilot", name, True)]

    def arm(self, arm: bool = True) -> None:
        raise AssertionError("--no-arm: the flight must not arm")

    def takeoff(self, altitude_m: float) -> None:
        raise AssertionError("--no-arm: the flight must not take off")

    def land(self) -> None:
        raise AssertionError("on-goal hold: the flight must not land")

    def velocity_setpoint(self, t_boot_ms: int, v: tuple[float, float, float],
                          accel: tuple[float, float] | None = None) -> Sent:
        self.setpoints.append((self.clock.t, "velocity", v))
        self.target = ("velocity", (), v)
        return Sent((v[1], v[0], -v[2]))  # as a Link at the default origin

    def position_setpoint(self, t_boot_ms: int, p: tuple[float, float, float],
                          v: tuple[float, float, float]) -> Sent:
        self.setpoints.append((self.clock.t, "position", p))
        self.target = ("position", p, v)
        return Sent((v[1], v[0], -v[2]), (p[1], p[0], -p[2]))


@dataclass
class ListRecorder:
    """Collects what the flight records (``fly.Recorder``)."""

    controls: list[tuple[int, Command, tuple[float, float, float] | None]] = field(
        default_factory=list)
    ages: list[dict[int, float]] = field(default_factory=list)
    events: list[tuple[str, str]] = field(default_factory=list)
    states: int = 0

    def fixes(self, t_ns: int, fixes: Any, ages_s: Any, /) -> None:
        self.ages.append(dict(ages_s))

    def control(self, t_ns: int, fixes: Any, velocity: Any, cmd: Command, sent: Any, /, *,
                target: Any = None) -> None:
        self.controls.append((t_ns, cmd, sent))

    def monitor(self, *args: Any, **kwargs: Any) -> None:
        pass

    def state(self, *args: Any) -> None:
        self.states += 1

    def event(self, t_ns: int, kind: str, text: str, level: str = "info", /) -> None:
        self.events.append((kind, text))

    def flush_if_due(self) -> None:
        pass


@pytest.fixture(scope="module")
def pillar() -> Any:
    """A 10 x 8 m room with a pillar, the goal (9, 4) behind it."""
    return plan.plan(mission.parse(MISSIONS["pillar"], source="pillar.yaml")).table


def _fly(table: Any, **fake: Any) -> tuple[Any, FakeVehicle, ListRecorder, list[str]]:
    clock, rec, said = Clock(), ListRecorder(), []
    vehicle = FakeVehicle(table, clock, (1.0, 4.0), **fake)
    flight = Flight(table, vehicle, FlyOptions(rate_hz=RATE_HZ, no_arm=True), clock=clock,
                    say=said.append, recorder=rec, wall_ns=lambda: int(clock.t * 1e9))
    outcome = flight.run()
    return outcome, vehicle, rec, said


def _mission_setpoints(vehicle: FakeVehicle, rec: ListRecorder) -> list[float]:
    """When the rate loop's setpoints were sent (from the first control step to the last)."""
    first, last = rec.controls[0][0] / 1e9, rec.controls[-1][0] / 1e9
    return [t for t, _, _ in vehicle.setpoints if first - 1e-9 <= t <= last + 1e-9]


def test_the_loop_flies_to_the_goal_at_its_rate_locked_to_the_fixes(pillar: Any) -> None:
    outcome, vehicle, rec, said = _fly(pillar)
    assert (outcome.status, outcome.reason) == (0, "goal reached; holding in LOITER"), said
    goal = pillar.objective.point
    assert math.dist(vehicle.p[:2], goal) < 0.1
    assert vehicle.p[2] == pytest.approx(pillar.params.altitude, abs=0.05)
    # the rate: one setpoint a period, every tick (none skipped, none doubled)
    times = _mission_setpoints(vehicle, rec)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert len(times) == len(rec.controls) > 100
    assert len(gaps) / (times[-1] - times[0]) == pytest.approx(RATE_HZ, rel=0.01)
    # at most one irregular period (the phase lock's acquisition), the others within the wait
    # for late fixes
    slack = FIX_WAIT_S + 1e-9
    irregular = [g for g in gaps if not PERIOD - slack <= g <= PERIOD + slack]
    assert len(irregular) <= 1 and all(PERIOD / 2 <= g < 1.5 * PERIOD for g in irregular)
    # locked to the fixes: after settling, each step uses fixes about PHASE_LAG_S old
    settled = [min(a.values()) for a in rec.ages[40:]]
    assert max(settled) < 0.002 and sum(settled) / len(settled) == pytest.approx(PHASE_LAG_S,
                                                                                  abs=5e-4)
    # what the loop did, in order, as the flight's output says it
    assert [c.status for _, c, _ in rec.controls].count("goal") > 0
    assert {c.status for _, c, _ in rec.controls} <= {"ok", "goal"}
    kinds = [k for k, _ in rec.events]
    assert kinds.index("connected") < kinds.index("start") < kinds.index("done")
    assert rec.states > 0 and vehicle.stats.total == 0


def test_stale_fixes_hover_then_the_flight_resumes(pillar: Any) -> None:
    blackout = (103.0, 105.0)  # 2 s without fixes, shorter than --lost-timeout (3 s)
    outcome, vehicle, rec, said = _fly(pillar, blackout=blackout)
    assert outcome.status == 0, said
    stale = [(t / 1e9, c, s) for t, c, s in rec.controls if c.status == "stale"]
    # stale once the newest fix is older than --fix-timeout (0.3 s), until fixes come again
    assert stale[0][0] == pytest.approx(blackout[0] + 0.3, abs=2 * PERIOD)
    assert stale[-1][0] == pytest.approx(blackout[1], abs=2 * PERIOD)
    assert all(s is not None and s[:2] == (0.0, 0.0) for _, _, s in stale)  # hovering
    assert all(c.cell is not None for _, c, _ in stale)  # the cell is held
    failsafe = [text for kind, text in rec.events if kind == "failsafe"]
    assert failsafe[0] == "fixes stale: hovering"
    assert re.fullmatch(r"fixes back after 1\.[7-8] s: resuming", failsafe[1]), failsafe
    # the setpoints kept their rate through it
    times = _mission_setpoints(vehicle, rec)
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert max(gaps[1:]) <= PERIOD + FIX_WAIT_S + 1e-9  # after the phase lock's acquisition


def test_fixes_stale_past_the_lost_timeout_abort_and_hold(pillar: Any) -> None:
    outcome, vehicle, rec, _ = _fly(pillar, blackout=(103.0, math.inf))
    assert outcome.status == 1
    assert re.fullmatch(r"fixes stale for 3\.\d s: abort", outcome.reason), outcome.reason
    assert vehicle.mode == "LOITER"  # recovered: hover, then the holding mode
    stale = [t / 1e9 for t, c, _ in rec.controls if c.status == "stale"]
    assert stale[-1] - stale[0] == pytest.approx(3.0, abs=2 * PERIOD)
    assert ("failsafe", outcome.reason) in rec.events
