"""Benchmark of the simulator: vehicle-seconds simulated per wall second, 1,000 starts per table.

    python tools/bench_sim.py                              # the shipped missions, noise 0 and 2 cm
    python tools/bench_sim.py --quick                      # building only, noise 0 (about 10 s)
    python tools/bench_sim.py --starts 1000 --repeat 3 --json sim.json

What ``lpmav sim GAINS --starts 1000 [--noise M]`` does, timed around ``sim.simulate_many`` (the
starts are drawn first, untimed): every run flies until it reaches the goal (or laps the patrol),
leaves the free space or times out, and is judged against the world's walls. A table that is not
in ``missions/`` is planned from its mission first (``bench_common.gains_for``). Exactly
``--starts``: ``default_starts`` spreads a count over the cells by area, rounds per cell and drops
starts in the clearance band, so it is asked for more until it gives enough, and that many are
taken evenly from its list (every cell keeps its share).
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from bench_common import gains_for, machine_line

from lpmav import gains
from lpmav.sim import closedloop as sim

TABLES = ("building.gains.json", "office.gains.json", "patrol.gains.json")


def exactly(world: sim.World, clearance: float, count: int) -> list[tuple[float, float]]:
    """``count`` start points from ``sim.default_starts`` (seed 0), spread over its list."""
    asked = count
    while len(points := sim.default_starts(world, clearance, asked, 0)) < count:
        asked = int(asked * count / len(points)) + 1
    return [points[int(i * len(points) / count)] for i in range(count)]


def bench(path: Path, starts: int, noise_m: float, repeat: int) -> dict[str, Any]:
    """Median vehicle-seconds per wall second over ``repeat`` runs of every start."""
    table = gains.load(gains_for(path))
    world = sim.nominal_world(table)
    points = exactly(world, table.params.clearance, starts)
    options = sim.SimOptions(noise_m=noise_m)
    walls, vehicle_s = [], 0.0
    for _ in range(repeat):
        started = time.perf_counter()
        runs = sim.simulate_many(table, world, points, options)
        walls.append(time.perf_counter() - started)
        vehicle_s = sum(len(r.t) for r in runs) * options.period_s
        ok = sum(r.success for r in runs)
    wall = statistics.median(walls)
    return {"table": path.name, "starts": len(points), "noise_m": noise_m, "ok": ok,
            "vehicle_s": vehicle_s, "wall_s": wall, "walls_s": walls,
            "vehicle_s_per_s": vehicle_s / wall, "steps_per_s": vehicle_s / wall / options.period_s}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tables", nargs="*", type=Path,
                   default=[ROOT / "missions" / name for name in TABLES])
    p.add_argument("--starts", type=int, default=1000)
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.02])
    p.add_argument("--repeat", type=int, default=1, help="timed passes; the median is kept")
    p.add_argument("--quick", action="store_true", help="building only, noise 0")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    if args.quick:
        args.tables, args.noise = args.tables[:1], [0.0]
    rows = [bench(t, args.starts, n, args.repeat) for t in args.tables for n in args.noise]
    print(f"{'table':<22}{'starts':>7}{'ok':>6}{'noise m':>9}{'vehicle-s':>11}{'wall s':>8}"
          f"{'vehicle-s/s':>13}{'steps/s':>10}")
    for r in rows:
        print(f"{r['table']:<22}{r['starts']:>7}{r['ok']:>6}{r['noise_m']:>9g}"
              f"{r['vehicle_s']:>11.0f}{r['wall_s']:>8.2f}{r['vehicle_s_per_s']:>13.0f}"
              f"{r['steps_per_s']:>10.0f}")
    print(f"steps at {1 / sim.SimOptions().period_s:g} Hz; {machine_line()}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
