"""``onboard.link.decode``: MAVLink messages, packed and parsed by pymavlink as they come off the
wire (no sockets), become frozen, typed messages (``onboard.messages``) in the mission frame; bad
ones become ``Refused`` with the reason. The expected values are worked by hand from the frame
definitions: LOCAL_NED x is north, y is east, z is down; BODY_FRD x is forward, y is right,
turned by the heading (ATTITUDE.yaw, from north toward east); the mission x axis lies ``yaw_deg``
counter-clockwise from local east and the mission origin at local (east, north) = (E, N).

The setpoints go the other way (``Link.velocity_setpoint``/``position_setpoint``): mission-frame
vectors in, local NED on the wire, checked here by parsing what was sent."""
from __future__ import annotations

import dataclasses
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from lpmav.onboard import messages as m
from lpmav.onboard.frames import Origin
from lpmav.onboard.link import MAX_FIX_M, MAX_POSITION_M, MAX_SPEED_M_S, Link, decode

LOCAL_NED = mav.MAV_FRAME_LOCAL_NED
BODY_FRD = mav.MAV_FRAME_BODY_FRD
ARMED = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
#: Facing east: NED yaw 90 degrees is mission heading 0 when the frames coincide.
EAST = 0.0


def _wire(msg: object, *, sysid: int = 1, compid: int = 1) -> object:
    """A message as the autopilot's parser hands it over: packed by ``sysid``/``compid``, parsed."""
    sender = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    parsed = mav.MAVLink(None).parse_buffer(msg.pack(sender))  # type: ignore[attr-defined]
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def _fix(x: float, y: float, *, frame: int = LOCAL_NED, target: int = 2, valid: int = 1,
         time_usec: int = 123_456, sysid: int = 1, compid: int = 197) -> object:
    return _wire(mav.MAVLink_landing_target_message(time_usec, target, frame, 0.0, 0.0, 0.0, 0.0,
                                                    0.0, x=x, y=y, z=0.0, position_valid=valid),
                 sysid=sysid, compid=compid)


def _position(x: float, y: float, z: float, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0,
              *, boot_ms: int = 5000) -> object:
    return _wire(mav.MAVLink_local_position_ned_message(boot_ms, x, y, z, vx, vy, vz))


def _attitude(roll: float, pitch: float, yaw: float, *, boot_ms: int = 5000) -> object:
    return _wire(mav.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0))


def _landmark(got: m.Message, landmark: int, fix: tuple[float, float]) -> m.LandmarkFix:
    assert isinstance(got, m.LandmarkFix), got
    assert got.landmark == landmark
    assert got.fix == pytest.approx(fix, abs=1e-6)  # float32 on the wire
    return got


# --- LANDING_TARGET -------------------------------------------------------------------------

def test_a_local_ned_fix_swaps_north_east_into_east_north() -> None:
    # 3 m north, 4 m east of the vehicle; mission frame = local ENU
    got = _landmark(decode(_fix(3.0, 4.0, target=2), Origin(), None), 2, (4.0, 3.0))
    assert (got.sysid, got.compid, got.kind) == (1, 197, "LANDING_TARGET")
    assert got.measured_s == pytest.approx(0.123456)


def test_a_fix_without_a_measurement_time_says_so() -> None:
    got = decode(_fix(3.0, 4.0, time_usec=0), Origin(), None)
    assert isinstance(got, m.LandmarkFix) and got.measured_s is None


def test_a_local_ned_fix_is_turned_into_a_rotated_mission_frame() -> None:
    # mission x points north (yaw 90): 3 m north is +3 in x, 4 m east is -4 in y (y points west);
    # the origin's offset does not move an offset
    _landmark(decode(_fix(3.0, 4.0), Origin(10.0, -5.0, 90.0), None), 2, (3.0, -4.0))


@pytest.mark.parametrize(("forward", "right", "heading", "fix"), [
    (2.0, 1.0, 0.0, (2.0, -1.0)),                  # facing mission +x: right is -y
    (2.0, 1.0, math.pi / 2, (1.0, 2.0)),           # facing +y: forward +y, right +x
    (1.0, 0.0, math.radians(225), (-math.sqrt(0.5), -math.sqrt(0.5))),
    (0.0, 1.0, math.pi, (0.0, 1.0)),               # facing -x: right is +y
])
def test_a_body_frd_fix_is_turned_by_the_mission_heading(forward: float, right: float,
                                                         heading: float,
                                                         fix: tuple[float, float]) -> None:
    _landmark(decode(_fix(forward, right, frame=BODY_FRD), Origin(), heading), 2, fix)


@pytest.mark.parametrize("origin", [Origin(), Origin(3.0, -2.0, 90.0), Origin(0.0, 0.0, -30.0)])
@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, 225.0, -40.0])
def test_a_body_frd_fix_agrees_with_the_same_fix_in_local_ned(origin: Origin,
                                                              yaw_deg: float) -> None:
    """The heading as the link decodes it from ATTITUDE turns a body-frame fix to the same
    mission-frame fix as the sender's own LOCAL_NED report of it, whatever the --origin."""
    yaw = math.radians(yaw_deg)
    heading = decode(_attitude(0.0, 0.0, yaw), origin, None)
    assert isinstance(heading, m.Attitude)
    forward, right = 2.5, -1.25
    north = math.cos(yaw) * forward - math.sin(yaw) * right
    east = math.sin(yaw) * forward + math.cos(yaw) * right
    body = _landmark(decode(_fix(forward, right, frame=BODY_FRD), origin, heading.yaw), 2,
                     decode(_fix(north, east), origin, None).fix)  # type: ignore[union-attr]
    assert body.landmark == 2


def test_a_body_frd_fix_before_any_heading_is_refused() -> None:
    assert decode(_fix(2.0, 1.0, frame=BODY_FRD), Origin(), None) == m.Refused(
        1, 197, "LANDING_TARGET", "fix rejected: body frame fix before any ATTITUDE")


@pytest.mark.parametrize(("x", "y", "valid", "frame", "reason"), [
    (1.0, 1.0, 0, LOCAL_NED, "position not valid"),
    (math.nan, 1.0, 1, LOCAL_NED, "absurd offset"),
    (1.0, math.inf, 1, LOCAL_NED, "absurd offset"),
    (math.nan, 0.0, 1, BODY_FRD, "absurd offset"),
    (MAX_FIX_M * 1.5, 0.0, 1, LOCAL_NED, "absurd offset"),
    (0.0, -MAX_FIX_M * 1.5, 1, BODY_FRD, "absurd offset"),
    (1.0, 1.0, 1, mav.MAV_FRAME_GLOBAL, f"unsupported frame {mav.MAV_FRAME_GLOBAL}"),
])
def test_bad_fixes_are_refused_with_the_reason(x: float, y: float, valid: int, frame: int,
                                               reason: str) -> None:
    got = decode(_fix(x, y, frame=frame, valid=valid), Origin(), EAST)
    assert got == m.Refused(1, 197, "LANDING_TARGET", f"fix rejected: {reason}")


# --- telemetry ------------------------------------------------------------------------------

def test_local_position_is_in_the_mission_frame() -> None:
    # 3 m north, 4 m east, 1.5 m up; moving 0.2 m/s north, 0.1 m/s east, 0.3 m/s up
    got = decode(_position(3.0, 4.0, -1.5, 0.2, 0.1, -0.3, boot_ms=777), Origin(), None)
    assert isinstance(got, m.LocalPosition) and got.boot_ms == 777
    assert got.position == pytest.approx((4.0, 3.0, 1.5))
    assert got.velocity == pytest.approx((0.1, 0.2, 0.3))


def test_local_position_applies_the_origin_to_points_not_to_velocities() -> None:
    # the mission origin at local (east 10, north -5), its x axis pointing north: local
    # (east 4, north 3) is 8 m along mission x (north) and 6 m along mission y (west) from it
    got = decode(_position(3.0, 4.0, -2.0, 1.0, 0.0, 0.0), Origin(10.0, -5.0, 90.0), None)
    assert isinstance(got, m.LocalPosition)
    assert got.position == pytest.approx((8.0, 6.0, 2.0))
    assert got.velocity == pytest.approx((1.0, 0.0, 0.0))  # 1 m/s north = mission +x


@pytest.mark.parametrize(("values", "reason"), [
    ((math.nan, 0, 0, 0, 0, 0), "non-finite LOCAL_POSITION_NED"),
    ((0, 0, 0, 0, math.inf, 0), "non-finite LOCAL_POSITION_NED"),
    ((MAX_POSITION_M * 2, 0, 0, 0, 0, 0), "absurd LOCAL_POSITION_NED"),
    ((0, 0, 0, 0, 0, -MAX_SPEED_M_S * 2), "absurd LOCAL_POSITION_NED"),
])
def test_bad_local_positions_are_refused(values: tuple[float, ...], reason: str) -> None:
    assert decode(_position(*values), Origin(), None) == m.Refused(1, 1, "LOCAL_POSITION_NED",
                                                                    reason)


@pytest.mark.parametrize(("origin_deg", "yaw_deg", "heading_deg"), [
    (0.0, 0.0, 90.0),     # facing north: mission +y
    (0.0, 90.0, 0.0),     # facing east: mission +x
    (0.0, 180.0, -90.0),  # facing south
    (90.0, 0.0, 0.0),     # mission x points north: facing north is heading 0
    (30.0, 90.0, -30.0),
])
def test_attitude_is_flu_in_the_mission_frame(origin_deg: float, yaw_deg: float,
                                              heading_deg: float) -> None:
    got = decode(_attitude(0.1, 0.2, math.radians(yaw_deg), boot_ms=9), Origin(0, 0, origin_deg),
                 None)
    assert isinstance(got, m.Attitude) and got.boot_ms == 9
    # float32 on the wire; FRD pitch up is FLU negative
    assert (got.roll, got.pitch) == pytest.approx((0.1, -0.2), abs=1e-6)
    assert got.yaw == pytest.approx(math.radians(heading_deg), abs=1e-6)


@pytest.mark.parametrize("angles", [(math.nan, 0, 0), (0, math.inf, 0), (0, 0, -math.inf)])
def test_non_finite_attitude_is_refused(angles: tuple[float, float, float]) -> None:
    assert decode(_attitude(*angles), Origin(), None) == m.Refused(1, 1, "ATTITUDE",
                                                                    "non-finite ATTITUDE")


@pytest.mark.parametrize(("autopilot", "custom_mode", "flavor", "mode"), [
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 4, "ardupilot", "GUIDED"),
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 99, "ardupilot", "MODE99"),
    (mav.MAV_AUTOPILOT_PX4, 6 << 16, "px4", "OFFBOARD"),
    (mav.MAV_AUTOPILOT_PX4, (4 << 16) | (3 << 24), "px4", "HOLD"),
    (mav.MAV_AUTOPILOT_INVALID, 4, None, "?"),  # a GCS or a camera
])
def test_heartbeat_names_the_flavor_and_the_mode(autopilot: int, custom_mode: int,
                                                 flavor: str | None, mode: str) -> None:
    for base_mode, armed in ((ARMED, True), (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, False)):
        hb = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, autopilot, base_mode,
                                           custom_mode, mav.MAV_STATE_ACTIVE, 3)
        assert decode(_wire(hb, sysid=7, compid=1), Origin(), None) == m.Heartbeat(
            7, 1, flavor, mode, armed)  # type: ignore[arg-type]


def test_the_other_messages_the_flight_reads() -> None:
    o = Origin(1.0, 2.0, 45.0)  # none of these depends on the frame
    assert decode(_wire(mav.MAVLink_sys_status_message(0b111, 0b111, 0b101, 500, 12000, -1, 50,
                                                       0, 0, 0, 0, 0, 0)), o, None) == \
        m.SysStatus(1, 1, 0b111, 0b101)
    for state, name in ((mav.MAV_LANDED_STATE_ON_GROUND, "on_ground"),
                        (mav.MAV_LANDED_STATE_IN_AIR, "in_air"),
                        (mav.MAV_LANDED_STATE_TAKEOFF, "takeoff"),
                        (mav.MAV_LANDED_STATE_LANDING, "landing"),
                        (mav.MAV_LANDED_STATE_UNDEFINED, "undefined"), (42, "undefined")):
        assert decode(_wire(mav.MAVLink_extended_sys_state_message(0, state)), o, None) == \
            m.ExtendedSysState(1, 1, name)  # type: ignore[arg-type]
    ack = mav.MAVLink_command_ack_message(mav.MAV_CMD_COMPONENT_ARM_DISARM,
                                          mav.MAV_RESULT_TEMPORARILY_REJECTED, 0, 0, 255, 191)
    assert decode(_wire(ack), o, None) == m.CommandAck(
        1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_RESULT_TEMPORARILY_REJECTED, 255, 191)
    param = mav.MAVLink_param_value_message(b"GUID_TIMEOUT", 3.0, mav.MAV_PARAM_TYPE_REAL32, 900, 7)
    assert decode(_wire(param), o, None) == m.ParamValue(1, 1, "GUID_TIMEOUT", 3.0)
    text = decode(_wire(mav.MAVLink_statustext_message(mav.MAV_SEVERITY_WARNING,
                                                       b"PreArm: EKF not ready")), o, None)
    assert text == m.StatusText(1, 1, "PreArm: EKF not ready", mav.MAV_SEVERITY_WARNING)
    assert isinstance(text, m.StatusText) and text.warning
    assert not m.StatusText(1, 1, "", mav.MAV_SEVERITY_INFO).warning
    vfr = mav.MAVLink_vfr_hud_message(0.0, 0.0, 90, 50, 1.5, 0.0)
    assert decode(_wire(vfr), o, None) == m.Other(1, 1, "VFR_HUD")


def test_a_nan_parameter_value_decodes_as_sent() -> None:
    """The value is the vehicle's to judge (it keeps only finite ones): decoded as sent."""
    param = mav.MAVLink_param_value_message(b"COM_OF_LOSS_T", math.nan, 9, 900, 7)
    got = decode(_wire(param), Origin(), None)
    assert isinstance(got, m.ParamValue) and got.name == "COM_OF_LOSS_T"
    assert math.isnan(got.value)


def test_decoded_messages_are_frozen() -> None:
    got = decode(_position(1.0, 2.0, -1.0), Origin(), None)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.east = 0.0  # type: ignore[misc,union-attr]


# --- setpoints ------------------------------------------------------------------------------

class _Sent:
    """Captures what a Link sends (its pymavlink connection's ``mav.send``), parsed back."""

    def __init__(self, link: Link) -> None:
        self.frames: list[object] = []
        link.mav.send = lambda msg, force_mavlink1=False: self.frames.append(  # type: ignore
            mav.MAVLink(None).parse_buffer(msg.pack(mav.MAVLink(None)))[0])  # type: ignore


@pytest.fixture
def link() -> object:
    out = Link("udpout:127.0.0.1:31517")  # nothing is sent to it: mav.send is replaced
    yield out
    out.close()


def test_a_velocity_setpoint_goes_out_in_local_ned(link: Link) -> None:
    sent = _Sent(link)
    link.origin = Origin(10.0, -5.0, 90.0)  # mission x points north
    got = link.velocity_setpoint(1234, (0.5, 0.25, 0.2))
    wire = sent.frames[-1]
    assert got.v_ned == pytest.approx((0.5, -0.25, -0.2)) and got.p_ned is None
    assert (wire.vx, wire.vy, wire.vz) == pytest.approx((0.5, -0.25, -0.2))  # type: ignore
    assert wire.type_mask == 3527 and wire.coordinate_frame == LOCAL_NED  # type: ignore
    link.velocity_setpoint(1235, (0.0, 0.0, 0.0), (1.0, 0.0))
    wire = sent.frames[-1]
    # 1 m/s^2 along mission x, which points north
    assert (wire.afx, wire.afy, wire.afz) == pytest.approx((1.0, 0.0, 0.0))  # type: ignore
    assert wire.type_mask == 3079  # type: ignore[attr-defined]


def test_a_position_setpoint_goes_out_in_local_ned(link: Link) -> None:
    sent = _Sent(link)
    link.origin = Origin(10.0, -5.0, 90.0)
    # mission (8, 6) is local (east 4, north 3), as in the LocalPosition test above
    got = link.position_setpoint(99, (8.0, 6.0, 1.5), (0.1, 0.0, 0.0))
    wire = sent.frames[-1]
    assert got.p_ned == pytest.approx((3.0, 4.0, -1.5))
    assert (wire.x, wire.y, wire.z) == pytest.approx((3.0, 4.0, -1.5))  # type: ignore
    assert (wire.vx, wire.vy, wire.vz) == pytest.approx((0.1, 0.0, 0.0))  # type: ignore
    assert got.v_ned == pytest.approx((0.1, 0.0, 0.0))
    assert wire.type_mask == 3520  # type: ignore[attr-defined]
