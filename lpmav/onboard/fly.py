"""The onboard loop (``lpmav fly``): fixes -> ``Controller.step`` -> velocity setpoints, with failsafes.

A flight is sequenced as: connect and wait for the autopilot's heartbeat; ask for the telemetry
rates; start (ArduPilot: GUIDED, arm, take off; PX4: stream setpoints, arm, OFFBOARD, climb),
or with ``no_arm`` wait for the pilot to have done so; then loop at ``rate_hz``. Every setpoint
comes from fixes no older than ``fix_max_age_s``; otherwise the loop commands zero velocity
(hover) and, after ``lost_abort_s``, aborts. Rates and timeouts are measured on the wall clock
passed in (``clock``).

Only the autopilot (``sysid``/``compid``, default the first autopilot heard) is obeyed, and fixes
come only from ``fix_source`` (default that autopilot). Fixes pass ``lpmav.onboard.fixgate`` first (no
out-of-order, repeated or jumping fix reaches the controller); telemetry older than what is held
is dropped. An autopilot whose time since boot goes back has rebooted: the flight aborts and
commands nothing more (the vehicle lost its motors; it must not be re-armed from here).
Everything refused is counted, and recorded as ``rejected`` events: the first of each reason at
once, then a count every ``reject_report_s``.

The parts: ``lpmav.onboard.vehicle`` (telemetry and its filters), ``lpmav.onboard.autopilot`` (the per-flavor
start and stop sequences), ``lpmav.onboard.approach`` (the final approach near the goal),
``lpmav.onboard.watchdog`` (no progress in a cell) and ``lpmav.onboard.monitor`` (the world against the
certificate); this module is the loop that ties them to the link at ``rate_hz``.

The loop's I/O is passed in: the link is a ``lpmav.onboard.link.Port`` (what arrives, decoded
into the typed, mission-frame messages of ``lpmav.onboard.messages``; setpoints out as
mission-frame vectors), the clock (``clock``, rates and timeouts) and the log's clock
(``wall_ns``). Nothing here sees a pymavlink message or a NED vector, so a test drives the whole
flight with a fake clock and a fake port that collects the setpoints (``tests/test_fly_loop.py``).
"""
from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

from . import frames
from .control import Command, Controller, ControllerConfig
from .approach import FinalApproach
from .autopilot import SETPOINT_TIMEOUT_PARAM, Aborted, Outcome, Sequences
from .fixgate import FixGate, GateOptions
from .laps import LapCounter
from ..gains import GainTable, GoalExit, GoalObjective, PatrolObjective
from .link import MESSAGE_IDS, Port, Sent, guided_mode
from .loopstats import LoopStats
from .monitor import CertificateMonitor, Check
from .messages import LandmarkFix, Message
from .vehicle import Vehicle
from .watchdog import StallWatch

Say = Callable[[str], None]


@dataclass(frozen=True, slots=True)
class FlyOptions:
    """What the operator chose; times in seconds of wall clock."""

    rate_hz: float = 20.0
    fixes: Literal["mavlink", "pose"] = "mavlink"
    no_arm: bool = False
    on_goal: Literal["hold", "land"] = "hold"
    on_abort: Literal["hold", "land"] = "hold"
    laps: int | None = None
    origin: frames.Origin = frames.Origin()
    sysid: int | None = None
    compid: int | None = None
    fix_source: tuple[int, int] | None = None  # (system, component); None: the autopilot
    gate: GateOptions = GateOptions()
    connect_timeout_s: float = 30.0
    link_timeout_s: float = 3.0  # nothing at all from the autopilot this long: the link is lost
    fix_max_age_s: float = 0.3
    lost_abort_s: float = 3.0
    arm_timeout_s: float = 60.0
    takeoff_timeout_s: float = 60.0
    goal_hold_s: float = 1.0
    goal_speed_m_s: float = 0.15
    goal_tolerance_m: float | None = None  # "goal reached" within this (None: the default)
    pilot_wait_s: float = 120.0
    land_timeout_s: float = 60.0
    start_attempts: int = 10  # mode and takeoff requests before giving up (a lossy link)
    reject_report_s: float = 10.0
    approach: bool = True  # the final approach near the goal (lpmav.onboard.approach)
    on_stall: Literal["hold", "land", "continue"] = "hold"  # lpmav.onboard.watchdog
    stall_patience_s: float = 10.0  # hold after a stall this long, then abort
    response_time_s: float = 0.0  # order 1: the lag compensation (lpmav.onboard.control)

    def controller_config(self) -> ControllerConfig:
        """The flight's Controller settings: its period is the loop's; the loop reads them back
        from ``Flight.ctl.config`` (and the recorder is given the same)."""
        return ControllerConfig(period_s=1.0 / self.rate_hz, response_time_s=self.response_time_s,
                                **({} if self.goal_tolerance_m is None
                                   else {"goal_tolerance_m": self.goal_tolerance_m}))


#: The loop's phase lock: ticks drift toward PHASE_LAG_S after the newest fix's arrival, by at
#: most PHASE_STEP_S a tick (so the setpoint period moves by no more than that), PHASE_GAIN of the
#: error at a time. A fix source that runs at the loop's rate is then used within about a
#: millisecond of its arrival, not up to a period later.
PHASE_LAG_S = 0.0005
PHASE_STEP_S = 0.00025
PHASE_GAIN = 0.3
#: When the fixes have come every period and this period's are late, the tick waits this long
#: for them (a jitter the setpoint period can afford) rather than use the previous period's.
FIX_WAIT_S = 0.0015
#: The final approach's position target is smoothed over this time constant (s): fix noise.
TARGET_SMOOTHING_S = 0.3
#: "Goal reached" allows this many times --goal-speed while the approach holds at the goal.
HOLD_SPEED_FACTOR = 2.0
#: Loop timing is summarised, and recorded as a ``loop`` event, per window of this many seconds.
LOOP_WINDOW_S = 10.0
#: Requests of the setpoint-timeout parameter at connect (0.5 s apart) over a lossy link.
PARAM_ATTEMPTS = 4
#: Telemetry not heard for this long (s) is asked for again.
STREAM_RETRY_S = 2.0


def _phase_step(lag_s: float, period_s: float, locked: bool) -> float | None:
    """How far to move the next tick (s, + later) given how long after the newest fix this
    tick was due (negative: the fix came later, while the tick waited for it): toward
    PHASE_LAG_S after the fixes, the shorter way round the period. Once, when fixes start
    coming every period, the whole way (one irregular period, as at the start); then by at most
    PHASE_STEP_S a tick. None: no fix in the last period, not locked."""
    if not -2 * FIX_WAIT_S <= lag_s < period_s:  # no fix in the last period: nothing to lock to
        return None
    error = lag_s - PHASE_LAG_S
    if error > period_s / 2:  # the fixes come just after our ticks: wait for them instead
        error -= period_s
    if not locked:
        return -error
    return -max(-PHASE_STEP_S, min(PHASE_STEP_S, PHASE_GAIN * error))


class Recorder(Protocol):
    """What the loop records (lpmav.log.recorder.Recorder implements it)."""

    def fixes(self, t_ns: int, fixes: Mapping[int, tuple[float, float]],
              ages_s: Mapping[int, float], /) -> None: ...
    def control(self, t_ns: int, fixes: Mapping[int, tuple[float, float]],
                velocity: tuple[float, float] | None, cmd: Command,
                sent: tuple[float, float, float] | None, /, *,
                target: tuple[float, float, float] | None = None) -> None: ...
    def monitor(self, t_ns: int, cell: int, residual_m: float, margin_m: float | None,
                landmarks: int, /, *, noise_m: float = 0.0,
                ticks: int | None = None) -> None: ...
    def state(self, t_ns: int, position_enu: Sequence[float], velocity_enu: Sequence[float],
              attitude_rpy: Sequence[float], mode: str, armed: bool, /) -> None: ...
    def event(self, t_ns: int, kind: str, text: str,
              level: Literal["info", "warning", "error"] = "info", /) -> None: ...
    def flush_if_due(self) -> None: ...


class Flight(Sequences):
    """One flight of a gain table over a link (a ``Port``: ``Link``, or a test's fake). ``run()``
    returns the Outcome. ``clock``: monotonic seconds; ``wall_ns``: the log's timestamps."""

    o: FlyOptions

    def __init__(self, table: GainTable, link: Port, options: FlyOptions = FlyOptions(), *,
                 clock: Callable[[], float] = time.monotonic, say: Say = print,
                 status: Say | None = None, recorder: Recorder | None = None,
                 wall_ns: Callable[[], int] = time.time_ns) -> None:
        self.table, self.link, self.o = table, link, options
        self.clock, self.say, self.status_line, self.rec = clock, say, status, recorder
        self.wall_ns = wall_ns  # the log's timestamps (ns since the epoch)
        link.origin = options.origin  # the link decodes and encodes in the mission frame
        self.ctl = Controller(table, config=options.controller_config())
        self.period_s = self.ctl.config.period_s
        self.vehicle = Vehicle(sysid=options.sysid, compid=options.compid,
                               fix_source=options.fix_source,
                               our_ids=(link.mav.srcSystem, link.mav.srcComponent))
        self.tm = self.vehicle.tm
        self.altitude_m = table.params.altitude
        self.started = clock()
        self.last_heartbeat_sent = -math.inf
        self._streams: dict[str, tuple[int, float]] = {}  # telemetry asked for: name -> (id, Hz)
        self._streams_asked = -math.inf
        self.sent_setpoints = 0
        self.overruns = 0
        self.flying = False
        self.airborne = False
        self.airborne_t = math.inf  # when the altitude that made us airborne arrived
        self.streaming = False  # send hover setpoints while waiting (PX4 start and stops)
        self._last_stream = -math.inf
        self._landmarks = {i: p for i, p in enumerate(table.landmarks)}
        self._last_status = -math.inf
        self._cycle = table.objective.cycle if isinstance(table.objective, PatrolObjective) else ()
        self._goal_id = (table.landmarks.index(table.objective.point) if isinstance(
            table.objective, GoalObjective) and table.objective.point in table.landmarks else None)
        self.gate = FixGate(options.gate)
        self._fix_rx = -math.inf  # when the newest accepted fix arrived (the loop's clock)
        self.loop = LoopStats(self.period_s, window_s=LOOP_WINDOW_S)
        self.fix_source = options.fix_source
        self._rejects: dict[str, int] = {}  # reason -> refused since the last report
        self._rejects_reported = -math.inf
        link.on_reject = self._rejected
        self.approach = FinalApproach(table) if options.approach else None
        self._target: tuple[float, float] | None = None  # the approach's filtered target
        self.stalls = StallWatch(table)
        self.monitor = CertificateMonitor(table)
        self.worst_residual: Check | None = None

    # --- running ----------------------------------------------------------------------------

    def run(self) -> Outcome:
        """Connect, start, fly the mission and finish; every ending is an Outcome."""
        try:
            return self._run()
        finally:
            self._report_rejects()
            if self.loop.work.n:
                self._event("loop", self.loop.summary())

    def _run(self) -> Outcome:
        try:
            self._connect()
            self._start()
            outcome = self._mission()
            return self._finish(outcome)
        except Aborted as e:
            self._event("failsafe" if e.status else "operator", e.reason,
                        "error" if e.status else "info")
            if e.recover and self.tm.flavor is not None and self.flying:
                self._recover(land=e.land)
            return Outcome(e.status, e.reason)
        except KeyboardInterrupt:
            self._event("operator", "stopped by operator (Ctrl-C): hover and hold")
            if self.tm.flavor is not None and self.flying:
                self._recover(land=False)
            return Outcome(0, "stopped by operator")

    def _connect(self) -> None:
        deadline = self.clock() + self.o.connect_timeout_s
        self.say(f"waiting for an autopilot heartbeat on {self.link.url} ...")
        while self.tm.flavor is None:
            if self.clock() > deadline:
                raise Aborted(f"no autopilot heartbeat on {self.link.url} within "
                              f"{self.o.connect_timeout_s:g} s{self._refused_hint()}",
                              recover=False)
            self._pump(0.1)
        self.link.target_system, self.link.target_component = self.tm.sysid, self.tm.compid
        rates = {"LOCAL_POSITION_NED": max(20.0, self.o.rate_hz), "ATTITUDE": 20.0,
                 "EXTENDED_SYS_STATE": 2.0, "SYS_STATUS": 1.0}
        self._streams = {name: (MESSAGE_IDS[name], hz) for name, hz in rates.items()}
        self._request_streams(self.clock(), everything=True)
        timeout_param = SETPOINT_TIMEOUT_PARAM[self.tm.flavor]
        self.link.request_param(timeout_param)
        self._pump(0.5)
        name = {"ardupilot": "ArduPilot", "px4": "PX4"}[self.tm.flavor or "px4"]
        pos = "valid" if self.tm.position is not None else "not valid yet"
        self._event("connected", f"{name} (system {self.tm.sysid}), mode {self.tm.mode}, "
                    f"{'armed' if self.tm.armed else 'disarmed'}, position {pos}")
        for _ in range(PARAM_ATTEMPTS):  # the request or its answer may be lost
            if timeout_param in self.tm.params:
                break
            self.link.request_param(timeout_param)
            self._pump_until(lambda: timeout_param in self.tm.params, 0.5)
        self._check_setpoint_timeout(timeout_param)

    # --- the mission loop ---------------------------------------------------------------------

    def _mission(self) -> str:
        period = self.period_s
        next_t = self.clock()
        lost_since: float | None = None
        goal = _GoalWatch(self.o.goal_hold_s, self.ctl.config.goal_tolerance_m,
                          self.o.goal_speed_m_s)
        laps = LapCounter(self._cycle)
        last_cell: int | None = None
        self.streaming = False  # from here every setpoint is the loop's own
        last_tick = -math.inf
        locked = False  # the ticks' phase follows the fixes' (see _phase_step)
        stalled_at: float | None = None  # when the watchdog stopped the vehicle (on_stall hold)
        stall_text = ""
        stall_hold: tuple[float, float, float] | None = None  # mission frame, while stalled
        while True:
            self._pump_to(next_t, stream=False)
            if last_tick - self._fix_rx < period and self._fix_rx <= last_tick:
                # the fixes came every period, and this period's are late: wait a little
                since = last_tick
                self._pump_to(next_t + FIX_WAIT_S, stream=False,
                              stop=lambda: self._fix_rx > since)  # noqa: B023 - used at once
            now = self.clock()
            last_tick = now
            due = next_t
            next_t += period
            if next_t < now:  # we overran: skip the missed ticks rather than burst
                self.overruns += 1
                next_t = now + period
            self._check_vehicle()
            fixes, ages = self._fresh_fixes(now)
            velocity = self._velocity(now)
            blind = self.table.order == 2 and velocity is None
            give_v = self.ctl.uses_velocity
            if blind:  # no fresh velocity telemetry: the order-2 law cannot run, hover
                cmd = Command((0.0, 0.0), None, self.ctl.cell, "stale", (0.0, 0.0), None)
            else:
                cmd = self.ctl.step(fixes, velocity if give_v else None)
            ok = cmd.status in ("ok", "goal") and not blind
            check = self._monitor(cmd, fixes) if ok and self.o.fixes == "mavlink" else None
            target = None
            if ok and stalled_at is None:
                target = self._approach(cmd, fixes)
                sent = self._send_target(*target) if target is not None else \
                    self._send_command(cmd)
            elif stalled_at is not None and stall_hold is not None:
                # a position target where the stall was declared: a velocity of zero lets
                # PX4 SIH drift metres with its estimator (3.5 m, to a pillar, in 10 s)
                target = (stall_hold, (0.0, 0.0, 0.0))
                sent = self._send_target(*target)
            else:
                sent = self._send_hover()
            if not blind:  # the log's control steps are Controller.step calls (replay --check)
                self._record(now, fixes, ages, velocity, cmd, sent, check)
            stall = self.stalls.update(now, cmd.cell if ok else None)
            if stall is not None:
                stall_text = stall.text
                stalled_at = self._stalled(stall_text, now)
                p = self.tm.position
                stall_hold = None if p is None or stalled_at is None else (
                    p[0], p[1], self.altitude_m)
            if stalled_at is not None and now - stalled_at > self.o.stall_patience_s:
                raise Aborted(f"{stall_text}: held {self.o.stall_patience_s:g} s, abort")
            if (window := self.loop.tick(now, now - due, self.clock() - now)) is not None \
                    and self.rec is not None:
                self.rec.event(self.wall_ns(), "loop", window)
            if self.rec is not None:
                self.rec.flush_if_due()  # here, just after a setpoint: never just before one
            step = _phase_step(due - self._fix_rx, period, locked)
            locked = step is not None
            next_t += step or 0.0
            if cmd.cell != last_cell and cmd.cell is not None:
                self._event("cell", f"cell {cmd.cell}" + (f" (from {last_cell})"
                                                          if last_cell is not None else ""))
                if laps.update(cmd.cell) and self.o.laps is not None and laps.laps >= self.o.laps:
                    return f"completed {laps.laps} lap(s)"
                last_cell = cmd.cell
            if not ok:
                what = "velocity telemetry stale" if blind else f"fixes {cmd.status}"
                lost_since = now if lost_since is None else lost_since
                if now - lost_since > self.o.lost_abort_s:
                    raise Aborted(f"{what} for {now - lost_since:.1f} s: abort")
                if lost_since == now:
                    self._event("failsafe", f"{what}: hovering", "warning")
            elif lost_since is not None:
                self._event("failsafe", f"fixes back after {now - lost_since:.1f} s: resuming")
                lost_since = None
            speed = math.hypot(*self._velocity_or_zero(now))
            holding = target is not None and self.approach is not None and self.approach.holding
            if goal.update(now, self._goal_fix(cmd, fixes) if ok else None, holding=holding):
                return "goal reached"
            self._show(cmd, ages, speed)

    def _approach(self, cmd: Command, fixes: dict[int, tuple[float, float]]
                  ) -> tuple[tuple[float, float, float], tuple[float, float, float]] | None:
        """The final approach's setpoint this tick, as (position, velocity) in the mission frame
        (east, north, up), or None when the certified field flies (see lpmav.onboard.approach)."""
        if self.approach is None or self.tm.position is None or self.table.order != 1:
            return None
        was = self.approach.active
        sp = self.approach.step(cmd.cell, self._goal_fix(cmd, fixes), self.period_s)
        if sp is None:
            if was:
                self._event("approach", "final approach ended: the certified field flies")
            self._target = None
            return None
        e, n, _ = self.tm.position
        new = (e + sp.target_rel[0], n + sp.target_rel[1])
        if self._target is None:
            self._event("approach", f"final approach: position target at the goal, "
                        f"{math.hypot(*sp.target_rel) + sp.reference_m:.2f} m away")
            self._target = new
        else:  # smooth the fix noise out of the target (the target itself hardly moves)
            a = min(1.0, self.period_s / TARGET_SMOOTHING_S)
            t = self._target
            self._target = (t[0] + a * (new[0] - t[0]), t[1] + a * (new[1] - t[1]))
        lim = self.table.params.u_max  # the approach caps it already; the loop enforces it
        ve, vn = (min(lim, max(-lim, sp.velocity[0])), min(lim, max(-lim, sp.velocity[1])))
        return ((self._target[0], self._target[1], self.altitude_m), (ve, vn, 0.0))

    def _send_target(self, p: tuple[float, float, float],
                     v: tuple[float, float, float]) -> Sent:
        sent = self.link.position_setpoint(self._boot_ms(), p, v)
        self.sent_setpoints += 1
        self._last_stream = self.clock()
        return sent

    def _monitor(self, cmd: Command, fixes: dict[int, tuple[float, float]]) -> Check | None:
        """The certificate monitor's check this tick; warns once per cell over its margin."""
        check = self.monitor.check(cmd.cell, fixes)
        if check is not None and (self.worst_residual is None
                                  or check.residual_m > self.worst_residual.residual_m):
            self.worst_residual = check
        if self.monitor.first_excess(check):
            assert check is not None
            self._event("monitor", f"cell {check.cell}: the landmarks are {check.residual_m:.2f} m "
                        f"from the table's layout (best rigid fit of {check.landmarks}, averaged "
                        f"over {check.ticks} ticks), beyond its certified margin "
                        f"{check.margin_m:.2f} m + {check.noise_m:.2f} m for fix noise: the "
                        "certificate does not cover this world", "warning")
        return check

    def _stalled(self, text: str, now: float) -> float | None:
        """The watchdog fired: say so and act per --on-stall; returns when holding began."""
        action = self.o.on_stall
        what = {"hold": f"holding; abort in {self.o.stall_patience_s:g} s",
                "land": "landing (--on-stall land)",
                "continue": "continuing (--on-stall continue)"}[action]
        self._event("stall", f"{text}: {what}", "warning")
        if action == "land":  # lands whatever --on-abort says: the operator asked for it
            raise Aborted(f"{text}: landing", recover=True, land=True)
        return now if action == "hold" else None

    def _goal_fix(self, cmd: Command, fixes: dict[int, tuple[float, float]]
                  ) -> tuple[float, float] | None:
        """The goal landmark's fix when the command comes from a goal cell, else None."""
        if cmd.cell is None or self._goal_id is None or not isinstance(
                self.table.cells[cmd.cell].exit, GoalExit):
            return None
        return fixes.get(self._goal_id)

    def _send_command(self, cmd: Command) -> Sent:
        """The command as a velocity setpoint, altitude held, limits enforced again."""
        lim = self.table.params.u_max if self.table.order == 1 else (self.table.params.v_max or 0)
        ve = min(lim, max(-lim, cmd.velocity[0]))
        vn = min(lim, max(-lim, cmd.velocity[1]))
        sent = self.link.velocity_setpoint(self._boot_ms(), (ve, vn, self._vertical()),
                                           cmd.accel)
        self.sent_setpoints += 1
        self._last_stream = self.clock()
        return sent

    def _send_hover(self) -> Sent:
        sent = self.link.velocity_setpoint(self._boot_ms(), (0.0, 0.0, self._vertical()))
        self.sent_setpoints += 1
        self._last_stream = self.clock()
        return sent

    def _vertical(self) -> float:
        """Up velocity that holds the mission altitude (a proportional loop, +-0.5 m/s)."""
        alt = self.tm.altitude_m
        if alt is None or self.clock() - self.tm.position_t > 1.0:
            return 0.0
        return max(-0.5, min(0.5, self.altitude_m - alt))

    def _fresh_fixes(self, now: float) -> tuple[dict[int, tuple[float, float]], dict[int, float]]:
        if self.o.fixes == "pose":
            return self._pose_fixes(now)
        fixes, ages = {}, {}
        for lid, (fix, t) in self.gate.held().items():
            age = now - t
            if age <= self.o.fix_max_age_s:
                fixes[lid], ages[lid] = fix, age
        return fixes, ages

    def _pose_fixes(self, now: float) -> tuple[dict[int, tuple[float, float]], dict[int, float]]:
        """Fixes from LOCAL_POSITION_NED and the table's landmark map (indoor positioning)."""
        if self.tm.position is None or now - self.tm.position_t > self.o.fix_max_age_s:
            return {}, {}
        p = self.tm.position
        age = now - self.tm.position_t
        fixes = {i: (q[0] - p[0], q[1] - p[1]) for i, q in self._landmarks.items()}
        return fixes, {i: age for i in fixes}

    def _velocity(self, now: float) -> tuple[float, float] | None:
        if now - self.tm.position_t > self.o.fix_max_age_s:
            return None
        v = self.tm.velocity
        return (v[0], v[1])

    def _velocity_or_zero(self, now: float) -> tuple[float, float]:
        return self._velocity(now) or (0.0, 0.0)

    # --- failsafes and endings ----------------------------------------------------------------

    def _check_vehicle(self) -> None:
        now = self.clock()
        assert self.tm.flavor is not None
        if self.tm.rebooted is not None:
            raise Aborted(f"the autopilot rebooted ({self.tm.rebooted}): abort; not commanding "
                          "it any more", recover=False)
        if now - self.tm.alive_t > self.o.link_timeout_s:
            raise Aborted(f"link lost: nothing from the autopilot for "
                          f"{now - self.tm.alive_t:.1f} s: abort")
        want = guided_mode(self.tm.flavor)
        if self.flying and not self.tm.armed:  # before the mode: a reboot also changes the mode
            raise Aborted(f"the vehicle disarmed unexpectedly (mode {self.tm.mode})",
                          recover=False)
        if self.flying and self.tm.mode != want:
            raise Aborted(f"pilot took over (mode {self.tm.mode}): stopped sending",
                          recover=False)
        # only a landed state sent after we saw the vehicle up there: one from before the takeoff
        # is still the latest if the link lost those sent during the climb
        if (self.airborne and self.tm.landed_state == "on_ground"
                and self.tm.landed_state_t > self.airborne_t):
            raise Aborted("the vehicle landed unexpectedly", recover=False)

    # --- messages -----------------------------------------------------------------------------

    def _pump(self, duration_s: float) -> None:
        """Process messages for a while."""
        self._pump_to(self.clock() + duration_s)

    def _pump_to(self, deadline: float, *, stream: bool = True,
                 stop: Callable[[], bool] | None = None) -> None:
        """Handle what arrives until ``deadline`` (or until ``stop()`` holds)."""
        while True:
            self._handle_all()
            if stop is not None and stop():
                return
            now = self.clock()
            if now - self.last_heartbeat_sent >= 1.0:
                self.link.heartbeat()
                self.last_heartbeat_sent = now
            if now - self._streams_asked >= STREAM_RETRY_S and self._streams:
                self._request_streams(now)
            if stream and self.streaming and now - self._last_stream >= self.period_s:
                self._send_hover()
            left = deadline - now
            if left <= 0:
                return
            self.link.wait_readable(min(left, 0.05 if stop is None else 0.0002))

    def _request_streams(self, now: float, *, everything: bool = False) -> None:
        """Ask for the telemetry the loop needs; afterwards again for any not heard for
        STREAM_RETRY_S (over a lossy link a SET_MESSAGE_INTERVAL or its effect may be lost,
        and ArduPilot's SERIAL1 sends no LOCAL_POSITION_NED unless asked)."""
        self._streams_asked = now
        for name, (msg_id, hz) in self._streams.items():
            if everything or now - self.tm.seen_t.get(name, -math.inf) > STREAM_RETRY_S:
                self.link.set_message_interval(msg_id, hz)

    def _pump_until(self, done: Callable[[], bool], timeout_s: float) -> None:
        deadline = self.clock() + timeout_s
        while not done() and self.clock() < deadline:
            self._pump(min(0.05, self.period_s))

    def _handle_all(self) -> None:
        now = self.clock()
        for msg in self.link.decoded(lambda: self.tm.heading_rad):
            self._handle(msg, now)

    def _handle(self, msg: Message, now: float) -> None:
        """One message through the vehicle's filters (lpmav.onboard.vehicle); acts on what it says."""
        u = self.vehicle.handle(msg, now)
        for reason in u.rejects:
            self.link.reject(reason)
        if u.first_contact:
            self.fix_source = self.o.fix_source or (self.tm.sysid, self.tm.compid)
            self.vehicle.fix_source = self.fix_source
        for kind, text, level in u.events:
            self._event(kind, text, level)
        if u.position:
            self._record_state(now)
        if u.fix is not None:
            self._fix(u.fix, now)

    def _fix(self, fix: LandmarkFix, now: float) -> None:
        if not 0 <= fix.landmark < len(self.table.landmarks):
            self.link.reject("fix of an unknown landmark id")
            return
        velocity = self._velocity(now) if self.tm.position is not None else None
        why = self.gate.offer(fix.landmark, fix.fix, received=now, measured=fix.measured_s,
                              velocity=velocity)
        if why is not None:
            self.link.reject(why)
        else:
            self._fix_rx = now

    # --- what was refused ----------------------------------------------------------------------

    def _rejected(self, reason: str, raw: bytes) -> None:
        """The link refused something: the first of each reason is recorded at once, then the
        counts every ``reject_report_s``."""
        if reason not in self._rejects:
            frame = f" (first bytes {raw[:24].hex(' ')})" if raw else ""
            self._log_reject(f"first {reason}{frame}")
            self._rejects[reason] = 0
        else:
            self._rejects[reason] += 1
        if self.clock() - self._rejects_reported >= self.o.reject_report_s:
            self._report_rejects()

    def _report_rejects(self) -> None:
        due = {r: n for r, n in self._rejects.items() if n}
        if due:
            self._log_reject("; ".join(f"{n} more {r}" for r, n in sorted(due.items())))
        self._rejects = dict.fromkeys(self._rejects, 0)
        self._rejects_reported = self.clock()

    def _log_reject(self, text: str) -> None:
        if self.rec is not None:
            self.rec.event(self.wall_ns(), "rejected", text, "warning")

    def _refused_hint(self) -> str:
        refused = self.link.stats.ignored
        if not refused:
            return ""
        worst = max(refused, key=lambda r: refused[r])
        hint = ""
        if "signature" in worst or "signed" in worst:
            hint = ": is --signing-key the autopilot's key, and does the autopilot sign?"
        return f" ({sum(refused.values())} frames refused, most as {worst}{hint})"

    # --- output -------------------------------------------------------------------------------

    def _event(self, kind: str, text: str,
               level: Literal["info", "warning", "error"] = "info") -> None:
        self.say(f"{kind}: {text}" if kind not in ("autopilot",) else f"autopilot says: {text}")
        if self.rec is not None and kind not in ("cell", "vehicle"):  # the recorder derives those
            self.rec.event(self.wall_ns(), kind, text, level)

    def _record(self, now: float, fixes: dict[int, tuple[float, float]], ages: dict[int, float],
                velocity: tuple[float, float] | None, cmd: Command, sent: Sent,
                check: Check | None) -> None:
        if self.rec is None:
            return
        t = self.wall_ns()
        self.rec.fixes(t, fixes, ages)
        # the setpoint as it went on the wire (the log's schema: local NED), passed through
        self.rec.control(t, fixes, velocity if self.ctl.uses_velocity else None, cmd, sent.v_ned,
                         target=sent.p_ned)
        if check is not None:
            self.rec.monitor(t, check.cell, check.residual_m, check.margin_m, check.landmarks,
                             noise_m=check.noise_m, ticks=check.ticks)

    def _record_state(self, now: float) -> None:
        if self.rec is None or self.tm.position is None:
            return
        # the log's attitude is FLU in the mission frame, as the Telemetry holds it; before any
        # ATTITUDE, level and facing local north (NED yaw 0)
        flu = self.tm.attitude or (0.0, -0.0, frames.ned_heading_to_mission(0.0, self.o.origin))
        self.rec.state(self.wall_ns(), self.tm.position, self.tm.velocity, flu, self.tm.mode,
                       self.tm.armed)

    def _show(self, cmd: Command, ages: dict[int, float], speed: float) -> None:
        if self.status_line is None or self.clock() - self._last_status < 0.2:
            return
        self._last_status = self.clock()
        age = min(ages.values()) if ages else math.inf
        dist = f"{cmd.exit_distance_m:5.2f} m" if cmd.exit_distance_m is not None else "  -   "
        self.status_line(f"cell {cmd.cell if cmd.cell is not None else '-':>4} | exit {dist} | "
                         f"{speed:4.2f} m/s | fix age {age:4.2f} s | {self.tm.mode} | {cmd.status}")

    def _boot_ms(self) -> int:
        return int((self.clock() - self.started) * 1000)


Entry = tuple[float, float, float]  # (time, east, north) of one goal fix in the window


def _mean(entries: Sequence[Entry]) -> Entry:
    """The mean time and fix of consecutive window entries: "goal reached" judges the fixes by
    such means (the whole window's, its halves' for the speed, its quarters' while holding).

    >>> _mean([(0.0, 0.1, -0.2), (1.0, 0.3, 0.0)])
    (0.5, 0.2, -0.1)
    """
    n = len(entries)
    return (sum(e[0] for e in entries) / n, sum(e[1] for e in entries) / n,
            sum(e[2] for e in entries) / n)


def _quarter_distance(window: deque[Entry]) -> float:
    """Mean distance from the origin of the means of the window's four consecutive quarters.

    >>> _quarter_distance(deque((t, 0.3 * (-1) ** t, 0.0) for t in range(24)))  # noise round 0
    0.0
    >>> round(_quarter_distance(deque((t, 0.2 if t < 10 else -0.2, 0.0) for t in range(20))), 3)
    0.2
    """
    pts = list(window)
    k = max(1, len(pts) // 4)
    chunks = [pts[i:i + k] for i in range(0, len(pts), k)]
    return sum(math.hypot(*_mean(c)[1:]) for c in chunks) / len(chunks)


class _GoalWatch:
    """Decides "goal reached": the goal landmark's fix, averaged over the last ``hold_s``, lies
    within ``tolerance_m`` of the vehicle, which has moved slower than ``speed_m_s`` meanwhile.

    The average, not every single fix: with fix noise near the tolerance (0.1 m per axis) a
    vehicle sitting on the goal sees single fixes outside it most of the time, and waiting for
    ``hold_s`` of consecutive fixes within it would never end. The speed is judged from the
    fixes too (the mean of the window's second half against its first half): PX4 SIH's velocity
    estimate reads up to 0.8 m/s while its position estimate holds within 0.1 m, and a vehicle
    that does move shows it in its fixes. While the final approach holds a position target at
    the goal (``holding``) the vehicle wanders round it with the autopilot's position hold, so
    the mean distance of the window's quarters (not only the mean fix) must lie within the
    tolerance, and the speed allowed is ``HOLD_SPEED_FACTOR`` times larger: a vehicle whose
    position estimate slides (PX4 on GPS; the mock's ``px4sih`` preset) is held by its autopilot
    at a target that the fixes keep moving, and at the plain speed it never arrived (the watchdog
    aborted the preset's flight after 40 s in the goal cell). The quarters keep a vehicle that
    swings across the goal from being taken for one held at it.

    >>> w = _GoalWatch(1.0, 0.1, 0.15)
    >>> [w.update(t / 10, (0.12 * (-1) ** t, 0.0)) for t in range(12)][-3:]
    [False, True, True]
    >>> w = _GoalWatch(1.0, 0.1, 0.15)  # passing over the goal at 0.3 m/s
    >>> any(w.update(t / 10, (0.3 - 0.03 * t, 0.0)) for t in range(21))
    False
    >>> def drift(holding, speed):  # wandering across the goal
    ...     w = _GoalWatch(1.0, 0.1, 0.15)
    ...     step = speed / 10
    ...     return any(w.update(t / 10, (0.6 * step - step * t, 0.0), holding=holding)
    ...                for t in range(13))
    >>> drift(holding=False, speed=0.2), drift(holding=True, speed=0.2)
    (False, True)
    >>> drift(holding=True, speed=0.4)
    False
    """

    def __init__(self, hold_s: float, tolerance_m: float, speed_m_s: float) -> None:
        self.hold_s, self.tolerance_m, self.speed_m_s = hold_s, tolerance_m, speed_m_s
        self.since: float | None = None
        self.window: deque[Entry] = deque()

    def update(self, now: float, goal_fix: tuple[float, float] | None, *,
               holding: bool = False) -> bool:
        """One tick: the goal fix (None outside a goal cell or without fresh fixes); ``holding``:
        the final approach holds a position target at the goal this tick."""
        if goal_fix is None:
            self.since = None
            self.window.clear()
            return False
        self.since = now if self.since is None else self.since
        self.window.append((now, goal_fix[0], goal_fix[1]))
        while now - self.window[0][0] > self.hold_s:
            self.window.popleft()
        pts = list(self.window)
        _, east, north = _mean(pts)
        # holding (more speed allowed): the mean distance of the window's quarters too, so a
        # vehicle swinging across the goal is not taken for one held at it; quarters, not single
        # fixes, so that fix noise (0.1 m per axis: a mean single-fix distance of 0.125 m at the
        # goal itself) does not hide a vehicle that is there
        near = math.hypot(east, north) if not holding else _quarter_distance(self.window)
        if now - self.since < self.hold_s or near > self.tolerance_m:
            return False
        half = len(pts) // 2
        if not half:
            return False
        (t0, e0, n0), (t1, e1, n1) = _mean(pts[:half]), _mean(pts[half:])
        span, moved = t1 - t0, math.hypot(e1 - e0, n1 - n0)
        limit = self.speed_m_s * (HOLD_SPEED_FACTOR if holding else 1.0)
        return span > 0 and moved / span < limit

