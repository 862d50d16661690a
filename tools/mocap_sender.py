"""A stand-in for an indoor motion-capture system next to PX4 SIH: it reads the simulator's ground
truth on a link of its own and sends it back to PX4 as an external position source (``ODOMETRY``,
``MAV_FRAME_LOCAL_NED``), as a mocap bridge would.

    python tools/mocap_sender.py --link udpin:127.0.0.1:19410 --rate 50 --noise 0.005 \\
        --latency-ms 10-20

PX4 SIH (``make px4_sitl sihsim_quadx``) opens a MAVLink link for a display that carries
``HIL_STATE_QUATERNION``: the simulator's own state, not the estimate (instance N: PX4 on
19450+N sends to 19410+N). The sender listens there, asks for ``HIL_STATE_QUATERNION`` at
``--rate`` Hz, turns each sample's latitude, longitude and altitude into north, east, down metres
about a fixed reference (``--reference LAT,LON,ALT``; default: the first sample, so the mocap
frame's origin is where the vehicle stood), adds Gaussian noise of ``--noise`` m per axis, and
sends ``ODOMETRY`` back on the same link after a latency drawn from ``--latency-ms`` (the pose
only: velocities NaN, as a mocap gives; the covariance NaN, so PX4 uses ``EKF2_EVP_NOISE``).
It also sets the estimator's global origin to the reference once (``SET_GPS_GLOBAL_ORIGIN``):
PX4's HOLD needs a global position, which an indoor vehicle without GPS has only so.

PX4 fuses it with ``EKF2_EV_CTRL 3`` (horizontal and vertical position), ``EKF2_GPS_CTRL 0``,
``EKF2_HGT_REF 3`` (vision; read at boot) and ``EKF2_EV_DELAY`` about the latency (README,
"Flying a real autopilot"). SIGTERM stops it; it prints ``mocap sender: N poses`` and exits 0.
"""
from __future__ import annotations

import argparse
import math
import os
import random
import signal
import sys
import time
from collections import deque
from types import FrameType

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from sitl_mock.argtypes import ms_range

HIL_STATE_QUATERNION = 115
#: PX4's map projection radius (m).
EARTH_RADIUS_M = 6371000.0
#: Ask for the ground truth again when none came for this long (s).
ASK_AGAIN_S = 2.0


def _reference(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        lat, lon, alt = (float(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT (degrees, degrees, m), got "
                                         f"{text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"latitude or longitude out of range in {text!r}")
    return lat, lon, alt


def ned_of(lat: float, lon: float, alt: float,
           ref: tuple[float, float, float]) -> tuple[float, float, float]:
    """North, east, down (m) of a point about ``ref`` (flat earth: centimetres over a building).

    >>> [round(v, 3) for v in ned_of(45.00001, 7.0, 101.5, (45.0, 7.0, 100.0))]
    [1.112, 0.0, -1.5]
    """
    k = math.pi / 180 * EARTH_RADIUS_M
    return ((lat - ref[0]) * k, (lon - ref[1]) * k * math.cos(math.radians(ref[0])),
            -(alt - ref[2]))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--link", required=True, metavar="CONN",
                   help="PX4 SIH's display link (udpin:127.0.0.1:19410+N)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ")
    p.add_argument("--noise", type=float, default=0.005, metavar="M")
    p.add_argument("--velocity-noise", type=float, default=None, metavar="M/S",
                   help="also send the velocity, with this noise per axis (default: pose only)")
    p.add_argument("--latency-ms", type=ms_range, default=(0.01, 0.02), metavar="LO-HI")
    p.add_argument("--reference", type=_reference, default=None, metavar="LAT,LON,ALT")
    p.add_argument("--sysid", type=int, default=42)
    p.add_argument("--compid", type=int, default=mavutil.mavlink.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
    p.add_argument("--seed", type=int, default=None)
    a = p.parse_args(argv)
    if not 0 < a.rate <= 200:
        p.error(f"--rate: expected 0 < HZ <= 200, got {a.rate:g}")
    if a.noise < 0:
        p.error(f"--noise: expected M >= 0, got {a.noise:g}")
    rng = random.Random(a.seed)
    try:
        conn = mavutil.mavlink_connection(a.link, source_system=a.sysid,
                                          source_component=a.compid)
    except OSError as e:
        print(f"error: --link {a.link}: {e}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def on_term(_sig: int, _frame: FrameType | None) -> None:
        stop["now"] = True
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)

    target: tuple[int, int] | None = None
    ref = a.reference
    origin_sent = False
    pending: deque[tuple[float, tuple[float, ...]]] = deque()  # (send at, odometry fields)
    last_truth = -math.inf
    asked = -math.inf
    sent = 0
    nan = float("nan")
    while not stop["now"]:
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            _, (t_us, n, e, d, qw, qx, qy, qz, vn, ve, vd) = pending.popleft()
            conn.mav.odometry_send(
                int(t_us), mavutil.mavlink.MAV_FRAME_LOCAL_NED, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                n, e, d, [qw, qx, qy, qz], vn, ve, vd, nan, nan, nan,
                [nan] * 21, [nan] * 21, 0, mavutil.mavlink.MAV_ESTIMATOR_TYPE_VISION, 100)
            sent += 1
        if target is not None and now - last_truth > ASK_AGAIN_S and now - asked > ASK_AGAIN_S:
            conn.mav.command_long_send(target[0], target[1],
                                       mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                       HIL_STATE_QUATERNION, 1e6 / a.rate, 0, 0, 0, 0, 0)
            asked = now
        timeout = max(0.0, min(0.01, pending[0][0] - now)) if pending else 0.01
        try:
            msg = conn.recv_match(blocking=True, timeout=timeout)
        except (OSError, ConnectionError):
            time.sleep(0.05)
            continue
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
            target = (msg.get_srcSystem(), msg.get_srcComponent())
        elif kind == "HIL_STATE_QUATERNION" and target is not None \
                and msg.get_srcSystem() == target[0]:
            last_truth = now
            lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
            if ref is None:
                ref = (lat, lon, alt)
            if not origin_sent:
                conn.mav.set_gps_global_origin_send(target[0], round(ref[0] * 1e7),
                                                    round(ref[1] * 1e7),
                                                    round(ref[2] * 1e3))
                origin_sent = True
            n, e, d = ned_of(lat, lon, alt, ref)
            n, e, d = (v + rng.gauss(0.0, a.noise) for v in (n, e, d))
            q = msg.attitude_quaternion
            if a.velocity_noise is None:
                vn = ve = vd = nan
            else:
                vn, ve, vd = (v * 0.01 + rng.gauss(0.0, a.velocity_noise)
                              for v in (msg.vx, msg.vy, msg.vz))
            at = now + rng.uniform(*a.latency_ms)  # in order: a link does not reorder
            at = max(at, pending[-1][0]) if pending else at
            pending.append((at, (msg.time_usec, n, e, d, q[0], q[1], q[2], q[3], vn, ve, vd)))
    print(f"mocap sender: {sent} poses")
    conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
