"""Per-flavor start and stop sequences: ArduPilot GUIDED and PX4 OFFBOARD.

ArduPilot: wait for the position estimate, GUIDED, arm, NAV_TAKEOFF (arming again when
DISARM_DELAY disarms it on the ground before a takeoff gets through a lossy link), climb on its
takeoff. PX4: stream hover setpoints (it enters OFFBOARD only on a stream), OFFBOARD, arm, climb
on the stream. ``--no-arm``: wait for the pilot to have armed in GUIDED/OFFBOARD. Stops: at the
goal LOITER/HOLD or NAV_LAND; after a failsafe hover, LOITER/HOLD, and land if asked.

Every command is retried over a lossy link until answered or its effect shows; a refusal quotes
only what the autopilot said while it was asked (STATUSTEXT; PX4 sends none on an offboard link,
so then the sensors its SYS_STATUS reports unhealthy), and a repeated refusal is said once.

``Sequences`` is the part of the flight (``lpmav.onboard.fly.Flight``) that runs them: it uses the
flight's message pump, telemetry and event output, declared below.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mav

from .link import Port, Sent, guided_mode, hold_mode
from .vehicle import Telemetry

if TYPE_CHECKING:
    from ..gains import GainTable

#: Arm-and-takeoff rounds on ArduPilot when it disarms on the ground (DISARM_DELAY) before a
#: takeoff command gets through a lossy link.
TAKEOFF_ROUNDS = 3
#: The autopilot parameter that says how long a velocity setpoint is flown without a new one.
SETPOINT_TIMEOUT_PARAM = {"ardupilot": "GUID_TIMEOUT", "px4": "COM_OF_LOSS_T"}
#: ``--on-goal land``: the descent on the final approach's position target at the goal (m/s),
#: down to this height (m), where the autopilot's own landing takes over for the touchdown.
DESCENT_M_S = 0.5
HANDOVER_M = 0.3
#: ... given up (and the autopilot's landing asked for) this long after it should have ended (s).
DESCENT_SLACK_S = 5.0


@dataclass(frozen=True, slots=True)
class Outcome:
    """How the flight ended: the exit status (0 done, 1 aborted) and why."""

    status: int
    reason: str


class Aborted(Exception):
    """Raised inside the loop to end the flight: ``status`` 1 unless the operator stopped it.

    ``recover``: hover and switch to the holding mode afterwards; ``land``: then land (True),
    or not (False), whatever ``--on-abort`` says; None: as ``--on-abort`` says."""

    def __init__(self, reason: str, *, status: int = 1, recover: bool = True,
                 land: bool | None = None) -> None:
        super().__init__(reason)
        self.reason, self.status, self.recover, self.land = reason, status, recover, land


class SequenceOptions(Protocol):
    """What the sequences read of ``fly.FlyOptions`` (a protocol: this module is below fly)."""

    @property
    def no_arm(self) -> bool: ...
    @property
    def on_goal(self) -> Literal["hold", "land"]: ...
    @property
    def on_abort(self) -> Literal["hold", "land"]: ...
    @property
    def link_timeout_s(self) -> float: ...
    @property
    def arm_timeout_s(self) -> float: ...
    @property
    def takeoff_timeout_s(self) -> float: ...
    @property
    def pilot_wait_s(self) -> float: ...
    @property
    def land_timeout_s(self) -> float: ...
    @property
    def start_attempts(self) -> int: ...


class Sequences(ABC):
    """The start and stop sequences of a flight (mixed into ``lpmav.onboard.fly.Flight``, which provides
    the attributes and the four abstract methods: its message pump, events and checks)."""

    o: SequenceOptions
    tm: Telemetry
    link: Port
    table: GainTable
    clock: Callable[[], float]
    say: Callable[[str], None]
    altitude_m: float
    period_s: float
    _target: tuple[float, float] | None  # the final approach's target (east, north, mission)
    flying: bool
    airborne: bool
    airborne_t: float
    streaming: bool

    @abstractmethod
    def _pump(self, duration_s: float) -> None:
        """Handle what arrives for a while (streaming hover setpoints if ``streaming``)."""

    @abstractmethod
    def _pump_until(self, done: Callable[[], bool], timeout_s: float) -> None:
        """Handle what arrives until ``done()`` or the timeout."""

    @abstractmethod
    def _event(self, kind: str, text: str,
               level: Literal["info", "warning", "error"] = "info") -> None:
        """Say and record an event."""

    @abstractmethod
    def _check_vehicle(self) -> None:
        """Raise Aborted on a failsafe (link lost, reboot, disarm, pilot takeover, landing)."""

    @abstractmethod
    def _send_target(self, p: tuple[float, float, float],
                     v: tuple[float, float, float]) -> Sent:
        """Send a position target (east, north, up m, mission frame) with a velocity
        feed-forward (east, north, up m/s)."""

    def _check_setpoint_timeout(self, param: str) -> None:
        """Warn when a link cut could carry the vehicle through the clearance band: the autopilot
        keeps flying the last velocity setpoint for ``param`` seconds, and the barrier allows a
        velocity toward a wall of up to ``c_b[0] * h`` at distance ``h`` from the band (order 1),
        so the band holds through a cut only if ``c_b[0] * timeout <= 1``."""
        timeout = self.tm.params.get(param)
        if timeout is None:
            self._event("link-cut", f"{param} not reported: the vehicle's behaviour on a link "
                        "cut is unknown", "warning")
            return
        c0 = self.table.params.rates.c_b[0]
        if self.table.order == 1 and c0 * timeout > 1.0:
            self._event("link-cut", f"{param} is {timeout:g} s: on a link cut the vehicle flies "
                        f"its last setpoint that long, which with c_b {c0:g} can cross the "
                        f"clearance band near a wall (set {param} <= {1.0 / c0:.2g} s, plus "
                        "braking, to keep it)", "warning")
        else:
            self._event("link-cut", f"the vehicle flies a setpoint for {param} = {timeout:g} s "
                        "after a link cut")

    def _start(self) -> None:
        assert self.tm.flavor is not None
        want = guided_mode(self.tm.flavor)
        if self.o.no_arm:
            self._wait_for_pilot(want)
            return
        self._wait_for_position()
        if self.tm.flavor == "px4":
            # PX4 enters OFFBOARD only while setpoints stream, and may switch to it disarmed
            self.streaming = True
            self._pump(1.2)
            self._request_mode(want, self.o.start_attempts)
            self._arm()
            self.flying = True
            self._climb()
        else:
            self._request_mode(want, self.o.start_attempts)
            for round_ in range(1, TAKEOFF_ROUNDS + 1):
                self._arm()
                self.flying = True
                # on a lossy link the takeoff may not get through before the autopilot's
                # DISARM_DELAY disarms it on the ground: then (and only then) arm again
                again = round_ < TAKEOFF_ROUNDS
                try:
                    self._command_until(mav.MAV_CMD_NAV_TAKEOFF,
                                        lambda: self.link.takeoff(self.altitude_m),
                                        lambda: not self.tm.armed or self._climbing(),
                                        attempts=self.o.start_attempts)
                except Aborted:
                    if not (again and self._disarmed_on_ground()):
                        raise
                if not (again and self._disarmed_on_ground()):
                    break
                self.flying = False
                self._event("start", f"the autopilot disarmed on the ground before the takeoff "
                            f"got through; arming again ({round_ + 1}/{TAKEOFF_ROUNDS})",
                            "warning")
            self._climb()

    def _wait_for_position(self) -> None:
        """GUIDED and OFFBOARD both need the autopilot's position estimate: wait for it (up to
        ``arm_timeout_s``; then the mode request gets the autopilot's own reason)."""
        if self.tm.position is not None:
            return
        self.say("waiting for the autopilot's position estimate ...")
        self._pump_until(lambda: self.tm.position is not None, self.o.arm_timeout_s)
        if self.tm.position is not None:
            self._event("position", "position estimate valid")

    def _wait_for_pilot(self, want: str) -> None:
        self.say(f"--no-arm: waiting for the pilot to arm and switch to {want} ...")
        deadline = self.clock() + self.o.pilot_wait_s
        while not (self.tm.armed and self.tm.mode == want):
            if self.clock() > deadline:
                raise Aborted(f"the vehicle was not armed in {want} within "
                              f"{self.o.pilot_wait_s:g} s", recover=False)
            self.streaming = self.tm.flavor == "px4"  # PX4 enters OFFBOARD only on a stream
            self._pump(self.period_s)
        self.flying = True
        self._event("start", f"vehicle armed in {want} by the pilot")
        self._climb()

    def _arm(self) -> None:
        """Arm, retrying a refusal until ``arm_timeout_s``. The reason quoted is what the
        autopilot said with the refusal (a STATUSTEXT; PX4 sends none on an offboard link, so
        then the sensors its SYS_STATUS reports unhealthy); a line is printed when the refusal
        or its reason changes, not for every retry."""
        deadline = self.clock() + self.o.arm_timeout_s
        started, refusals, last_line = self.clock(), 0, ""
        while not self.tm.armed:
            texts_before = self.tm.text_count
            result = self._command_ack(mav.MAV_CMD_COMPONENT_ARM_DISARM, self.link.arm,
                                       accept_failure=True)
            if self.tm.armed or result == mav.MAV_RESULT_ACCEPTED:
                self._pump_until(lambda: self.tm.armed, 2.0)
                if self.tm.armed:
                    break
            # the autopilot's reason is a STATUSTEXT sent with the refusal, not an older one
            why = self._texts_since(texts_before) or self._unhealthy() or "no reason given"
            if result not in (mav.MAV_RESULT_TEMPORARILY_REJECTED, mav.MAV_RESULT_DENIED,
                              mav.MAV_RESULT_FAILED, None, mav.MAV_RESULT_ACCEPTED):
                raise Aborted(f"arming refused ({_result(result)}): {why}", recover=False)
            refusals += 1
            if self.clock() > deadline:
                raise Aborted(f"arming refused {refusals} times in {self.o.arm_timeout_s:g} s "
                              f"({_result(result)}): {why}", recover=False)
            line = f"arming refused ({_result(result)}: {why})"
            if line != last_line:
                self._event("arming", f"{line}; retrying every second", "warning")
                last_line = line
            self._pump(1.0)
        if refusals:
            self._event("armed", f"vehicle armed after {refusals} refusals "
                        f"({self.clock() - started:.0f} s)")
        else:
            self._event("armed", "vehicle armed")

    def _unhealthy(self) -> str:
        """The sensors the autopilot's SYS_STATUS says are enabled but not healthy."""
        if self.tm.sensors is None:
            return ""
        enabled, health = self.tm.sensors
        bad = [name for bit, name in _SENSORS.items() if enabled & bit and not health & bit
               and name != "rc receiver"]  # flying without RC is allowed (COM_RC_IN_MODE)
        return f"it reports unhealthy: {', '.join(bad)}" if bad else ""

    def _request_mode(self, name: str, attempts: int = 5) -> None:
        """Ask for a mode until the heartbeat shows it; the reason of a failure is only what
        the autopilot said while we asked (an older STATUSTEXT is about something else). Each
        retry is said, with how long the autopilot has been silent."""
        assert self.tm.flavor is not None
        flavor = self.tm.flavor
        texts_before = self.tm.text_count
        result: int | None = None
        for attempt in range(1, attempts + 1):
            if self.tm.mode == name:
                break
            if attempt > 1:  # said, never silent (a cut link may come back: keep asking)
                silent = self.clock() - self.tm.alive_t
                self.say(f"asking for {name} again ({attempt}/{attempts}): "
                         f"{_result(result)}" + (f", nothing heard for {silent:.0f} s"
                                                 if silent > self.o.link_timeout_s else ""))
            result = self._command_ack(mav.MAV_CMD_DO_SET_MODE,
                                       lambda: self.link.set_mode(flavor, name),
                                       accept_failure=True)
            self._pump_until(lambda: self.tm.mode == name, 1.5)
        if self.tm.mode != name:
            said = self.tm.text_count - texts_before
            why = "; ".join(self.tm.texts[-min(said, 3):]) if said > 0 else (
                f"{_result(result)}, no reason given")
            if self.clock() - self.tm.alive_t > self.o.link_timeout_s:
                why = f"nothing heard from the autopilot for " \
                      f"{self.clock() - self.tm.alive_t:.0f} s"
            raise Aborted(f"the autopilot did not enter {name}: {why}", recover=self.flying)
        self._event("mode", f"mode {name}")

    def _climb(self) -> None:
        deadline = self.clock() + self.o.takeoff_timeout_s
        target = 0.9 * self.altitude_m
        while (self.tm.altitude_m or 0.0) < target:
            if self.clock() > deadline:
                raise Aborted(f"did not reach {self.altitude_m:g} m within "
                              f"{self.o.takeoff_timeout_s:g} s")
            self._check_vehicle()
            self._pump(self.period_s)  # PX4 climbs on the stream; ArduPilot on its takeoff
        self.airborne, self.airborne_t = True, self.tm.position_t
        self._event("airborne", f"at {self.tm.altitude_m:.2f} m")

    def _finish(self, reason: str) -> Outcome:
        assert self.tm.flavor is not None
        self._event("done", reason)
        if self.o.on_goal == "land":
            self._descend_at_goal()
            self._land()
            return Outcome(0, reason + "; landed")
        self.streaming = True  # hover until the holding mode takes over
        self._request_mode(hold_mode(self.tm.flavor), self.o.start_attempts)
        self.streaming = False
        return Outcome(0, reason + f"; holding in {self.tm.mode}")

    def _recover(self, *, land: bool | None = None) -> None:
        """Abort: hover, switch to the holding mode, and land if the operator asked."""
        assert self.tm.flavor is not None
        try:
            self.streaming = True
            self._pump(3 * self.period_s)
            self._request_mode(hold_mode(self.tm.flavor), self.o.start_attempts)
            self.streaming = False
            if land if land is not None else self.o.on_abort == "land":
                self._land()
        except Aborted as e:
            self._event("recovery", f"recovery incomplete: {e.reason}", "warning")

    def _descend_at_goal(self) -> None:
        """``--on-goal land`` after the final approach: descend on its position target at the goal
        (DESCENT_M_S, down to HANDOVER_M), so that the autopilot's own landing starts where the
        vehicle is held, not where it happened to be heading: PX4's LAND re-plans from the
        vehicle's position and velocity when it starts and wandered 0.2-0.3 m on SIH while
        descending from 1.5 m; ArduPilot's LAND holds within 0.05 m. The target stays fixed in
        the autopilot's frame for these few seconds. Without an approach target (``--no-approach``,
        a patrol), nothing: the autopilot lands where it is."""
        if self._target is None or self.tm.altitude_m is None:
            return
        east, north = self._target
        start, top = self.clock(), self.tm.altitude_m
        if top <= HANDOVER_M:
            return
        self._event("land", f"descending on the position target at the goal to {HANDOVER_M:g} m")
        self.streaming = False  # every setpoint below is the target's
        deadline = start + (top - HANDOVER_M) / DESCENT_M_S + DESCENT_SLACK_S
        while (self.tm.altitude_m or 0.0) > HANDOVER_M + 0.05:
            now = self.clock()
            if now > deadline:
                self._event("land", f"still at {self.tm.altitude_m:.2f} m after the descent: "
                            "landing from there", "warning")
                return
            self._check_vehicle()
            height = max(HANDOVER_M, top - DESCENT_M_S * (now - start))
            self._send_target((east, north, height),
                              (0.0, 0.0, -DESCENT_M_S if height > HANDOVER_M else 0.0))
            self._pump(self.period_s)

    def _land(self) -> None:
        self.airborne = False  # landing is now expected
        self.streaming = False
        self._event("land", "landing")
        self._command_until(mav.MAV_CMD_NAV_LAND, self.link.land,
                            lambda: self.tm.mode == "LAND" or not self.tm.armed)
        self._pump_until(lambda: self.tm.landed_state == "on_ground"
                         or not self.tm.armed, self.o.land_timeout_s)
        if self.tm.armed and self.tm.landed_state != "on_ground":
            self.say(f"warning: not landed after {self.o.land_timeout_s:g} s")
        else:
            self._event("landed", "landed" + ("" if self.tm.armed else " and disarmed"))

    def _command_ack(self, command: int, send: Callable[[], None], *,
                     accept_failure: bool = False, timeout_s: float = 1.5) -> int | None:
        """Send a command and wait for its COMMAND_ACK; returns the result (None: no ack)."""
        self.tm.acks.pop(command, None)
        texts_before = self.tm.text_count
        send()
        self._pump_until(lambda: command in self.tm.acks, timeout_s)
        result = self.tm.acks.get(command, (None, 0.0))[0]
        if result not in (None, mav.MAV_RESULT_ACCEPTED) and not accept_failure:
            why = self._texts_since(texts_before)
            raise Aborted(f"command {_command(command)} refused ({_result(result)}) {why}".strip(),
                          recover=self.flying)
        return result

    def _command_until(self, command: int, send: Callable[[], None], done: Callable[[], bool],
                       *, attempts: int = 5, timeout_s: float = 0.5) -> None:
        """Send a command until it is answered or its effect shows (``done``): over a lossy link
        the command or its COMMAND_ACK may be lost (MAVSDK likewise retries after 0.5 s). A
        refused first try raises; a refused retry only if the effect does not show, since an
        earlier try may have been obeyed (ArduPilot refuses a second takeoff once climbing)."""
        texts_before = self.tm.text_count
        for attempt in range(attempts):
            result = self._command_ack(command, send, accept_failure=attempt > 0,
                                       timeout_s=timeout_s)
            if result == mav.MAV_RESULT_ACCEPTED or done():
                return
            if result is not None:
                self._pump_until(done, 1.0)
                if done():
                    return
                why = self._texts_since(texts_before)
                raise Aborted(f"command {_command(command)} refused ({_result(result)}) "
                              f"{why}".strip(), recover=self.flying)

    def _texts_since(self, count: int, most: int = 3) -> str:
        """The STATUSTEXTs received since the count was ``count`` (the newest ``most``)."""
        said = min(self.tm.text_count - count, most, len(self.tm.texts))
        return "; ".join(self.tm.texts[-said:]) if said > 0 else ""

    def _disarmed_on_ground(self) -> bool:
        return not self.tm.armed and not self._climbing()

    def _climbing(self) -> bool:
        return (self.tm.altitude_m or 0.0) > 0.05 or self.tm.landed_state in (
            "takeoff", "in_air")


#: SYS_STATUS sensor bits, named for the operator.
_SENSORS = {bit: entry.name.replace("MAV_SYS_STATUS_", "").replace("SENSOR_", "").lower()
            .replace("_", " ")
            for bit, entry in mav.enums["MAV_SYS_STATUS_SENSOR"].items()
            if bit and bit & (bit - 1) == 0 and "ENUM_END" not in entry.name}


def _result(result: int | None) -> str:
    if result is None:
        return "no answer"
    entry = mav.enums["MAV_RESULT"].get(result)
    return entry.name.replace("MAV_RESULT_", "") if entry else str(result)


def _command(command: int) -> str:
    entry = mav.enums["MAV_CMD"].get(command)
    return entry.name.replace("MAV_CMD_", "") if entry else str(command)
