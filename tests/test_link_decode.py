"""``onboard.link.decode_fix``: LANDING_TARGET messages, packed and parsed by pymavlink as they come
off the wire (no sockets), become mission-frame fixes (d_east, d_north); bad ones are refused
with a reason. The expected fixes are worked by hand from the frame definitions: LOCAL_NED x is
north, y is east; BODY_FRD x is forward, y is right, turned by the heading (ATTITUDE.yaw, from
north toward east); the mission x axis lies ``yaw_deg`` counter-clockwise from local east."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from lpmav.onboard.frames import Origin
from lpmav.onboard.link import MAX_FIX_M, RawFix, decode_fix

LOCAL_NED = mav.MAV_FRAME_LOCAL_NED
BODY_FRD = mav.MAV_FRAME_BODY_FRD


def _wire(x: float, y: float, *, frame: int = LOCAL_NED, target: int = 2,
          valid: int = 1) -> mav.MAVLink_landing_target_message:
    """A LANDING_TARGET as the autopilot's parser hands it over: packed, then parsed back."""
    sender = mav.MAVLink(None, srcSystem=1, srcComponent=197)
    sent = mav.MAVLink_landing_target_message(123_456, target, frame, 0.0, 0.0, 0.0, 0.0, 0.0,
                                              x=x, y=y, z=0.0, position_valid=valid)
    parsed = mav.MAVLink(None).parse_buffer(sent.pack(sender))
    assert parsed is not None and len(parsed) == 1
    return parsed[0]


def _close(got: RawFix | str, landmark: int, fix: tuple[float, float]) -> None:
    assert isinstance(got, RawFix), got
    assert got.landmark == landmark
    assert got.fix == pytest.approx(fix, abs=1e-6)


def test_a_local_ned_fix_swaps_north_east_into_east_north() -> None:
    # 3 m north, 4 m east of the vehicle; mission frame = local ENU
    _close(decode_fix(_wire(3.0, 4.0, target=2), Origin(), yaw_rad=None), 2, (4.0, 3.0))


def test_a_local_ned_fix_is_turned_into_a_rotated_mission_frame() -> None:
    # mission x points north (yaw 90): 3 m north is +3 in x, 4 m east is -4 in y (y points west);
    # the origin's offset does not move an offset
    got = decode_fix(_wire(3.0, 4.0), Origin(10.0, -5.0, 90.0), yaw_rad=None)
    _close(got, 2, (3.0, -4.0))


def test_a_body_frd_fix_is_rotated_by_the_heading() -> None:
    # facing east (yaw 90): 2 m forward is 2 m east, 1 m right is 1 m south
    _close(decode_fix(_wire(2.0, 1.0, frame=BODY_FRD), Origin(), yaw_rad=math.pi / 2),
           2, (2.0, -1.0))
    # facing south-west (yaw 225): 1 m forward is (-0.7071, -0.7071) east, north
    h = math.sqrt(0.5)
    _close(decode_fix(_wire(1.0, 0.0, frame=BODY_FRD), Origin(), yaw_rad=math.radians(225)),
           2, (-h, -h))
    # facing north (yaw 0) in a mission frame turned 90: forward = north = mission +x,
    # right = east = mission -y
    _close(decode_fix(_wire(2.0, 1.0, frame=BODY_FRD), Origin(0.0, 0.0, 90.0), yaw_rad=0.0),
           2, (2.0, -1.0))


def test_a_body_frd_fix_before_any_heading_is_refused() -> None:
    assert decode_fix(_wire(2.0, 1.0, frame=BODY_FRD), Origin(), yaw_rad=None) == \
        "body frame fix before any ATTITUDE"


@pytest.mark.parametrize(("x", "y", "valid", "frame", "reason"), [
    (1.0, 1.0, 0, LOCAL_NED, "position not valid"),
    (math.nan, 1.0, 1, LOCAL_NED, "absurd offset"),
    (1.0, math.inf, 1, LOCAL_NED, "absurd offset"),
    (MAX_FIX_M * 1.5, 0.0, 1, LOCAL_NED, "absurd offset"),
    (0.0, -MAX_FIX_M * 1.5, 1, BODY_FRD, "absurd offset"),
    (1.0, 1.0, 1, mav.MAV_FRAME_GLOBAL, f"unsupported frame {mav.MAV_FRAME_GLOBAL}"),
])
def test_bad_fixes_are_refused_with_the_reason(x: float, y: float, valid: int, frame: int,
                                               reason: str) -> None:
    assert decode_fix(_wire(x, y, frame=frame, valid=valid), Origin(), yaw_rad=0.0) == reason
