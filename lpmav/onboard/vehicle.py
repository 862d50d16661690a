"""The vehicle as the link reports it, and the filters every message passes on the way in.

``Vehicle.handle(msg, now)`` updates the ``Telemetry`` from one decoded MAVLink message and says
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
- sanity: non-finite or absurd positions and attitudes are refused before they move a clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mav

from .link import Flavor, flavor_of, mode_name

Level = Literal["info", "warning", "error"]

#: Telemetry beyond these is not an indoor vehicle (m, m/s): refused as absurd.
MAX_POSITION_M = 1.0e5
MAX_SPEED_M_S = 100.0
#: Time since boot that goes back by more than this (ms) is an autopilot reboot, not reordering.
REBOOT_BACKSTEP_MS = 1000
#: Why a LANDING_TARGET from anyone but the fix source (the autopilot, or --fix-source) is refused.
FIX_NOT_FROM_SOURCE = "fix not from the fix source (see --fix-source)"
#: STATUSTEXTs kept.
TEXTS_KEPT = 20


@dataclass
class Telemetry:
    """The vehicle as the link reports it (local NED as received)."""

    flavor: Flavor | None = None
    sysid: int = 0
    compid: int = 0
    mode: str = "?"
    armed: bool = False
    heartbeat_t: float = -math.inf
    alive_t: float = -math.inf  # when anything from the autopilot last arrived
    heartbeats: int = 0
    position_ned: tuple[float, float, float] | None = None
    velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    position_t: float = -math.inf
    attitude: tuple[float, float, float] | None = None
    landed_state: int = 0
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
        return -self.position_ned[2] if self.position_ned is not None else None


@dataclass(frozen=True, slots=True)
class Update:
    """What one message means for the flight."""

    rejects: tuple[str, ...] = ()
    events: tuple[tuple[str, str, Level], ...] = ()
    position: bool = False  # a new LOCAL_POSITION_NED is held
    fix: Any = None  # a LANDING_TARGET from the fix source, to decode and gate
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

    def handle(self, msg: Any, now: float) -> Update:
        tm = self.tm
        kind = msg.get_type()
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        first = False
        if tm.flavor is None:
            if kind == "HEARTBEAT" and flavor_of(msg) is not None and (
                    self.want_sysid is None or src == self.want_sysid) and (
                    self.want_compid is None or comp == self.want_compid):
                tm.flavor = flavor_of(msg)
                tm.sysid, tm.compid = src, comp
                self.fix_source = self.fix_source or (src, comp)
                first = True
            elif kind == "HEARTBEAT" and flavor_of(msg) is not None:
                return Update(rejects=("heartbeat of an autopilot other than --sysid/--compid",))
            else:
                return _NOTHING
        if kind == "LANDING_TARGET":
            if (src, comp) == (tm.sysid, tm.compid):
                tm.alive_t = now
            if (src, comp) == self.fix_source:
                return Update(fix=msg)
            return Update(rejects=(FIX_NOT_FROM_SOURCE,))
        if src != tm.sysid or comp != tm.compid:
            return Update(rejects=("from another system or component",))
        tm.alive_t = now  # the link lives on any message: HEARTBEATs come only at 1 Hz
        tm.seen_t[kind] = now
        if kind == "HEARTBEAT":
            if flavor_of(msg) != tm.flavor:
                return Update(rejects=(
                    "heartbeat of another autopilot type from the autopilot's ids",))
            return self._heartbeat(msg, now, first)
        if kind == "LOCAL_POSITION_NED":
            # judge the values before the time: an absurd message must not move the clock
            why = absurd_position(msg)
            if why is not None:
                return Update(rejects=(why,))
            late = self._late(msg, kind)
            if late is not None:
                return Update(rejects=(late,))
            tm.position_ned = (msg.x, msg.y, msg.z)
            tm.velocity_ned = (msg.vx, msg.vy, msg.vz)
            tm.position_t = now
            return Update(position=True)
        if kind == "ATTITUDE":
            if not all(math.isfinite(v) for v in (msg.roll, msg.pitch, msg.yaw)):
                return Update(rejects=("non-finite ATTITUDE",))
            late = self._late(msg, kind)
            if late is not None:
                return Update(rejects=(late,))
            tm.attitude = (msg.roll, msg.pitch, msg.yaw)
        elif kind == "SYS_STATUS":
            tm.sensors = (msg.onboard_control_sensors_enabled, msg.onboard_control_sensors_health)
        elif kind == "EXTENDED_SYS_STATE":
            tm.landed_state, tm.landed_state_t = msg.landed_state, now
        elif kind == "COMMAND_ACK":
            if not self._for_us(msg):
                return Update(rejects=("COMMAND_ACK addressed to another system",))
            tm.acks[msg.command] = (msg.result, now)
        elif kind == "PARAM_VALUE":
            name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
            if name and math.isfinite(msg.param_value):
                tm.params[name] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
            tm.texts.append(text)
            tm.text_count += 1
            del tm.texts[:-TEXTS_KEPT]
            return Update(events=(("autopilot", text,
                                   "warning" if msg.severity <= 4 else "info"),))
        return _NOTHING

    def _heartbeat(self, msg: Any, now: float, first: bool) -> Update:
        tm = self.tm
        assert tm.flavor is not None
        mode = mode_name(tm.flavor, msg.custom_mode)
        armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        events: tuple[tuple[str, str, Level], ...] = ()
        if tm.heartbeats and (mode != tm.mode or armed != tm.armed):
            events = (("vehicle", f"mode {mode}, {'armed' if armed else 'disarmed'}", "info"),)
        tm.mode, tm.armed = mode, armed
        tm.heartbeat_t = now
        tm.heartbeats += 1
        return Update(events=events, first_contact=first)

    def _for_us(self, ack: Any) -> bool:
        """A COMMAND_ACK for us, or for everyone (MAVLink 1 acks carry no target: 0)."""
        system, component = getattr(ack, "target_system", 0), getattr(ack, "target_component", 0)
        return system in (0, self.our_ids[0]) and component in (0, self.our_ids[1])

    def _late(self, msg: Any, kind: str) -> str | None:
        """Why telemetry is not newer than what is held (by time since boot), or None; notes a
        reboot when that time goes back by more than reordering could explain."""
        tm = self.tm
        ms, last = int(msg.time_boot_ms), tm.boot_ms.get(kind)
        if last is not None and ms < last - REBOOT_BACKSTEP_MS and tm.rebooted is None:
            tm.rebooted = f"its time since boot went back from {last / 1000:.1f} s to " \
                          f"{ms / 1000:.1f} s"
        elif last is not None and ms <= last:
            return "telemetry out of order or repeated"
        tm.boot_ms[kind] = ms
        return None


def absurd_position(msg: Any) -> str | None:
    """Why a LOCAL_POSITION_NED cannot be an indoor vehicle's, or None when it can."""
    values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    if not all(math.isfinite(v) for v in values):
        return "non-finite LOCAL_POSITION_NED"
    if max(map(abs, values[:3])) > MAX_POSITION_M or max(map(abs, values[3:])) > MAX_SPEED_M_S:
        return "absurd LOCAL_POSITION_NED"
    return None
