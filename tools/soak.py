"""Soak: a long patrol with ``lpmav fly --laps N`` against the mock, checked for slow failures.

    python tools/soak.py --laps 100 --speedup 4 --out /tmp/soak      # ~1 h simulated, ~15 min
    python tools/soak.py --laps 3 --json soak.json                     # a short one (CI's form)

lpmav flies ``missions/patrol.yaml`` (order 2, a cycle of 8 cells round the central obstacle: 8
cell transitions a lap) in the mock, with the mock's ``--noise`` so that the fixes are not
perfect. While it flies, the resident memory of the ``lpmav fly`` process is sampled from
``/proc/PID/status`` (``VmRSS``). Afterwards these are checked, each against a stated bound:

- **memory**: RSS growth from the end of the first lap (imports and buffers warmed up) to the
  largest sample after it, at most ``--max-rss-growth-mb``;
- **loop time**: the per-window loop statistics lpmav records (``loop`` events, one per 10 s of
  loop, ``lpmav/onboard/loopstats.py``): the mean work of the last third of the windows at most
  ``--max-work-growth`` times that of the first third (plus 0.2 ms for timer noise);
- **deadlines**: ticks started more than a period late (the final ``loop`` event) at most
  ``--max-missed-pct`` percent of all ticks; and no setpoint ever sent on fixes older than the
  fix timeout (``/lpmav/fixes`` ages of every moving setpoint);
- **safety**: every airborne point of the mock's ``--truth`` inside the world's free space
  (``sitl_mock.judge.min_clearance``, the tests' own judge);
- **the log**: ``lpmav replay LOG --check`` passes (every command re-computed identically).

Exit status 0 when every check passes, 1 otherwise; ``--json`` writes the numbers.
"""
from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import re
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lpmav import cli
from lpmav.log import replay
from lpmav.mission import load
from sitl_mock.judge import free_udp_port, load_truth, min_clearance, stop
from sitl_mock.judge import laps as count_laps

MISSION = ROOT / "missions" / "patrol.yaml"
FIX_TIMEOUT_S = 0.3
#: wall seconds from start to the mission loop (connect, arm, take off), before the first lap
WARM_UP_S = 5.0


@dataclass
class Soak:
    """The numbers of one soak run."""

    laps: int
    speedup: float
    status: int = -1
    last_line: str = ""
    wall_s: float = 0.0
    vehicle_s: float = 0.0
    transitions: int = 0
    truth_laps: int = 0
    rss_mb: list[tuple[float, float]] = field(default_factory=list)  # (wall s, MB)
    rss_first_mb: float = 0.0
    rss_growth_mb: float = 0.0
    ticks: int = 0
    missed: int = 0
    late_max_ms: float = 0.0
    work_first_ms: float = 0.0
    work_last_ms: float = 0.0
    windows: int = 0
    oldest_fix_ms: float = 0.0
    stale_moves: int = 0
    clearance_m: float = 0.0
    replay_ok: bool = False
    replay_line: str = ""
    log_mb: float = 0.0
    failures: list[str] = field(default_factory=list)


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (VmRSS), None once it has gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text(encoding="ascii")
    except OSError:
        return None
    m = re.search(r"^VmRSS:\s+(\d+) kB", text, re.MULTILINE)
    return int(m.group(1)) / 1024 if m else None


def fly(out: Path, laps: int, speedup: float, *, noise: float, seed: int, sample_s: float,
        lap_wall_s: float) -> tuple[Soak, Path, Path]:
    """Run the patrol; returns the numbers so far, the log and the truth paths."""
    out.mkdir(parents=True, exist_ok=True)
    gains, log, truth = out / "patrol.gains.json", out / "soak.mcap", out / "truth.csv"
    if cli.main(["plan", str(MISSION), "-o", str(gains), "-q"]) != 0:
        raise SystemExit("soak: planning patrol.yaml failed")
    port = free_udp_port()
    budget = 120.0 + 3.0 * lap_wall_s * laps
    soak = Soak(laps, speedup)
    with (out / "fly.out").open("w") as fly_out, (out / "mock.err").open("wb") as mock_err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "lpmav", "fly", str(gains), "--link", f"udp:127.0.0.1:{port}",
             "--laps", str(laps), "--log", str(log), "--connect-timeout", "30"],
            cwd=out, stdout=fly_out, stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        mock = subprocess.Popen(
            [sys.executable, "-m", "sitl_mock", str(MISSION), "--link", f"udpout:127.0.0.1:{port}",
             "--start", "2,2", "--speedup", f"{speedup:g}", "--noise", f"{noise:g}", "--seed",
             str(seed), "--truth", str(truth), "--ready-after", "1", "--duration",
             f"{budget + 30:.0f}"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=mock_err)
        started = time.monotonic()
        try:
            while proc.poll() is None and time.monotonic() - started < budget:
                if (mb := rss_mb(proc.pid)) is not None:
                    soak.rss_mb.append((round(time.monotonic() - started, 2), mb))
                try:
                    proc.wait(timeout=sample_s)
                except subprocess.TimeoutExpired:
                    pass
            soak.wall_s = time.monotonic() - started
            if proc.poll() is None:
                soak.failures.append(f"lpmav still flying after {budget:.0f} s")
        finally:
            soak.status = stop(proc)
            time.sleep(0.5)
            stop(mock)
    lines = (out / "fly.out").read_text(encoding="utf-8").splitlines()
    soak.last_line = lines[-1] if lines else ""
    return soak, log, truth


def check_memory(soak: Soak, lap_wall_s: float, max_growth_mb: float) -> None:
    """RSS growth after the first lap."""
    after = [mb for t, mb in soak.rss_mb if t >= WARM_UP_S + lap_wall_s]
    if len(after) < 2:
        soak.failures.append("memory: too few RSS samples after the first lap")
        return
    soak.rss_first_mb, soak.rss_growth_mb = after[0], max(after) - after[0]
    if soak.rss_growth_mb > max_growth_mb:
        soak.failures.append(f"memory: RSS grew {soak.rss_growth_mb:.1f} MB after the first lap "
                             f"(bound {max_growth_mb:g} MB)")


def check_log(soak: Soak, log: Path, max_work_growth: float, max_missed_pct: float) -> None:
    """Loop windows, missed deadlines, fix ages, and ``replay --check``, from the flight log."""
    flight = replay.read(log)
    soak.log_mb = log.stat().st_size / 1e6
    windows = [dict(re.findall(r"(\w+)=([0-9.]+)", e.text)) for e in flight.events
               if e.kind == "loop" and e.text.startswith("window ")]
    final = [e.text for e in flight.events if e.kind == "loop" and not e.text.startswith("window")]
    soak.windows = len(windows)
    if len(windows) >= 3:
        third = max(1, len(windows) // 3)
        mean = [float(w["work_mean_ms"]) for w in windows]
        soak.work_first_ms = sum(mean[:third]) / third
        soak.work_last_ms = sum(mean[-third:]) / third
        if soak.work_last_ms > max_work_growth * soak.work_first_ms + 0.2:
            soak.failures.append(f"loop time: mean work grew from {soak.work_first_ms:.3f} ms to "
                                 f"{soak.work_last_ms:.3f} ms")
    if final:
        m = re.match(r"(\d+) ticks .*?, (\d+) late by more than a period \(max ([0-9.]+) ms",
                     final[-1])
        if m:
            soak.ticks, soak.missed, soak.late_max_ms = int(m[1]), int(m[2]), float(m[3])
    if not soak.ticks or 100.0 * soak.missed / soak.ticks > max_missed_pct:
        soak.failures.append(f"deadlines: {soak.missed} of {soak.ticks} ticks late by more than a "
                             f"period (bound {max_missed_pct:g} %)")
    ages = {r.t_ns: r.fixes for r in flight.fixes}
    for c in flight.controls:
        if c.sent is None or math.hypot(c.sent[0], c.sent[1]) == 0.0:
            continue
        if not c.fixes or c.command.status not in ("ok", "goal"):
            soak.stale_moves += 1
            continue
        oldest = max((age for _, _, _, age in ages.get(c.t_ns, ())), default=math.inf)
        soak.oldest_fix_ms = max(soak.oldest_fix_ms, oldest * 1e3)
        soak.stale_moves += oldest > FIX_TIMEOUT_S
    if soak.stale_moves:
        soak.failures.append(f"stale data: {soak.stale_moves} setpoints moved on stale fixes")
    done = subprocess.run([sys.executable, "-m", "lpmav", "replay", str(log), "--check"],
                          cwd=ROOT, capture_output=True, text=True, timeout=1800, check=False)
    soak.replay_ok = done.returncode == 0
    soak.replay_line = next((x for x in done.stdout.splitlines() if x.startswith("check:")),
                            done.stdout.strip().splitlines()[-1:] and "" or done.stderr.strip())
    if not soak.replay_ok:
        soak.failures.append(f"replay --check: exit {done.returncode}: {soak.replay_line}")


def check_truth(soak: Soak, truth_path: Path) -> None:
    """Free space, laps and transitions, from the mock's truth."""
    world = load(MISSION)
    truth = load_truth(truth_path)
    soak.vehicle_s = float(truth.t[-1])
    try:
        soak.clearance_m = min_clearance(truth, world)
    except AssertionError as e:
        soak.failures.append(f"free space: {e}")
    air = truth.up > 1e-3
    cells = truth.cell[air].tolist()
    soak.transitions = sum(a != b for a, b in itertools.pairwise(cells))
    cycle = getattr(world.objective, "cells", ())
    soak.truth_laps = count_laps(cells, cycle)
    if soak.truth_laps < soak.laps:
        soak.failures.append(f"laps: the truth shows {soak.truth_laps} of {soak.laps}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--laps", type=int, default=100, help="laps of the patrol (default 100)")
    p.add_argument("--speedup", type=float, default=4.0, help="mock --speedup (default 4)")
    p.add_argument("--noise", type=float, default=0.02, help="mock --noise, m (default 0.02)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("soak-out"), help="working directory")
    p.add_argument("--sample-s", type=float, default=1.0, help="RSS sampling period, wall s")
    p.add_argument("--lap-s", type=float, default=40.0,
                   help="vehicle seconds a lap takes, for the first-lap warm-up and timeouts")
    p.add_argument("--max-rss-growth-mb", type=float, default=8.0)
    p.add_argument("--max-work-growth", type=float, default=1.5)
    p.add_argument("--max-missed-pct", type=float, default=5.0,
                   help="ticks late by more than a period, %% of all (default 5: a shared machine)")
    p.add_argument("--json", type=Path, help="write the numbers here")
    args = p.parse_args(argv)
    lap_wall_s = args.lap_s / args.speedup
    soak, log, truth = fly(args.out, args.laps, args.speedup, noise=args.noise, seed=args.seed,
                           sample_s=args.sample_s, lap_wall_s=lap_wall_s)
    if soak.status != 0 or not soak.last_line.startswith(f"done: completed {args.laps} lap"):
        soak.failures.append(f"lpmav: exit {soak.status}: {soak.last_line}")
    check_memory(soak, lap_wall_s, args.max_rss_growth_mb)
    check_truth(soak, truth)
    if log.exists():
        check_log(soak, log, args.max_work_growth, args.max_missed_pct)
    else:
        soak.failures.append("no flight log")
    print(report(soak))
    if args.json:
        args.json.write_text(json.dumps(asdict(soak), indent=1) + "\n", encoding="utf-8")
    return 1 if soak.failures else 0


def report(s: Soak) -> str:
    """The soak's numbers, a few lines."""
    lines = [
        (f"soak: {s.laps} laps at --speedup {s.speedup:g}: exit {s.status} after {s.wall_s:.0f} "
         f"s wall, {s.vehicle_s:.0f} s vehicle; {s.truth_laps} laps and {s.transitions} cell "
         f"transitions in the truth; min clearance {s.clearance_m:.3f} m"),
        (f"memory: RSS {s.rss_first_mb:.1f} MB after the first lap, grew {s.rss_growth_mb:.2f} "
         f"MB ({len(s.rss_mb)} samples)"),
        (f"loop: {s.ticks} ticks, {s.missed} late by more than a period (max {s.late_max_ms:.1f} "
         f"ms); mean work first third of {s.windows} windows {s.work_first_ms:.3f} ms, last "
         f"{s.work_last_ms:.3f} ms; oldest fix of a moving setpoint {s.oldest_fix_ms:.0f} ms"),
        f"log: {s.log_mb:.1f} MB; replay --check: {s.replay_line}",
    ]
    lines += [f"FAIL {f}" for f in s.failures] or ["all checks passed"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
