"""``onboard.frames``: known answers worked by hand, round trips, and parse_origin's errors."""
from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from lpmav.onboard import frames
from lpmav.onboard.frames import Origin

finite = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-720.0, 720.0, allow_nan=False)


def _close(a: tuple[float, float], b: tuple[float, float], tol: float = 1e-9) -> bool:
    return math.dist(a, b) <= tol * max(1.0, math.hypot(*a), math.hypot(*b))


def test_known_answers() -> None:
    """Mission x axis 90 degrees CCW from local east = local north; origin at local (2, -1)."""
    o = Origin(2.0, -1.0, 90.0)
    assert _close(frames.mission_to_local_enu((1.0, 0.0), o, point=True), (2.0, 0.0))
    assert _close(frames.mission_to_local_enu((1.0, 0.0), o, point=False), (0.0, 1.0))
    assert frames.ned_to_enu(3.0, 4.0) == (4.0, 3.0) and frames.enu_to_ned(4.0, 3.0) == (3.0, 4.0)
    # heading east (NED yaw 90 degrees): forward is east, right is south
    assert _close(frames.frd_to_ned(1.0, 0.0, math.pi / 2), (0.0, 1.0))
    assert _close(frames.frd_to_ned(0.0, 1.0, math.pi / 2), (-1.0, 0.0))
    # a target 2 m ahead of a vehicle heading east, mission frame = local frame: 2 m east
    assert _close(frames.body_frd_fix_to_mission(2.0, 0.0, math.pi / 2, Origin()), (2.0, 0.0))
    # a mission velocity along mission x is local north with the yaw above: NED (1, 0)
    assert _close(frames.mission_velocity_to_ned((1.0, 0.0), o), (1.0, 0.0))


@given(finite, finite, finite, finite, angle, st.booleans())
def test_mission_and_local_enu_round_trip(x: float, y: float, e: float, n: float, yaw: float,
                                          point: bool) -> None:
    o = Origin(e, n, yaw)
    there = frames.mission_to_local_enu((x, y), o, point=point)
    assert _close(frames.local_enu_to_mission(there, o, point=point), (x, y), 1e-9)


@given(finite, finite, finite, finite, angle)
def test_velocity_and_position_round_trip(x: float, y: float, e: float, n: float,
                                          yaw: float) -> None:
    o = Origin(e, n, yaw)
    north, east = frames.mission_velocity_to_ned((x, y), o)
    assert _close(frames.ned_velocity_to_mission(north, east, o), (x, y))
    local_e, local_n = frames.mission_to_local_enu((x, y), o, point=True)
    assert _close(frames.ned_position_to_mission(local_n, local_e, o), (x, y), 1e-9)


@given(finite, finite, st.floats(-10.0, 10.0, allow_nan=False))
def test_body_fix_keeps_its_length(forward: float, right: float, yaw_rad: float) -> None:
    fix = frames.body_frd_fix_to_mission(forward, right, yaw_rad, Origin(5.0, 5.0, 30.0))
    assert math.hypot(*fix) == pytest.approx(math.hypot(forward, right), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize(("text", "message"), [
    ("1", "expected E,N or E,N,YAW_DEG, got '1'"),
    ("1,2,3,4", "expected E,N or E,N,YAW_DEG, got '1,2,3,4'"),
    ("1,x", "expected numbers in E,N[,YAW_DEG], got '1,x'"),
    ("1,inf", "expected finite numbers in E,N[,YAW_DEG], got '1,inf'"),
    ("nan,0,0", "expected finite numbers in E,N[,YAW_DEG], got 'nan,0,0'"),
])
def test_parse_origin_errors(text: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        frames.parse_origin(text)
    assert str(info.value) == message


def test_parse_origin_two_and_three_numbers() -> None:
    assert frames.parse_origin(" 1.5 , -2 ") == Origin(1.5, -2.0, 0.0)
    assert frames.parse_origin("0,0,-45").yaw_rad == pytest.approx(-math.pi / 4)
