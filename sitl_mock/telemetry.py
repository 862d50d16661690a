"""Telemetry the mock sends: message builders and the stream scheduler.

Builders are pure: a state in, a pymavlink message out. ``LOCAL_POSITION_NED`` maps the mission
frame to NED (x = north, y = east, z = -up). ``Streams`` holds each message's interval in vehicle
time, as ``MAV_CMD_SET_MESSAGE_INTERVAL`` and ``REQUEST_DATA_STREAM`` set them.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .vehicle import State, attitude

#: Default stream intervals (s of vehicle time) of the messages a client may re-rate.
DEFAULT_INTERVALS_S: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.05,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.05,
}

#: REQUEST_DATA_STREAM groups (the legacy rate request MAVProxy still sends) -> message ids.
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                              mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
}

_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
            | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink.MAV_SYS_STATUS_AHRS)
#: Health bits that only come good once the estimator is ready.
_ESTIMATOR = mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION


def time_boot_ms(t: float) -> int:
    """Vehicle time (s) as MAVLink's ``time_boot_ms``."""
    return round(t * 1000.0) & 0xFFFFFFFF


def local_position_ned(state: State) -> Any:
    """``LOCAL_POSITION_NED``: x, y, z = north, east, -up (m); vx, vy, vz likewise (m/s)."""
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms(state.t), state.north, state.east, -state.up, state.v_north, state.v_east,
        -state.v_up)


def attitude_message(state: State) -> Any:
    """``ATTITUDE``: roll and pitch from the horizontal acceleration, yaw NED (rad)."""
    roll, pitch = attitude(state)
    return mavlink.MAVLink_attitude_message(time_boot_ms(state.t), roll, pitch, state.yaw_rad,
                                            0.0, 0.0, state.yaw_rate)


def sys_status(*, ready: bool, armed: bool) -> Any:
    """``SYS_STATUS`` with a full, steady battery; the estimator bits healthy once ready."""
    health = _SENSORS if ready else _SENSORS & ~_ESTIMATOR
    load = 250 if armed else 150
    return mavlink.MAVLink_sys_status_message(_SENSORS, _SENSORS, health, load, 16200,
                                              1500 if armed else 50, 100, 0, 0, 0, 0, 0, 0)


def extended_sys_state(landed_state: int) -> Any:
    """``EXTENDED_SYS_STATE`` of a multirotor (no VTOL state)."""
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                      landed_state)


def statustext(severity: int, text: str) -> Any:
    """``STATUSTEXT`` of at most 50 characters (longer text is cut, as autopilots do)."""
    return mavlink.MAVLink_statustext_message(severity, text[:50].encode("ascii", "replace"))


def command_ack(command: int, result: int, source: Any) -> Any:
    """``COMMAND_ACK`` addressed to the sender of ``source`` (a received message)."""
    return mavlink.MAVLink_command_ack_message(command, result, 0, 0, source.get_srcSystem(),
                                              source.get_srcComponent())


@dataclass(frozen=True, slots=True)
class VersionInfo:
    """What ``AUTOPILOT_VERSION`` reports: capabilities bitmask and a packed firmware version."""

    capabilities: int
    major: int
    minor: int
    patch: int


def autopilot_version(info: VersionInfo, sysid: int) -> Any:
    """``AUTOPILOT_VERSION`` of an official release; the custom version names the mock."""
    version = ((info.major << 24) | (info.minor << 16) | (info.patch << 8)
               | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL)
    custom = list(b"sitlmock")
    return mavlink.MAVLink_autopilot_version_message(
        info.capabilities, version, 0, 0, 0, custom, [0] * 8, [0] * 8, 0, 0, sysid)


class Streams:
    """Which periodic messages are due, each at its own interval in vehicle time."""

    def __init__(self) -> None:
        self._interval: dict[int, float | None] = dict(DEFAULT_INTERVALS_S)
        self._next: dict[int, float] = {msg_id: 0.0 for msg_id in DEFAULT_INTERVALS_S}

    def supports(self, msg_id: int) -> bool:
        """Whether ``msg_id`` is a message this vehicle streams."""
        return msg_id in DEFAULT_INTERVALS_S

    def set_interval(self, msg_id: int, interval_us: float, t: float) -> bool:
        """Apply ``MAV_CMD_SET_MESSAGE_INTERVAL``: -1 disables, 0 restores the default.

        Returns False for a message this vehicle does not stream.
        """
        if not self.supports(msg_id):
            return False
        if interval_us < 0:
            self._interval[msg_id] = None
        elif interval_us == 0:
            self._interval[msg_id] = DEFAULT_INTERVALS_S[msg_id]
        else:
            self._interval[msg_id] = interval_us * 1e-6
        self._next[msg_id] = t
        return True

    def interval_us(self, msg_id: int) -> int:
        """The current interval as ``MESSAGE_INTERVAL`` reports it: -1 disabled, 0 unknown."""
        if not self.supports(msg_id):
            return 0
        interval = self._interval[msg_id]
        return -1 if interval is None else round(interval * 1e6)

    def due(self, t: float) -> tuple[int, ...]:
        """Message ids due at vehicle time ``t``; each is then scheduled one interval later."""
        ready = []
        for msg_id, interval in self._interval.items():
            if interval is None or t + 1e-9 < self._next[msg_id]:
                continue
            ready.append(msg_id)
            self._next[msg_id] += interval
            if self._next[msg_id] <= t:
                self._next[msg_id] = t + interval
        return tuple(ready)
