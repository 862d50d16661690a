"""The ``lpmav`` command: argparse, printing and exit statuses. The only module that prints."""
from __future__ import annotations

import argparse
import logging
import signal
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from . import __version__
from .errors import GainsError, LpmavError, PlanInfeasible, UsageError

if TYPE_CHECKING:
    from .gains import GainTable

log = logging.getLogger("lpmav")

_PLAN_EXAMPLE = """\
example:
  lpmav plan missions/office.yaml --plot office.png
  lpmav plan missions/building.yaml -o building.gains.json --export-cells building.cells.yaml
  lpmav plan warehouse.yaml --jobs 2          # a 10,000-cell floor on two cores
exit status: 0 ok, 2 bad mission, 3 some cell infeasible (the table is not written)"""
_SIM_EXAMPLE = """\
example:
  lpmav sim missions/building.gains.json --plot building.sim.png
  lpmav sim building.gains.json --world missions/building.walls-moved.yaml --starts 200
exit status: 0 every start reached the goal (or finished a patrol lap) safely, 1 otherwise"""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = _parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.debug else logging.WARNING,
                        format="%(levelname)s: %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except LpmavError as e:
        if args.debug:
            raise
        _error(str(e) if not isinstance(e, PlanInfeasible) else _infeasible_text(e))
        return e.exit_status
    except KeyboardInterrupt:
        _error("interrupted")
        return 130


def _error(text: str) -> None:
    first, *rest = text.splitlines() or [""]
    print(f"error: {first}", file=sys.stderr)
    for line in rest:
        print(f"  {line}", file=sys.stderr)


def _infeasible_text(e: PlanInfeasible) -> str:
    lines = [f"{len(e.cells)} cell(s) infeasible; the gain table was not written"]
    lines += [str(c) for c in e.cells]
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpmav", description="Output-feedback drone navigation from per-cell robust LPs "
        "(Bahreinian, Aasi, Tron), flown over MAVLink.",
        epilog="example:\n  lpmav demo            # plan, start the mock autopilot, fly, log\n"
               "  lpmav plan missions/office.yaml --plot office.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"lpmav {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = p.add_subparsers(title="commands", metavar="COMMAND")
    _plan_parser(sub)
    _sim_parser(sub)
    for extra in _EXTRA_PARSERS:
        extra(sub)
    return p


def _plan_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("plan", help="plan a mission: cells, routes and one LP per cell",
                        description="Validate a mission, decompose its free space into convex "
                        "cells, route every cell to the goal (or onto the patrol cycle) and solve "
                        "each cell's robust CLF-CBF LP. Writes the gain table.",
                        epilog=_PLAN_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("mission", type=Path, metavar="MISSION.yaml")
    sp.add_argument("-o", "--output", type=Path, metavar="GAINS.json",
                    help="gain table to write (default: NAME.gains.json beside the mission)")
    sp.add_argument("--plot", type=Path, metavar="PNG", help="draw the cells, exits and goal")
    sp.add_argument("--export-cells", type=Path, metavar="CELLS.yaml",
                    help="write the cells as an explicit-cell mission (a template for a world)")
    sp.add_argument("-j", "--jobs", type=_positive_int, default=1, metavar="N",
                    help="solve the cells' LPs in N processes on maps of 1500 cells or more "
                    "(default 1; the table is the same)")
    sp.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    sp.set_defaults(func=cmd_plan)


def _sim_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("sim", help="simulate the closed loop from many starts and judge it",
                        description="Fly lpmav.Controller from many start points in the nominal "
                        "world or a deformed one, and judge every run against the world's walls.",
                        epilog=_SIM_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("gains", type=Path, metavar="GAINS.json")
    sp.add_argument("--world", type=Path, metavar="WORLD.yaml",
                    help="a deformed world: the table's cells with their vertices moved")
    sp.add_argument("--starts", type=_positive_int, metavar="N",
                    help="about N start points in all, at least one per cell (default: the "
                    "centroid of every cell and the points halfway to its vertices)")
    sp.add_argument("--noise", type=_nonnegative, default=0.0, metavar="SIGMA",
                    help="fix noise, metres (std per axis; default 0)")
    sp.add_argument("--rate", type=_positive, default=20.0, metavar="HZ",
                    help="control rate (default 20)")
    sp.add_argument("--t-max", type=_positive, default=300.0, metavar="S",
                    help="simulated seconds allowed per start (default 300)")
    sp.add_argument("--seed", type=int, default=0, help="seed of starts and noise (default 0)")
    sp.add_argument("--lag", type=_nonnegative, default=0.0, metavar="S",
                    help="order 1: the vehicle follows the command with a first-order lag of "
                    "this time constant, as real autopilots do (default 0: an ideal vehicle)")
    sp.add_argument("--response-time", type=_nonnegative, default=0.0, metavar="S",
                    help="the controller's lag compensation, as 'lpmav fly --response-time' "
                    "(default 0: off)")
    sp.add_argument("--plot", type=Path, metavar="PNG", help="draw the trajectories")
    sp.add_argument("--log", type=Path, metavar="OUT.mcap",
                    help="record every run (MCAP, for lpmav replay and Foxglove)")
    sp.add_argument("-q", "--quiet", action="store_true", help="print only the summary")
    sp.set_defaults(func=cmd_sim)


_FLY_EXAMPLE = """\
example:
  python -m sitl_mock missions/building.yaml --link udpout:127.0.0.1:14550 &
  lpmav fly missions/building.gains.json --link udp:127.0.0.1:14550 --on-goal land
  lpmav fly office.gains.json --link tcp:127.0.0.1:5760 --no-arm --origin 2.0,-1.5,90
  lpmav fly building.gains.json --link udp:127.0.0.1:14550 --sysid 1 --signing-key fleet.key
exit status: 0 mission done (or stopped with Ctrl-C), 1 aborted by a failsafe, 2 bad arguments"""
_DEMO_EXAMPLE = """\
example:
  lpmav demo                    # the building: three entrances, one exit
  lpmav demo missions/patrol.yaml --flavor px4 --speedup 2"""


def _fly_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("fly", help="fly a gain table over MAVLink (ArduPilot or PX4)",
                        description="The onboard loop: landmark fixes -> current cell -> "
                        "u = K1 y + K2 v -> velocity setpoints to an ArduPilot (GUIDED) or PX4 "
                        "(OFFBOARD) autopilot, with failsafes (stale fixes, a silent link, no "
                        "progress, pilot takeover, unexpected disarm or landing).",
                        epilog=_FLY_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("gains", type=Path, metavar="GAINS.json")
    sp.add_argument("--link", required=True, metavar="CONN",
                    help="pymavlink connection: udp:127.0.0.1:14550 (listen), udpout:HOST:PORT, "
                    "tcp:HOST:PORT, /dev/ttyACM0,57600")
    sp.add_argument("--log", type=Path, metavar="FLIGHT.mcap",
                    help="flight log (default: lpmav-YYYYMMDD-HHMMSS.mcap, UTC, in the current "
                    "directory)")
    sp.add_argument("--no-log", action="store_true", help="do not record the flight")
    sp.add_argument("--fixes", choices=("mavlink", "pose"), default="mavlink",
                    help="mavlink: LANDING_TARGET fixes (default); pose: from LOCAL_POSITION_NED "
                    "and the table's landmark map (indoor positioning)")
    sp.add_argument("--rate", type=_positive, default=20.0, metavar="HZ",
                    help="control rate (default 20)")
    sp.add_argument("--no-arm", action="store_true",
                    help="attach to a vehicle the pilot has armed in GUIDED/OFFBOARD")
    sp.add_argument("--on-goal", choices=("hold", "land"), default="hold",
                    help="at the goal (or after --laps): hold position (default) or land")
    sp.add_argument("--on-abort", choices=("hold", "land"), default="hold",
                    help="after a failsafe: hold (default) or land")
    sp.add_argument("--laps", type=_positive_int, metavar="N",
                    help="patrol: stop after N laps (default: until Ctrl-C)")
    sp.add_argument("--origin", type=_origin, default=_origin("0,0,0"), metavar="E,N[,YAW_DEG]",
                    help="where the mission frame lies in the vehicle's local frame (default 0,0,0)")
    sp.add_argument("--sysid", type=_positive_int, metavar="N",
                    help="obey only this autopilot system id (default: the first autopilot heard)")
    sp.add_argument("--compid", type=_positive_int, metavar="N",
                    help="and only this component of it (default: the component whose autopilot "
                    "heartbeat comes first, normally 1)")
    sp.add_argument("--fix-source", type=_sys_comp, metavar="SYS:COMP",
                    help="take LANDING_TARGET fixes only from this system:component, e.g. 1:100 "
                    "for a companion camera (default: the autopilot)")
    sp.add_argument("--fix-gate", type=_nonnegative, default=0.5, metavar="M",
                    help="refuse a fix that jumps more than M metres (plus 2 m/s of motion) from "
                    "its landmark's last fix (default 0.5; 0: off)")
    sp.add_argument("--signing-key", type=Path, metavar="FILE",
                    help="MAVLink 2 signing: sign everything sent, accept only what is signed with "
                    "this key. FILE holds 64 hex digits or a passphrase (key = its SHA-256, as "
                    "MAVProxy's 'signing setup'); keep it mode 600")
    sp.add_argument("--connect-timeout", type=_positive, default=30.0, metavar="S",
                    help="seconds to wait for a heartbeat (default 30)")
    sp.add_argument("--fix-timeout", type=_positive, default=0.3, metavar="S",
                    help="fixes older than this are stale (default 0.3 s)")
    sp.add_argument("--arm-timeout", type=_positive, default=60.0, metavar="S",
                    help="seconds to keep retrying a refused arm (default 60)")
    sp.add_argument("--lost-timeout", type=_positive, default=3.0, metavar="S",
                    help="hover this long on stale or lost fixes, then abort (default 3)")
    sp.add_argument("--link-timeout", type=_positive, default=3.0, metavar="S",
                    help="abort when nothing at all comes from the autopilot for this long "
                    "(default 3 s; any message counts, not only heartbeats)")
    sp.add_argument("--on-stall", choices=("hold", "land", "continue"), default="hold",
                    help="when the vehicle stays in a cell well past its certified exit time: "
                    "hover, then abort after --stall-patience (default); land; or only warn")
    sp.add_argument("--stall-patience", type=_positive, default=10.0, metavar="S",
                    help="--on-stall hold: hover this long, then abort (default 10)")
    sp.add_argument("--goal-tolerance", type=_positive, metavar="M",
                    help="'goal reached' once the goal, averaged over 1 s, is this close and the "
                    "vehicle still (default 0.1 m); PX4 SIH, whose position hold wanders 0.2-0.5 "
                    "m with its estimator, needs 0.2")
    sp.add_argument("--response-time", type=_nonnegative, default=0.0, metavar="S",
                    help="order 1: the autopilot's velocity time constant; the command gets a "
                    "lag compensation from the velocity estimate (README 'Known limits'; "
                    "measured: ArduCopter 0.7, PX4 1.1-1.5; default 0: off)")
    sp.add_argument("--no-approach", action="store_true",
                    help="no final approach: the certified field alone flies to the goal "
                    "(default: a position target at the goal within ~1.5 m of it)")
    sp.set_defaults(func=cmd_fly)


def _demo_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("demo", help="plan a shipped mission and fly it on the mock autopilot",
                        description="The first command to run: plans a shipped mission, starts "
                        "the mock autopilot (sitl_mock) on a free loopback port, flies the "
                        "mission over MAVLink and prints where the log and pictures are.",
                        epilog=_DEMO_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("mission", type=Path, nargs="?", metavar="MISSION.yaml",
                    help="a mission (default: the shipped building)")
    sp.add_argument("--flavor", choices=("ardupilot", "px4"), default="ardupilot")
    sp.add_argument("--start", metavar="X,Y", help="where the vehicle starts (default: the "
                    "south-west entrance of the building, else the first cell's centroid)")
    sp.add_argument("--speedup", type=_positive, default=2.0, metavar="K",
                    help="run the mock's time K times faster (default 2)")
    sp.add_argument("--out", type=Path, default=Path("lpmav-demo"), metavar="DIR",
                    help="where to write the table, pictures and log (default ./lpmav-demo)")
    sp.set_defaults(func=cmd_demo)


_REPLAY_EXAMPLE = """\
example:
  lpmav replay lpmav-20260101-120000.mcap --check
  lpmav replay sim.mcap --plot sim.png --csv sim.csv
exit status: 0 ok (with --check: every command identical), 1 --check found a difference,
2 the log cannot be read"""


def _replay_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("replay", help="summarise a flight or simulation log; re-check its commands",
                        description="Read an MCAP log of 'lpmav fly' or 'lpmav sim --log' (also "
                        "one cut short by a crash) and summarise it. --check re-runs the "
                        "controller from the stored gain table on the recorded inputs and "
                        "compares every command.", epilog=_REPLAY_EXAMPLE,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("log", type=Path, metavar="LOG.mcap")
    sp.add_argument("--check", action="store_true", help="re-run the controller on the recorded "
                    "inputs; exit 1 unless every command is identical")
    sp.add_argument("--plot", type=Path, metavar="PNG",
                    help="draw the trajectory by cell and the events; speed and distance to goal")
    sp.add_argument("--csv", type=Path, metavar="CSV",
                    help="write the commands and states, one row per control step")
    sp.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from . import replay
    progress = _Progress(f"reading {args.log.name}")
    try:
        text, status = replay.report(args.log, check_commands=args.check, plot_path=args.plot,
                                     csv_path=args.csv, progress=progress)
    finally:
        progress.close()
    print(text)
    return status


_EXTRA_PARSERS: list = [_fly_parser, _demo_parser, _replay_parser]  # type: ignore[type-arg]


def _origin(text: str) -> object:
    from .frames import parse_origin
    try:
        return parse_origin(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _sys_comp(text: str) -> tuple[int, int]:
    system, _, component = text.partition(":")
    if not (system.isdigit() and component.isdigit() and 1 <= int(system) <= 255
            and 0 <= int(component) <= 255):
        raise argparse.ArgumentTypeError(f"expected SYS:COMP, system 1-255 and component 0-255 "
                                         f"(e.g. 1:100), got {text!r}")
    return int(system), int(component)


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1, got {n}")
    return n


def _positive(text: str) -> float:
    x = _float(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
    return x


def _nonnegative(text: str) -> float:
    x = _float(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text}")
    return x


def _float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if x != x or x in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return x


class _Progress:
    """A one-line progress counter on stderr, only when it is a terminal and the job is long."""

    def __init__(self, label: str, stream: TextIO = sys.stderr, *, after_s: float = 1.0) -> None:
        self.label, self.stream = label, stream
        self.started = time.monotonic()
        self.after_s = after_s
        self.shown = False
        self.tty = stream.isatty()

    def __call__(self, done: int, total: int) -> None:
        if not self.tty or time.monotonic() - self.started < self.after_s:
            return
        if done == total or done % max(1, total // 100) == 0:
            self.stream.write(f"\r{self.label}: {done}/{total} ({100 * done // total}%)")
            self.stream.flush()
            self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r" + " " * 60 + "\r")
            self.stream.flush()


# --- plan -------------------------------------------------------------------------------------

def cmd_plan(args: argparse.Namespace) -> int:
    from . import gains, mission, plan

    started = time.perf_counter()
    m = mission.load(args.mission)
    if args.export_cells is not None:
        from .geometry import decompose
        _write_yaml(args.export_cells, plan.export_cells(m, decompose(m)))
    progress = _Progress(f"solving {m.name}")
    try:
        result = plan.plan(m, progress=progress, jobs=args.jobs)
    finally:
        progress.close()
    out = args.output or args.mission.with_name(f"{m.name}.gains.json")
    gains.save(result.table, out)
    for w in result.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.plot is not None:
        from .plot import plan_figure
        plan_figure(result.table, args.plot)
    if not args.quiet:
        _plan_report(result, out, time.perf_counter() - started, args)
    return 0


def _plan_report(result: object, out: Path, elapsed: float, args: argparse.Namespace) -> None:
    from .plan import PlanResult
    assert isinstance(result, PlanResult)
    t, cells = result.timings, result.table.cells
    walls = [c.margins.wall_m for c in cells if c.margins and c.margins.wall_m is not None]
    exits = [(c.margins.exit_time_s, c.id) for c in cells
             if c.margins and c.margins.exit_time_s]
    print(f"{result.table.mission}: {len(cells)} cells, {len(result.table.landmarks)} landmarks, "
          f"order {result.table.order}; planned in {elapsed:.2f} s "
          f"(decompose {t.decompose_s:.2f}, route {t.route_s:.2f}, LPs {t.lp_s:.2f} of which "
          f"HiGHS {t.highs_s:.2f}; slowest cell {t.worst_cell} {1000 * t.worst_cell_s:.1f} ms)")
    if walls:
        worst = min(range(len(cells)), key=lambda i: _wall(cells[i]))
        print(f"certified fix-error margin at walls: min {min(walls):.3f} m (cell {worst}), "
              f"median {statistics.median(walls):.3f} m")
    if exits:
        longest, slow = max(exits)
        print(f"longest certified time to leave a cell: {longest:.1f} s (cell {slow})")
    stalled = [c.id for c in cells if c.margins and c.margins.progress_m is not None
               and c.S_l > -1e-6]
    if stalled:
        print(f"warning: cells {stalled[:10]} have S_l = 0: no guaranteed progress to their exit; "
              "raise controller.w_l or lower controller.c_v", file=sys.stderr)
    print(f"wrote {out}" + (f" and {args.plot}" if args.plot else "")
          + (f"; cells in {args.export_cells}" if args.export_cells else ""))


def _wall(c: object) -> float:
    from .gains import CellGains
    assert isinstance(c, CellGains)
    return c.margins.wall_m if c.margins and c.margins.wall_m is not None else float("inf")


def _write_yaml(path: Path, data: object) -> None:
    import yaml
    try:
        path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None),
                        encoding="utf-8")
    except OSError as e:
        raise UsageError(f"{path}: {e.strerror or e}") from None


# --- sim --------------------------------------------------------------------------------------

def cmd_sim(args: argparse.Namespace) -> int:
    from . import gains, mission, sim

    table = gains.load(args.gains)
    if table.order != 1 and (args.lag > 0 or args.response_time > 0):
        _error(f"{args.gains}: order {table.order} table: --lag and --response-time apply to "
               "order 1 (velocity-commanded) tables only")
        return 2
    world = (sim.deformed_world(table, mission.load(args.world)) if args.world
             else sim.nominal_world(table))
    starts = sim.default_starts(world, table.params.clearance, args.starts, args.seed)
    options = sim.SimOptions(period_s=1.0 / args.rate, t_max_s=args.t_max, noise_m=args.noise,
                             seed=args.seed, lag_s=args.lag,
                             response_time_s=args.response_time)
    progress = _Progress(f"simulating {len(starts)} starts")
    started = time.perf_counter()
    try:
        runs = sim.simulate_many(table, world, starts, options, progress=progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - started
    ok = [r for r in runs if r.success]
    times = [r.time_to_goal_s for r in ok if r.time_to_goal_s is not None]
    what = "reached the goal" if world.goal is not None else "completed a lap"
    print(f"{table.mission} in world {world.name}: {len(runs)} starts, {len(ok)} {what}"
          + (f", median time {statistics.median(times):.1f} s" if times else "")
          + f", min wall clearance {min(r.min_clearance_m for r in runs):.3f} m "
          f"(clearance {table.params.clearance:g} m); {sum(len(r.t) for r in runs) * options.period_s:.0f}"
          f" vehicle-s in {elapsed:.1f} s")
    for r in runs:
        if not r.success and not args.quiet:
            print(f"  start [{r.start[0]:.2f}, {r.start[1]:.2f}]: {r.outcome}")
    if args.plot is not None:
        from .plot import sim_figure
        sim_figure(table, world.cells, [(r.p, r.success) for r in runs], args.plot,
                   title=f"{table.mission} in {world.name}: {len(ok)}/{len(runs)}",
                   goal=world.goal)
    if args.log is not None:
        from . import simlog
        simlog.record_sim(args.log, table, world, runs, options, ["lpmav", *sys.argv[1:]])
    return 0 if len(ok) == len(runs) else 1


# --- fly --------------------------------------------------------------------------------------

def cmd_fly(args: argparse.Namespace) -> int:
    from .fixgate import GateOptions
    from .fly import Flight, FlyOptions
    from .link import Link, check_url, key_file_exposed, read_signing_key

    check_url(args.link)
    table = _load_gains(args.gains)
    if table.order != 1 and args.response_time > 0:
        _error(f"{args.gains}: order {table.order} table: --response-time applies to order 1 "
               "(velocity-commanded) tables only")
        return 2
    key = read_signing_key(args.signing_key) if args.signing_key is not None else None
    if key is not None and key_file_exposed(args.signing_key):
        print(f"warning: --signing-key {args.signing_key}: other users may read it; chmod 600 it",
              file=sys.stderr)
    options = FlyOptions(rate_hz=args.rate, fixes=args.fixes, no_arm=args.no_arm,
                         on_goal=args.on_goal, on_abort=args.on_abort, laps=args.laps,
                         origin=args.origin, sysid=args.sysid, compid=args.compid,
                         fix_source=args.fix_source, gate=GateOptions(jump_m=args.fix_gate),
                         connect_timeout_s=args.connect_timeout, fix_max_age_s=args.fix_timeout,
                         arm_timeout_s=args.arm_timeout, lost_abort_s=args.lost_timeout,
                         link_timeout_s=args.link_timeout, on_stall=args.on_stall,
                         stall_patience_s=args.stall_patience, approach=not args.no_approach,
                         goal_tolerance_m=args.goal_tolerance,
                         response_time_s=args.response_time)
    recorder = None
    log_path = None
    if not args.no_log:
        from . import log as flight_log
        start_ns = time.time_ns()
        log_path = args.log or flight_log.default_path(start_ns)
        from .control import GOAL_TOLERANCE_M, HYSTERESIS_M
        recorder = flight_log.Recorder(
            log_path, table, period_s=1.0 / args.rate, hysteresis_m=HYSTERESIS_M,
            goal_tolerance_m=GOAL_TOLERANCE_M, start_ns=start_ns,
            metadata={**flight_log.flight_metadata(link=args.link, autopilot="detected at connect",
                                                   argv=["lpmav", *sys.argv[1:]],
                                                   start_ns=start_ns),
                      "fix_timeout_s": f"{args.fix_timeout:g}",
                      "response_time_s": repr(float(args.response_time))},
            gains_json=args.gains.read_bytes())
    tty = sys.stdout.isatty()
    status = _StatusLine() if tty else None
    say = status.say if status is not None else _say
    link = Link(args.link, tap=_tap(recorder) if recorder is not None else None,
                signing_key=key)
    del key
    flight = Flight(table, link, options, say=say, status=status, recorder=recorder)
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a kill ends like Ctrl-C: hover, hold
    try:
        outcome = flight.run()
    finally:
        signal.signal(signal.SIGTERM, previous)
        if status is not None:
            status.clear()
        link.close()
    ignored = link.stats.ignored
    if ignored:
        say("ignored: " + ", ".join(f"{n} {why}" for why, n in sorted(ignored.items())))
    if recorder is not None:
        recorder.close(outcome.reason, level="info" if outcome.status == 0 else "error",
                       rejected=ignored)
    where = f"; log {log_path}" if log_path else ""
    print(f"{'done' if outcome.status == 0 else 'aborted'}: {outcome.reason} "
          f"({flight.sent_setpoints} setpoints){where}")
    return outcome.status


def _load_gains(path: Path) -> GainTable:
    """The gain table; a mission file given instead gets told to be planned first."""
    from . import gains
    try:
        return gains.load(path)
    except GainsError:
        if _looks_like_mission(path):
            raise UsageError(f"{path}: this is a mission, not a gain table: run "
                             f"'lpmav plan {path}' first and fly the .gains.json it writes") \
                from None
        raise


def _looks_like_mission(path: Path) -> bool:
    import yaml
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(data, dict) and "lpmav" in data and ("map" in data or "objective" in data)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _tap(recorder: object):  # type: ignore[no-untyped-def]
    def tap(direction: str, msg: object, raw: bytes) -> None:
        recorder.mavlink(time.time_ns(), direction, msg.get_msgId(),  # type: ignore[attr-defined]
                         msg.get_srcSystem(), msg.get_srcComponent(), raw)  # type: ignore[attr-defined]
    return tap


def _say(text: str) -> None:
    print(text, flush=True)


class _StatusLine:
    """One status line refreshed in place on a terminal; events print above it."""

    def __init__(self) -> None:
        self.shown = False

    def __call__(self, text: str) -> None:
        sys.stdout.write("\r\x1b[2K" + text)
        sys.stdout.flush()
        self.shown = True

    def say(self, text: str) -> None:
        self.clear()
        print(text, flush=True)

    def clear(self) -> None:
        if self.shown:
            sys.stdout.write("\r\x1b[2K")
            sys.stdout.flush()
            self.shown = False


# --- demo -------------------------------------------------------------------------------------

def cmd_demo(args: argparse.Namespace) -> int:
    import socket
    import subprocess

    from . import gains, mission, plan
    from .geometry import decompose

    shipped = Path(__file__).resolve().parent.parent / "missions"
    path = args.mission or shipped / "building.yaml"
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    m = mission.load(path)
    print(f"1/3 planning {path} ...")
    result = plan.plan(m)
    table_path = out / f"{m.name}.gains.json"
    gains.save(result.table, table_path)
    world = out / f"{m.name}.world.yaml"
    _write_yaml(world, plan.export_cells(m, decompose(m)))
    from .plot import plan_figure
    plan_figure(result.table, out / f"{m.name}.cells.png")
    print(f"    {len(result.table.cells)} cells -> {table_path}, picture {out / (m.name + '.cells.png')}")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = args.start or ("1.5,1.5" if m.name == "building" and args.mission is None else None)
    truth = out / "truth.csv"
    cmd = [sys.executable, "-m", "sitl_mock", str(world), "--link", f"udpout:127.0.0.1:{port}",
           "--flavor", args.flavor, "--speedup", f"{args.speedup:g}", "--truth", str(truth)]
    if start:
        cmd += ["--start", start]
    print(f"2/3 starting the mock autopilot ({args.flavor}) on udp 127.0.0.1:{port} ...")
    mock = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    log_path = out / f"{m.name}.flight.mcap"
    try:
        print("3/3 flying (Ctrl-C stops and holds) ...")
        status = main(["fly", str(table_path), "--link", f"udp:127.0.0.1:{port}",
                       "--log", str(log_path), "--on-goal", "land", "--connect-timeout", "20"]
                      + (["--laps", "1"] if not isinstance(m.objective, mission.Goal) else []))
    finally:
        mock.terminate()
        try:
            _, err = mock.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            mock.kill()
            _, err = mock.communicate()
    if mock.returncode not in (0, -15) and err.strip():
        print(f"mock autopilot: {err.strip().splitlines()[-1]}", file=sys.stderr)
    picture = out / f"{m.name}.flight.png"
    try:
        from . import replay
        flight = replay.read(log_path)
        replay.plot(flight, picture)
        print(f"flight log {log_path} (open it in Foxglove, or: lpmav replay {log_path}); "
              f"picture {picture}; true trajectory {truth}")
    except LpmavError as e:
        print(f"flight log {log_path} could not be read back: {e}", file=sys.stderr)
    return status
