"""Benchmark of the flight recorder: cost per message, log size per flight minute, loss on a kill.

    python tools/bench_log.py                          # building mission, 20 Hz, 3 flight minutes
    python tools/bench_log.py --rate 50 --minutes 5 --kills 10
    python tools/bench_log.py --json bench.json

The flight is ``lpmav sim`` runs of the mission replayed through ``lpmav.log.recorder.Recorder`` with the
traffic of a real flight at the loop rate: per step one batch of fixes, one control record, one
state (plus its two Foxglove poses), one ``LANDING_TARGET`` frame in per visible landmark,
``LOCAL_POSITION_NED`` and ``ATTITUDE`` in, one setpoint out; ``HEARTBEAT`` and ``SYS_STATUS`` at
1 Hz. Frames are packed by pymavlink when it is installed. The recorder's pacing clock follows the
flight's time, so chunks are closed and flushed exactly as in flight (every 0.25 s).

Cost: wall time of each recording call (median, p99, max, per channel) and per loop step.
Kill loss: a child process records in real time; it is SIGKILLed at a random moment and the file
is read back without the summary; the loss is the kill time minus the newest readable message.
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from bench_common import gains_for, machine_line

from lpmav import gains
from lpmav.log import recorder as log
from lpmav.sim import closedloop as sim
from lpmav.onboard.control import Command, ControllerConfig

T0 = 1_700_000_000_000_000_000

Step = tuple[dict[int, tuple[float, float]], Command, tuple[float, float], tuple[float, float]]


def frames() -> dict[str, Callable[[int], bytes]]:
    """Packers of the MAVLink frames of a flight (pymavlink, or zero bytes of the same length)."""
    try:
        from pymavlink.dialects.v20 import common as m
    except ImportError:  # pragma: no cover
        sizes = {"landing_target": 72, "local_position_ned": 40, "attitude": 40, "setpoint": 65,
                 "heartbeat": 21, "sys_status": 55}
        return {name: functools.partial(_zeros, n) for name, n in sizes.items()}
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    r = random.Random(0)
    return {
        "landing_target": lambda i: mav.landing_target_encode(
            r.getrandbits(32), i, 12, 0, 0, 0, 0, 0, r.random(), r.random(), -1.5,
            [1, 0, 0, 0], 2, 1).pack(mav),
        "local_position_ned": lambda _i: mav.local_position_ned_encode(
            r.getrandbits(32), *(r.random() for _ in range(6))).pack(mav),
        "attitude": lambda _i: mav.attitude_encode(
            r.getrandbits(32), *(r.random() for _ in range(6))).pack(mav),
        "setpoint": lambda _i: mav.set_position_target_local_ned_encode(
            r.getrandbits(32), 1, 1, 1, 3527, 0, 0, 0, r.random(), r.random(), 0, 0, 0, 0, 0,
            0).pack(mav),
        "heartbeat": lambda _i: mav.heartbeat_encode(2, 3, 89, 4, 4).pack(mav),
        "sys_status": lambda _i: mav.sys_status_encode(
            *([0] * 3), 500, 12000, -1, 80, *([0] * 6)).pack(mav),
    }


def _zeros(n: int, _i: int) -> bytes:
    return bytes(n)


def steps(table: gains.GainTable, seconds: float, period_s: float) -> Iterator[Step]:
    """Simulated steps (fixes, command, position, velocity), runs end to end, ``seconds`` long."""
    world = sim.nominal_world(table)
    starts = sim.default_starts(world, table.params.clearance)
    opts = sim.SimOptions(period_s=period_s, noise_m=0.01)
    n = int(seconds / period_s)
    k = 0
    while True:
        for s in starts:
            run = sim.simulate(table, world, s, opts, record=True)
            for j, cmd in enumerate(run.commands):
                yield (run.fixes[j], cmd, (float(run.p[j][0]), float(run.p[j][1])),
                       (float(run.v[j][0]), float(run.v[j][1])))
                k += 1
                if k >= n:
                    return


class Timer:
    """Per-channel call times (ns)."""

    def __init__(self) -> None:
        self.times: dict[str, list[int]] = {}

    def __call__(self, channel: str, fn: Callable[..., None], *args: object) -> int:
        a = time.perf_counter_ns()
        fn(*args)
        dt = time.perf_counter_ns() - a
        self.times.setdefault(channel, []).append(dt)
        return dt


def record_flight(rec: log.Recorder, table: gains.GainTable, seconds: float, rate_hz: float,
                  clock: list[int], timer: Timer) -> list[int]:
    """Drive ``rec`` with a flight's traffic; returns each step's total recording time (ns)."""
    pack = frames()
    dt_ns = int(1e9 / rate_hz)
    per_step = []
    for k, (fixes, cmd, p, v) in enumerate(steps(table, seconds, 1 / rate_hz)):
        clock[0] = now = T0 + k * dt_ns
        total = 0
        for i in fixes:
            total += timer("mavlink in", rec.mavlink, now, "in", 149, 1, 1, pack["landing_target"](i))
        total += timer("mavlink in", rec.mavlink, now, "in", 32, 1, 1, pack["local_position_ned"](0))
        total += timer("mavlink in", rec.mavlink, now, "in", 30, 1, 1, pack["attitude"](0))
        if k % int(rate_hz) == 0:
            total += timer("mavlink in", rec.mavlink, now, "in", 0, 1, 1, pack["heartbeat"](0))
            total += timer("mavlink in", rec.mavlink, now, "in", 1, 1, 1, pack["sys_status"](0))
        total += timer("fixes", rec.fixes, now, fixes, {i: 0.03 for i in fixes})
        sent = (cmd.velocity[1], cmd.velocity[0], 0.0)
        total += timer("control", rec.control, now, fixes, None, cmd, sent)
        total += timer("state (+tf, pose)", rec.state, now, (p[0], p[1], 1.5), (v[0], v[1], 0.0),
                       (0.0, 0.0, 0.0), "GUIDED", True)
        total += timer("mavlink out", rec.mavlink, now, "out", 84, 255, 190, pack["setpoint"](0))
        per_step.append(total)
    return per_step


def stats_us(xs: list[int]) -> dict[str, float]:
    s = sorted(xs)
    return {"n": len(s), "median_us": statistics.median(s) / 1e3,
            "p99_us": s[min(len(s) - 1, int(0.99 * len(s)))] / 1e3, "max_us": s[-1] / 1e3}


def bench_cost(table: gains.GainTable, minutes: float, rate_hz: float, tmp: Path) -> dict[str, object]:
    """Cost per message and per step, flush cost, and log size per flight minute."""
    clock = [T0]
    path = tmp / "bench.mcap"
    rec = log.Recorder(path, table, controller=ControllerConfig(period_s=1 / rate_hz), start_ns=T0,
                       clock=lambda: clock[0])
    flushes: list[int] = []
    flush = rec.flush

    def timed_flush() -> None:
        a = time.perf_counter_ns()
        flush()
        flushes.append(time.perf_counter_ns() - a)

    rec.flush = timed_flush  # type: ignore[method-assign]
    timer = Timer()
    per_step = record_flight(rec, table, minutes * 60, rate_hz, clock, timer)
    counts = rec.counts
    rec.close("bench")
    size = path.stat().st_size
    flight_min = len(per_step) / rate_hz / 60
    raw: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, channel, m in NonSeekingReader(f).iter_messages(log_time_order=False):
            raw[channel.topic] = raw.get(channel.topic, 0) + len(m.data)
    return {"rate_hz": rate_hz, "flight_minutes": flight_min,
            "messages": sum(counts.values()), "messages_per_s": sum(counts.values()) / flight_min / 60,
            "per_channel": {c: stats_us(t) for c, t in sorted(timer.times.items())},
            "per_message": stats_us([x for t in timer.times.values() for x in t]),
            "per_step": stats_us(per_step), "flush": stats_us(flushes),
            "cpu_share": sum(per_step) / (len(per_step) / rate_hz * 1e9),
            "bytes": size, "mib_per_flight_minute": size / flight_min / 2**20,
            "json_kib_per_flight_minute": {t: n / flight_min / 1024 for t, n in sorted(raw.items())}}


def child(gains_path: str, path: str, rate_hz: float) -> None:
    """Record in real time until killed (the kill-loss measurement's subject)."""
    table = gains.load(gains_path)
    rec = log.Recorder(path, table, controller=ControllerConfig(period_s=1 / rate_hz))
    timer = Timer()
    pack = frames()
    period = 1 / rate_hz
    print("running", flush=True)
    for fixes, cmd, p, v in steps(table, 3600, period):
        now = time.time_ns()
        for i in fixes:
            rec.mavlink(now, "in", 149, 1, 1, pack["landing_target"](i))
        rec.fixes(now, fixes, {i: 0.03 for i in fixes})
        timer("control", rec.control, now, fixes, None, cmd, (cmd.velocity[1], cmd.velocity[0], 0.0))
        rec.state(now, (p[0], p[1], 1.5), (v[0], v[1], 0.0), (0.0, 0.0, 0.0), "GUIDED", True)
        time.sleep(period)


def bench_kill(gains_path: Path, rate_hz: float, kills: int, tmp: Path,
               seed: int = 0) -> dict[str, object]:
    """Seconds of data lost when the recording process is SIGKILLed, over ``kills`` trials."""
    rng = random.Random(seed)
    losses = []
    for k in range(kills):
        path = tmp / f"kill{k}.mcap"
        proc = subprocess.Popen([sys.executable, __file__, "--child", str(gains_path), str(path),
                                 str(rate_hz)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        proc.stdout.readline()
        time.sleep(rng.uniform(1.5, 3.0))
        killed = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        last = 0
        with open(path, "rb") as f:
            try:
                for _, _, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                    last = max(last, m.log_time)
            except McapError:
                pass
        losses.append((killed - last) / 1e9)
    return {"kills": kills, "median_lost_s": statistics.median(losses),
            "max_lost_s": max(losses), "losses_s": losses}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gains", type=Path, default=ROOT / "missions" / "building.gains.json")
    p.add_argument("--rate", type=float, default=20.0, help="loop rate, Hz (default 20)")
    p.add_argument("--minutes", type=float, default=3.0, help="flight minutes (default 3)")
    p.add_argument("--kills", type=int, default=5, help="kill trials (default 5; 0: none)")
    p.add_argument("--json", type=Path, help="also write the results as JSON")
    p.add_argument("--child", nargs=3, metavar=("GAINS", "PATH", "RATE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(args.child[0], args.child[1], float(args.child[2]))
        return 0
    args.gains = gains_for(args.gains)
    table = gains.load(args.gains)
    with tempfile.TemporaryDirectory() as d:
        result = bench_cost(table, args.minutes, args.rate, Path(d))
        if args.kills:
            result["kill"] = bench_kill(args.gains, args.rate, args.kills, Path(d))
    print(report(result, args.gains.name))
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


def report(r: dict[str, Any], name: str) -> str:
    """The results as text."""
    lines = [(f"{name} at {r['rate_hz']:g} Hz, {r['flight_minutes']:.1f} flight minutes, "
              f"{r['messages']} messages ({r['messages_per_s']:.0f}/s)"),
             f"{'channel':<20}{'calls':>8}{'median us':>11}{'p99 us':>9}{'max us':>9}"]
    rows = {**r["per_channel"], "every call": r["per_message"],
            "per loop step": r["per_step"], "flush": r["flush"]}
    for c, s in rows.items():
        lines.append(f"{c:<20}{s['n']:>8}{s['median_us']:>11.1f}{s['p99_us']:>9.1f}"
                     f"{s['max_us']:>9.1f}")
    lines.append(f"recording uses {100 * r['cpu_share']:.2f} % of the loop's time; log "
                 f"{r['mib_per_flight_minute']:.2f} MiB per flight minute (compressed); JSON "
                 "before compression, KiB per minute: " + ", ".join(
                     f"{t} {n:.0f}" for t, n in r["json_kib_per_flight_minute"].items()))
    if "kill" in r:
        k = r["kill"]
        lines.append(f"SIGKILL x{k['kills']}: lost median {k['median_lost_s']:.3f} s, "
                     f"max {k['max_lost_s']:.3f} s of the newest data")
    lines.append(machine_line())
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
