"""Benchmark of the onboard law: ``Controller.step`` time per call, median and p99, by landmarks.

    python tools/bench_control.py                      # the three tables below, 20 s of flight each
    python tools/bench_control.py --seconds 60 --json control.json

Tables: the building mission (18 cells of 4 landmarks), an auto-cell warehouse of about 1,400
cells (3 to 8 landmarks), and the building mission re-planned with every cell's landmarks being
its own vertices and its neighbours' (8 to 10 landmarks: "many landmarks"), and with those of its
neighbours' neighbours too (10 to 17). The fixes are those
of ``lpmav sim`` flights from every default start (noise 1 cm, seeded), replayed in order into a
fresh ``Controller`` per flight; each call is timed with ``perf_counter_ns`` (the timer's own
cost, about 0.1 us, included). Cell switches and searches are part of the sample, as in flight.
"""
from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import gen_warehouse
from bench_common import machine_line

from lpmav import mission
from lpmav.plan import planner as plan
from lpmav.sim import closedloop as sim
from lpmav.onboard.control import Controller
from lpmav.gains import CellMargins, GainTable


def neighbour_landmarks(path: Path, rings: int = 1) -> GainTable:
    """The mission's table re-planned with each cell's landmarks = its vertices and those of the
    cells up to ``rings`` neighbours away (the LP takes any landmarks; lp.md)."""
    m = mission.load(path)
    result = plan.plan(m)
    dec, routing, params = result.decomposition, result.routing, plan.lp_params(m)
    cells = []
    for i, (spec, cell) in enumerate(zip(plan.cell_specs(dec, routing), result.table.cells)):
        ids = list(dec.landmark_ids[i])
        near, frontier = {i}, {i}
        for _ in range(rings):
            frontier = {n for c in frontier for n in dec.neighbors[c] if n is not None} - near
            near |= frontier
        for n in sorted(near - {i}):
            ids += [k for k in dec.landmark_ids[n] if k not in ids]
        spec = replace(spec, landmarks=tuple(dec.landmarks[k] for k in ids))
        sol = plan.solve_cell(spec, params, i)
        cells.append(replace(cell, landmark_ids=tuple(ids), K1=sol.K1, K2=sol.K2, S_b=sol.S_b,
                             S_l=sol.S_l, objective=sol.objective, lp_objective=sol.lp_objective,
                             margins=CellMargins(sol.margins.wall_m, sol.margins.progress_m,
                                                 sol.margins.exit_time_s)))
    return replace(result.table, cells=tuple(cells))


def tables(tmp: Path) -> dict[str, GainTable]:
    """The benchmark's tables by name."""
    building = ROOT / "missions" / "building.yaml"
    wh = tmp / "wh1000a.yaml"
    wh.write_text(yaml.safe_dump(gen_warehouse.warehouse(gen_warehouse.pillars_for(1000),
                                                         auto=True)), encoding="utf-8")
    return {"building (4 landmarks)": plan.plan(mission.load(building)).table,
            "warehouse auto (3-8)": plan.plan(mission.load(wh)).table,
            "building, neighbours' landmarks too": neighbour_landmarks(building),
            "building, two rings of neighbours": neighbour_landmarks(building, rings=2)}


def flights(table: GainTable, seconds: float, period_s: float) -> list[list[dict[int, Any]]]:
    """Fix sequences of simulated flights, about ``seconds`` of flight in all."""
    world = sim.nominal_world(table)
    starts = sim.default_starts(world, table.params.clearance)
    opts = sim.SimOptions(period_s=period_s, noise_m=0.01)
    out, steps = [], 0
    while steps * period_s < seconds:
        for k, s in enumerate(starts):
            run = sim.simulate(table, world, s, replace(opts, seed=k), record=True)
            out.append(list(run.fixes))
            steps += len(run.fixes)
            if steps * period_s >= seconds:
                break
    return out


def time_steps(table: GainTable, runs: list[list[dict[int, Any]]],
               period_s: float) -> dict[int, list[int]]:
    """Nanoseconds per ``step``, grouped by the landmark count of the cell it commanded."""
    order2 = table.order == 2
    by_m: dict[int, list[int]] = {}
    n_landmarks = {c.id: len(c.landmark_ids) for c in table.cells}
    clock = time.perf_counter_ns
    for fixes_seq in runs:
        ctl = Controller(table, period_s)
        velocity = (0.0, 0.0) if order2 else None
        for fixes in fixes_seq:
            a = clock()
            cmd = ctl.step(fixes, velocity)
            dt = clock() - a
            by_m.setdefault(n_landmarks.get(cmd.cell, 0) if cmd.cell is not None else 0,
                            []).append(dt)
    return by_m


def stats(ns: list[int]) -> dict[str, float]:
    s = sorted(ns)
    return {"n": len(s), "median_us": statistics.median(s) / 1e3,
            "p99_us": s[min(len(s) - 1, int(0.99 * len(s)))] / 1e3, "max_us": s[-1] / 1e3}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=20.0, help="flight seconds per table")
    p.add_argument("--rate", type=float, default=50.0, help="loop rate, Hz")
    p.add_argument("--repeat", type=int, default=3, help="timing passes over the flights")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    import tempfile
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        named = tables(Path(d))
    period = 1 / args.rate
    print(f"{'table':<38}{'landmarks':>10}{'steps':>9}{'median us':>11}{'p99 us':>9}"
          f"{'max us':>9}")
    for name, table in named.items():
        runs = flights(table, args.seconds, period)
        passes = [time_steps(table, runs, period) for _ in range(args.repeat)]
        merged: dict[int, list[int]] = {}
        for by_m in passes:
            for m, ns in by_m.items():
                merged.setdefault(m, []).extend(ns)
        every = [x for ns in merged.values() for x in ns]
        results[name] = {"all": stats(every), **{str(m): stats(ns) for m, ns in
                                                 sorted(merged.items())}}
        for m, s in [("all", results[name]["all"])] + [(str(m), results[name][str(m)])
                                                      for m in sorted(merged)]:
            label = "all" if m == "all" else ("lost" if m == "0" else m)
            print(f"{name:<38}{label:>10}{s['n']:>9}{s['median_us']:>11.1f}{s['p99_us']:>9.1f}"
                  f"{s['max_us']:>9.1f}")
    print(f"gc enabled: {gc.isenabled()}; {args.rate:g} Hz, {args.seconds:g} flight s per table, "
          f"{args.repeat} passes; {machine_line()}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
