"""Plan time of ragged floors against their number of wall vertices (issue 14: linear?).

    python tools/bench_ragged.py                 # floors of 100 to ~1000 vertices, 3 runs each
    python tools/bench_ragged.py --runs 5 --seeds 1 2

Floors come from tools/gen_ragged.py (no thin gaps, so that every one plans): the same 30 m x
18 m office traced with runs of ``--steps`` metres (shorter runs, more vertices), and floors of
1, 2 and 4 times its width. For each: wall vertices, cells, the median wall-clock plan time
(``lpmav.plan.plan``, one process) and its decomposition share, and the time per vertex.
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from pathlib import Path

from lpmav.errors import MissionError, PlanInfeasible
from lpmav.mission import parse
from lpmav.plan.planner import plan

_spec = importlib.util.spec_from_file_location("gen_ragged", Path(__file__).with_name("gen_ragged.py"))
assert _spec is not None and _spec.loader is not None
gen_ragged = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_ragged)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--steps", type=float, nargs="+", default=[2.0, 1.0, 0.6])
    ap.add_argument("--widths", type=float, nargs="+", default=[30.0, 60.0, 120.0])
    args = ap.parse_args()
    print("seed  width  step  vertices  cells  plan_s(median)  decompose_s  ms/vertex  outcome")
    for seed in args.seeds:
        for width in args.widths:
            for step in args.steps if width == args.widths[0] else args.steps[1:2]:
                data = gen_ragged.ragged_floor(seed, width=width, step=step, gaps=False)
                mission = parse(data, source=f"ragged{seed}.yaml")
                n = gen_ragged.vertex_count(data)
                times, dec_s, cells, outcome = [], [], 0, "ok"
                for _ in range(args.runs):
                    t = time.perf_counter()
                    try:
                        result = plan(mission)
                        cells = len(result.table.cells)
                        dec_s.append(result.timings.decompose_s)
                    except PlanInfeasible as e:
                        outcome = f"exit 3 ({len(e.cells)} cells)"
                        cells = e.n_cells
                    except MissionError as e:
                        outcome = f"error: {e}"[:60]
                    times.append(time.perf_counter() - t)
                med = statistics.median(times)
                dmed = statistics.median(dec_s) if dec_s else float("nan")
                print(f"{seed:4d}  {width:5.0f}  {step:4.1f}  {n:8d}  {cells:5d}  {med:14.2f}  "
                      f"{dmed:11.2f}  {1000 * med / n:9.2f}  {outcome}", flush=True)


if __name__ == "__main__":
    main()
