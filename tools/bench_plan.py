"""Benchmark of the planner: whole ``lpmav plan`` time on warehouse floors, split by stage, against
the sum of HiGHS's own solve times, against cvxpy, and its peak memory.

    python tools/bench_plan.py --quick                          # 16, 100, 1000 cells once (~15 s)
    python tools/bench_plan.py --cvxpy 200                      # 16 ... 10000 explicit cells
    python tools/bench_plan.py --sizes 1000 10000 --auto        # cells: auto
    python tools/bench_plan.py --sizes 1000 --order 2 --repeat 5
    python tools/bench_plan.py --sizes 10000 --jobs 2           # LPs in two processes
    python tools/bench_plan.py --cvxpy 1000                     # and cvxpy on up to 1000 cells each

Each floor (``tools/gen_warehouse.py``) is planned ``--repeat`` times in a fresh ``python -m lpmav
plan`` (wall time from process start to exit, and its peak RSS), and ``--repeat`` times in this
process, stage by stage: load (read and check the mission), decompose, route, LP build (rows and
matrices), LP solve (the HiGHS calls of every cell), LP check (certificates, slacks, margins), the
rest of the LP stage (exit fallbacks, the table), write. Medians are reported. ``HiGHS`` is the sum
of HiGHS's own run times. Ratios over it: ``plan/HiGHS`` (decompose + route + LPs: what
``lpmav.plan.planner.plan`` does), ``total/HiGHS`` (in-process, load to write) and ``CLI/HiGHS`` (the
whole ``lpmav plan`` process, interpreter start included). ``ms/cell`` of the in-process total
shows whether time grows linearly. With ``--jobs N`` and a CLI without ``--jobs``, the fresh-process
runs call ``lpmav.plan.planner.plan(jobs=N)`` from ``python -c`` instead (said so in the output).

The cvxpy comparison (``tools/bench_cvxpy.py``) solves the same cells, with the exits lpmav chose,
one cvxpy problem per cell and stage; with more cells than ``--cvxpy``, the first that many are
timed and the time per cell is scaled to the floor (said so in the table).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import gen_warehouse
from bench_common import machine

from lpmav import gains, mission
from lpmav.plan import planner as plan


def floor(directory: Path, cells: int, *, auto: bool, order: int,
          objective: str = "progress") -> Path:
    """Write a warehouse floor of about ``cells`` explicit cells (or its auto twin).

    ``objective`` "progress": no controller block (the default objective of lp.md);
    "weighted": ``w_l: 5`` (the paper's objective, as the floors were planned before).
    """
    data = gen_warehouse.warehouse(gen_warehouse.pillars_for(cells), auto=auto, order=order)
    if objective == "progress":
        data.pop("controller", None)
    else:
        data["controller"] = {"w_l": 5.0}
    tag = "" if objective == "progress" else "w"
    path = directory / f"wh{cells}{'a' if auto else ''}{'' if order == 1 else 'o2'}{tag}.yaml"
    path.write_text(yaml.safe_dump(data, default_flow_style=None, width=120), encoding="utf-8")
    return path


PLAN_JOBS = ("import sys; from lpmav import gains, mission; from lpmav.plan import planner as plan; gains.save(plan.plan("
             "mission.load(sys.argv[1]), jobs=int(sys.argv[3])).table, sys.argv[2])")


def cli_has_jobs() -> bool:
    """Whether ``lpmav plan`` takes ``--jobs``."""
    out = subprocess.run([sys.executable, "-m", "lpmav", "plan", "--help"], capture_output=True,
                         text=True, check=False).stdout
    return "--jobs" in out


def cli_command(path: Path, out: Path, jobs: int) -> list[str]:
    """The fresh-process command: ``lpmav plan``, or ``plan.plan(jobs=N)`` if it has no --jobs."""
    if jobs == 1:
        return [sys.executable, "-m", "lpmav", "plan", str(path), "-o", str(out), "-q"]
    if cli_has_jobs():
        return [sys.executable, "-m", "lpmav", "plan", str(path), "-o", str(out), "-q",
                "--jobs", str(jobs)]
    return [sys.executable, "-c", PLAN_JOBS, str(path), str(out), str(jobs)]


def cli_run(path: Path, out: Path, jobs: int = 1) -> tuple[float, float]:
    """``python -m lpmav plan`` in a fresh process: (wall seconds, peak RSS MiB).

    The peak comes from ``/usr/bin/time``: a child forked from this (large) process would
    report this process's size as its own. With ``jobs > 1`` it is the parent's peak only.
    """
    stats = out.with_suffix(".time")
    started = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", str(stats),
                           *cli_command(path, out, jobs)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"lpmav plan {path.name} failed: {proc.stderr}")
    return wall, int(stats.read_text().split()[-1]) / 1024  # KiB


def in_process(path: Path, out: Path, jobs: int) -> dict[str, float]:
    """One plan, stage by stage (seconds)."""
    c0, t0 = time.process_time(), time.perf_counter()
    m = mission.load(path)
    c1, t1 = time.process_time(), time.perf_counter()
    result = plan.plan(m, jobs=jobs)
    c2, t2 = time.process_time(), time.perf_counter()
    gains.save(result.table, out)
    c3, t3 = time.process_time(), time.perf_counter()
    t = result.timings
    return {"cells": len(result.table.cells), "load": t1 - t0, "decompose": t.decompose_s,
            "route": t.route_s, "lp": t.lp_s, "lp_build": t.build_s, "lp_solve": t.solve_s,
            "lp_check": t.check_s, "lp_rest": t.lp_s - t.build_s - t.solve_s - t.check_s,
            "highs": t.highs_s, "write": t3 - t2, "total": t3 - t0, "plan": t2 - t1,
            # this process's CPU seconds: on a machine shared with other work, less distorted
            # by it than wall time (``--jobs``: the parent's only)
            "cpu_plan": c2 - c1, "cpu_total": c3 - c0}


def cvxpy_run(path: Path, limit: int) -> dict[str, float]:
    """cvxpy on the floor's cells (the first ``limit``), scaled to all of them."""
    import bench_cvxpy

    specs, params, table = bench_cvxpy.planned_cells(path)
    n = min(limit, len(specs))
    bench_cvxpy.solve_all(specs[:1], params)  # untimed: cvxpy's first problem pays for its imports
    started = time.perf_counter()
    results = bench_cvxpy.solve_all(specs[:n], params)
    wall = time.perf_counter() - started
    return {"cells": n, "of": len(specs), "wall": wall, "scaled": wall * len(specs) / n,
            "solver": sum(r.solver_s for r in results),
            "max_rel_diff": bench_cvxpy.check(results, table, range(n))}


def report(rows: list[dict[str, Any]], info: dict[str, str]) -> str:
    """Markdown tables of the medians: stages, then ratios and targets."""
    jobs = int(info.get("jobs", "1"))
    head = ("| floor | cells | load | decompose | route | LP build | LP solve | LP check | "
            "LP other | LP stage | write | in-process total | HiGHS sum | `lpmav plan` wall | "
            "peak RSS MiB |")
    lines = ["seconds, median of the runs" + (
        f"; with --jobs {jobs}, LP build/solve/check and HiGHS are summed over the processes, "
        "LP stage is wall time" if jobs > 1 else ""), "", head,
        "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        s = r["median"]
        other = f"{s['lp_rest']:.3f}" if jobs == 1 else "-"
        lines.append(
            f"| {r['floor']} | {s['cells']:.0f} | {s['load']:.3f} | {s['decompose']:.3f} | "
            f"{s['route']:.3f} | {s['lp_build']:.3f} | {s['lp_solve']:.3f} | {s['lp_check']:.3f} | "
            f"{other} | {s['lp']:.3f} | {s['write']:.3f} | {s['total']:.3f} | {s['highs']:.3f} | "
            + (f"{r['cli_wall']:.2f} | {r['cli_rss']:.0f} |" if r["cli_wall"] else "- | - |"))
    head = ("| floor | cells | ms/cell (in-process) | ms/cell (CLI) | plan/HiGHS | total/HiGHS | "
            "CLI/HiGHS | cvxpy cells timed | cvxpy ms/cell | cvxpy s (floor) | cvxpy/lpmav LPs | "
            "cvxpy/lpmav total | cvxpy max rel. diff |")
    lines += ["", head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        s = r["median"]
        cv = r.get("cvxpy")
        plan_s = s["decompose"] + s["route"] + s["lp"]
        cvx = "- | - | - | - | - | -"
        if cv:
            star = "*" if cv["cells"] < cv["of"] else ""
            cvx = (f"{cv['cells']} of {cv['of']} | {1e3 * cv['wall'] / cv['cells']:.1f} | "
                   f"{cv['scaled']:.1f}{star} | {cv['scaled'] / s['lp']:.0f}x | "
                   f"{cv['scaled'] / s['total']:.0f}x | {cv['max_rel_diff']:.1g}")
        cli = (f"{1e3 * r['cli_wall'] / s['cells']:.2f}", f"{r['cli_wall'] / s['highs']:.2f}")
        cli = cli if r["cli_wall"] else ("-", "-")
        lines.append(
            f"| {r['floor']} | {s['cells']:.0f} | {1e3 * s['total'] / s['cells']:.2f} | "
            f"{cli[0]} | {plan_s / s['highs']:.2f} | {s['total'] / s['highs']:.2f} | {cli[1]} | "
            f"{cvx} |")
    lines.append("")
    lines.append("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    if any(r.get("cvxpy", {}).get("cells", 0) < r.get("cvxpy", {}).get("of", 0) for r in rows):
        lines.append("`*`: cvxpy timed on the first cells of the floor and scaled to all of them "
                     "(its time per cell does not depend on the floor's size)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[16, 100, 1000, 10000])
    p.add_argument("--auto", action="store_true", help="cells: auto floors")
    p.add_argument("--order", type=int, default=1, choices=(1, 2))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--objective", choices=("progress", "weighted", "both"), default="progress",
                   help="the floors' LP objective (default progress, lp.md's default); both: "
                   "each floor in both, runs interleaved, and the extra stage's cost")
    p.add_argument("--jobs", type=int, default=1, help="processes for the LPs (in-process runs)")
    p.add_argument("--cvxpy", type=int, default=0, metavar="N",
                   help="also time cvxpy on up to N cells of each floor")
    p.add_argument("--no-cli", action="store_true", help="skip the fresh-process runs")
    p.add_argument("--json", type=Path, help="also write the results as JSON")
    p.add_argument("--quick", action="store_true",
                   help="16, 100 and 1000 cells, once each, cvxpy on 50 cells")
    args = p.parse_args(argv)
    if args.quick:
        args.sizes, args.repeat, args.cvxpy = [16, 100, 1000], 1, args.cvxpy or 50
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        # untimed: the first plan in a process pays for lazy imports and HiGHS's start-up
        in_process(floor(tmp, 16, auto=args.auto, order=args.order), tmp / "warm.json", 1)
        objectives = ("weighted", "progress") if args.objective == "both" else (args.objective,)
        for n in args.sizes:
            paths = {o: floor(tmp, n, auto=args.auto, order=args.order, objective=o)
                     for o in objectives}
            out = tmp / "out.gains.json"
            runs_of: dict[str, list[dict[str, float]]] = {o: [] for o in objectives}
            cli_of: dict[str, list[tuple[float, float]]] = {o: [] for o in objectives}
            for _ in range(args.repeat):  # interleaved: the load hits both alike
                for o in objectives:
                    runs_of[o].append(in_process(paths[o], out, args.jobs))
            for _ in range(args.repeat):
                for o in objectives:
                    cli_of[o].append((0.0, 0.0) if args.no_cli
                                     else cli_run(paths[o], out, args.jobs))
            for o in objectives:
                rows.append(_row(paths[o], runs_of[o], cli_of[o], args))
    info = machine()
    info["load before"] = load_before
    info["load after"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    info["jobs"] = str(args.jobs)
    info["repeat"] = str(args.repeat)
    info["objective"] = args.objective
    if args.jobs > 1 and not args.no_cli and not cli_has_jobs():
        info["fresh-process runs"] = "plan.plan(jobs=N) via python -c (lpmav plan has no --jobs)"
    text = report(rows, info)
    if args.objective == "both":
        text += "\n\n" + stage_cost(rows)
    print(text)
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "rows": rows}, indent=1) + "\n")
    return 0


def stage_cost(rows: list[dict[str, Any]]) -> str:
    """What progress mode's extra stage costs: LP stage and HiGHS, progress over weighted."""
    head = ("| floor | cells | LP stage weighted | LP stage progress | ratio | HiGHS weighted | "
            "HiGHS progress | ratio | in-process total weighted | progress | ratio | "
            "plan CPU s weighted | progress | ratio |")
    lines = [("progress (stages A, B, L1) against weighted (stage 1, L1), same floor, runs "
              "interleaved; seconds, medians"), "", head, "|" + "---|" * (head.count("|") - 1)]
    by = {r["floor"]: r for r in rows}
    for r in rows:
        if not r["floor"].endswith("w") or r["floor"][:-1] not in by:
            continue
        w, p = r["median"], by[r["floor"][:-1]]["median"]
        lines.append(f"| {r['floor'][:-1]} | {p['cells']:.0f} | {w['lp']:.3f} | {p['lp']:.3f} | "
                     f"{p['lp'] / w['lp']:.2f} | {w['highs']:.3f} | {p['highs']:.3f} | "
                     f"{p['highs'] / w['highs']:.2f} | {w['total']:.3f} | {p['total']:.3f} | "
                     f"{p['total'] / w['total']:.2f} | {w['cpu_plan']:.3f} | {p['cpu_plan']:.3f} | "
                     f"{p['cpu_plan'] / w['cpu_plan']:.2f} |")
    return "\n".join(lines)


def _row(path: Path, runs: list[dict[str, float]], cli: list[tuple[float, float]],
         args: argparse.Namespace) -> dict[str, Any]:
    """One floor's medians (and cvxpy, when asked)."""
    row: dict[str, Any] = {
        "floor": path.stem, "runs": runs, "cli": cli,
        "median": {k: statistics.median(r[k] for r in runs) for k in runs[0]},
        "cli_wall": statistics.median(w for w, _ in cli),
        "cli_rss": max(m for _, m in cli)}
    if args.cvxpy:
        row["cvxpy"] = cvxpy_run(path, args.cvxpy)
    print(f"{path.stem}: {row['median']['cells']:.0f} cells, lpmav plan "
          f"{row['cli_wall']:.2f} s, in-process {row['median']['total']:.2f} s, HiGHS "
          f"{row['median']['highs']:.2f} s", file=sys.stderr, flush=True)
    return row


if __name__ == "__main__":
    sys.exit(main())
