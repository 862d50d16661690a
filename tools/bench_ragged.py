"""Plan time of ragged floors against their number of wall vertices (issue 14: linear?).

    python tools/bench_ragged.py                    # floors of ~180 to ~1300 vertices, 3 runs each
    python tools/bench_ragged.py --runs 5 --seeds 1 2
    python tools/bench_ragged.py --compare /tmp/base   # and the lpmav of another checkout

Floors come from tools/gen_ragged.py (no thin gaps): the same 30 m x 18 m office traced with runs
of ``--steps`` metres (shorter runs, more vertices), and floors of 2 and 4 times its width (the
middle step). For each: wall vertices, cells, the median wall-clock and CPU time of
``lpmav.plan.planner.plan`` (each floor planned in a process that has planned one floor before,
so imports are not counted), its passes, the last pass's decomposition time, the time per
vertex, and the outcome (``exit 3`` when the plan fails: how many cells, the first one's
diagnosis and the narrow places, if the planner names any).
Last, a least-squares fit of the median time against vertices over the floors that plan: the
slope (ms per vertex) and the exponent k of ``time ~ vertices^k`` (1 is linear).

``--compare TREE`` plans every floor with TREE's lpmav too (another checkout, e.g. ``git worktree
add --detach /tmp/base main``), runs alternating between the two so that the machine's load hits
both alike, and says whether the gain tables (or, on exit 3, the messages) are identical. The
machine's load is printed: on a shared 2-core machine, give medians of a quiet moment.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import statistics
import subprocess
import sys
from pathlib import Path

from bench_common import machine_line

_spec = importlib.util.spec_from_file_location("gen_ragged", Path(__file__).with_name("gen_ragged.py"))
assert _spec is not None and _spec.loader is not None
gen_ragged = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(gen_ragged)

ROOT = Path(__file__).resolve().parent.parent

#: A planner process: reads one mission dict (JSON) a line, plans it, answers one JSON line.
_WORKER = r'''
import hashlib, json, sys, time
from lpmav.errors import MissionError, PlanInfeasible
from lpmav.gains import to_dict
from lpmav.mission import parse
from lpmav.plan.planner import plan

for line in sys.stdin:
    data = json.loads(line)
    mission = parse(data, source=data["name"] + ".yaml")
    out = {}
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        result = plan(mission)
    except PlanInfeasible as e:
        out.update(outcome="exit 3", cells=e.n_cells, failing=len(e.cells),
                   digest=hashlib.sha256((str(e) + "|".join(e.notes)).encode()).hexdigest(),
                   summary="; ".join([str(e.cells[0])[:160]] + [
                       line for line in e.summary.splitlines()
                       if line.startswith("narrow places")]))
    except MissionError as e:
        out.update(outcome="error", digest=str(e), summary=str(e))
    else:
        table = to_dict(result.table)
        table.pop("lpmav_version", None)
        for cell in table["cells"]:
            cell.pop("solve_s", None)  # timing, not the plan
        out.update(outcome="ok", cells=len(result.table.cells),
                   digest=hashlib.sha256((json.dumps(table, sort_keys=True)
                                          + "|".join(result.notes)).encode()).hexdigest(),
                   passes=result.timings.passes, decompose_s=result.timings.decompose_s,
                   lps=getattr(result.timings, "cell_lps", None))
    out.update(wall_s=time.perf_counter() - wall, cpu_s=time.process_time() - cpu)
    print(json.dumps(out), flush=True)
'''


class Planner:
    """A planner process running the lpmav of ``tree`` (None: this checkout)."""

    def __init__(self, tree: Path | None) -> None:
        env = dict(os.environ)
        path = str(tree or ROOT)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (path, env.get("PYTHONPATH")) if p)
        self.tree = path
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env, text=True, cwd="/")

    def plan(self, data: dict) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(data) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the planner of {self.tree} stopped")
        return json.loads(line)

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def fit(points: list[tuple[int, float]]) -> str:
    """Least squares of time against vertices: slope (ms/vertex) and log-log exponent."""
    if len(points) < 2:
        return "(too few floors to fit)"
    n = [float(v) for v, _ in points]
    t = [s for _, s in points]
    mn, mt = statistics.fmean(n), statistics.fmean(t)
    slope = sum((a - mn) * (b - mt) for a, b in zip(n, t)) / sum((a - mn) ** 2 for a in n)
    ln, lt = [math.log(a) for a in n], [math.log(b) for b in t]
    ml, mlt = statistics.fmean(ln), statistics.fmean(lt)
    k = sum((a - ml) * (b - mlt) for a, b in zip(ln, lt)) / sum((a - ml) ** 2 for a in ln)
    return (f"time = {1000 * (mt - slope * mn):.0f} ms + {1000 * slope:.2f} ms/vertex; "
            f"time ~ vertices^{k:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--steps", type=float, nargs="+", default=[2.0, 1.0, 0.6])
    ap.add_argument("--widths", type=float, nargs="+", default=[30.0, 60.0, 120.0])
    ap.add_argument("--compare", type=Path, metavar="TREE",
                    help="also plan with the lpmav of this checkout, and compare")
    ap.add_argument("--json", type=Path, help="write the raw results here")
    args = ap.parse_args()
    floors = []
    for seed in args.seeds:
        for width in args.widths:
            for step in args.steps if width == args.widths[0] else args.steps[1:2]:
                data = gen_ragged.ragged_floor(seed, width=width, step=step, gaps=False)
                floors.append(((seed, width, step), data))
    planners = {"this": Planner(None)}
    if args.compare is not None:
        planners["other"] = Planner(args.compare.resolve())
    print(machine_line(), flush=True)
    for p in planners.values():  # imports and first-call costs, untimed
        p.plan(gen_ragged.ragged_floor(1, width=10.0, step=2.0, gaps=False))
    names = list(planners)
    head = "seed  width  step  vertices  cells  passes    LPs"
    for name in names:
        head += f"  {name}:wall_s  cpu_s  ms/vertex"
    print(head + "  decompose_s  identical  outcome", flush=True)
    raw: list[dict] = []
    for (seed, width, step), data in floors:
        n = gen_ragged.vertex_count(data)
        runs: dict[str, list[dict]] = {name: [] for name in names}
        for r in range(args.runs):
            for name in names if r % 2 == 0 else names[::-1]:  # alternate who goes first
                runs[name].append(planners[name].plan(data))
        first = runs["this"][0]
        row = (f"{seed:4d}  {width:5.0f}  {step:4.1f}  {n:8d}  {first.get('cells', 0):5d}  "
               f"{first.get('passes', '-')!s:>6}  {first.get('lps') or '-'!s:>5}")
        rec = {"seed": seed, "width": width, "step": step, "vertices": n,
               "load": os.getloadavg()[0], "outcome": first["outcome"]}
        for name in names:
            wall = statistics.median(o["wall_s"] for o in runs[name])
            cpu = statistics.median(o["cpu_s"] for o in runs[name])
            row += f"  {wall:12.2f}  {cpu:5.2f}  {1000 * wall / n:9.2f}"
            rec[name] = {"wall_s": wall, "cpu_s": cpu, "runs": runs[name]}
        same = {o["digest"] for name in names for o in runs[name]}
        identical = ("-" if len(names) == 1 and len(same) == 1 else "yes" if len(same) == 1
                     else "NO")
        outcome = first["outcome"]
        if outcome == "exit 3":
            outcome += f" ({first['failing']} cells): {first['summary']}"
        elif outcome == "error":
            outcome = f"error: {first['summary']}"[:100]
        dec = first.get("decompose_s")
        row += f"  {dec if dec is None else f'{dec:11.2f}'!s:>11}  {identical:>9}  {outcome}"
        print(row, flush=True)
        raw.append(rec)
    for name in names:  # the floors that plan (an exit 3 stops after other work)
        print(f"{name} ({planners[name].tree}), floors that plan: " + fit(
            [(r["vertices"], r[name]["wall_s"]) for r in raw if r["outcome"] == "ok"]))
    print(machine_line())
    for p in planners.values():
        p.close()
    if args.json is not None:
        args.json.write_text(json.dumps(raw, indent=1))


if __name__ == "__main__":
    main()
