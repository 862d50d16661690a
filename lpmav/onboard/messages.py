"""What the autopilot says, as the flight sees it: frozen, typed messages in the mission frame.

``lpmav.onboard.link`` decodes every MAVLink message it passes on into one of these (``decode``):
positions, velocities and headings are already in the mission frame (ENU metres, ``--origin``
applied), landmark fixes are mission-frame offsets (landmark − vehicle) whatever frame the sender
used. Above the link nothing sees a pymavlink message or a NED vector.

Values are taken as sent: a non-finite or absurd value the link can judge on its own is decoded to
a ``Refused`` carrying the reason, so the vehicle's filters (``lpmav.onboard.vehicle``) still
decide, from the sender, whether it counts as the autopilot's (liveness) and what to say about it.
Every message carries its sender (``sysid``, ``compid``) and its MAVLink name (``kind``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

Flavor = Literal["ardupilot", "px4"]
#: EXTENDED_SYS_STATE.landed_state, named.
LandedState = Literal["undefined", "on_ground", "in_air", "takeoff", "landing"]


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """HEARTBEAT: ``flavor`` None for a non-autopilot (GCS, camera); ``mode`` the flavor's mode
    name (e.g. GUIDED, OFFBOARD, HOLD; "?" for a non-autopilot)."""

    sysid: int
    compid: int
    flavor: Flavor | None
    mode: str
    armed: bool
    kind: ClassVar[str] = "HEARTBEAT"


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED in the mission frame: position (m) and velocity (m/s), east, north, up.
    ``boot_ms``: the autopilot's time since boot."""

    sysid: int
    compid: int
    boot_ms: int
    east: float
    north: float
    up: float
    v_east: float
    v_north: float
    v_up: float
    kind: ClassVar[str] = "LOCAL_POSITION_NED"

    @property
    def position(self) -> tuple[float, float, float]:
        return (self.east, self.north, self.up)

    @property
    def velocity(self) -> tuple[float, float, float]:
        return (self.v_east, self.v_north, self.v_up)


@dataclass(frozen=True, slots=True)
class Attitude:
    """ATTITUDE as FLU angles in the mission frame (rad): ``yaw`` is the heading from the mission
    x axis, counter-clockwise (not wrapped); ``pitch`` positive nose down, as FLU has it."""

    sysid: int
    compid: int
    boot_ms: int
    roll: float
    pitch: float
    yaw: float
    kind: ClassVar[str] = "ATTITUDE"


@dataclass(frozen=True, slots=True)
class LandmarkFix:
    """LANDING_TARGET: landmark ``landmark`` (``target_num``) lies (``d_east``, ``d_north``) m from
    the vehicle in the mission frame; ``measured_s`` the sender's measurement time
    (``time_usec``), None when it sends none (0)."""

    sysid: int
    compid: int
    landmark: int
    d_east: float
    d_north: float
    measured_s: float | None
    kind: ClassVar[str] = "LANDING_TARGET"

    @property
    def fix(self) -> tuple[float, float]:
        return (self.d_east, self.d_north)


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS: the onboard sensors enabled and healthy (MAV_SYS_STATUS_SENSOR bits)."""

    sysid: int
    compid: int
    sensors_enabled: int
    sensors_health: int
    kind: ClassVar[str] = "SYS_STATUS"


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    """EXTENDED_SYS_STATE: whether the vehicle is on the ground, in the air, taking off, landing."""

    sysid: int
    compid: int
    landed: LandedState
    kind: ClassVar[str] = "EXTENDED_SYS_STATE"


@dataclass(frozen=True, slots=True)
class CommandAck:
    """COMMAND_ACK: ``command`` (MAV_CMD) and ``result`` (MAV_RESULT); the target is 0 when the
    ack names none (MAVLink 1)."""

    sysid: int
    compid: int
    command: int
    result: int
    target_system: int
    target_component: int
    kind: ClassVar[str] = "COMMAND_ACK"


@dataclass(frozen=True, slots=True)
class ParamValue:
    """PARAM_VALUE: a parameter's name ("" when unreadable) and value as sent."""

    sysid: int
    compid: int
    name: str
    value: float
    kind: ClassVar[str] = "PARAM_VALUE"


@dataclass(frozen=True, slots=True)
class StatusText:
    """STATUSTEXT: the text and its MAV_SEVERITY (0 emergency ... 7 debug)."""

    sysid: int
    compid: int
    text: str
    severity: int
    kind: ClassVar[str] = "STATUSTEXT"

    @property
    def warning(self) -> bool:
        """Severity WARNING or worse."""
        return self.severity <= 4


@dataclass(frozen=True, slots=True)
class Refused:
    """A message of ``kind`` whose content cannot be used, and why (e.g. "non-finite
    ATTITUDE", "fix rejected: absurd offset")."""

    sysid: int
    compid: int
    kind: str
    reason: str


@dataclass(frozen=True, slots=True)
class Other:
    """Any other message: it tells only that its sender is alive."""

    sysid: int
    compid: int
    kind: str


Message = (Heartbeat | LocalPosition | Attitude | LandmarkFix | SysStatus | ExtendedSysState
           | CommandAck | ParamValue | StatusText | Refused | Other)
