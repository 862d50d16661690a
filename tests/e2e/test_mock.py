"""End to end: the mock autopilot (``python -m sitl_mock``) driven by a plain pymavlink client.

Each test starts the mock on loopback with a free port and ``--speedup 4``, talks to it as a ground
station or companion computer would, and judges the vehicle from its ``--truth`` file. Worlds are
the named missions of ``tests/conftest.py`` ("ring": a 10 m room, a 2 m pillar, eight cells).
"""
from __future__ import annotations

import itertools
import math
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

MAV = mavutil.mavlink
FAST = ("--speedup", "4")
VEL_ONLY, VEL_YAW, VEL_ACCEL = 3527, 2503, 3079
#: ring world, cell 0 = [0,4]x[0,4]; its neighbours are cells 1 and 7 (mission.md numbering)
RING_LANDMARKS = {0: (0, 0), 1: (4, 0), 2: (4, 4), 3: (0, 4), 4: (6, 0), 5: (6, 4), 12: (4, 6),
                  14: (0, 6)}
PX4_OFFBOARD = 6 << 16
PX4_LOITER = 4 << 16 | 3 << 24
PX4_LAND = 4 << 16 | 6 << 24


@pytest.fixture
def ring(missions: Any, tmp_path: Path) -> Path:
    """The ring world file."""
    return Path(missions.write(tmp_path, missions.get("ring"), "ring.yaml"))


class Stream:
    """Sends SET_POSITION_TARGET_LOCAL_NED every ``period`` wall seconds when called."""

    def __init__(self, run: Any, period: float = 0.05) -> None:
        self.run, self.period, self.next = run, period, 0.0
        self.fields: dict[str, float] = {}
        self.mask = VEL_ONLY
        self.on = True

    def set(self, mask: int = VEL_ONLY, **fields: float) -> None:
        """New setpoint fields (vx, vy, vz, afx, afy, afz, yaw); the rest 0."""
        self.mask, self.fields, self.next = mask, fields, 0.0

    def send(self) -> None:
        """Send the setpoint now."""
        f = {k: 0.0 for k in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw",
                              "yaw_rate")}
        f.update(self.fields)
        self.run.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, self.mask, f["x"], f["y"], f["z"], f["vx"], f["vy"],
            f["vz"], f["afx"], f["afy"], f["afz"], f["yaw"], f["yaw_rate"])

    def __call__(self) -> None:
        if self.on and time.monotonic() >= self.next:
            self.send()
            self.next = time.monotonic() + self.period

    def for_seconds(self, seconds: float) -> None:
        """Keep streaming (and reading) for ``seconds`` wall seconds."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self()
            if (msg := self.run.conn.recv_match(blocking=True, timeout=0.01)) is not None:
                self.run.log.append(msg)


def texts(run: Any) -> list[str]:
    """Every STATUSTEXT received so far."""
    run.drain()
    return [m.text for m in run.log if m.get_type() == "STATUSTEXT"]


def retry_until_accepted(run: Any, command: int, *params: float, timeout: float,
                         each: Callable[[], None] | None = None) -> Any:
    """Repeat a command until it is ACCEPTED (an autopilot that is still starting up)."""
    deadline = time.monotonic() + timeout
    while True:
        ack = run.command(command, *params, each=each)
        if ack.result == MAV.MAV_RESULT_ACCEPTED or time.monotonic() > deadline:
            return ack
        run.wait("HEARTBEAT", timeout=2.0, each=each)


def last_position(run: Any) -> Any:
    """Drain the socket; the newest LOCAL_POSITION_NED seen."""
    run.drain()
    return next(m for m in reversed(run.log) if m.get_type() == "LOCAL_POSITION_NED")


def stop_stream_bounds(run: Any, stream: Stream) -> tuple[float, float]:
    """Send the last setpoint; bounds (s, vehicle time) on when the mock received it."""
    t_lo = last_position(run).time_boot_ms / 1000.0
    stream.send()
    stream.on = False
    t_hi = run.wait("LOCAL_POSITION_NED", timeout=2).time_boot_ms / 1000.0
    return t_lo, t_hi + 0.05


def rows_by_time(rows: list[dict[str, str]]) -> dict[int, dict[str, str]]:
    """Truth rows keyed by time in ms."""
    return {round(float(r["t"]) * 1000): r for r in rows}


def at(rows: list[dict[str, str]], t: float) -> dict[str, str]:
    """The truth row at or just after vehicle time ``t``."""
    return next(r for r in rows if float(r["t"]) >= t - 1e-6)


def f(row: dict[str, str], key: str) -> float:
    """A numeric truth field."""
    return float(row[key])


# --- identity: heartbeat, modes, parameters ---------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("flavor, autopilot, initial", [
    ("ardupilot", MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, "STABILIZE"),
    ("px4", MAV.MAV_AUTOPILOT_PX4, "LOITER")])
def test_heartbeat_identifies_the_flavor(sitl: Any, ring: Path, flavor: str, autopilot: int,
                                         initial: str) -> None:
    """A standard client sees a quadrotor of the flavor, its mode names and its parameters."""
    run = sitl(ring, "--flavor", flavor, *FAST, "--ready-after", "0", truth=False)
    hb = run.wait("HEARTBEAT", timeout=10)
    assert (hb.type, hb.autopilot, hb.mavlink_version) == (MAV.MAV_TYPE_QUADROTOR, autopilot, 3)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, MAV.MAV_COMP_ID_AUTOPILOT1)
    assert hb.base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == MAV.MAV_STATE_STANDBY
    assert run.conn.flightmode == initial
    name = "LOITER" if flavor == "ardupilot" else "POSCTL"
    assert name in run.conn.mode_mapping()
    run.conn.set_mode(name)
    assert run.wait("COMMAND_ACK", timeout=3).result == MAV.MAV_RESULT_ACCEPTED
    run.wait("HEARTBEAT", lambda m: mavutil.mode_string_v10(m) == name, timeout=3)
    # SET_MODE, the message, too (ArduPilot acks it as command 11, PX4 as DO_SET_MODE)
    custom, ack_cmd = (4, 11) if flavor == "ardupilot" else (PX4_LOITER, 176)
    run.conn.mav.set_mode_send(1, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom)
    assert run.wait("COMMAND_ACK", lambda m: m.command == ack_cmd, timeout=3).result == 0
    run.wait("HEARTBEAT", lambda m: m.custom_mode == custom, timeout=3)
    assert run.conn.flightmode == ("GUIDED" if flavor == "ardupilot" else "LOITER")
    _check_params(run, flavor)


def _check_params(run: Any, flavor: str) -> None:
    timeout, sysid = (("GUID_TIMEOUT", 3.0), "SYSID_THISMAV") if flavor == "ardupilot" else \
        (("COM_OF_LOSS_T", 1.0), "MAV_SYS_ID")
    run.conn.mav.param_request_read_send(1, 1, timeout[0].encode(), -1)
    value = run.wait("PARAM_VALUE", lambda m: m.param_id == timeout[0], timeout=3)
    assert value.param_value == pytest.approx(timeout[1])
    run.conn.mav.param_request_list_send(1, 1)
    got = run.wait("PARAM_VALUE", lambda m: m.param_id == sysid, timeout=3)
    as_int = got.param_value if flavor == "ardupilot" else \
        struct.unpack("<i", struct.pack("<f", got.param_value))[0]  # PX4: bytewise int32
    assert as_int == 1 and got.param_count >= 2


# --- arming -----------------------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("flavor, refused, why", [
    ("ardupilot", MAV.MAV_RESULT_FAILED, "PreArm:"),
    ("px4", MAV.MAV_RESULT_TEMPORARILY_REJECTED, "Preflight Fail")])
def test_arming_refused_until_the_estimator_is_ready(sitl: Any, ring: Path, flavor: str,
                                                     refused: int, why: str) -> None:
    """Arming right after boot is refused with a reason; accepted once ready (6 s vehicle time)."""
    run = sitl(ring, "--flavor", flavor, *FAST, "--ready-after", "6")
    run.wait("HEARTBEAT", timeout=10)
    ack = run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == refused
    run.wait("STATUSTEXT", lambda m: m.text.startswith(why), timeout=2)
    ack = retry_until_accepted(run, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=5)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED
    hb = run.wait("HEARTBEAT", lambda m: m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
    assert hb.system_status == MAV.MAV_STATE_ACTIVE
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == MAV.MAV_RESULT_ACCEPTED
    run.wait("HEARTBEAT", lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, timeout=3)
    assert run.stop() == 0
    armed = [f(r, "t") for r in run.truth_rows() if r["armed"] == "1"]
    assert armed and armed[0] >= 6.0


# --- ArduPilot GUIDED flight ------------------------------------------------------------------

@pytest.mark.e2e
def test_guided_takeoff_velocity_frames_and_timeout(sitl: Any, ring: Path) -> None:
    """GUIDED: takeoff to the world's altitude, NED velocities fly the mission frame, GUID_TIMEOUT
    stops the vehicle, yaw and acceleration masks are accepted."""
    run = sitl(ring, *FAST, "--ready-after", "1")
    run.wait("HEARTBEAT", timeout=10)
    assert retry_until_accepted(run, MAV.MAV_CMD_DO_SET_MODE, 1, 4, timeout=5).result == 0
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    takeoff = run.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                          math.nan)
    assert takeoff.result == MAV.MAV_RESULT_ACCEPTED
    run.wait("LOCAL_POSITION_NED", lambda m: m.z <= -1.49, timeout=5)
    stream = Stream(run)
    t_north = last_position(run).time_boot_ms / 1000.0
    stream.set(VEL_ONLY, vx=0.5)                     # NED x = north
    stream.for_seconds(0.6)
    t_lo, t_hi = stop_stream_bounds(run, stream)
    run.wait("LOCAL_POSITION_NED", lambda m: m.time_boot_ms / 1000.0 > t_hi + 4.6, timeout=4)
    stream.on = True
    t_east = last_position(run).time_boot_ms / 1000.0
    stream.set(VEL_YAW, vy=0.5, yaw=math.pi / 2)     # NED y = east, heading east
    stream.for_seconds(0.6)
    run.wait("ATTITUDE", lambda m: abs(m.yaw - math.pi / 2) < 0.02, timeout=2, each=stream)
    t_west = last_position(run).time_boot_ms / 1000.0
    stream.set(VEL_ACCEL, vy=-0.5, afy=-0.2)
    stream.for_seconds(0.5)
    t_end = last_position(run).time_boot_ms / 1000.0
    lpns = [m for m in run.log if m.get_type() == "LOCAL_POSITION_NED"]
    assert run.stop() == 0
    rows = run.truth_rows()
    _check_takeoff(rows, t_north)
    _check_ned_mapping(rows, lpns)
    _check_north_then_timeout(rows, t_north, t_lo, t_hi)
    assert f(at(rows, t_west), "east") - f(at(rows, t_east), "east") > 0.5
    assert abs(f(at(rows, t_west), "north") - f(at(rows, t_east), "north")) < 0.01
    assert f(at(rows, t_west), "yaw_deg") == pytest.approx(90.0, abs=1.0)
    assert f(at(rows, t_end), "east") < f(at(rows, t_west), "east") - 0.3


def _check_takeoff(rows: list[dict[str, str]], t_north: float) -> None:
    before = [r for r in rows if f(r, "t") <= t_north]
    assert f(before[0], "up") == 0.0 and before[0]["mode"] == "STABILIZE"
    assert max(f(r, "up") for r in before) == pytest.approx(1.5, abs=0.05)
    assert before[-1]["mode"] == "GUIDED" and before[-1]["armed"] == "1"
    assert all(r["cell"] == "0" for r in before)


def _check_ned_mapping(rows: list[dict[str, str]], lpns: list[Any]) -> None:
    """LOCAL_POSITION_NED x, y, z = north, east, -up of the truth at the same vehicle time."""
    by_t = rows_by_time(rows)
    matched = 0
    for m in lpns:
        row = by_t.get(m.time_boot_ms)
        if row is None:
            continue
        matched += 1
        assert (m.x, m.y, m.z) == pytest.approx((f(row, "north"), f(row, "east"), -f(row, "up")),
                                                abs=2e-4)
        assert (m.vx, m.vy) == pytest.approx((f(row, "v_north"), f(row, "v_east")), abs=2e-4)
    assert matched > 20


def _check_north_then_timeout(rows: list[dict[str, str]], t0: float, t_lo: float,
                              t_hi: float) -> None:
    cruise = [r for r in rows if t0 + 1.0 <= f(r, "t") <= t_lo]
    assert cruise and all(f(r, "v_north") == pytest.approx(0.5, abs=0.02) for r in cruise)
    assert all(abs(f(r, "v_east")) < 1e-3 for r in cruise)
    assert f(at(rows, t_lo), "north") > f(at(rows, t0), "north") + 0.5
    # GUID_TIMEOUT 3 s: still flying the last setpoint just before, hovering soon after
    assert f(at(rows, t_lo + 2.9), "v_north") == pytest.approx(0.5, abs=0.02)
    slowing = next(f(r, "t") for r in rows if f(r, "t") > t_lo and f(r, "v_north") < 0.45)
    assert t_lo + 3.0 <= slowing <= t_hi + 3.2
    assert math.hypot(f(at(rows, t_hi + 4.5), "v_north"), f(at(rows, t_hi + 4.5), "v_east")) < 0.01


# --- PX4 OFFBOARD -----------------------------------------------------------------------------

@pytest.mark.e2e
def test_px4_offboard_needs_a_stream_and_fails_safe(sitl: Any, ring: Path) -> None:
    """OFFBOARD is refused without setpoints, accepted with a stream; losing the stream for
    COM_OF_LOSS_T switches to Hold, and COM_FAIL_ACT_T later to Land, which disarms."""
    run = sitl(ring, "--flavor", "px4", *FAST, "--ready-after", "1")
    run.wait("STATUSTEXT", lambda m: m.text == "Ready for takeoff!", timeout=10)
    offboard = (MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
    assert run.command(*offboard).result == MAV.MAV_RESULT_TEMPORARILY_REJECTED
    run.wait("STATUSTEXT", lambda m: "Offboard" in m.text, timeout=2)
    stream = Stream(run)
    stream.set(VEL_ONLY)
    stream.for_seconds(0.5)                          # 2 s of vehicle time at 20 Hz wall
    assert run.command(*offboard, each=stream).result == MAV.MAV_RESULT_ACCEPTED
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, each=stream).result == 0
    stream.set(VEL_ONLY, vz=-1.0)                    # NED: negative down = climb
    run.wait("LOCAL_POSITION_NED", lambda m: m.z <= -1.0, timeout=4, each=stream)
    stream.set(VEL_ONLY)
    stream.for_seconds(0.3)
    t_lo, t_hi = stop_stream_bounds(run, stream)
    run.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_LOITER, timeout=2)
    assert run.conn.flightmode == "LOITER"
    assert any("offboard" in t for t in texts(run))
    run.wait("HEARTBEAT", lambda m: m.custom_mode == PX4_LAND, timeout=3)
    run.wait("HEARTBEAT", lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, timeout=5)
    assert run.stop() == 0
    rows = run.truth_rows()
    modes = [(f(r, "t"), r["mode"]) for r in rows]
    t_hold = next(t for t, m in modes if t > t_lo and m == "LOITER")
    t_land = next(t for t, m in modes if m == "LAND")
    assert t_lo + 1.0 - 0.02 <= t_hold <= t_hi + 1.05
    assert t_land - t_hold == pytest.approx(5.0, abs=0.03)
    assert max(f(r, "up") for r in rows if r["mode"] == "OFFBOARD") > 1.0
    assert f(rows[-1], "up") == 0.0 and rows[-1]["armed"] == "0"


# --- landmark fixes ---------------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("frame", ["local", "body"])
def test_landing_target_is_landmark_minus_true_position(sitl: Any, ring: Path,
                                                        frame: str) -> None:
    """Fixes (noise 0) are landmark - vehicle in NED or, rotated by the yaw, in body FRD, for the
    landmarks of the vehicle's cell and its neighbours, at 20 Hz each."""
    run = sitl(ring, *FAST, "--ready-after", "0", "--start", "1.5,2.5", "--yaw", "90",
               "--fix-frame", frame)
    run.wait("HEARTBEAT", timeout=10)
    assert retry_until_accepted(run, MAV.MAV_CMD_DO_SET_MODE, 1, 4, timeout=5).result == 0
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert run.command(MAV.MAV_CMD_NAV_TAKEOFF, *[0] * 6, 1.2).result == 0
    run.wait("LOCAL_POSITION_NED", lambda m: m.z <= -0.6, timeout=5)
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        run.wait("LANDING_TARGET", timeout=2)
    assert run.stop() == 0
    by_t = rows_by_time(run.truth_rows())
    fixes = [m for m in run.log if m.get_type() == "LANDING_TARGET"]
    frames: dict[int, set[int]] = {}
    for fix in fixes:
        frames.setdefault(fix.time_usec, set()).add(fix.target_num)
        _check_fix(fix, by_t[fix.time_usec // 1000], frame)
    last = max(frames)                               # may be cut short by the stop
    assert [t for t, ids in frames.items() if ids != set(RING_LANDMARKS) and t != last] == []
    times = sorted(fix.time_usec for fix in fixes if fix.target_num == 0)
    assert {b - a for a, b in itertools.pairwise(times)} == {50_000}
    assert len(times) >= 8


def _check_fix(fix: Any, row: dict[str, str], frame: str) -> None:
    east, north = RING_LANDMARKS[fix.target_num]
    dn, de, dd = north - f(row, "north"), east - f(row, "east"), f(row, "up")
    yaw = math.radians(f(row, "yaw_deg"))
    assert yaw == pytest.approx(math.pi / 2, abs=1e-3)
    forward, right = math.cos(yaw) * dn + math.sin(yaw) * de, -math.sin(yaw) * dn + math.cos(yaw) * de
    if frame == "local":
        assert fix.frame == MAV.MAV_FRAME_LOCAL_NED
        assert (fix.x, fix.y, fix.z) == pytest.approx((dn, de, dd), abs=3e-4)
    else:
        assert fix.frame == MAV.MAV_FRAME_BODY_FRD
        assert (fix.x, fix.y, fix.z) == pytest.approx((forward, right, dd), abs=3e-3)
    assert fix.type == MAV.LANDING_TARGET_TYPE_VISION_FIDUCIAL and fix.position_valid == 1
    assert list(fix.q) == [1.0, 0.0, 0.0, 0.0]
    assert fix.distance == pytest.approx(math.sqrt(dn * dn + de * de + dd * dd), abs=3e-4)
    assert fix.angle_x == pytest.approx(math.atan2(right, dd), abs=3e-3)
    assert fix.angle_y == pytest.approx(math.atan2(-forward, dd), abs=3e-3)


@pytest.mark.e2e
def test_fix_noise_and_dropout(sitl: Any, ring: Path) -> None:
    """--noise is a per-axis standard deviation, --dropout the fraction of fixes not sent."""
    run = sitl(ring, *FAST, "--fix-min-alt", "0", "--noise", "0.1", "--dropout", "0.5")
    run.wait("LANDING_TARGET", timeout=10)
    end = time.monotonic() + 0.8
    while time.monotonic() < end:
        run.wait("LANDING_TARGET", timeout=2)
    assert run.stop() == 0
    fixes = [m for m in run.log if m.get_type() == "LANDING_TARGET"]
    frames = {m.time_usec for m in fixes}
    sent = len(fixes) / (len(frames) * len(RING_LANDMARKS))
    assert 0.35 < sent < 0.65
    errors = [m.x - (RING_LANDMARKS[m.target_num][1] - 2.0) for m in fixes]  # start (2, 2)
    sigma = math.sqrt(sum(e * e for e in errors) / len(errors))
    assert 0.07 < sigma < 0.13


# --- message rates and requests ---------------------------------------------------------------

@pytest.mark.e2e
def test_message_interval_and_requests(sitl: Any, ring: Path) -> None:
    """MAV_CMD_SET_MESSAGE_INTERVAL changes, disables and restores a stream (vehicle time);
    REQUEST_MESSAGE answers; unknown commands are UNSUPPORTED; other systems are ignored."""
    run = sitl(ring, *FAST, "--ready-after", "0", truth=False)
    run.wait("HEARTBEAT", timeout=10)
    assert 40 <= _attitude_period_ms(run) <= 60
    set_interval = MAV.MAV_CMD_SET_MESSAGE_INTERVAL
    assert run.command(set_interval, MAV.MAVLINK_MSG_ID_ATTITUDE, 500_000).result == 0
    assert 490 <= _attitude_period_ms(run) <= 510
    reply = run.command(MAV.MAV_CMD_GET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_ATTITUDE)
    assert reply.result == 0
    assert run.wait("MESSAGE_INTERVAL", timeout=2).interval_us == 500_000
    assert run.command(set_interval, MAV.MAVLINK_MSG_ID_ATTITUDE, -1).result == 0
    run.wait("HEARTBEAT", timeout=2)
    run.drain()
    with pytest.raises(AssertionError, match="no ATTITUDE"):
        run.wait("ATTITUDE", timeout=0.6)            # 2.4 s of vehicle time
    assert run.command(set_interval, MAV.MAVLINK_MSG_ID_ATTITUDE, 0).result == 0
    assert 40 <= _attitude_period_ms(run) <= 60
    assert run.command(set_interval, MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5).result == \
        MAV.MAV_RESULT_FAILED
    assert run.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    version = run.wait("AUTOPILOT_VERSION", timeout=2)
    assert version.flight_sw_version >> 24 == 4
    assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert run.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE).result == 0
    state = run.wait("EXTENDED_SYS_STATE", timeout=2)
    assert state.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND
    assert run.command(MAV.MAV_CMD_DO_DIGICAM_CONTROL).result == MAV.MAV_RESULT_UNSUPPORTED
    run.conn.mav.command_long_send(2, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0)
    with pytest.raises(AssertionError, match="no COMMAND_ACK"):
        run.wait("COMMAND_ACK", timeout=0.5)


def _attitude_period_ms(run: Any) -> float:
    run.wait("ATTITUDE", timeout=2)
    stamps = [run.wait("ATTITUDE", timeout=2).time_boot_ms for _ in range(4)]
    return (stamps[-1] - stamps[0]) / 3


# --- links and the truth file -----------------------------------------------------------------

@pytest.mark.e2e
def test_tcp_server_like_sitl(sitl: Any, ring: Path) -> None:
    """--link tcpin: serves one TCP client, as ArduPilot SITL does on 5760."""
    run = sitl(ring, *FAST, tcp=True, truth=False)
    run.wait("HEARTBEAT", timeout=10)
    assert run.conn.flightmode == "STABILIZE"
    assert run.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    run.wait("AUTOPILOT_VERSION", timeout=2)


@pytest.mark.e2e
def test_truth_header_and_flush(sitl: Any, ring: Path) -> None:
    """The truth CSV has the spec's columns first, one row per 10 ms step, flushed while running
    and on SIGINT."""
    run = sitl(ring, *FAST)
    run.wait("HEARTBEAT", timeout=10)
    deadline = time.monotonic() + 3.0
    while not run.truth_rows() and time.monotonic() < deadline:
        run.wait("HEARTBEAT", timeout=2)
    assert run.truth_rows(), "nothing flushed while running"
    assert run.truth is not None
    header = run.truth.read_text(encoding="utf-8").splitlines()[0].split(",")
    assert header[:9] == ["t", "east", "north", "up", "v_east", "v_north", "v_up", "armed", "mode"]
    run.proc.send_signal(signal.SIGINT)              # Ctrl-C: a clean exit that flushes too
    assert run.proc.wait(timeout=5) == 0
    text = run.truth.read_text(encoding="utf-8")
    assert text.endswith("\n")
    times = [f(r, "t") for r in run.truth_rows()]
    assert all(b - a == pytest.approx(0.01, abs=1e-6) for a, b in itertools.pairwise(times))
    first = run.truth_rows()[0]
    assert (f(first, "east"), f(first, "north"), first["mode"], first["cell"]) == \
        (2.0, 2.0, "STABILIZE", "0")


@pytest.mark.e2e
@pytest.mark.parametrize("args, says", [
    (["--flavor", "inav"], "--flavor"),
    (["--speedup", "0"], "--speedup"),
    (["--start", "5,5"], "not in the free space"),
    (["--link", "serial:/dev/null"], "--link"),
])
def test_bad_arguments_are_one_error_line(ring: Path, args: list[str], says: str) -> None:
    """Bad arguments: exit 2 and one ``error:`` line, no traceback."""
    done = subprocess.run([sys.executable, "-m", "sitl_mock", str(ring), *args],
                          capture_output=True, text=True, timeout=30, check=False)
    assert done.returncode == 2
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and says in lines[0]


@pytest.mark.e2e
def test_world_needs_explicit_cells(missions: Any, tmp_path: Path) -> None:
    """A mission with ``cells: auto`` is refused with the command that writes a world."""
    path = missions.write(tmp_path, missions.get("pillar"), "pillar.yaml")
    done = subprocess.run([sys.executable, "-m", "sitl_mock", str(path)], capture_output=True,
                          text=True, timeout=30, check=False)
    assert done.returncode == 2
    assert done.stderr.startswith("error: pillar.yaml: ")
    assert "--export-cells" in done.stderr and len(done.stderr.splitlines()) == 1


# --- test faults (faults.py) ------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("flavor, refused, why", [
    ("ardupilot", MAV.MAV_RESULT_FAILED, "PreArm: Hardware safety switch"),
    ("px4", MAV.MAV_RESULT_TEMPORARILY_REJECTED, "Preflight Fail: Press safety button first")],
    ids=("ardupilot", "px4"))
def test_deny_arm_fails_like_a_pre_arm_check(sitl: Any, ring: Path, flavor: str, refused: int,
                                              why: str) -> None:
    """--deny-arm: every arming request, forced too, gets the flavor's result and reason."""
    run = sitl(ring, "--flavor", flavor, *FAST, "--ready-after", "0", "--deny-arm", truth=False)
    run.wait("HEARTBEAT", timeout=10)
    for force in (0, 21196):
        assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, force).result == refused
        run.wait("STATUSTEXT", lambda m: m.text == why, timeout=2)
    assert not run.wait("HEARTBEAT", timeout=3).base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.e2e
def test_scheduled_faults_act_after_takeoff(sitl: Any, ring: Path) -> None:
    """--fix-blackout, --link-cut and --pilot-mode, in vehicle seconds since takeoff: no fixes in
    the blackout; nothing either way in the cut; the pilot's switch shows as STATUSTEXT and
    heartbeat, with no COMMAND_ACK."""
    run = sitl(ring, *FAST, "--ready-after", "0", "--fix-blackout", "1,1", "--link-cut", "3,1",
               "--pilot-mode", "5,LOITER")
    run.wait("HEARTBEAT", timeout=10)
    assert retry_until_accepted(run, MAV.MAV_CMD_DO_SET_MODE, 1, 4, timeout=5).result == 0
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert run.command(MAV.MAV_CMD_NAV_TAKEOFF, *[0] * 6, 1.2).result == 0
    run.wait("LOCAL_POSITION_NED", lambda m: m.z <= -1.0, timeout=3)
    acks = sum(m.get_type() == "COMMAND_ACK" for m in run.log)
    t_up_seen = min(m.time_boot_ms / 1e3 for m in run.log
                    if m.get_type() == "LOCAL_POSITION_NED" and m.z < 0)
    stream = Stream(run)
    stream.set(VEL_ONLY, vx=0.3)                     # north, until the link goes quiet
    last, turned, t_seen = time.monotonic(), False, 0.0
    end = time.monotonic() + 4.0
    while time.monotonic() < end and run.conn.flightmode != "LOITER":
        stream()
        if (msg := run.conn.recv_match(blocking=True, timeout=0.005)) is not None:
            run.log.append(msg)
            last = time.monotonic()
            if msg.get_type() == "LOCAL_POSITION_NED":
                t_seen = msg.time_boot_ms / 1e3
        elif not turned and time.monotonic() - last > 0.06 and t_seen - t_up_seen > 2.5:
            stream.set(VEL_ONLY, vy=0.3)              # east: sent into the cut
            turned = True
    if run.conn.flightmode != "LOITER":
        run.wait("HEARTBEAT", lambda m: m.custom_mode == 5, timeout=3)
    assert "Mode LOITER" in texts(run)
    assert run.stop() == 0
    assert turned, "the link never went quiet"
    rows = run.truth_rows()
    t_up = next(f(r, "t") for r in rows if r["armed"] == "1" and (f(r, "up") > 0 or
                                                                  f(r, "v_up") > 0))
    # times since takeoff, read from the truth to within a step or two of the mock's own
    fixes = [m.time_usec / 1e6 - t_up for m in run.log if m.get_type() == "LANDING_TARGET"]
    assert any(t < 1.0 for t in fixes) and any(t >= 2.0 for t in fixes)
    assert not [t for t in fixes if 1.02 <= t < 1.98]
    stamped = [m.time_boot_ms / 1e3 - t_up for m in run.log if m.get_type() == "ATTITUDE"]
    assert any(t < 3.0 for t in stamped) and any(t >= 4.0 for t in stamped)
    assert not [t for t in stamped if 3.02 <= t < 3.98]
    # the east setpoint, sent in the cut, was lost: the vehicle turns east only with a later one
    assert all(abs(f(r, "v_east")) < 1e-3 for r in rows if t_up + 3.0 <= f(r, "t") < t_up + 3.98)
    assert max(f(r, "v_east") for r in rows) > 0.2
    assert f(rows[-1], "t") > t_up + 5.5
    assert {r["mode"] for r in rows if f(r, "t") >= t_up + 5.02} == {"LOITER"}   # +1 step
    assert sum(m.get_type() == "COMMAND_ACK" for m in run.log) == acks


# --- motion presets ---------------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("preset", ["ideal", "ardupilot", "px4sih"])
def test_motion_presets_lag_err_and_drift_while_the_truth_stays_true(sitl: Any, ring: Path,
                                                                    preset: str) -> None:
    """``--preset``: the velocity step response has the preset's time constant (truth), the
    vehicle tracks with the preset's error, and LOCAL_POSITION_NED drifts from the truth by the
    estimate error (ideal: none), while the reported velocity is the true one."""
    from sitl_mock.motion import PRESETS
    m = PRESETS[preset]
    run = sitl(ring, *FAST, "--ready-after", "1", "--preset", preset)
    run.wait("HEARTBEAT", timeout=10)
    assert retry_until_accepted(run, MAV.MAV_CMD_DO_SET_MODE, 1, 4, timeout=5).result == 0
    assert run.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert run.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                       math.nan).result == MAV.MAV_RESULT_ACCEPTED
    run.wait("LOCAL_POSITION_NED", lambda msg: msg.z <= -1.45, timeout=10)
    stream = Stream(run)
    t0 = last_position(run).time_boot_ms / 1000.0
    stream.set(VEL_ONLY, vx=0.4)  # north, for 5 time constants
    stream.for_seconds((5 * m.tau_s + 1.0) / 4)
    t1 = last_position(run).time_boot_ms / 1000.0
    lpns = [msg for msg in run.log if msg.get_type() == "LOCAL_POSITION_NED"]
    assert run.stop() == 0
    rows = run.truth_rows()
    step = [r for r in rows if t0 <= f(r, "t") <= t1]
    v0 = f(step[0], "v_north")
    # 63 % of the step: the time constant (the setpoint arrives within a physics step or two)
    t63 = next(f(r, "t") for r in step if f(r, "v_north") >= v0 + 0.632 * (0.4 - v0))
    assert t63 - t0 == pytest.approx(m.tau_s, abs=0.1 + 0.2 * m.tau_s)
    settled = [r for r in step if f(r, "t") > t0 + 4 * m.tau_s]
    error = max(math.hypot(f(r, "v_north") - 0.4, f(r, "v_east")) for r in settled)
    if m.bias_m_s == 0 and m.noise_m_s == 0:
        assert error < 0.01
    else:
        assert 0.2 * m.bias_m_s < error < m.bias_m_s + 4 * m.noise_m_s + 0.02
    by_t = rows_by_time(rows)
    gaps, vgaps = [], []
    for msg in lpns:
        row = by_t.get(msg.time_boot_ms)
        if row is not None and f(row, "t") > t0:
            gaps.append(math.hypot(msg.x - f(row, "north"), msg.y - f(row, "east")))
            vgaps.append(math.hypot(msg.vx - f(row, "v_north"), msg.vy - f(row, "v_east")))
    assert len(gaps) > 20 and max(vgaps) < 2e-4
    if m.drift_m == 0:
        assert max(gaps) < 2e-4
    else:  # the estimate error grows from 0 at boot towards its stationary deviation
        assert 0.02 * m.drift_m < max(gaps) < 4 * m.drift_m
