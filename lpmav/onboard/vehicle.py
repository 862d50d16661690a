"""The vehicle as the link reports it, and the filters every message passes on the way in.

``Vehicle.handle(msg, now)`` updates the ``Telemetry`` from one decoded message (a typed value of
``lpmav.onboard.messages``, mission frame, as ``lpmav.onboard.link.decode`` makes it) and says
what the flight has to do about it (an ``Update``): what was refused and why, what to record as
an event, whether a new position arrived, and a fix to offer the fix gate. No I/O: the flight
does the sending, recording and counting. The filters:

- source pinning: only the autopilot (the first heard, or ``sysid``/``compid``) is obeyed;
  LANDING_TARGET fixes only from ``fix_source`` (default that autopilot);
- liveness: ``alive_t`` is the time of the newest message of any kind from the autopilot
  (HEARTBEATs come at 1 Hz, and three in a row are lost on a 20 % lossy link about once a
  minute, while telemetry comes at 10-50 Hz); the HEARTBEAT still gives mode and arming;
- ordering: telemetry older than what is held (by time since boot) is refused; time since boot
  that goes back by more than ``REBOOT_BACKSTEP_MS`` is a reboot;
- sanity: non-finite or absurd positions and attitudes (judged by the decoder: ``Refused``)
  are refused before they move a clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from . import messages as m
from .messages import Flavor, LandedState

Level = Literal["info", "warning", "error"]

#: Time since boot that goes back by more than this (ms) is an autopilot reboot, not reordering.
REBOOT_BACKSTEP_MS = 1000
#: Why a LANDING_TARGET from anyone but the fix source (the autopilot, or --fix-source) is refused.
FIX_NOT_FROM_SOURCE = "fix not from the fix source (see --fix-source)"
#: STATUSTEXTs kept.
TEXTS_KEPT = 20


@dataclass
class Telemetry:
    """The vehicle as the link reports it, in the mission frame (ENU metres, m/s, FLU radians)."""

    flavor: Flavor | None = None
    sysid: int = 0
    compid: int = 0
    mode: str = "?"
    armed: bool = False
    heartbeat_t: float = -math.inf
    alive_t: float = -math.inf  # when anything from the autopilot last arrived
    heartbeats: int = 0
    position: tuple[float, float, float] | None = None  # east, north, up
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # east, north, up
    position_t: float = -math.inf
    attitude: tuple[float, float, float] | None = None  # roll, pitch, yaw (FLU, mission frame)
    landed_state: LandedState = "undefined"
    landed_state_t: float = -math.inf
    boot_ms: dict[str, int] = field(default_factory=dict)  # newest time_boot_ms, by message
    rebooted: str | None = None
    acks: dict[int, tuple[int, float]] = field(default_factory=dict)
    texts: list[str] = field(default_factory=list)  # the newest TEXTS_KEPT STATUSTEXTs
    text_count: int = 0  # STATUSTEXTs received in all
    params: dict[str, float] = field(default_factory=dict)  # PARAM_VALUE answers, by name
    sensors: tuple[int, int] | None = None  # SYS_STATUS (enabled, health) bits
    seen_t: dict[str, float] = field(default_factory=dict)  # when each message kind last came

    @property
    def altitude_m(self) -> float | None:
        return self.position[2] if self.position is not None else None

    @property
    def heading_rad(self) -> float | None:
        """The heading in the mission frame (from the mission x axis, counter-clockwise)."""
        return self.attitude[2] if self.attitude is not None else None


@dataclass(frozen=True, slots=True)
class Update:
    """What one message means for the flight."""

    rejects: tuple[str, ...] = ()
    events: tuple[tuple[str, str, Level], ...] = ()
    position: bool = False  # a new LocalPosition is held
    fix: m.LandmarkFix | None = None  # a fix from the fix source, to gate
    first_contact: bool = False  # this heartbeat pinned the autopilot


_NOTHING = Update()


class Vehicle:
    """Telemetry and its filters. ``our_ids`` are lpmav's own (system, component): acks to
    anyone else are refused."""

    def __init__(self, *, sysid: int | None = None, compid: int | None = None,
                 fix_source: tuple[int, int] | None = None,
                 our_ids: tuple[int, int] = (255, 191)) -> None:
        self.want_sysid, self.want_compid = sysid, compid
        self.fix_source = fix_source
        self.our_ids = our_ids
        self.tm = Telemetry()

    def handle(self, msg: m.Message, now: float) -> Update:
        tm = self.tm
        kind = msg.kind
        src, comp = msg.sysid, msg.compid
        first = False
        if tm.flavor is None:
            if isinstance(msg, m.Heartbeat) and msg.flavor is not None and (
                    self.want_sysid is None or src == self.want_sysid) and (
                    self.want_compid is None or comp == self.want_compid):
                tm.flavor = msg.flavor
                tm.sysid, tm.compid = src, comp
                self.fix_source = self.fix_source or (src, comp)
                first = True
            elif isinstance(msg, m.Heartbeat) and msg.flavor is not None:
                return Update(rejects=("heartbeat of an autopilot other than --sysid/--compid",))
            else:
                return _NOTHING
        if kind == "LANDING_TARGET":
            if (src, comp) == (tm.sysid, tm.compid):
                tm.alive_t = now
            if (src, comp) != self.fix_source:
                return Update(rejects=(FIX_NOT_FROM_SOURCE,))
            if isinstance(msg, m.Refused):
                return Update(rejects=(msg.reason,))
            assert isinstance(msg, m.LandmarkFix)
            return Update(fix=msg)
        if src != tm.sysid or comp != tm.compid:
            return Update(rejects=("from another system or component",))
        tm.alive_t = now  # the link lives on any message: HEARTBEATs come only at 1 Hz
        tm.seen_t[kind] = now
        return self._from_autopilot(msg, now, first)

    def _from_autopilot(self, msg: m.Message, now: float, first: bool) -> Update:
        tm = self.tm
        if isinstance(msg, m.Refused):  # judged before the time: it must not move the clock
            return Update(rejects=(msg.reason,))
        if isinstance(msg, m.Heartbeat):
            if msg.flavor != tm.flavor:
                return Update(rejects=(
                    "heartbeat of another autopilot type from the autopilot's ids",))
            return self._heartbeat(msg, now, first)
        if isinstance(msg, m.LocalPosition):
            late = self._late(msg.boot_ms, msg.kind)
            if late is not None:
                return Update(rejects=(late,))
            tm.position, tm.velocity = msg.position, msg.velocity
            tm.position_t = now
            return Update(position=True)
        if isinstance(msg, m.Attitude):
            late = self._late(msg.boot_ms, msg.kind)
            if late is not None:
                return Update(rejects=(late,))
            tm.attitude = (msg.roll, msg.pitch, msg.yaw)
        elif isinstance(msg, m.SysStatus):
            tm.sensors = (msg.sensors_enabled, msg.sensors_health)
        elif isinstance(msg, m.ExtendedSysState):
            tm.landed_state, tm.landed_state_t = msg.landed, now
        elif isinstance(msg, m.CommandAck):
            if not self._for_us(msg):
                return Update(rejects=("COMMAND_ACK addressed to another system",))
            tm.acks[msg.command] = (msg.result, now)
        elif isinstance(msg, m.ParamValue):
            if msg.name and math.isfinite(msg.value):
                tm.params[msg.name] = msg.value
        elif isinstance(msg, m.StatusText):
            tm.texts.append(msg.text)
            tm.text_count += 1
            del tm.texts[:-TEXTS_KEPT]
            return Update(events=(("autopilot", msg.text,
                                   "warning" if msg.warning else "info"),))
        return _NOTHING

    def _heartbeat(self, msg: m.Heartbeat, now: float, first: bool) -> Update:
        tm = self.tm
        events: tuple[tuple[str, str, Level], ...] = ()
        if tm.heartbeats and (msg.mode != tm.mode or msg.armed != tm.armed):
            state = "armed" if msg.armed else "disarmed"
            events = (("vehicle", f"mode {msg.mode}, {state}", "info"),)
        tm.mode, tm.armed = msg.mode, msg.armed
        tm.heartbeat_t = now
        tm.heartbeats += 1
        return Update(events=events, first_contact=first)

    def _for_us(self, ack: m.CommandAck) -> bool:
        """A COMMAND_ACK for us, or for everyone (MAVLink 1 acks carry no target: 0)."""
        return ack.target_system in (0, self.our_ids[0]) and \
            ack.target_component in (0, self.our_ids[1])

    def _late(self, ms: int, kind: str) -> str | None:
        """Why telemetry is not newer than what is held (by time since boot), or None; notes a
        reboot when that time goes back by more than reordering could explain."""
        tm = self.tm
        last = tm.boot_ms.get(kind)
        if last is not None and ms < last - REBOOT_BACKSTEP_MS and tm.rebooted is None:
            tm.rebooted = f"its time since boot went back from {last / 1000:.1f} s to " \
                          f"{ms / 1000:.1f} s"
        elif last is not None and ms <= last:
            return "telemetry out of order or repeated"
        tm.boot_ms[kind] = ms
        return None
