"""The ``lpmav`` command: argparse, printing and exit statuses. The only module that prints."""
from __future__ import annotations

import argparse
import logging
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from . import __version__
from .errors import LpmavError, PlanInfeasible, UsageError

log = logging.getLogger("lpmav")

_PLAN_EXAMPLE = """\
example:
  lpmav plan missions/office.yaml --plot office.png
  lpmav plan missions/building.yaml -o building.gains.json --export-cells building.cells.yaml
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
    sp.add_argument("--plot", type=Path, metavar="PNG", help="draw the trajectories")
    sp.add_argument("-q", "--quiet", action="store_true", help="print only the summary")
    sp.set_defaults(func=cmd_sim)


_EXTRA_PARSERS: list = []  # type: ignore[type-arg]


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
        result = plan.plan(m, progress=progress)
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
    exits = [c.margins.exit_time_s for c in cells if c.margins and c.margins.exit_time_s]
    print(f"{result.table.mission}: {len(cells)} cells, {len(result.table.landmarks)} landmarks, "
          f"order {result.table.order}; planned in {elapsed:.2f} s "
          f"(decompose {t.decompose_s:.2f}, route {t.route_s:.2f}, LPs {t.lp_s:.2f} of which "
          f"HiGHS {t.highs_s:.2f}; slowest cell {t.worst_cell} {1000 * t.worst_cell_s:.1f} ms)")
    if walls:
        worst = min(range(len(cells)), key=lambda i: _wall(cells[i]))
        print(f"certified fix-error margin at walls: min {min(walls):.3f} m (cell {worst}), "
              f"median {statistics.median(walls):.3f} m")
    if exits:
        print(f"longest certified time to leave a cell: {max(exits):.1f} s")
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
    world = (sim.deformed_world(table, mission.load(args.world)) if args.world
             else sim.nominal_world(table))
    starts = sim.default_starts(world, table.params.clearance, args.starts, args.seed)
    options = sim.SimOptions(period_s=1.0 / args.rate, t_max_s=args.t_max, noise_m=args.noise,
                             seed=args.seed)
    progress = _Progress(f"simulating {len(starts)} starts")
    started = time.perf_counter()
    try:
        runs = sim.simulate_many(table, world, starts, options, progress=progress)
    finally:
        progress.close()
    elapsed = time.perf_counter() - started
    ok = [r for r in runs if r.success]
    times = [r.time_to_goal_s for r in ok if r.time_to_goal_s is not None]
    what = "goal" if world.goal is not None else "lap"
    print(f"{table.mission} in world {world.name}: {len(runs)} starts, {len(ok)} reached the "
          f"{what}" + (f", median time {statistics.median(times):.1f} s" if times else "")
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
    return 0 if len(ok) == len(runs) else 1
