"""Frames: the mission's ENU frame, the vehicle's local NED frame, and body FRD.

The mission frame is placed in the vehicle's local frame by an ``Origin`` (interfaces.md,
``--origin E,N[,YAW_DEG]``): the mission origin lies at local (east, north) = ``(east_m,
north_m)`` and the mission x axis points ``yaw_deg`` counter-clockwise from local east. NED exists
only here and in ``link.py``; everything else is mission ENU metres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

Vec2 = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Origin:
    """Where the mission frame lies in the vehicle's local frame (m, m, degrees CCW from east)."""

    east_m: float = 0.0
    north_m: float = 0.0
    yaw_deg: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)


def parse_origin(text: str) -> Origin:
    """``"E,N"`` or ``"E,N,YAW_DEG"`` -> Origin. Raises ValueError with the reason.

    >>> parse_origin("2,-1.5,90")
    Origin(east_m=2.0, north_m=-1.5, yaw_deg=90.0)
    """
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise ValueError(f"expected E,N or E,N,YAW_DEG, got {text!r}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ValueError(f"expected numbers in E,N[,YAW_DEG], got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"expected finite numbers in E,N[,YAW_DEG], got {text!r}")
    return Origin(*values)


def rotate(v: Vec2, angle_rad: float) -> Vec2:
    """Rotate a 2-vector counter-clockwise."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def mission_to_local_enu(v: Vec2, origin: Origin, *, point: bool) -> Vec2:
    """A mission-frame point (``point=True``) or vector in local ENU."""
    r = rotate(v, origin.yaw_rad)
    return (r[0] + origin.east_m, r[1] + origin.north_m) if point else r


def local_enu_to_mission(v: Vec2, origin: Origin, *, point: bool) -> Vec2:
    """A local-ENU point or vector in the mission frame (inverse of ``mission_to_local_enu``)."""
    if point:
        v = (v[0] - origin.east_m, v[1] - origin.north_m)
    return rotate(v, -origin.yaw_rad)


def ned_to_enu(north: float, east: float) -> Vec2:
    """Horizontal NED components -> (east, north)."""
    return (east, north)


def enu_to_ned(east: float, north: float) -> Vec2:
    """Horizontal ENU components -> (north, east)."""
    return (north, east)


def frd_to_ned(forward: float, right: float, yaw_rad: float) -> Vec2:
    """Body forward/right -> (north, east), for a vehicle whose heading is ``yaw_rad`` (NED: from
    north toward east, as MAVLink ATTITUDE.yaw)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c * forward - s * right, s * forward + c * right)


def local_ned_fix_to_mission(north: float, east: float, origin: Origin) -> Vec2:
    """A LANDING_TARGET offset in MAV_FRAME_LOCAL_NED -> the mission-frame fix (d_east, d_north)."""
    return local_enu_to_mission(ned_to_enu(north, east), origin, point=False)


def body_frd_fix_to_mission(forward: float, right: float, yaw_rad: float,
                            origin: Origin) -> Vec2:
    """A LANDING_TARGET offset in MAV_FRAME_BODY_FRD -> the mission-frame fix (d_east, d_north)."""
    north, east = frd_to_ned(forward, right, yaw_rad)
    return local_ned_fix_to_mission(north, east, origin)


def ned_heading_to_mission(yaw_rad: float, origin: Origin) -> float:
    """A NED heading (ATTITUDE.yaw: from north toward east) -> the mission frame's (from the
    mission x axis, counter-clockwise; not wrapped)."""
    return math.pi / 2 - yaw_rad - origin.yaw_rad


def body_frd_fix_to_mission_by_heading(forward: float, right: float, heading_rad: float) -> Vec2:
    """A body-FRD offset -> the mission-frame fix (d_east, d_north), for a vehicle whose heading
    in the mission frame is ``heading_rad`` (``ned_heading_to_mission``): forward lies along the
    heading, right a quarter turn clockwise from it."""
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return (c * forward + s * right, s * forward - c * right)


def mission_point_to_ned(p: Vec2, origin: Origin) -> Vec2:
    """A mission-frame point (east, north) -> local (north, east) for a position setpoint."""
    e, n = mission_to_local_enu(p, origin, point=True)
    return enu_to_ned(e, n)


def mission_velocity_to_ned(v: Vec2, origin: Origin) -> Vec2:
    """A mission-frame velocity (east, north) -> local (north, east) for a setpoint."""
    e, n = mission_to_local_enu(v, origin, point=False)
    return enu_to_ned(e, n)


def ned_velocity_to_mission(north: float, east: float, origin: Origin) -> Vec2:
    """A local NED velocity -> mission (east, north)."""
    return local_enu_to_mission(ned_to_enu(north, east), origin, point=False)


def ned_position_to_mission(north: float, east: float, origin: Origin) -> Vec2:
    """A local NED position -> mission (east, north)."""
    return local_enu_to_mission(ned_to_enu(north, east), origin, point=True)
