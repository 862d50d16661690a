"""The mock's flight stack: a state machine driven by received messages and vehicle time.

``Autopilot`` holds what a flight controller holds (armed, mode, last setpoint, takeoff target,
stream rates, parameters) and is driven from outside: ``handle(msg, state)`` for each received
message, ``tick(state)`` once per physics step. Both return the messages to send; ``tick`` also
returns the ``Target`` the vehicle flies during the step. Everything is in vehicle time (``state.t``),
so ``--speedup`` scales every timeout. The flavors (``flavor.py``) fill in modes, result codes,
texts and their own rules (PX4's offboard stream, ArduPilot's guided timeout).
"""
from __future__ import annotations

import abc
import math
import struct
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import setpoint as sp
from . import telemetry as tm
from .vehicle import HOVER, IDLE, State, Target
from .world import World

Kind = Literal["manual", "guided", "offboard", "hold", "takeoff", "land", "rtl"]
Out = list[Any]

#: Magic param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces arming/disarming.
FORCE_DISARM = 21196
#: Setpoints closer together than this (s) form one stream (PX4: "> 2 Hz").
STREAM_GAP_S = 0.5
#: Horizontal distance (m) from home at which RTL starts descending.
_RTL_REACHED_M = 0.3
#: Altitude error (m) at which a takeoff counts as complete.
_TAKEOFF_DONE_M = 0.1


@dataclass(frozen=True, slots=True)
class Mode:
    """A flight mode: ``name`` as pymavlink's ``flightmode`` prints it, the HEARTBEAT
    ``custom_mode``, what the vehicle does in it, and the extra ``base_mode`` flags it reports."""

    name: str
    custom_mode: int
    kind: Kind
    armable: bool
    needs_position: bool
    flags: int
    label: str


@dataclass(frozen=True, slots=True)
class Param:
    """A parameter: value and ``MAV_PARAM_TYPE``."""

    value: float
    type: int


Refusal = tuple[int, str]


class Autopilot(abc.ABC):
    """Common behaviour of both flavors; subclasses set the class attributes and the hooks."""

    autopilot_type: ClassVar[int]
    modes: ClassVar[tuple[Mode, ...]]
    initial_mode: ClassVar[str]
    version: ClassVar[tm.VersionInfo]
    grouped_masks: ClassVar[bool]
    bytewise_params: ClassVar[bool]
    set_mode_ack_command: ClassVar[int]
    force_arm: ClassVar[int]

    def __init__(self, world: World, *, home: tuple[float, float], sysid: int = 1,
                 compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1, ready_after_s: float = 4.0,
                 deny_arm: bool = False, boot_t: float = 0.0) -> None:
        self.world, self.home, self.sysid, self.compid = world, home, sysid, compid
        # vehicle time at which this autopilot booted: time_boot_ms counts from it, and the
        # estimator is ready ready_after_s later (a reboot makes a new Autopilot)
        self.boot_t = boot_t
        self.ready_after_s = boot_t + ready_after_s
        self.deny_arm = deny_arm  # test hook (faults.py): every arming request fails a check
        self.ready = ready_after_s <= 0
        self.armed = False
        self.mode = self.mode_named(self.initial_mode)
        self.streams = tm.Streams()
        self.params: dict[str, Param] = self.default_params()
        self.setpoint: sp.Setpoint | None = None
        self.takeoff_alt: float | None = None
        self.landed = True
        self.took_off = False
        self.failsafe_since: float | None = None
        self.stream_start: float | None = None
        self.stream_last: float | None = None
        self._ground_since: float | None = None
        self._rtl_descending = False

    # --- flavor hooks ------------------------------------------------------------------------

    @abc.abstractmethod
    def default_params(self) -> dict[str, Param]:
        """The parameters a ground station sees."""

    @abc.abstractmethod
    def decode_mode(self, base_mode: int, custom_mode: int, sub_mode: int) -> Mode | None:
        """The mode a DO_SET_MODE (param1..3) or SET_MODE asks for, or None if unknown."""

    @abc.abstractmethod
    def mode_refusal(self, mode: Mode, state: State) -> Refusal | None:
        """Why switching to ``mode`` is refused now (result, STATUSTEXT), or None."""

    @abc.abstractmethod
    def arm_refusal(self, state: State) -> Refusal | None:
        """Why arming is refused now (result, STATUSTEXT), or None."""

    @abc.abstractmethod
    def arm_denied(self) -> Refusal:
        """The refusal of a pre-arm check that keeps failing (``--deny-arm``)."""

    @abc.abstractmethod
    def disarm_refusal(self, state: State) -> Refusal | None:
        """Why a normal (not forced) disarm is refused now, or None."""

    @abc.abstractmethod
    def takeoff(self, altitude: float, state: State) -> tuple[int, Out]:
        """Handle MAV_CMD_NAV_TAKEOFF (altitude NaN: the default); returns result and texts."""

    @abc.abstractmethod
    def accept_setpoint(self, setpoint: sp.Setpoint) -> None:
        """Take a decoded SET_POSITION_TARGET_LOCAL_NED."""

    @abc.abstractmethod
    def mode_setpoint(self, state: State) -> Target:
        """Target in the flavor's guided/offboard mode."""

    def failsafes(self, state: State) -> Out:
        """Flavor failsafes checked every step (PX4: offboard loss)."""
        return []

    @abc.abstractmethod
    def disarm_delay_s(self) -> float | None:
        """How long an armed vehicle may sit on the floor before it disarms itself."""

    @abc.abstractmethod
    def text(self, event: str, mode: Mode | None = None) -> str:
        """The flavor's STATUSTEXT for an event ("armed", "landed", "mode", ...)."""

    # --- queries -----------------------------------------------------------------------------

    def mode_named(self, name: str) -> Mode:
        """The flavor's mode called ``name``."""
        return next(m for m in self.modes if m.name == name)

    @classmethod
    def find_mode(cls, text: str) -> Mode | None:
        """The mode whose name or label is ``text`` (any case): "LOITER", "hold", "Position"."""
        wanted = text.strip().lower()
        return next((m for m in cls.modes if wanted in (m.name.lower(), m.label.lower())), None)

    def param(self, name: str) -> float:
        """Current value of a parameter."""
        return self.params[name].value

    def landed_state(self, state: State) -> int:
        """``MAV_LANDED_STATE`` for EXTENDED_SYS_STATE."""
        if state.on_ground and (not self.armed or self.takeoff_alt is None):
            return int(mavlink.MAV_LANDED_STATE_ON_GROUND)
        if self.takeoff_alt is not None and state.up < self.takeoff_alt - _TAKEOFF_DONE_M:
            return int(mavlink.MAV_LANDED_STATE_TAKEOFF)
        if self.mode.kind == "land" or (self.mode.kind == "rtl" and self._rtl_descending):
            return int(mavlink.MAV_LANDED_STATE_LANDING)
        return int(mavlink.MAV_LANDED_STATE_IN_AIR)

    def heartbeat(self) -> Any:
        """``HEARTBEAT`` of a quadrotor of this flavor."""
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.flags
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        if self.failsafe_since is not None:
            status = mavlink.MAV_STATE_CRITICAL
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, self.autopilot_type,
                                                 base, self.mode.custom_mode, status, 3)

    # --- per step ----------------------------------------------------------------------------

    def tick(self, state: State) -> tuple[Target, Out]:
        """One physics step at ``state.t``: transitions, then the target, then due telemetry."""
        out: Out = []
        if not self.ready and state.t >= self.ready_after_s:
            self.ready = True
            out.append(self._say(mavlink.MAV_SEVERITY_INFO, self.text("ready")))
        if self.armed:
            out += self._ground_checks(state)
        out += self.failsafes(state)
        target = self._target(state)
        out += [self.build(msg_id, state) for msg_id in self.streams.due(state.t)
                if self._streamable(msg_id)]
        return target, out

    def _streamable(self, msg_id: int) -> bool:
        # No position estimate, no LOCAL_POSITION_NED: as an autopilot without an EKF origin.
        return self.ready or msg_id != mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED

    def _target(self, state: State) -> Target:
        if not self.armed:
            return IDLE
        kind = self.mode.kind
        if self.takeoff_alt is not None and kind in ("guided", "takeoff"):
            return Target(up=self.takeoff_alt, climb=self.takeoff_speed())
        if kind in ("guided", "offboard"):
            return self.mode_setpoint(state)
        if kind == "land":
            return Target(v_up=-self.land_speed())
        if kind == "rtl":
            return self._rtl_target(state)
        return HOVER

    def _rtl_target(self, state: State) -> Target:
        # Simplified RTL: back home at the current altitude (no RTL_ALT climb indoors), then land.
        if math.hypot(self.home[0] - state.east, self.home[1] - state.north) < _RTL_REACHED_M:
            self._rtl_descending = True
        v_up = -self.land_speed() if self._rtl_descending else 0.0
        return Target(position=self.home, max_speed=1.5, v_up=v_up)

    def _ground_checks(self, state: State) -> Out:
        if not state.on_ground:
            self._ground_since = None
            self.landed, self.took_off = False, True
            return self._takeoff_progress(state)
        if self.takeoff_alt is not None and self.mode.kind in ("guided", "takeoff"):
            self._ground_since = None   # spooling up for a takeoff
            return []
        out: Out = []
        if not self.landed:
            out.append(self._say(mavlink.MAV_SEVERITY_INFO, self.text("landed")))
            self.landed = True
        if self._ground_since is None:
            self._ground_since = state.t
        delay = self.disarm_delay_s()
        if delay is not None and state.t - self._ground_since >= delay:
            out += self.disarm(state, reason="auto")
        return out

    def _takeoff_progress(self, state: State) -> Out:
        if self.takeoff_alt is None or state.up < self.takeoff_alt - _TAKEOFF_DONE_M:
            return []
        return self.takeoff_complete(state)

    def takeoff_complete(self, state: State) -> Out:
        """Called each step once the takeoff altitude is reached (ArduPilot keeps holding it)."""
        return []

    # --- state changes -----------------------------------------------------------------------

    def set_mode(self, mode: Mode, state: State, *, announce: bool = True) -> Out:
        """Switch to ``mode`` (no checks) and reset what the old mode held."""
        if mode == self.mode:
            return []
        self.mode = mode
        self.takeoff_alt = None
        self._rtl_descending = False
        self.failsafe_since = None
        self.on_mode_entry(mode, state)
        if not announce:
            return []
        return [self._say(mavlink.MAV_SEVERITY_INFO, self.text("mode", mode))]

    def on_mode_entry(self, mode: Mode, state: State) -> None:
        """Flavor hook run when a mode is entered."""

    def pilot_switch(self, mode: Mode, state: State) -> Out:
        """The pilot selects ``mode`` on the RC switch (``--pilot-mode``): checked and announced
        like a requested mode change, but there is no command, so no COMMAND_ACK."""
        return self._mode_request(mode, state)[1]

    def arm(self, state: State) -> Out:
        """Arm (no checks)."""
        self.armed, self.landed, self.took_off = True, state.on_ground, not state.on_ground
        self._ground_since = None
        return [self._say(mavlink.MAV_SEVERITY_INFO, self.text("armed"))]

    def disarm(self, state: State, *, reason: Literal["command", "auto"]) -> Out:
        """Disarm (no checks); motors stop at once."""
        self.armed, self.takeoff_alt, self._ground_since = False, None, None
        self.failsafe_since = None
        return [self._say(mavlink.MAV_SEVERITY_INFO, self.text(f"disarmed_{reason}"))]

    @abc.abstractmethod
    def takeoff_speed(self) -> float:
        """Climb rate (m/s) of a takeoff."""

    @abc.abstractmethod
    def land_speed(self) -> float:
        """Descent rate (m/s) of LAND and of the end of RTL."""

    # --- messages in -------------------------------------------------------------------------

    def handle(self, msg: Any, state: State) -> Out:
        """React to one received message; returns the replies. Messages for others are ignored."""
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, state) if self._for_me(msg) else []
        if kind == "SET_POSITION_TARGET_LOCAL_NED" and self._for_me(msg):
            decoded = sp.decode(msg, state, grouped=self.grouped_masks)
            if decoded is not None:
                self._note_stream(decoded.t)
                self.accept_setpoint(decoded)
            return []
        if kind == "SET_MODE" and msg.target_system in (0, self.sysid):
            return self._set_mode_message(msg, state)
        if kind.startswith("PARAM_") and self._for_me(msg):
            return self._param_message(msg)
        if kind == "REQUEST_DATA_STREAM" and self._for_me(msg):
            self._data_stream(msg, state.t)
        elif kind == "MISSION_REQUEST_LIST" and self._for_me(msg):
            return [mavlink.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)]
        return []

    def _note_stream(self, t: float) -> None:
        if self.stream_last is None or t - self.stream_last > STREAM_GAP_S:
            self.stream_start = t
        self.stream_last = t

    def _for_me(self, msg: Any) -> bool:
        target_component = getattr(msg, "target_component", 0)
        return (msg.target_system in (0, self.sysid)
                and target_component in (0, self.compid))

    def _command(self, msg: Any, state: State) -> Out:
        params = _command_params(msg)
        result, out = self.command(msg.command, params, state)
        return [tm.command_ack(msg.command, result, msg), *out]

    def command(self, command: int, p: tuple[float, ...], state: State) -> tuple[int, Out]:
        """Execute one COMMAND_LONG/COMMAND_INT (params 1..7); returns result and other replies."""
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_command(p, state)
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            mode = self.decode_mode(as_int(p[0], 0), as_int(p[1]), as_int(p[2], 0))
            return self._mode_request(mode, state)
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            return self.takeoff(p[6], state)
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self._mode_request(self._mode_of_kind("land"), state)
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._mode_request(self._mode_of_kind("rtl"), state)
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = math.isfinite(p[1]) and self.streams.set_interval(as_int(p[0]), p[1], state.t)
            return (mavlink.MAV_RESULT_ACCEPTED if ok else mavlink.MAV_RESULT_FAILED), []
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = as_int(p[0], 0)
            reply = mavlink.MAVLink_message_interval_message(msg_id,
                                                             self.streams.interval_us(msg_id))
            return mavlink.MAV_RESULT_ACCEPTED, [reply]
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(as_int(p[0]), state)
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self._request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, state)
        return mavlink.MAV_RESULT_UNSUPPORTED, []

    def _arm_command(self, p: tuple[float, ...], state: State) -> tuple[int, Out]:
        forced = as_int(p[1]) in (self.force_arm, FORCE_DISARM)
        if p[0] == 1.0:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            if self.deny_arm:
                refusal: Refusal | None = self.arm_denied()
            else:
                refusal = None if forced else self.arm_refusal(state)
            if refusal is not None:
                return refusal[0], [self._say(mavlink.MAV_SEVERITY_CRITICAL, refusal[1])]
            return mavlink.MAV_RESULT_ACCEPTED, self.arm(state)
        if p[0] == 0.0:
            if not self.armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            refusal = None if forced else self.disarm_refusal(state)
            if refusal is not None:
                return refusal[0], [self._say(mavlink.MAV_SEVERITY_CRITICAL, refusal[1])]
            return mavlink.MAV_RESULT_ACCEPTED, self.disarm(state, reason="command")
        return mavlink.MAV_RESULT_UNSUPPORTED, []

    def _mode_request(self, mode: Mode | None, state: State) -> tuple[int, Out]:
        if mode is None:
            return self.unknown_mode_result(), []
        if mode == self.mode:
            return mavlink.MAV_RESULT_ACCEPTED, []
        refusal = self.mode_refusal(mode, state)
        if refusal is not None:
            return refusal[0], [self._say(mavlink.MAV_SEVERITY_WARNING, refusal[1])]
        return mavlink.MAV_RESULT_ACCEPTED, self.set_mode(mode, state)

    def unknown_mode_result(self) -> int:
        """COMMAND_ACK result for a mode this flavor does not have."""
        return int(mavlink.MAV_RESULT_FAILED)

    def _mode_of_kind(self, kind: Kind) -> Mode:
        return next(m for m in self.modes if m.kind == kind)

    def _set_mode_message(self, msg: Any, state: State) -> Out:
        mode = self.decode_mode(msg.base_mode, msg.custom_mode, -1)
        result, out = self._mode_request(mode, state)
        return [tm.command_ack(self.set_mode_ack_command, result, msg), *out]

    def _request_message(self, msg_id: int, state: State) -> tuple[int, Out]:
        requestable = (*tm.DEFAULT_INTERVALS_S, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if msg_id not in requestable or not self._streamable(msg_id):
            return mavlink.MAV_RESULT_FAILED, []
        return mavlink.MAV_RESULT_ACCEPTED, [self.build(msg_id, state)]

    def build(self, msg_id: int, state: State) -> Any:
        """The message ``msg_id`` describing the vehicle now (times since this boot)."""
        if self.boot_t:
            state = replace(state, t=state.t - self.boot_t)
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
            return tm.sys_status(ready=self.ready, armed=self.armed)
        if msg_id == mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return tm.extended_sys_state(self.landed_state(state))
        if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
            return tm.attitude_message(state)
        if msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return tm.local_position_ned(state)
        return tm.autopilot_version(self.version, self.sysid)

    def _data_stream(self, msg: Any, t: float) -> None:
        ids: tuple[int, ...] = ()
        if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
            ids = tuple(i for group in tm.DATA_STREAMS.values() for i in group)
        ids = ids or tm.DATA_STREAMS.get(msg.req_stream_id, ())
        on = msg.start_stop != 0 and msg.req_message_rate > 0
        for msg_id in ids:
            self.streams.set_interval(msg_id, 1e6 / msg.req_message_rate if on else -1, t)

    # --- parameters --------------------------------------------------------------------------

    def _param_message(self, msg: Any) -> Out:
        kind = msg.get_type()
        names = sorted(self.params)
        if kind == "PARAM_REQUEST_LIST":
            return [self._param_value(name, names) for name in names]
        if kind == "PARAM_REQUEST_READ":
            name = names[msg.param_index] if 0 <= msg.param_index < len(names) else msg.param_id
            return [self._param_value(name, names)] if name in self.params else []
        if kind == "PARAM_SET" and msg.param_id in self.params and math.isfinite(msg.param_value):
            old = self.params[msg.param_id]
            self.params[msg.param_id] = Param(self._decode_param(msg.param_value, old.type),
                                              old.type)
            return [self._param_value(msg.param_id, names)]
        return []

    def _param_value(self, name: str, names: list[str]) -> Any:
        param = self.params[name]
        value = param.value
        if self.bytewise_params and param.type == mavlink.MAV_PARAM_TYPE_INT32:
            # PX4 sends integers bytewise: the int32's bytes reinterpreted as a float.
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return mavlink.MAVLink_param_value_message(name.encode("ascii"), value, param.type,
                                                   len(names), names.index(name))

    def _decode_param(self, value: float, param_type: int) -> float:
        if self.bytewise_params and param_type == mavlink.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", value))[0])
        return float(value)

    def _say(self, severity: int, text: str) -> Any:
        return tm.statustext(severity, text)


def _command_params(msg: Any) -> tuple[float, ...]:
    """Params 1..7 of a COMMAND_LONG, or of a COMMAND_INT (x, y scaled ints as params 5, 6)."""
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


def as_int(value: float, default: int = -1) -> int:
    """A command parameter as an int; NaN (PX4 clients' "unset") and infinities give ``default``.

    >>> as_int(4.0), as_int(float("nan"))
    (4, -1)
    """
    return int(value) if math.isfinite(value) else default
