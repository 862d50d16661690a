"""Benchmark of the planner: whole ``lpmav plan`` time on warehouse floors, split by stage, against
the sum of HiGHS's own solve times, against cvxpy, and its peak memory.

    python tools/bench_plan.py                                  # 16, 100, 1000, 10000 explicit cells
    python tools/bench_plan.py --sizes 1000 10000 --auto        # cells: auto
    python tools/bench_plan.py --sizes 1000 --order 2 --repeat 5
    python tools/bench_plan.py --sizes 10000 --jobs 2           # LPs in two processes
    python tools/bench_plan.py --cvxpy 1000                     # and cvxpy on up to 1000 cells each

Each floor (``tools/gen_warehouse.py``) is planned ``--repeat`` times in a fresh ``python -m lpmav
plan`` (wall time from process start to exit, and its peak RSS), and ``--repeat`` times in this
process, stage by stage: load (read and check the mission), decompose, route, LP build (rows and
matrices), LP solve (the HiGHS calls of every cell), LP check (certificates, slacks, margins), the
rest of the LP stage (exit fallbacks, the table), write. Medians are reported. ``HiGHS`` is the sum
of HiGHS's own run times; ``total/HiGHS`` is the in-process total over it.

The cvxpy comparison (``tools/bench_cvxpy.py``) solves the same cells, with the exits lpmav chose,
one cvxpy problem per cell and stage; with more cells than ``--cvxpy``, the first that many are
timed and the time per cell is scaled to the floor (said so in the table).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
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

import gen_warehouse  # noqa: E402

from lpmav import gains, mission, plan  # noqa: E402


def floor(directory: Path, cells: int, *, auto: bool, order: int) -> Path:
    """Write a warehouse floor of about ``cells`` explicit cells (or its auto twin)."""
    data = gen_warehouse.warehouse(gen_warehouse.pillars_for(cells), auto=auto, order=order)
    path = directory / f"wh{cells}{'a' if auto else ''}{'' if order == 1 else 'o2'}.yaml"
    path.write_text(yaml.safe_dump(data, default_flow_style=None, width=120), encoding="utf-8")
    return path


def cli_run(path: Path, out: Path) -> tuple[float, float]:
    """``python -m lpmav plan`` in a fresh process: (wall seconds, peak RSS MiB).

    The peak comes from ``/usr/bin/time``: a child forked from this (large) process would
    report this process's size as its own.
    """
    stats = out.with_suffix(".time")
    started = time.perf_counter()
    proc = subprocess.run(["/usr/bin/time", "-f", "%M", "-o", str(stats), sys.executable, "-m",
                           "lpmav", "plan", str(path), "-o", str(out), "-q"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"lpmav plan {path.name} failed: {proc.stderr}")
    return wall, int(stats.read_text().split()[-1]) / 1024  # KiB


def in_process(path: Path, out: Path, jobs: int) -> dict[str, float]:
    """One plan, stage by stage (seconds)."""
    t0 = time.perf_counter()
    m = mission.load(path)
    t1 = time.perf_counter()
    result = plan.plan(m, jobs=jobs)
    t2 = time.perf_counter()
    gains.save(result.table, out)
    t3 = time.perf_counter()
    t = result.timings
    return {"cells": len(result.table.cells), "load": t1 - t0, "decompose": t.decompose_s,
            "route": t.route_s, "lp": t.lp_s, "lp_build": t.build_s, "lp_solve": t.solve_s,
            "lp_check": t.check_s, "lp_rest": t.lp_s - t.build_s - t.solve_s - t.check_s,
            "highs": t.highs_s, "write": t3 - t2, "total": t3 - t0, "plan": t2 - t1}


def cvxpy_run(path: Path, limit: int) -> dict[str, float]:
    """cvxpy on the floor's cells (the first ``limit``), scaled to all of them."""
    import bench_cvxpy

    specs, params, table = bench_cvxpy.planned_cells(path)
    n = min(limit, len(specs))
    started = time.perf_counter()
    results = bench_cvxpy.solve_all(specs[:n], params)
    wall = time.perf_counter() - started
    return {"cells": n, "of": len(specs), "wall": wall, "scaled": wall * len(specs) / n,
            "solver": sum(r.solver_s for r in results),
            "max_rel_diff": bench_cvxpy.check(results, table, range(n))}


def machine() -> dict[str, str]:
    """CPU, cores, Python and library versions."""
    import highspy
    import numpy
    import scipy
    import shapely

    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {"numpy": numpy.__version__, "scipy": scipy.__version__,
                "shapely": shapely.__version__, "highspy": _version("highspy", highspy)}
    try:
        import cvxpy
        versions["cvxpy"] = cvxpy.__version__
    except ImportError:
        pass
    return {"cpu": cpu, "cores": str(os.cpu_count()), "python": platform.python_version(),
            "load": " ".join(f"{x:.2f}" for x in os.getloadavg()),
            **versions}


def _version(name: str, module: object) -> str:
    from importlib.metadata import version
    try:
        return version(name)
    except Exception:  # noqa: BLE001 - a version string is a nicety
        return str(getattr(module, "__version__", "?"))


def report(rows: list[dict[str, Any]], info: dict[str, str]) -> str:
    """A markdown table of the medians."""
    head = ("| floor | cells | `lpmav plan` wall s | peak RSS MiB | in-process total s | load | "
            "decompose | route | LP build | LP solve | LP check | LP rest | write | HiGHS s | "
            "total/HiGHS | ms/cell | cvxpy s | cvxpy/lpmav LPs | cvxpy/lpmav total |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        s = r["median"]
        cv = r.get("cvxpy")
        cvx = (f"{cv['scaled']:.1f}{'*' if cv['cells'] < cv['of'] else ''} | "
               f"{cv['scaled'] / s['lp']:.0f}x | {cv['scaled'] / s['total']:.0f}x") if cv else "- | - | -"
        lines.append(
            f"| {r['floor']} | {s['cells']:.0f} | {r['cli_wall']:.2f} | {r['cli_rss']:.0f} | "
            f"{s['total']:.2f} | {s['load']:.2f} | {s['decompose']:.2f} | {s['route']:.2f} | "
            f"{s['lp_build']:.2f} | {s['lp_solve']:.2f} | {s['lp_check']:.2f} | {s['lp_rest']:.2f} | "
            f"{s['write']:.2f} | {s['highs']:.2f} | {s['total'] / s['highs']:.2f} | "
            f"{1e3 * s['total'] / s['cells']:.2f} | {cvx} |")
    lines.append("")
    lines.append("machine: " + ", ".join(f"{k} {v}" for k, v in info.items()))
    if any(r.get("cvxpy", {}).get("cells", 0) < r.get("cvxpy", {}).get("of", 0) for r in rows):
        lines.append("`*`: cvxpy timed on the first cells of the floor and scaled to all of them")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[16, 100, 1000, 10000])
    p.add_argument("--auto", action="store_true", help="cells: auto floors")
    p.add_argument("--order", type=int, default=1, choices=(1, 2))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--jobs", type=int, default=1, help="processes for the LPs (in-process runs)")
    p.add_argument("--cvxpy", type=int, default=0, metavar="N",
                   help="also time cvxpy on up to N cells of each floor")
    p.add_argument("--no-cli", action="store_true", help="skip the fresh-process runs")
    p.add_argument("--json", type=Path, help="also write the results as JSON")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for n in args.sizes:
            path = floor(tmp, n, auto=args.auto, order=args.order)
            out = tmp / "out.gains.json"
            runs = [in_process(path, out, args.jobs) for _ in range(args.repeat)]
            cli = [(0.0, 0.0)] if args.no_cli else [cli_run(path, out) for _ in range(args.repeat)]
            row: dict[str, Any] = {
                "floor": path.stem, "runs": runs, "cli": cli,
                "median": {k: statistics.median(r[k] for r in runs) for k in runs[0]},
                "cli_wall": statistics.median(w for w, _ in cli),
                "cli_rss": max(m for _, m in cli)}
            if args.cvxpy:
                row["cvxpy"] = cvxpy_run(path, args.cvxpy)
            rows.append(row)
            print(f"{path.stem}: {row['median']['cells']:.0f} cells, lpmav plan "
                  f"{row['cli_wall']:.2f} s, in-process {row['median']['total']:.2f} s, HiGHS "
                  f"{row['median']['highs']:.2f} s", file=sys.stderr, flush=True)
    info = machine()
    info["jobs"] = str(args.jobs)
    print(report(rows, info))
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
