"""``python -m sitl_mock WORLD.yaml --link CONN [options]``: the command line of the mock autopilot.

The only module that prints or exits. Errors are one ``error: ...`` line on stderr: exit 2 for bad
arguments or a bad world, 1 when the link cannot be opened; 0 after SIGINT/SIGTERM or --duration.
"""
from __future__ import annotations

import argparse
import math
import signal
import sys
import traceback
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import NoReturn

from . import fixes as fx
from .faults import Faults, Hide, Outlier, PilotSwitch, Reboot, Window
from .flavor import FLAVORS
from .link import Link, LinkError, LinkFaults, check_address, read_key
from .motion import PRESETS, Motion
from .runner import Config, Mock
from .world import World, WorldError, cell_of, centroid, load_world

EPILOG = """\
Frames: the mock's local NED frame is its world's mission frame (north = y, east = x, down =
-altitude). Vehicle rates and timeouts run on vehicle time (--speedup); --latency and --loss act on
the network, on the wall clock. Fixes: one LANDING_TARGET per landmark of the cell the vehicle is in
and of its neighbouring cells (or within --range), --fix-rate times a second, above --fix-min-alt.
Test faults (all off by default): --fix-blackout, --link-cut, --pilot-mode, --reboot and the
window of --hide-landmarks are timed in vehicle seconds since takeoff (the first moment the armed
vehicle leaves the floor); --deny-arm refuses every arming request as the flavor refuses a failed
pre-arm check. --reorder and --duplicate act on packets, on the wall clock, as --loss does.
Signing: --signing-key FILE (64 hex digits, or a passphrase hashed with SHA-256 as MAVProxy's
"signing setup") signs everything sent and refuses what arrives unsigned or wrongly signed; the
refused counts are printed on exit.

example:
  python -m sitl_mock world.yaml --link udpout:127.0.0.1:14550 --flavor px4 --speedup 2 \\
      --noise 0.02 --truth truth.csv --seed 1
  python -m sitl_mock world.yaml --speedup 2 --fix-blackout 3,4 --pilot-mode 12,LOITER
  python -m sitl_mock world.yaml --reorder 0.2 --duplicate 0.1 --reboot 6 --outlier 9,1.5
  python -m sitl_mock world.yaml --hide-landmarks 18@2,4 --signing-key fleet.key
"""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one ``error:`` line."""

    def error(self, message: str) -> NoReturn:
        """Print one line and exit 2."""
        sys.stderr.write(f"error: {message} (see python -m sitl_mock --help)\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (also used by tests to check the help text)."""
    p = _Parser(prog="python -m sitl_mock", epilog=EPILOG,
                description="A MAVLink 2 mock autopilot (ArduPilot Copter or PX4) flying a "
                            "simulated multirotor in a world file, with landmark fixes as "
                            "LANDING_TARGET.", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("world", type=Path, metavar="WORLD.yaml",
                   help="mission file with explicit cells (the vehicle's true world)")
    p.add_argument("--link", default="udpout:127.0.0.1:14550", metavar="CONN",
                   help="udpout:HOST:PORT (default udpout:127.0.0.1:14550), udpin:/udp:HOST:PORT "
                        "(listen), tcpin:HOST:PORT (TCP server, as SITL's 5760), tcp:HOST:PORT")
    p.add_argument("--flavor", choices=("ardupilot", "px4"), default="ardupilot")
    p.add_argument("--start", type=_point, metavar="X,Y",
                   help="start position, mission frame m (default: centroid of the first cell)")
    p.add_argument("--yaw", type=float, default=0.0, metavar="DEG",
                   help="initial heading, degrees clockwise from north (default 0)")
    p.add_argument("--speedup", type=_positive, default=1.0, metavar="K",
                   help="vehicle time runs K times faster than wall time (default 1)")
    p.add_argument("--noise", type=_nonnegative, default=0.0, metavar="SIGMA",
                   help="fix noise, m standard deviation per axis (default 0)")
    p.add_argument("--dropout", type=_probability, default=0.0, metavar="P",
                   help="probability that a fix is not sent (default 0)")
    p.add_argument("--loss", type=_probability, default=0.0, metavar="P",
                   help="packet loss probability, each direction (default 0)")
    p.add_argument("--latency", type=_nonnegative, default=0.0, metavar="MS",
                   help="one-way link latency, wall-clock ms, each direction (default 0)")
    p.add_argument("--reorder", type=_reorder, default=(0.0, 0.03), metavar="P[,MS]",
                   help="hold a packet back MS more wall-clock ms (default 30) with probability "
                        "P, so later ones overtake it; each direction (default 0)")
    p.add_argument("--duplicate", type=_probability, default=0.0, metavar="P",
                   help="deliver a packet twice with probability P, each direction (default 0)")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing with the key in FILE (64 hex digits or a passphrase)")
    p.add_argument("--truth", type=Path, metavar="TRUTH.csv",
                   help="write the true state at every physics step")
    p.add_argument("--seed", type=int, metavar="N", help="seed fix noise, dropout and loss")
    _add_fix_options(p)
    _add_vehicle_options(p)
    _add_fault_options(p)
    return p


def _add_fix_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fix-rate", type=_positive, default=20.0, metavar="HZ",
                   help="fixes per landmark per second of vehicle time (default 20)")
    p.add_argument("--fix-frame", choices=("local", "body"), default="local",
                   help="LANDING_TARGET frame: MAV_FRAME_LOCAL_NED or MAV_FRAME_BODY_FRD")
    p.add_argument("--range", type=_positive, metavar="M",
                   help="send every landmark within M metres (default: the current cell's and "
                        "its neighbours' landmarks)")
    p.add_argument("--fix-min-alt", type=_nonnegative, default=0.3, metavar="M",
                   help="no fixes below this altitude (default 0.3; 0: also on the ground)")
    p.add_argument("--fix-latency", type=_nonnegative, default=0.0, metavar="MS",
                   help="camera delay from measurement to sending, vehicle ms (default 0)")


def _add_vehicle_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=tuple(PRESETS), default="ideal",
                   help="how the vehicle and its estimator move: ideal (default: velocity "
                        "time constant 0.2 s, no error), ardupilot (ArduCopter SITL-like: 0.7 s, "
                        "small tracking error, estimate drift 0.24 m per 10 s) or px4sih (PX4 "
                        "SIH-like: 1.6 s, larger error, drift ~1.7 m per 10 s)")
    p.add_argument("--tau", type=_positive, metavar="S",
                   help="horizontal velocity time constant, s (default: the preset's)")
    p.add_argument("--track-bias", type=_nonnegative, metavar="M_S",
                   help="velocity tracking bias, m/s in a seeded direction (default: preset's)")
    p.add_argument("--track-noise", type=_nonnegative, metavar="M_S",
                   help="velocity tracking noise, m/s standard deviation (default: preset's)")
    p.add_argument("--drift", type=_nonnegative, metavar="M",
                   help="position estimate error, m standard deviation per axis, correlated "
                        "over 30 s (default: the preset's); the truth CSV stays the true state")
    p.add_argument("--ready-after", type=_nonnegative, default=4.0, metavar="S",
                   help="estimator ready (arming allowed) S s of vehicle time after start "
                        "(default 4)")
    p.add_argument("--sysid", type=_sysid, default=1, metavar="N", help="system id (default 1)")
    p.add_argument("--fix-compid", type=_compid, metavar="N",
                   help="send LANDING_TARGET as component N of the system, as a companion "
                        "camera would (default: the autopilot, component 1)")
    p.add_argument("--duration", type=_positive, metavar="S",
                   help="exit after S wall-clock seconds")
    p.add_argument("--debug", action="store_true", help="show a traceback on internal errors")


def _add_fault_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("test faults", "off by default; T and DUR are vehicle seconds "
                             "since takeoff (the armed vehicle first off the floor)")
    g.add_argument("--fix-blackout", type=_window, metavar="T,DUR",
                   help="send no LANDING_TARGET fixes during [T, T+DUR)")
    g.add_argument("--link-cut", type=_window, metavar="T,DUR",
                   help="drop every packet, both ways, during [T, T+DUR)")
    g.add_argument("--pilot-mode", type=_pilot_switch, metavar="T,MODE",
                   help="at T the pilot flips the RC mode switch to MODE (STATUSTEXT and "
                        "heartbeat, no COMMAND_ACK), e.g. LOITER (ArduPilot), POSCTL or HOLD "
                        "(PX4)")
    g.add_argument("--reboot", type=_reboot, metavar="T[,BOOT_S]",
                   help="at T the autopilot resets: motors off, silent for BOOT_S (default 2), "
                        "then a fresh autopilot, disarmed, time since boot from 0")
    g.add_argument("--hide-landmarks", type=_hide, metavar="IDS[@T,DUR]",
                   help="send no fixes of these landmarks (e.g. 5:6), always or during "
                        "[T, T+DUR)")
    g.add_argument("--outlier", type=_outlier, metavar="ID,JUMP_M[,P]",
                   help="fixes of landmark ID jump JUMP_M metres in a random direction with "
                        "probability P (default 0.3)")
    g.add_argument("--deny-arm", action="store_true",
                   help="refuse every arming request with the flavor's pre-arm failure "
                        "(ArduPilot: PreArm: Hardware safety switch; PX4: Preflight Fail: "
                        "Press safety button first)")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the mock; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.pilot_mode is not None and FLAVORS[args.flavor].find_mode(args.pilot_mode.mode) is None:
        names = ", ".join(m.name for m in FLAVORS[args.flavor].modes)
        parser.error(f"--pilot-mode: {args.flavor} has no mode {args.pilot_mode.mode!r} "
                     f"(modes: {names})")
    try:
        world = load_world(args.world)
        start = _start(world, args.start, args.world.name)
        config = _config(args, start)
        check_address(config.link)
        if config.truth is not None and not config.truth.parent.is_dir():
            raise WorldError(f"--truth {config.truth}: no such directory")
    except (WorldError, LinkError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    _warn_landmarks(world)
    try:
        key = read_key(args.signing_key) if args.signing_key is not None else None
    except LinkError as e:
        sys.stderr.write(f"error: {e}\n")
        return 2
    try:
        link = Link(config.link, sysid=config.sysid, compid=config.compid, faults=config.faults,
                    seed=config.seed, signing_key=key)
    except LinkError as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    del key
    status = _run(world, config, link, start, debug=args.debug)
    if link.refused:
        sys.stderr.write("sitl_mock: refused " + ", ".join(
            f"{n} {why}" for why, n in sorted(link.refused.items())) + "\n")
    return status


def _run(world: World, config: Config, link: Link, start: tuple[float, float], *,
         debug: bool) -> int:
    stop: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        """Ask the loop to finish (it flushes the truth file on the way out)."""
        stop.append(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sys.stderr.write(f"sitl_mock: {config.flavor} sysid {config.sysid} on {config.link}, world "
                     f"{world.name}, start {start[0]:.2f},{start[1]:.2f}, speedup "
                     f"{config.speedup:g}, motion {config.motion.name}\n")
    try:
        Mock(world, config, link).run(lambda: bool(stop))
    except OSError as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    except Exception as e:   # noqa: BLE001 - the CLI promises no traceback
        if debug:
            traceback.print_exc()
        sys.stderr.write(f"error: internal error: {type(e).__name__}: {e}\n")
        return 1
    return 0


def _motion(args: argparse.Namespace) -> Motion:
    m = PRESETS[args.preset]
    changes = {k: v for k, v in (("tau_s", args.tau), ("bias_m_s", args.track_bias),
                                 ("noise_m_s", args.track_noise), ("drift_m", args.drift))
               if v is not None}
    return replace(m, name=f"{m.name}, modified", **changes) if changes else m


def _config(args: argparse.Namespace, start: tuple[float, float]) -> Config:
    fix = fx.FixConfig(noise_m=args.noise, dropout=args.dropout, rate_hz=args.fix_rate,
                       frame=args.fix_frame, range_m=args.range,
                       min_alt_m=args.fix_min_alt if args.fix_min_alt > 0 else None,
                       latency_s=args.fix_latency / 1000.0)
    return Config(link=args.link, flavor=args.flavor, start=start, yaw_deg=args.yaw,
                  speedup=args.speedup, fix=fix,
                  faults=LinkFaults(loss=args.loss, latency_s=args.latency / 1000.0,
                                    reorder=args.reorder[0], reorder_s=args.reorder[1],
                                    duplicate=args.duplicate),
                  hooks=Faults(fix_blackout=args.fix_blackout, link_cut=args.link_cut,
                               pilot_mode=args.pilot_mode, deny_arm=args.deny_arm,
                               reboot=args.reboot, hide=args.hide_landmarks,
                               outlier=args.outlier),
                  truth=args.truth, seed=args.seed, sysid=args.sysid,
                  ready_after_s=args.ready_after, duration_wall_s=args.duration,
                  fix_compid=args.fix_compid, motion=_motion(args))


def _start(world: World, given: tuple[float, float] | None, source: str) -> tuple[float, float]:
    if given is None:
        return centroid(world.cells[0])
    if cell_of(world, given) is None:
        raise WorldError(f"{source}: --start {given[0]:g},{given[1]:g} is not in the free space "
                         "(inside no cell); pick a point inside one of the world's cells")
    return given


def _warn_landmarks(world: World) -> None:
    if len(world.landmarks) > fx.MAX_TARGET_NUM + 1:
        sys.stderr.write(f"warning: {world.name}: {len(world.landmarks)} landmarks; "
                         f"LANDING_TARGET.target_num is 8 bits, so ids above "
                         f"{fx.MAX_TARGET_NUM} are never sent\n")


def _point(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    if not all(map(_finite, (x, y))):
        raise argparse.ArgumentTypeError(f"expected finite X,Y, got {text!r}")
    return (x, y)


def _window(text: str) -> Window:
    try:
        start, duration = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected T,DUR in seconds, got {text!r}") from None
    if not (_finite(start) and _finite(duration)) or start < 0 or duration <= 0:
        raise argparse.ArgumentTypeError(f"expected T >= 0 and DUR > 0 seconds, got {text!r}")
    return Window(start, duration)


def _pilot_switch(text: str) -> PilotSwitch:
    at, _, mode = text.partition(",")
    if not mode.strip():
        raise argparse.ArgumentTypeError(f"expected T,MODE (e.g. 10,LOITER), got {text!r}")
    return PilotSwitch(_nonnegative(at), mode.strip())


def _reorder(text: str) -> tuple[float, float]:
    p, _, ms = text.partition(",")
    return _probability(p), (_positive(ms) if ms else 30.0) / 1000.0


def _reboot(text: str) -> Reboot:
    at, _, boot = text.partition(",")
    return Reboot(_nonnegative(at), _positive(boot) if boot else 2.0)


def _ids(text: str) -> frozenset[int]:
    parts = text.split(":")
    if not all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(f"expected landmark ids separated by ':', got {text!r}")
    return frozenset(int(p) for p in parts)


def _hide(text: str) -> Hide:
    ids, _, window = text.partition("@")
    return Hide(_ids(ids), _window(window) if window else None)


def _outlier(text: str) -> Outlier:
    parts = text.split(",")
    if len(parts) not in (2, 3) or not parts[0].isdigit():
        raise argparse.ArgumentTypeError(f"expected ID,JUMP_M[,P], got {text!r}")
    return Outlier(int(parts[0]), _positive(parts[1]),
                   _probability(parts[2]) if len(parts) == 3 else 0.3)


def _compid(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"expected a component id from 1 to 255, got {text!r}")
    return int(text)


def _finite(x: float) -> bool:
    return math.isfinite(x)


def _number(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not _finite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return x


def _positive(text: str) -> float:
    x = _number(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return x


def _nonnegative(text: str) -> float:
    x = _number(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}")
    return x


def _probability(text: str) -> float:
    x = _number(text)
    if not 0 <= x <= 1:
        raise argparse.ArgumentTypeError(f"expected a probability from 0 to 1, got {text!r}")
    return x


def _sysid(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"expected a system id from 1 to 255, got {text!r}")
    return int(text)


if __name__ == "__main__":
    sys.exit(main())
