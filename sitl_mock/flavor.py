"""The two flavors: ArduPilot Copter and PX4, as their MAVLink interfaces behave.

ArduPilot Copter: ``custom_mode`` is the mode number (STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5,
RTL 6, LAND 9, POSHOLD 16, BRAKE 17); refusals answer ``MAV_RESULT_FAILED`` with a "PreArm:" or
"Mode change failed:" STATUSTEXT, as ``GCS_MAVLINK`` does; velocity and acceleration setpoints
time out after ``GUID_TIMEOUT`` (3 s) and the vehicle hovers; ``MAV_CMD_NAV_TAKEOFF`` only armed,
landed and in GUIDED; GUIDED setpoints do not lift a landed vehicle.

PX4: ``custom_mode`` = main mode << 16 | sub mode << 24 (px4_custom_mode.h); refusals answer
``MAV_RESULT_TEMPORARILY_REJECTED``; OFFBOARD needs setpoints streaming faster than 2 Hz for a
second; losing them for ``COM_OF_LOSS_T`` (1 s) in OFFBOARD switches to Hold and, after
``COM_FAIL_ACT_T`` (5 s), to Land. Offboard setpoints with an upward velocity take off.
"""
from __future__ import annotations

import math
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from . import setpoint as sp
from . import telemetry as tm
from .autopilot import STREAM_GAP_S, Autopilot, Mode, Out, Param, Refusal
from .vehicle import HOVER, State, Target

FlavorName = Literal["ardupilot", "px4"]

_STAB = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_AP_GUIDED = _STAB | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
_PX4_AUTO = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
             | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
_CAPS = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
         | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
         | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)
_REAL32, _INT8 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT8
_INT16, _INT32 = mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT32
_TEMP = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
#: PX4 wants the setpoint stream to have lasted this long (s) before OFFBOARD may be entered.
_PX4_STREAM_MIN_S = 1.0


class ArduCopter(Autopilot):
    """ArduPilot Copter 4.5 in GUIDED, as seen over MAVLink."""

    autopilot_type = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    modes = (
        Mode("STABILIZE", 0, "manual", True, False, _STAB, "STABILIZE"),
        Mode("ALT_HOLD", 2, "manual", True, False, _STAB, "ALT_HOLD"),
        Mode("GUIDED", 4, "guided", True, True, _AP_GUIDED, "GUIDED"),
        Mode("LOITER", 5, "hold", True, True, _AP_GUIDED, "LOITER"),
        Mode("RTL", 6, "rtl", False, True, _AP_GUIDED, "RTL"),
        Mode("LAND", 9, "land", False, False, _STAB, "LAND"),
        Mode("POSHOLD", 16, "hold", True, True, _AP_GUIDED, "POSHOLD"),
        Mode("BRAKE", 17, "hold", False, True, _AP_GUIDED, "BRAKE"),
    )
    initial_mode = "STABILIZE"
    version = tm.VersionInfo(_CAPS | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, 4, 5, 7)
    grouped_masks = True
    bytewise_params = False
    set_mode_ack_command = mavlink.MAVLINK_MSG_ID_SET_MODE
    force_arm = 2989

    def default_params(self) -> dict[str, Param]:
        """A few real Copter parameters; GUID_TIMEOUT, DISARM_DELAY, LAND_SPEED and
        WPNAV_SPEED_UP change the behaviour."""
        return {"SYSID_THISMAV": Param(self.sysid, _INT8), "GUID_TIMEOUT": Param(3.0, _REAL32),
                "DISARM_DELAY": Param(10, _INT8), "LAND_SPEED": Param(50, _INT16),
                "WPNAV_SPEED_UP": Param(250.0, _REAL32), "FRAME_CLASS": Param(1, _INT8)}

    def decode_mode(self, base_mode: int, custom_mode: int, sub_mode: int) -> Mode | None:
        """Copter's mode number in param2 / SET_MODE.custom_mode (custom mode flag required)."""
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        return next((m for m in self.modes if m.custom_mode == custom_mode), None)

    def mode_refusal(self, mode: Mode, state: State) -> Refusal | None:
        """Position modes need the estimator."""
        if mode.needs_position and not self.ready:
            return mavlink.MAV_RESULT_FAILED, f"Mode change failed: {mode.label} requires position"
        return None

    def arm_refusal(self, state: State) -> Refusal | None:
        """Pre-arm checks: estimator ready and an armable mode."""
        if not self.ready:
            why = "Need Position Estimate" if self.mode.needs_position else "AHRS not healthy"
            return mavlink.MAV_RESULT_FAILED, f"PreArm: {why}"
        if not self.mode.armable:
            return mavlink.MAV_RESULT_FAILED, "Arm: Mode not armable"
        return None

    def arm_denied(self) -> Refusal:
        """AP_Arming's hardware safety switch check, reported as every pre-arm failure is."""
        return mavlink.MAV_RESULT_FAILED, "PreArm: Hardware safety switch"

    def disarm_refusal(self, state: State) -> Refusal | None:
        """Copter refuses a MAVLink disarm in flight unless forced."""
        if not state.on_ground:
            return mavlink.MAV_RESULT_FAILED, "Disarm: vehicle is flying"
        return None

    def takeoff(self, altitude: float, state: State) -> tuple[int, Out]:
        """Only armed, landed and in GUIDED; altitude above home in metres (NaN: the world's)."""
        alt = self.world.altitude if math.isnan(altitude) else altitude
        if self.mode.kind != "guided" or not self.armed or not self.landed or not alt > 0:
            return mavlink.MAV_RESULT_FAILED, []
        self.takeoff_alt, self.setpoint = alt, None
        return mavlink.MAV_RESULT_ACCEPTED, [tm.statustext(mavlink.MAV_SEVERITY_INFO,
                                                           f"Takeoff to {alt:.1f} m")]

    def accept_setpoint(self, setpoint: sp.Setpoint) -> None:
        """GUIDED only; a new setpoint ends the takeoff (and its altitude hold)."""
        if self.mode.kind == "guided":
            self.setpoint, self.takeoff_alt = setpoint, None

    def mode_setpoint(self, state: State) -> Target:
        """The last setpoint; velocity and acceleration drop after GUID_TIMEOUT."""
        if self.landed or self.setpoint is None:
            return HOVER
        setpoint = self.setpoint
        if setpoint.has_motion and state.t - setpoint.t > self.param("GUID_TIMEOUT"):
            setpoint = setpoint.without_motion()
        return sp.target(setpoint)

    def on_mode_entry(self, mode: Mode, state: State) -> None:
        """Entering GUIDED starts from a stop, as ModeGuided::init does."""
        self.setpoint = None

    def disarm_delay_s(self) -> float | None:
        """LAND and RTL disarm on touchdown (land detector, 1 s); otherwise DISARM_DELAY."""
        if self.mode.kind in ("land", "rtl") and self.took_off:
            return 1.0
        delay = self.param("DISARM_DELAY")
        return delay if delay > 0 else None

    def takeoff_speed(self) -> float:
        """WPNAV_SPEED_UP, cm/s -> m/s."""
        return self.param("WPNAV_SPEED_UP") / 100.0

    def land_speed(self) -> float:
        """LAND_SPEED, cm/s -> m/s."""
        return self.param("LAND_SPEED") / 100.0

    def text(self, event: str, mode: Mode | None = None) -> str:
        """Copter's wording."""
        texts = {"ready": "EKF3 IMU0 origin set", "armed": "Arming motors",
                 "disarmed_command": "Disarming motors", "disarmed_auto": "Disarming motors",
                 "landed": "Land complete"}
        return f"Mode {mode.label}" if mode is not None else texts[event]


class Px4(Autopilot):
    """PX4 1.15 multicopter in OFFBOARD, as seen over MAVLink."""

    autopilot_type = mavlink.MAV_AUTOPILOT_PX4
    modes = (
        Mode("MANUAL", 1 << 16, "manual", True, False, _STAB, "Manual"),
        Mode("ALTCTL", 2 << 16, "manual", True, False, _STAB, "Altitude"),
        Mode("POSCTL", 3 << 16, "manual", True, True, _STAB, "Position"),
        Mode("TAKEOFF", 4 << 16 | 2 << 24, "takeoff", True, True, _PX4_AUTO, "Takeoff"),
        Mode("LOITER", 4 << 16 | 3 << 24, "hold", True, True, _PX4_AUTO, "Hold"),
        Mode("RTL", 4 << 16 | 5 << 24, "rtl", False, True, _PX4_AUTO, "Return"),
        Mode("LAND", 4 << 16 | 6 << 24, "land", False, False, _PX4_AUTO, "Land"),
        Mode("OFFBOARD", 6 << 16, "offboard", True, True, _PX4_AUTO, "Offboard"),
        Mode("STABILIZED", 7 << 16, "manual", True, False, _STAB, "Stabilized"),
    )
    initial_mode = "LOITER"
    version = tm.VersionInfo(_CAPS | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                             1, 15, 0)
    grouped_masks = False
    bytewise_params = True
    set_mode_ack_command = mavlink.MAV_CMD_DO_SET_MODE
    force_arm = 21196

    def default_params(self) -> dict[str, Param]:
        """A few real PX4 parameters; all but MAV_SYS_ID/MAV_TYPE change the behaviour."""
        return {"MAV_SYS_ID": Param(self.sysid, _INT32), "MAV_TYPE": Param(2, _INT32),
                "COM_OF_LOSS_T": Param(1.0, _REAL32), "COM_FAIL_ACT_T": Param(5.0, _REAL32),
                "COM_DISARM_LAND": Param(2.0, _REAL32), "COM_DISARM_PRFLT": Param(10.0, _REAL32),
                "MIS_TAKEOFF_ALT": Param(self.world.altitude, _REAL32),
                "MPC_LAND_SPEED": Param(0.7, _REAL32), "MPC_TKO_SPEED": Param(1.5, _REAL32)}

    def decode_mode(self, base_mode: int, custom_mode: int, sub_mode: int) -> Mode | None:
        """DO_SET_MODE: param2 main, param3 sub; SET_MODE (sub_mode -1): the packed custom_mode."""
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        main, sub = custom_mode, sub_mode
        if sub_mode < 0:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        packed = (main << 16) | ((sub if main == 4 else 0) << 24)
        return next((m for m in self.modes if m.custom_mode == packed), None)

    def unknown_mode_result(self) -> int:
        """PX4 denies a mode it does not know."""
        return int(mavlink.MAV_RESULT_DENIED)

    def stream_ok(self, t: float) -> bool:
        """Setpoints arriving faster than 2 Hz for at least a second, the last one fresh."""
        if self.stream_start is None or self.stream_last is None:
            return False
        return t - self.stream_last <= STREAM_GAP_S and t - self.stream_start >= _PX4_STREAM_MIN_S

    def mode_refusal(self, mode: Mode, state: State) -> Refusal | None:
        """Position modes need the estimator; OFFBOARD needs the setpoint stream."""
        if (mode.needs_position and not self.ready) or (
                mode.kind == "offboard" and not self.stream_ok(state.t)):
            return _TEMP, f"Switching to {mode.label} is currently not available"
        return None

    def arm_refusal(self, state: State) -> Refusal | None:
        """Health checks (estimator) and a mode that allows arming."""
        if not self.ready:
            return _TEMP, "Preflight Fail: local position estimate invalid"
        if not self.mode.armable:
            return _TEMP, f"Arming denied: not possible in {self.mode.label}"
        if self.mode.kind == "offboard" and not self.stream_ok(state.t):
            return _TEMP, "Arming denied: no offboard signal"
        return None

    def arm_denied(self) -> Refusal:
        """The safety button health check, as Commander reports a failed arming check."""
        return _TEMP, "Preflight Fail: Press safety button first"

    def disarm_refusal(self, state: State) -> Refusal | None:
        """No disarm in the air unless forced."""
        if not state.on_ground:
            return mavlink.MAV_RESULT_DENIED, "Disarming denied: not landed"
        return None

    def takeoff(self, altitude: float, state: State) -> tuple[int, Out]:
        """Switch to Takeoff; param7 NaN takes MIS_TAKEOFF_ALT (home is reported at 0 m AMSL, so
        an AMSL altitude is an altitude above home)."""
        alt = self.param("MIS_TAKEOFF_ALT") if math.isnan(altitude) else altitude
        if not self.ready:
            return _TEMP, [tm.statustext(mavlink.MAV_SEVERITY_WARNING,
                                         "Switching to Takeoff is currently not available")]
        if not alt > 0:
            return mavlink.MAV_RESULT_DENIED, []
        out = self.set_mode(self.mode_named("TAKEOFF"), state)
        self.takeoff_alt = alt
        return mavlink.MAV_RESULT_ACCEPTED, out

    def takeoff_complete(self, state: State) -> Out:
        """Takeoff ends in Hold."""
        if self.mode.kind != "takeoff":
            return []
        return self.set_mode(self.mode_named("LOITER"), state)

    def accept_setpoint(self, setpoint: sp.Setpoint) -> None:
        """Kept in every mode (the stream is what OFFBOARD needs); OFFBOARD flies the last one."""
        self.setpoint = setpoint

    def mode_setpoint(self, state: State) -> Target:
        """OFFBOARD: the last setpoint (its loss is a failsafe, see ``failsafes``)."""
        return HOVER if self.setpoint is None else sp.target(self.setpoint)

    def failsafes(self, state: State) -> Out:
        """Offboard loss: Hold at once, Land after COM_FAIL_ACT_T if still flying."""
        last = self.stream_last
        if self.mode.kind == "offboard" and (last is None
                                             or state.t - last > self.param("COM_OF_LOSS_T")):
            out = self.set_mode(self.mode_named("LOITER"), state, announce=False)
            self.failsafe_since = state.t if self.armed else None
            return out + [tm.statustext(mavlink.MAV_SEVERITY_CRITICAL,
                                        "Failsafe activated: no offboard signal, Hold")]
        since = self.failsafe_since
        if (since is not None and self.mode.kind == "hold" and not state.on_ground
                and state.t - since >= self.param("COM_FAIL_ACT_T")):
            out = self.set_mode(self.mode_named("LAND"), state, announce=False)
            self.failsafe_since = since
            return out + [tm.statustext(mavlink.MAV_SEVERITY_CRITICAL,
                                        "Failsafe: no offboard signal, landing")]
        return []

    def disarm_delay_s(self) -> float | None:
        """COM_DISARM_LAND after a flight, COM_DISARM_PRFLT if it never took off."""
        delay = self.param("COM_DISARM_LAND" if self.took_off else "COM_DISARM_PRFLT")
        return delay if delay > 0 else None

    def takeoff_speed(self) -> float:
        """MPC_TKO_SPEED (m/s)."""
        return self.param("MPC_TKO_SPEED")

    def land_speed(self) -> float:
        """MPC_LAND_SPEED (m/s)."""
        return self.param("MPC_LAND_SPEED")

    def text(self, event: str, mode: Mode | None = None) -> str:
        """PX4's wording."""
        auto = "Disarmed by landing" if self.took_off else "Disarmed by auto preflight disarming"
        texts = {"ready": "Ready for takeoff!", "armed": "Armed by external command",
                 "disarmed_command": "Disarmed by external command", "disarmed_auto": auto,
                 "landed": "Landing detected"}
        return f"Switched to {mode.label}" if mode is not None else texts[event]


FLAVORS: dict[str, type[Autopilot]] = {"ardupilot": ArduCopter, "px4": Px4}
