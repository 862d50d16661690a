"""MAVLink adapter: pure decode/encode helpers, and a ``Link`` that owns the pymavlink connection.

Messages from anyone but the configured autopilot (system and component id) are counted and
ignored; malformed or absurd fixes never reach the controller. MAVLink 2 throughout.
"""
from __future__ import annotations

import math
import os
import select
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from . import frames  # noqa: E402
from .errors import LinkError  # noqa: E402

Flavor = Literal["ardupilot", "px4"]

#: ArduPilot Copter modes (custom_mode) we use or report.
COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
                6: "RTL", 7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS",
                21: "SMART_RTL"}
COPTER_MODE_IDS = {name: k for k, name in COPTER_MODES.items()}
#: PX4 main modes (bits 16-23 of custom_mode) and AUTO sub modes (bits 24-31).
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
            7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                8: "FOLLOW_TARGET", 9: "PRECLAND"}
PX4_MODE_IDS = {"OFFBOARD": (6, 0), "HOLD": (4, 3), "LAND": (4, 6), "POSCTL": (3, 0)}

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity only (ignore position, acceleration,
#: yaw, yaw rate) -- 3527 as ArduPilot and PX4 document; with acceleration: 3079.
MASK_VELOCITY = 3527
MASK_VELOCITY_ACCEL = 3079


def flavor_of(heartbeat: Any) -> Flavor | None:
    """The autopilot flavor of a HEARTBEAT, or None for non-autopilots (GCS, cameras)."""
    if heartbeat.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if heartbeat.autopilot == mav.MAV_AUTOPILOT_PX4:
        return "px4"
    return None


def mode_name(flavor: Flavor, custom_mode: int) -> str:
    """Human mode name of a custom_mode (e.g. GUIDED, OFFBOARD, HOLD)."""
    if flavor == "ardupilot":
        return COPTER_MODES.get(custom_mode, f"MODE{custom_mode}")
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        name = PX4_AUTO_SUB.get(sub, f"AUTO{sub}")
        return "HOLD" if name == "LOITER" else name
    return PX4_MAIN.get(main, f"MAIN{main}")


def guided_mode(flavor: Flavor) -> str:
    """The mode in which the autopilot follows our setpoints."""
    return "GUIDED" if flavor == "ardupilot" else "OFFBOARD"


def hold_mode(flavor: Flavor) -> str:
    """The mode that holds position when we stop (BRAKE stops at once, then we LOITER)."""
    return "LOITER" if flavor == "ardupilot" else "HOLD"


def set_mode_params(flavor: Flavor, name: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE param1..3 for a mode name."""
    flag = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if flavor == "ardupilot":
        return (flag, float(COPTER_MODE_IDS[name]), 0.0)
    main, sub = PX4_MODE_IDS[name]
    return (flag, float(main), float(sub))


@dataclass(frozen=True, slots=True)
class RawFix:
    """A decoded LANDING_TARGET: landmark id and the fix in the mission frame (d_east, d_north)."""

    landmark: int
    fix: tuple[float, float]


#: A fix farther than this (m) is not an indoor landmark: rejected as absurd.
MAX_FIX_M = 1000.0


def decode_fix(msg: Any, origin: frames.Origin, yaw_rad: float | None) -> RawFix | str:
    """Decode a LANDING_TARGET into a mission-frame fix, or return why it is rejected."""
    if not msg.position_valid:
        return "position not valid"
    x, y = float(msg.x), float(msg.y)
    if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > MAX_FIX_M:
        return "absurd offset"
    if msg.frame == mav.MAV_FRAME_LOCAL_NED:
        return RawFix(int(msg.target_num), frames.local_ned_fix_to_mission(x, y, origin))
    if msg.frame == mav.MAV_FRAME_BODY_FRD:
        if yaw_rad is None:
            return "body frame fix before any ATTITUDE"
        return RawFix(int(msg.target_num), frames.body_frd_fix_to_mission(x, y, yaw_rad, origin))
    return f"unsupported frame {msg.frame}"


@dataclass
class LinkStats:
    """Counters of what the link ignored or rejected, by reason."""

    ignored: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1


Tap = Callable[[str, Any, bytes], None]


class Link:
    """One MAVLink connection (pymavlink connection string, e.g. ``udp:127.0.0.1:14550``).

    ``tap(direction, msg, raw_bytes)`` sees every message both ways (for the flight recorder).
    """

    def __init__(self, url: str, *, source_system: int = 255, source_component: int = 191,
                 tap: Tap | None = None) -> None:
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component,
                                                   dialect="ardupilotmega", autoreconnect=True)
        except Exception as e:  # pymavlink raises bare Exceptions and OSErrors alike
            raise LinkError(f"cannot open {url}: {e}") from None
        self.url = url
        self.mav = self.conn.mav
        self.stats = LinkStats()
        self.tap = tap
        self.target_system = 0
        self.target_component = 0
        self._fd = getattr(self.conn, "fd", None)

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    def wait_readable(self, timeout_s: float) -> None:
        """Sleep until data arrives or the timeout passes."""
        if timeout_s <= 0:
            return
        if self._fd is not None:
            try:
                select.select([self._fd], [], [], timeout_s)
                return
            except (OSError, ValueError):
                pass
        import time
        time.sleep(timeout_s)

    def receive(self) -> list[Any]:
        """Every message waiting, decoded; bad frames are counted, not returned."""
        out = []
        for _ in range(10_000):
            try:
                msg = self.conn.recv_msg()
            except Exception:  # a malformed frame can make pymavlink's parser raise
                self.stats.count("unparsable frame")
                continue
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.stats.count("bad frame (CRC or truncated)")
                continue
            if self.tap is not None:
                self.tap("in", msg, bytes(msg.get_msgbuf()))
            out.append(msg)
        return out

    def send(self, msg: Any) -> None:
        """Send one message (built with ``self.mav.*_encode``)."""
        try:
            self.mav.send(msg)
        except OSError as e:
            self.stats.count(f"send failed: {e.strerror or e}")
            return
        if self.tap is not None:
            self.tap("out", msg, bytes(msg.get_msgbuf()))

    # --- messages ---------------------------------------------------------------------------

    def heartbeat(self) -> None:
        """Our own heartbeat, as a companion computer."""
        self.send(self.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                            mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE))

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.target_system, self.target_component,
                                               command, 0, *p))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / rate_hz)

    def set_mode(self, flavor: Flavor, name: str) -> None:
        self.command(mav.MAV_CMD_DO_SET_MODE, *set_mode_params(flavor, name))

    def arm(self, arm: bool = True) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff(self, altitude_m: float) -> None:
        self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, altitude_m)

    def land(self) -> None:
        self.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0.0)

    def velocity_setpoint(self, t_boot_ms: int, v_ned: tuple[float, float, float],
                          a_ned: tuple[float, float, float] | None = None) -> Any:
        """SET_POSITION_TARGET_LOCAL_NED with velocity (and acceleration); returns the message."""
        mask = MASK_VELOCITY if a_ned is None else MASK_VELOCITY_ACCEL
        a = a_ned or (0.0, 0.0, 0.0)
        msg = self.mav.set_position_target_local_ned_encode(
            t_boot_ms & 0xFFFFFFFF, self.target_system, self.target_component,
            mav.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, v_ned[0], v_ned[1], v_ned[2],
            a[0], a[1], a[2], 0.0, 0.0)
        self.send(msg)
        return msg
