# PYTHON_ARGCOMPLETE_OK  (argcomplete's marker: `lpmav` completes in shells that enable it)
"""The ``lpmav`` command: argparse, printing and exit statuses. The only module that prints."""
from __future__ import annotations

import argparse
import contextlib
import errno
import logging
import math
import os
import signal
import statistics
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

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
    with _closed_pipes_are_quiet():
        return _main(argv)


def _main(argv: Sequence[str] | None) -> int:
    parser = _parser()
    if "_ARGCOMPLETE" in os.environ:  # only when the shell asks for completions (argcomplete)
        import argcomplete
        argcomplete.autocomplete(parser)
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


class _PipeSafe:
    """A text stream whose reader may go away (``lpmav replay --check x | head``): the first
    write or flush that meets a closed pipe points the file descriptor at /dev/null (so the
    interpreter's own flush at exit is quiet too) and drops everything after it. The command
    goes on: a flight must not stop because its output was piped into ``head``."""

    def __init__(self, stream: TextIO) -> None:
        self._stream, self.broken = stream, False

    def write(self, text: str) -> int:
        if not self.broken:
            with self._guard():
                return self._stream.write(text)
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            with self._guard():
                self._stream.flush()

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        try:
            yield
        except OSError as e:
            if not isinstance(e, BrokenPipeError) and e.errno != errno.EPIPE:
                raise
            self.broken = True
            with contextlib.suppress(OSError, ValueError, AttributeError):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self._stream.fileno())
                os.close(devnull)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


@contextlib.contextmanager
def _closed_pipes_are_quiet() -> Iterator[None]:
    """stdout and stderr as ``_PipeSafe`` streams for the length of one command."""
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _PipeSafe(sys.stdout), _PipeSafe(sys.stderr)
    try:
        yield
    finally:
        sys.stdout, sys.stderr = saved


def _error(text: str) -> None:
    first, *rest = text.splitlines() or [""]
    print(f"error: {first}", file=sys.stderr)
    for line in rest:
        print(f"  {line}", file=sys.stderr)


#: Failing cells listed one by one in plan's error; the rest by id only.
_SHOWN = 12


def _infeasible_text(e: PlanInfeasible) -> str:
    from .errors import NoProgress
    stuck = sum(isinstance(c, NoProgress) for c in e.cells)
    what = ("infeasible" if not stuck else "without certified progress" if stuck == len(e.cells)
            else f"infeasible or without certified progress ({stuck} without progress)")
    replanned = any(n.startswith("re-planned") for n in e.notes)
    of = (f" of the final {e.n_cells}-cell decomposition" if e.n_cells and replanned
          else f" of {e.n_cells}" if e.n_cells else "")
    lines = [f"{len(e.cells)} cell(s){of} {what}; the gain table was not written"]
    if e.summary:
        lines.append(e.summary)
    shown = e.cells if len(e.cells) <= _SHOWN + 2 else e.cells[:_SHOWN]
    lines += [str(c) for c in shown]
    if len(shown) < len(e.cells):
        rest = [c.cell for c in e.cells[len(shown):]]
        ids = ", ".join(map(str, rest[:40])) + (", ..." if len(rest) > 40 else "")
        lines.append(f"... and {len(rest)} more cells ({ids}), of the same kinds")
    lines += [f"note: {n}" for n in e.notes]
    if replanned:
        lines.append("(cell ids are those of the final decomposition: lpmav plan --plot "
                     "draws it with these cells marked)")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpmav", description="Output-feedback drone navigation from per-cell robust LPs "
        "(Bahreinian, Aasi, Tron), flown over MAVLink.",
        epilog="example:\n  lpmav demo            # plan, start the mock autopilot, fly, log\n"
               "  lpmav plan missions/office.yaml --plot office.png",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action=_VersionAction, nargs=0,
                   help="print lpmav's version and the versions of the formats it reads and writes")
    p.add_argument("--debug", action="store_true", help="show tracebacks and debug logs")
    sub = p.add_subparsers(title="commands", metavar="COMMAND")
    _plan_parser(sub)
    _sim_parser(sub)
    for extra in _EXTRA_PARSERS:
        extra(sub)
    return p


#: The mission file format this lpmav reads (mission.md; ``lpmav: 1``, checked by mission.parse).
MISSION_FORMAT = 1


def version_text() -> str:
    """What ``lpmav --version`` prints: the program and the file formats it reads and writes."""
    from .gains import FORMAT as GAINS_FORMAT
    from .log.recorder import FORMAT as LOG_FORMAT
    return (f"lpmav {__version__}\nmission format {MISSION_FORMAT} (lpmav: {MISSION_FORMAT})\n"
            f"gain table format {GAINS_FORMAT} (lpmav_gains: {GAINS_FORMAT})\n"
            f"log format {LOG_FORMAT} (MCAP metadata 'lpmav', key format)")


class _VersionAction(argparse.Action):
    """``--version``; the formats are imported only when asked for."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit(0)


def _plan_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("plan", help="plan a mission: cells, routes and one LP per cell",
                        description="Validate a mission, decompose its free space into convex "
                        "cells, route every cell to the goal (or onto the patrol cycle) and solve "
                        "each cell's robust CLF-CBF LP. Writes the gain table.",
                        epilog=_PLAN_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("mission", type=Path, metavar="MISSION.yaml")
    sp.add_argument("-o", "--output", type=Path, metavar="GAINS.json",
                    help="gain table to write (default: beside the mission, its file name with "
                    ".gains.json for .yaml)")
    sp.add_argument("--plot", type=Path, metavar="PNG", help="draw the cells, exits and goal "
                    "(also when planning fails: the failing cells are marked)")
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
  lpmav replay flight-*.mcap --check | head     # several logs, one summary each
exit status: 0 ok (with --check: every command identical), 1 --check found a difference,
2 the log cannot be read"""


def _replay_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("replay", help="summarise a flight or simulation log; re-check its commands",
                        description="Read an MCAP log of 'lpmav fly' or 'lpmav sim --log' (also "
                        "one cut short by a crash) and summarise it. --check re-runs the "
                        "controller from the stored gain table on the recorded inputs and "
                        "compares every command.", epilog=_REPLAY_EXAMPLE,
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("logs", type=Path, nargs="+", metavar="LOG.mcap",
                    help="one log or several (each is summarised, and checked with --check)")
    sp.add_argument("--check", action="store_true", help="re-run the controller on the recorded "
                    "inputs; exit 1 unless every command is identical")
    sp.add_argument("--plot", type=Path, metavar="PNG",
                    help="draw the trajectory by cell and the events; speed and distance to goal")
    sp.add_argument("--csv", type=Path, metavar="CSV",
                    help="write the commands and states, one row per control step")
    sp.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    """Each log in turn; a log that cannot be read is one error line, and the others still run.
    Exit status: the worst of the logs' (2 unreadable, 1 --check found a difference, 0 ok)."""
    from .log import replay
    if len(args.logs) > 1 and (args.plot is not None or args.csv is not None):
        option = "--plot" if args.plot is not None else "--csv"
        raise UsageError(f"{option} writes one file for one log; got {len(args.logs)} logs: "
                         "replay them one at a time (or leave out --plot and --csv)")
    worst = 0
    for k, path in enumerate(args.logs):
        if k:
            print()
        progress = _Progress(f"reading {path.name}")
        try:
            text, status = replay.report(path, check_commands=args.check,
                                         figure=_flight_figure(args.plot), csv_path=args.csv,
                                         progress=progress)
        except LpmavError as e:
            if len(args.logs) == 1 or args.debug:
                raise
            _error(str(e))
            worst = max(worst, e.exit_status)
            continue
        finally:
            progress.close()
        print(text, flush=True)
        worst = max(worst, status)
    return worst


def _flight_figure(path: Path | None) -> Callable[[Any, Any], str] | None:
    """replay's figure: ``lpmav.plot.flight_figure`` to ``path`` (matplotlib only when asked)."""
    if path is None:
        return None

    def figure(flight: Any, summary: Any) -> str:
        from .plot import flight_figure
        flight_figure(flight, path, summary)
        return f"wrote {path}"
    return figure


# --- import -----------------------------------------------------------------------------------

_IMPORT_EXAMPLE = """\
example:
  lpmav import missions/maps/office_slam.yaml -o office.yaml --goal 26,3 --plot office.import.png
  lpmav import map.yaml -o patrol.yaml --patrol 1,1 8,1 8,6 --clearance 0.3 --min-gap 0.9
  lpmav import floor.dxf -o floor.yaml --layers WALLS,COLUMNS --goal 12,4
  lpmav import site.geojson -o site.yaml --origin-latlon 52.0116,4.3571
exit status: 0 ok, 2 bad map or arguments (one error line)"""


def _import_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sp = sub.add_parser("import", help="make a mission from an occupancy grid, a DXF or GeoJSON",
                        description="Turn a ROS map_server occupancy grid (map.yaml beside its "
                        "PGM/PNG, as slam_toolbox or map_saver save it), a DXF floor plan or a "
                        "GeoJSON polygon into a format-1 mission with cells: auto. Specks are "
                        "dropped, gaps narrower than the vehicle closed, walls simplified; the "
                        "free region with the goal (or the largest) is kept.",
                        epilog=_IMPORT_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp.add_argument("map", type=Path, metavar="MAP", help="map.yaml, floor.dxf or area.geojson")
    sp.add_argument("-o", "--output", type=Path, required=True, metavar="MISSION.yaml")
    goal = sp.add_mutually_exclusive_group()
    goal.add_argument("--goal", type=_xy, metavar="X,Y",
                      help="the goal, map frame (default: the point farthest from the walls)")
    goal.add_argument("--patrol", type=_xy, nargs="+", metavar="X,Y",
                      help="patrol waypoints, visited in order as a cycle")
    sp.add_argument("--clearance", type=_nonnegative, default=0.25, metavar="M",
                    help="vehicle radius + margin, metres (default 0.25)")
    sp.add_argument("--max-speed", type=_positive, default=1.0, metavar="M/S",
                    help="vehicle.max_speed (default 1.0)")
    sp.add_argument("--min-gap", type=_nonnegative, metavar="M",
                    help="close passages narrower than this (default 2 x clearance + 0.2 m)")
    sp.add_argument("--tolerance", type=_nonnegative, metavar="M",
                    help="simplify walls within this (default 1.5 pixels; drawings 5 mm)")
    sp.add_argument("--min-area", type=_nonnegative, metavar="M2",
                    help="drop obstacles smaller than this, m^2 (default 16 pixels; drawings 0)")
    sp.add_argument("--max-cell-size", type=_positive, metavar="M",
                    help="map.max_cell_size of the mission (default: none)")
    sp.add_argument("--name", help="mission name (default: the map file's name)")
    sp.add_argument("--unknown-free", action="store_true",
                    help="grids: fly through unknown cells (default: they are obstacles)")
    sp.add_argument("--free-thresh", type=_unit, metavar="P",
                    help="grids: override map.yaml's free_thresh")
    sp.add_argument("--occupied-thresh", type=_unit, metavar="P",
                    help="grids: override map.yaml's occupied_thresh")
    sp.add_argument("--layers", type=lambda t: tuple(x for x in t.split(",") if x),
                    metavar="A,B", help="DXF: the layers to read (default: all, listed)")
    sp.add_argument("--scale", type=_positive, metavar="M",
                    help="DXF: metres per drawing unit (default: from $INSUNITS)")
    sp.add_argument("--origin-latlon", type=_xy, metavar="LAT,LON",
                    help="GeoJSON in lon/lat: the origin of a local east/north plane")
    sp.add_argument("--plot", type=Path, metavar="PNG",
                    help="draw the source with what was kept, closed and dropped")
    sp.set_defaults(func=cmd_import)


def cmd_import(args: argparse.Namespace) -> int:
    from . import mapimport

    options = mapimport.ImportOptions(
        goal=args.goal, patrol=tuple(args.patrol or ()), min_gap_m=args.min_gap,
        tolerance_m=args.tolerance, min_area_m2=args.min_area, clearance_m=args.clearance,
        max_speed_m_s=args.max_speed, max_cell_size_m=args.max_cell_size, name=args.name,
        unknown_free=args.unknown_free, free_thresh=args.free_thresh,
        occupied_thresh=args.occupied_thresh, layers=args.layers, scale=args.scale,
        origin_latlon=args.origin_latlon)
    if args.patrol is not None and len(args.patrol) < 2:
        raise UsageError("--patrol: expected at least two waypoints")
    started = time.perf_counter()
    source = mapimport.read(args.map, options)
    imported = mapimport.import_map(source, options)
    mapimport.check(imported, args.output.name)
    try:
        args.output.write_text(mapimport.yaml_text(imported), encoding="utf-8")
    except OSError as e:
        raise UsageError(f"{args.output}: {e.strerror or e}") from None
    for note in imported.notes:
        print(note if note.startswith("warning:") else f"note: {note}", file=sys.stderr)
    if args.plot is not None:
        from .mapimport.plot import figure
        figure(imported, args.plot)
    c = imported.cleaned
    print(f"{args.map.name}: {c.free.area:.1f} m^2 kept, {len(c.free.interiors)} obstacles, "
          f"{c.vertices_after} vertices; {len(c.specks)} specks dropped, {len(c.closed)} gaps "
          f"closed (< {imported.options.min_gap_m:g} m); {time.perf_counter() - started:.2f} s")
    print(f"wrote {args.output}" + (f" and {args.plot}" if args.plot else "")
          + f"; next: lpmav plan {args.output}")
    return 0


def _xy(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}")
    return (_float(parts[0]), _float(parts[1]))


def _unit(text: str) -> float:
    x = _float(text)
    if not 0.0 <= x <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text}")
    return x


_EXTRA_PARSERS: list = [_fly_parser, _demo_parser, _replay_parser,  # type: ignore[type-arg]
                        _import_parser]


def _origin(text: str) -> object:
    from .onboard.frames import parse_origin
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
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text}")
    return x


class _Progress:
    """Progress of a long job on stderr. On a terminal: one line refreshed in place (counts, or
    the seconds spent in a stage without counts, refreshed by a timer thread). Elsewhere (a log,
    a pipe): a plain line at most every ``log_every_s`` once the job has run ``after_s``."""

    def __init__(self, label: str, stream: TextIO | None = None, *, after_s: float = 1.0,
                 log_every_s: float = 30.0) -> None:
        import threading
        stream = sys.stderr if stream is None else stream  # the stderr of now, not of import
        self.label, self.stream = label, stream
        self.started = self.stage_started = time.monotonic()
        self.after_s, self.log_every_s = after_s, log_every_s
        self.shown = False
        self.tty = stream.isatty()
        self.counts: tuple[int, int] | None = None
        self.logged = self.started
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.timer: threading.Thread | None = None
        if self.tty:
            self.timer = threading.Thread(target=self._tick, daemon=True)
            self.timer.start()

    def stage(self, label: str) -> None:
        """A new stage: its counts start afresh; until they come the line shows its seconds."""
        with self.lock:
            self.label, self.counts = label, None
            self.stage_started = time.monotonic()

    def __call__(self, done: int, total: int) -> None:
        with self.lock:
            first = self.counts is None
            self.counts = (done, total)
            now = time.monotonic()
            if now - self.started < self.after_s:
                return
            if self.tty:
                if first or done == total or done % max(1, total // 100) == 0:
                    self._show()
            elif now - self.logged >= self.log_every_s or (done == total and self.shown):
                self.stream.write(f"{self._text()}\n")
                self.stream.flush()
                self.logged, self.shown = now, True

    def _text(self) -> str:
        if self.counts is None:
            return f"{self.label} ... {time.monotonic() - self.stage_started:.0f} s"
        done, total = self.counts
        return f"{self.label}: {done}/{total} ({100 * done // max(total, 1)}%)"

    def _show(self) -> None:
        self.stream.write(f"\r\x1b[2K{self._text()}")
        self.stream.flush()
        self.shown = True

    def _tick(self) -> None:
        while not self.stop.wait(0.5):
            with self.lock:
                if time.monotonic() - self.started >= self.after_s:
                    self._show()

    def close(self) -> None:
        self.stop.set()
        if self.timer is not None:
            self.timer.join()
        if self.shown and self.tty:
            self.stream.write("\r\x1b[2K")
            self.stream.flush()


# --- plan -------------------------------------------------------------------------------------

def cmd_plan(args: argparse.Namespace) -> int:
    from . import gains
    from .plan import mapcheck
    from .plan import planner as plan

    started = time.perf_counter()
    m = mapcheck.load(args.mission)
    progress = _Progress(f"planning {m.name}")

    def stage(name: str) -> None:
        progress.stage(f"{name} {m.name}")

    try:
        result = plan.plan(m, progress=progress, jobs=args.jobs, stage=stage)
    except PlanInfeasible as e:
        progress.close()
        if args.plot is not None and e.layout is not None:
            from .plot import plan_figure
            failing = [c.cell for c in e.cells]
            plan_figure(e.layout, args.plot, marked=failing,  # type: ignore[arg-type]
                        title=f"{m.name}: {len(failing)} of {e.n_cells} cells fail (red)")
            e.notes += (f"the map with the failing cells marked: {args.plot}",)
        if args.export_cells is not None:  # the cells of the mission as written
            from .plan.geometry import decompose
            _write_yaml(args.export_cells, plan.export_cells(m, decompose(m)))
        raise
    finally:
        progress.close()
    if args.export_cells is not None:  # the cells the table has (after any refinement)
        _write_yaml(args.export_cells, plan.export_cells(m, result.decomposition))
    out = args.output or default_output(args.mission)
    gains.save(result.table, out)
    for line in plan_messages(result):
        print(line, file=sys.stderr)
    pictures: list[Path] = []
    if args.plot is not None:
        from .plot import plan_figure
        pictures = plan_figure(result.table, args.plot)
    if not args.quiet:
        _plan_report(result, out, time.perf_counter() - started, args, pictures)
    return 0


def default_output(mission_path: Path) -> Path:
    """interfaces.md: beside the mission, the mission file's name with .gains.json for .yaml
    (``site/office.yaml`` -> ``site/office.gains.json``)."""
    name = mission_path.name
    for suffix in (".yaml", ".yml"):
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            name = name[:-len(suffix)]
            break
    return mission_path.with_name(f"{name}.gains.json")


def _plan_report(result: object, out: Path, elapsed: float, args: argparse.Namespace,
                 pictures: Sequence[Path] = ()) -> None:
    from .gains import FaceExit
    from .plan.planner import PlanResult
    assert isinstance(result, PlanResult)
    t, cells, p = result.timings, result.table.cells, result.table.params
    r = p.rates
    walls = [c.margins.wall_m for c in cells if c.margins and c.margins.wall_m is not None]
    exits = [(c.margins.exit_time_s, c.id) for c in cells
             if c.margins and c.margins.exit_time_s]
    passes = (f"; {t.passes} passes, the earlier ones {t.earlier_passes_s:.2f} s"
              if t.passes > 1 else "")
    print(f"{result.table.mission}: {len(cells)} cells, {len(result.table.landmarks)} landmarks, "
          f"order {result.table.order}; planned in {elapsed:.2f} s "
          f"(decompose {t.decompose_s:.2f}, route {t.route_s:.2f}, LPs {t.lp_s:.2f} of which "
          f"HiGHS {t.highs_s:.2f}; slowest cell {t.worst_cell} {1000 * t.worst_cell_s:.1f} ms"
          f"{passes})")
    if r.objective == "progress":
        print(f"objective: progress (lp.md: fastest certified progress first, then keep at "
              f"least {r.progress_share:g} of it and maximise the wall margins)")
    else:
        print(f"objective: weighted (lp.md: min w_b sum S_b + w_l S_l, w_b = {r.w_b:g}, "
              f"w_l = {r.w_l:g})")
    if exits:
        longest, slow = max(exits)
        print(f"slowest certified exit: {longest:.1f} s to leave cell {slow}")
    moving = [c for c in cells if isinstance(c.exit, FaceExit)]
    shares = [(c.S_l / c.progress_best, c.id) for c in moving
              if c.progress_best is not None and c.progress_best < 0]
    if shares:
        share, cell = min(shares)
        print(f"smallest progress share S_l / S_l*: {share:.2f} (cell {cell}; at least "
              f"{r.progress_share:g} asked)")
    elif moving:
        weakest = max(moving, key=lambda c: c.S_l)
        print(f"weakest progress: S_l = {weakest.S_l:.3g} (cell {weakest.id}; the floor is "
              f"{-0.01 * p.u_max:.3g})")
    if walls:
        worst = min(range(len(cells)), key=lambda i: _wall(cells[i]))
        print(f"certified fix-error margin at walls: min {min(walls):.3f} m (cell {worst}), "
              f"median {statistics.median(walls):.3f} m")
        zero = [c.id for c in cells if c.margins and c.margins.wall_m is not None
                and c.margins.wall_m < 5e-4]
        if zero:
            ids = ", ".join(map(str, zero[:10])) + (", ..." if len(zero) > 10 else "")
            what = ("stage B left them no barrier margin" if r.objective == "progress"
                    else "the weighted optimum spent their barrier margin on progress")
            raise_it = ("a lower controller.progress_share" if r.objective == "progress"
                        else "a lower controller.w_l (or objective: progress)")
            print(f"  0 m in {len(zero)} cell(s) ({ids}): there the barriers are certified "
                  f"only for exact landmark positions ({what}); the clearance band "
                  f"(vehicle.clearance {p.clearance:g} m) is then all that keeps a vehicle "
                  f"with fix errors off the walls. {raise_it[0].upper() + raise_it[1:]} or "
                  "smaller cells (map.max_cell_size) raise it")
    print(f"wrote {out}" + "".join(f" and {p}" for p in pictures)
          + (f"; cells in {args.export_cells}" if args.export_cells else ""))


def plan_messages(result: object) -> list[str]:
    """What ``plan`` and ``demo`` tell the user beyond the report: the planner's notes (e.g. how
    the auto cells were refined) and its warnings, one ``note:`` or ``warning:`` line each."""
    from .plan.planner import PlanResult
    assert isinstance(result, PlanResult)
    return [f"note: {n}" for n in result.notes] + [f"warning: {w}" for w in result.warnings]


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
    from . import gains
    from .plan import mapcheck
    from .sim import closedloop as sim

    table = gains.load(args.gains)
    if table.order != 1 and (args.lag > 0 or args.response_time > 0):
        _error(f"{args.gains}: order {table.order} table: --lag and --response-time apply to "
               "order 1 (velocity-commanded) tables only")
        return 2
    world = (sim.deformed_world(table, mapcheck.load(args.world)) if args.world
             else sim.nominal_world(table))
    clearance = table.params.clearance
    starts = sim.default_starts(world, clearance, args.starts, args.seed)
    banded = set(sim.in_band(world, clearance, starts))
    options = sim.SimOptions(period_s=1.0 / args.rate, t_max_s=args.t_max, noise_m=args.noise,
                             seed=args.seed, lag_s=args.lag,
                             response_time_s=args.response_time)
    what = "reached the goal" if world.goal is not None else "completed a lap"
    if not args.quiet:
        why = ""
        if args.starts is not None and len(starts) > 1.5 * args.starts:
            why = (f" (--starts {args.starts} asked for fewer, but every one of the "
                   f"{len(table.cells)} cells gets at least one)")
        print(f"simulating {len(starts)} starts in world {world.name}{why}, up to "
              f"{args.t_max:g} s each", file=sys.stderr, flush=True)
    progress = _Progress(f"simulating {len(starts)} starts")
    started = time.perf_counter()
    try:
        runs = sim.simulate_many(table, world, starts, options, progress=progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - started
    ok = [r for r in runs if r.success]
    times = [r.time_to_goal_s for r in ok if r.time_to_goal_s is not None]
    outside = [r for i, r in enumerate(runs) if i not in banded]
    closest = min((r.min_clearance_m for r in outside), default=math.inf)
    print(f"{table.mission} in world {world.name}: {len(runs)} starts, {len(ok)} {what}"
          + (f", median time {statistics.median(times):.1f} s" if times else "")
          + (f", min wall clearance {closest:.3f} m" if outside else "")
          + f" (clearance {clearance:g} m); "
          f"{sum(len(r.t) for r in runs) * options.period_s:.0f} vehicle-s in {elapsed:.1f} s")
    if banded:
        cells = sorted({c for i in banded if (c := runs[i].cells[0]) is not None})
        ids = ", ".join(map(str, cells[:10])) + (", ..." if len(cells) > 10 else "")
        lie = f"cell {ids} lies" if len(cells) == 1 else f"cells {ids} lie"
        print(f"  {len(banded)} start(s) began inside the clearance band ({lie} "
              f"entirely within {clearance:g} m of a wall): judged by lp.md's band rule, from "
              f"when they first clear it; they began "
              f"{min(r.min_clearance_m for i, r in enumerate(runs) if i in banded):.3f} m from "
              "a wall at the least")
    for r in runs:
        if not r.success and not args.quiet:
            print(f"  start [{r.start[0]:.2f}, {r.start[1]:.2f}]: {r.outcome}")
    if args.plot is not None:
        from .plot import sim_figure
        sim_figure(table, world.cells, [(r.p, r.success) for r in runs], args.plot,
                   title=f"{table.mission} ({args.gains.name}) in world {world.name}: "
                   f"{len(ok)} of {len(runs)} starts {what}",
                   goal=world.goal)
    if args.log is not None:
        from .sim import simlog
        simlog.record_sim(args.log, table, world, runs, options, ["lpmav", *sys.argv[1:]])
    return 0 if len(ok) == len(runs) else 1


# --- fly --------------------------------------------------------------------------------------

def cmd_fly(args: argparse.Namespace) -> int:
    from .onboard.fixgate import GateOptions
    from .onboard.fly import Flight, FlyOptions
    from .onboard.link import Link, check_url, key_file_exposed, read_signing_key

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
        from .log import recorder as flight_log
        start_ns = time.time_ns()
        log_path = args.log or flight_log.default_path(start_ns)
        recorder = flight_log.Recorder(
            log_path, table, controller=options.controller_config(), start_ns=start_ns,
            metadata={**flight_log.flight_metadata(link=args.link, autopilot="detected at connect",
                                                   argv=["lpmav", *sys.argv[1:]],
                                                   start_ns=start_ns),
                      "fix_timeout_s": f"{args.fix_timeout:g}"},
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

    from . import gains, mission
    from .plan import mapcheck
    from .plan import planner as plan

    shipped = Path(__file__).resolve().parent.parent / "missions"
    path = args.mission or shipped / "building.yaml"
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    m = mapcheck.load(path)
    print(f"1/3 planning {path} ...")
    result = plan.plan(m)
    table_path = out / f"{m.name}.gains.json"
    gains.save(result.table, table_path)
    world = out / f"{m.name}.world.yaml"
    _write_yaml(world, plan.export_cells(m, result.decomposition))  # the table's cells
    from .plot import plan_figure
    pictures = plan_figure(result.table, out / f"{m.name}.cells.png")
    print(f"    {len(result.table.cells)} cells -> {table_path}, picture "
          + " and ".join(map(str, pictures)))
    for line in plan_messages(result):
        print(f"    {line}", file=sys.stderr)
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
        from .log import replay
        flight = replay.read(log_path)
        from .plot import flight_figure
        flight_figure(flight, picture, replay.summarize(flight))
        print(f"flight log {log_path} (open it in Foxglove, or: lpmav replay {log_path}); "
              f"picture {picture}; true trajectory {truth}")
    except LpmavError as e:
        print(f"flight log {log_path} could not be read back: {e}", file=sys.stderr)
    return status
