"""A stand-in for a downward landmark camera next to a real autopilot (SITL): it reads the vehicle's
position on a link of its own and sends ``LANDING_TARGET`` fixes to ``lpmav fly``.

    python tools/fix_sender.py room.gains.json --position tcp:127.0.0.1:5803 \
        --to udpout:127.0.0.1:22411 --origin=-3,-6 --noise 0.02 --latency-ms 40-60 --rate 20

Every ``1/--rate`` s it takes the autopilot's latest ``LOCAL_POSITION_NED`` (requested at 20 Hz,
carried forward to now with its velocity), measures the offset to every landmark of the gain table
within ``--range`` m (MAV_FRAME_LOCAL_NED: north, east, down from the vehicle to the landmark), adds
Gaussian noise of ``--noise`` m per axis, and sends the burst after a latency drawn from
``--latency-ms`` (``time_usec`` is the measurement time on the autopilot's boot clock). It sends
as ``--sysid:--compid`` (default 42:100: run ``lpmav fly --fix-source 42:100``) and a camera
HEARTBEAT once a second. ``--origin`` is the one given to ``lpmav fly``: where the mission frame
lies in the vehicle's local frame. No fixes below ``--min-alt`` (the camera sees nothing on the
ground). ``--world WORLD.yaml`` measures the landmarks where that world has them (a deformed
world: the same cells with vertices moved, mission.md) instead of the table's map, as a camera
in a room that is not the plan would. SIGTERM stops it; it prints ``fix sender: N bursts, M fixes`` and exits 0.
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
from pathlib import Path
from types import FrameType

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from lpmav import gains as gains_mod
from lpmav.onboard.frames import Origin, local_enu_to_mission, mission_to_local_enu, parse_origin
from sitl_mock.fixes import MAX_TARGET_NUM, Fix, landing_target
from sitl_mock.world import load_world
from sitl_mock.argtypes import ms_range

POSITION_INTERVAL_US = 50_000  # LOCAL_POSITION_NED at 20 Hz
LOCAL_POSITION_NED = 32


def _origin(text: str) -> Origin:
    try:
        return parse_origin(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("gains", type=Path, metavar="GAINS.json")
    p.add_argument("--position", required=True, metavar="CONN",
                   help="the autopilot link to read LOCAL_POSITION_NED from")
    p.add_argument("--to", required=True, metavar="CONN", help="where lpmav fly listens")
    p.add_argument("--world", type=Path, metavar="WORLD.yaml",
                   help="the real landmark positions (default: the gain table's map)")
    p.add_argument("--origin", type=_origin, default=Origin(), metavar="E,N[,YAW_DEG]")
    p.add_argument("--noise", type=float, default=0.02, metavar="M")
    p.add_argument("--latency-ms", type=ms_range, default=(0.04, 0.06), metavar="LO-HI")
    p.add_argument("--rate", type=float, default=20.0, metavar="HZ")
    p.add_argument("--range", type=float, default=8.0, metavar="M")
    p.add_argument("--min-alt", type=float, default=0.3, metavar="M")
    p.add_argument("--sysid", type=int, default=42)
    p.add_argument("--compid", type=int, default=100)
    p.add_argument("--seed", type=int, default=None)
    a = p.parse_args(argv)
    try:
        table = gains_mod.load(a.gains)
        where = table.landmarks if a.world is None else load_world(a.world).landmarks
    except Exception as e:  # noqa: BLE001 -- one line, whatever the loader says
        print(f"error: {a.world or a.gains}: {e}", file=sys.stderr)
        return 2
    if len(where) != len(table.landmarks):
        print(f"error: {a.world}: {len(where)} landmarks, the table has {len(table.landmarks)} "
              "(export the world with lpmav plan --export-cells)", file=sys.stderr)
        return 2
    rng = random.Random(a.seed)
    stop = False

    def _stop(_sig: int, _frame: FrameType | None) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    src = mavutil.mavlink_connection(a.position, source_system=a.sysid,
                                     source_component=a.compid + 1)
    out = mavutil.mavlink_connection(a.to, source_system=a.sysid, source_component=a.compid)
    landmarks = [(i, mission_to_local_enu(q, a.origin, point=True))
                 for i, q in enumerate(where) if i <= MAX_TARGET_NUM]
    pos = None  # (wall time received, LOCAL_POSITION_NED)
    target: tuple[int, int] | None = None
    pending: deque[tuple[float, list[Fix]]] = deque()
    period = 1.0 / a.rate
    next_frame = time.monotonic()
    next_beat = next_ask = 0.0
    bursts = fixes = 0
    while not stop:
        now = time.monotonic()
        msg = src.recv_match(blocking=True, timeout=0.005)
        while msg is not None:
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                target = (msg.get_srcSystem(), msg.get_srcComponent())
            elif kind == "LOCAL_POSITION_NED":
                pos = (time.monotonic(), msg)
            msg = src.recv_match(blocking=False)
        now = time.monotonic()
        if target is not None and now >= next_ask:  # (re)ask: the autopilot may reboot
            src.mav.command_long_send(target[0], target[1],
                                      mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      LOCAL_POSITION_NED, POSITION_INTERVAL_US, 0, 0, 0, 0, 0)
            next_ask = now + 5.0
        if now >= next_beat:
            out.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_CAMERA,
                                   mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_beat = now + 1.0
        if now >= next_frame:
            next_frame = max(next_frame + period, now - period)
            if pos is not None and now - pos[0] < 0.5:
                t_rx, m = pos
                dt = now - t_rx
                north, east = m.x + m.vx * dt, m.y + m.vy * dt
                up = -(m.z + m.vz * dt)
                t_boot = m.time_boot_ms / 1000.0 + dt
                here = local_enu_to_mission((east, north), a.origin, point=True)
                burst = []
                if up >= a.min_alt:
                    for i, (le, ln) in landmarks:
                        q = where[i]
                        if math.hypot(q[0] - here[0], q[1] - here[1]) > a.range:
                            continue
                        n = [rng.gauss(0.0, a.noise) for _ in range(3)]
                        burst.append(Fix(t_boot, i, "local", ln - north + n[0], le - east + n[1],
                                         up + n[2], 0.0))
                if burst:
                    pending.append((now + rng.uniform(*a.latency_ms), burst))
        while pending and pending[0][0] <= now:
            _, burst = pending.popleft()
            for f in burst:
                out.mav.send(landing_target(f))
            bursts += 1
            fixes += len(burst)
    print(f"fix sender: {bursts} bursts, {fixes} fixes", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
