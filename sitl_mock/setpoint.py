"""``SET_POSITION_TARGET_LOCAL_NED`` decoding, into the mission frame (east, north, up).

Local NED: x = north, y = east, z = down = -up (interfaces.md). Body frames rotate by the vehicle's
yaw (NED heading). Ignored fields (``type_mask`` bits) and NaN fields are both "not given".
ArduPilot reads the mask per group (any bit of the position, velocity or acceleration group set
ignores the whole group, as ``GCS_MAVLINK_Copter`` does); PX4 reads it per axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .vehicle import State, Target

_POS = 0b000000000111
_VEL = 0b000000111000
_ACC = 0b000111000000
_YAW = 0b010000000000
_YAW_RATE = 0b100000000000

_LOCAL_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_OFFSET_NED)
_BODY_FRAMES = (mavlink.MAV_FRAME_BODY_NED, mavlink.MAV_FRAME_BODY_OFFSET_NED,
                mavlink.MAV_FRAME_BODY_FRD)
_OFFSET_FRAMES = (mavlink.MAV_FRAME_LOCAL_OFFSET_NED, mavlink.MAV_FRAME_BODY_NED,
                  mavlink.MAV_FRAME_BODY_OFFSET_NED, mavlink.MAV_FRAME_BODY_FRD)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """A decoded setpoint received at vehicle time ``t`` (s); None means "not given".

    Mission frame: ``position`` (east, north) m, ``up`` m, ``velocity`` (east, north) m/s,
    ``v_up`` m/s, ``accel`` (east, north) m/s^2; ``yaw_rad`` NED heading, ``yaw_rate`` rad/s.
    """

    t: float
    position: tuple[float, float] | None = None
    up: float | None = None
    velocity: tuple[float, float] | None = None
    v_up: float | None = None
    accel: tuple[float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate: float | None = None

    @property
    def has_motion(self) -> bool:
        """Whether it carries velocity or acceleration (what GUID_TIMEOUT times out)."""
        return self.velocity is not None or self.v_up is not None or self.accel is not None

    def without_motion(self) -> Setpoint:
        """The same setpoint with velocity and acceleration dropped (after a timeout)."""
        return Setpoint(self.t, self.position, self.up, yaw_rad=self.yaw_rad)


def decode(msg: Any, state: State, *, grouped: bool) -> Setpoint | None:
    """A ``SET_POSITION_TARGET_LOCAL_NED`` as a Setpoint, or None for an unsupported frame."""
    frame = msg.coordinate_frame
    if frame not in _LOCAL_FRAMES + _BODY_FRAMES:
        return None
    mask = _expand_groups(msg.type_mask) if grouped else msg.type_mask
    yaw = state.yaw_rad if frame in _BODY_FRAMES else 0.0
    pos_n, pos_e = _rotate(_given(msg.x, mask, 0), _given(msg.y, mask, 1), yaw)
    vel_n, vel_e = _rotate(_given(msg.vx, mask, 3), _given(msg.vy, mask, 4), yaw)
    acc_n, acc_e = _rotate(_given(msg.afx, mask, 6), _given(msg.afy, mask, 7), yaw)
    down, v_down = _given(msg.z, mask, 2), _given(msg.vz, mask, 5)
    offset = frame in _OFFSET_FRAMES
    position = None
    if pos_n is not None and pos_e is not None:
        position = (pos_e + state.east, pos_n + state.north) if offset else (pos_e, pos_n)
    up = None if down is None else (state.up - down if offset else -down)
    return Setpoint(t=state.t, position=position, up=up,
                    velocity=_pair(vel_e, vel_n), v_up=None if v_down is None else -v_down,
                    accel=_pair(acc_e, acc_n), yaw_rad=_given(msg.yaw, mask, 10),
                    yaw_rate=_given(msg.yaw_rate, mask, 11))


def target(setpoint: Setpoint) -> Target:
    """The flight-controller target that flies ``setpoint``; missing axes hover."""
    velocity = setpoint.velocity or (0.0, 0.0)
    v_up = setpoint.v_up if setpoint.v_up is not None else 0.0
    return Target(velocity=velocity, accel=setpoint.accel, position=setpoint.position,
                  v_up=v_up, up=setpoint.up, yaw_rad=setpoint.yaw_rad,
                  yaw_rate=setpoint.yaw_rate)


def _expand_groups(mask: int) -> int:
    for group in (_POS, _VEL, _ACC):
        if mask & group:
            mask |= group
    return mask


def _given(value: float, mask: int, bit: int) -> float | None:
    if mask & (1 << bit) or not math.isfinite(value):
        return None
    return float(value)


def _rotate(x: float | None, y: float | None, yaw_rad: float) -> tuple[float | None, float | None]:
    """Body (forward, right) -> local (north, east); None stays None; yaw 0 leaves it as is."""
    if yaw_rad == 0.0 or x is None or y is None:
        return x, y
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * x - s * y, s * x + c * y


def _pair(east: float | None, north: float | None) -> tuple[float, float] | None:
    if east is None and north is None:
        return None
    return (east or 0.0, north or 0.0)
