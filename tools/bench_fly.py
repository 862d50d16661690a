"""Benchmark of the onboard loop: fix-to-setpoint latency and setpoint period jitter of ``lpmav fly``
against the mock autopilot on loopback.

    python tools/bench_fly.py --flights 1           # one flight, about 50 s
    python tools/bench_fly.py                       # building, 50 Hz loop and fixes, 3 flights
    python tools/bench_fly.py --flights 5 --rate 50 --fix-rate 50 --json fly.json

Each flight: ``python -m sitl_mock`` (real time, ``--speedup 1``) sends to a UDP relay in this
process, which forwards every datagram to ``lpmav fly --link udp:...`` and back, stamping each with
``time.time_ns()`` as it passes (the sniffer: what a wire would show). ``lpmav fly`` records its
flight log; its ``/lpmav/mavlink/in`` and ``/out`` topics date each frame as lpmav received or
sent it, ``/lpmav/fixes`` gives the age of every fix a step used.

Figures, over the mission loop (the setpoints ``SET_POSITION_TARGET_LOCAL_NED`` of the loop):

- fix-to-setpoint, wire: for each setpoint, its time on the wire minus that of the newest
  ``LANDING_TARGET`` forwarded to lpmav before it;
- fix-to-setpoint, log: the same from lpmav's own log (receive to send);
- fix age at the step: the youngest fix a step used, from ``/lpmav/fixes`` (time from a fix's
  arrival to the step that used it);
- period jitter: |setpoint interval minus the period|, on the wire and in the log;
- lpmav's own loop statistics (its ``loop`` line): how late each tick started, and its work from
  tick start to the setpoint sent and recorded (log-spaced histogram: quantiles within 26 %).

The loop is clocked by its own timer, not by the fixes: with fixes at the loop rate and no common
clock, the newest fix is on average half a period old when a tick reads it, whatever the work
costs. The ``all`` column pools the samples of every flight.
"""
from __future__ import annotations

import argparse
import itertools
import json
import os
import re
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from bench_common import gains_for, machine_line

SETPOINT, LANDING_TARGET = 84, 149


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def msgids(data: bytes) -> list[int]:
    """MAVLink message ids in one datagram (v1 and v2 frames)."""
    out, k = [], 0
    while k < len(data):
        if data[k] == 0xFD and k + 10 <= len(data):
            n = data[k + 1]
            out.append(data[k + 7] | data[k + 8] << 8 | data[k + 9] << 16)
            k += 12 + n + (13 if data[k + 2] & 1 else 0)
        elif data[k] == 0xFE and k + 6 <= len(data):
            out.append(data[k + 5])
            k += 8 + data[k + 1]
        else:
            break
    return out


class Relay:
    """UDP relay between the mock (sends to ``mock_port``) and lpmav (listens on ``lpmav_port``)."""

    def __init__(self, mock_port: int, lpmav_port: int) -> None:
        self.from_mock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.from_mock.bind(("127.0.0.1", mock_port))
        self.to_lpmav = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_lpmav.bind(("127.0.0.1", 0))
        self.lpmav = ("127.0.0.1", lpmav_port)
        self.mock: tuple[str, int] | None = None
        self.records: list[tuple[int, str, int]] = []  # (time_ns, "to lpmav" | "to mock", msgid)
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        socks = [self.from_mock, self.to_lpmav]
        while not self.stop:
            ready, _, _ = select.select(socks, [], [], 0.1)
            for s in ready:
                data, addr = s.recvfrom(65536)
                t = time.time_ns()
                if s is self.from_mock:
                    self.mock = addr
                    self.to_lpmav.sendto(data, self.lpmav)
                    direction = "to lpmav"
                elif self.mock is not None:
                    self.from_mock.sendto(data, self.mock)
                    direction = "to mock"
                else:
                    continue
                self.records.extend((t, direction, i) for i in msgids(data))

    def close(self) -> None:
        self.stop = True
        self.thread.join()
        self.from_mock.close()
        self.to_lpmav.close()


def fly(gains: Path, world: Path, rate: float, fix_rate: float, tmp: Path, k: int,
        timeout_s: float) -> tuple[list[tuple[int, str, int]], Path, str]:
    """One flight through the relay: the relay's records, the flight log, lpmav's output."""
    mock_port, lpmav_port = free_port(), free_port()
    relay = Relay(mock_port, lpmav_port)
    relay.thread.start()
    log = tmp / f"flight{k}.mcap"
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", str(world), "--link",
                             f"udpout:127.0.0.1:{mock_port}", "--fix-rate", f"{fix_rate:g}",
                             "--speedup", "1", "--seed", str(k)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        fly_proc = subprocess.run([sys.executable, "-m", "lpmav", "fly", str(gains), "--link",
                                   f"udp:127.0.0.1:{lpmav_port}", "--rate", f"{rate:g}",
                                   "--on-goal", "land", "--log", str(log)], cwd=ROOT, check=False,
                                  capture_output=True, text=True, timeout=timeout_s)
    finally:
        mock.terminate()
        mock.wait(timeout=10)
        if mock.stderr is not None:
            mock.stderr.close()
        relay.close()
    if fly_proc.returncode != 0:
        raise RuntimeError(f"lpmav fly exit {fly_proc.returncode}: {fly_proc.stdout[-800:]}"
                           f"{fly_proc.stderr[-800:]}")
    return relay.records, log, fly_proc.stdout


def read_log(path: Path) -> dict[str, list[Any]]:
    """Times (ns) of frames in and out by msgid, and control steps with their youngest fix age."""
    out: dict[str, list[Any]] = {"in_fix": [], "out_sp": [], "steps": [], "ages": []}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
                topics=["/lpmav/mavlink/in", "/lpmav/mavlink/out", "/lpmav/fixes",
                        "/lpmav/control"]):
            t = message.log_time
            if channel.topic in ("/lpmav/mavlink/in", "/lpmav/mavlink/out"):
                d = json.loads(message.data)
                if d["msgid"] == LANDING_TARGET and d["direction"] == "in":
                    out["in_fix"].append(t)
                elif d["msgid"] == SETPOINT and d["direction"] == "out":
                    out["out_sp"].append(t)
            elif channel.topic == "/lpmav/fixes":
                d = json.loads(message.data)
                ages = [x["age_s"] for x in d["fixes"]]
                out["ages"].append(min(ages) if ages else None)
            else:
                out["steps"].append(t)
    return out


def newest_before(fix_times: list[int], times: list[int]) -> list[float]:
    """For each time, ms since the newest fix time before it (fix_times sorted)."""
    out, j = [], 0
    for t in times:
        while j + 1 < len(fix_times) and fix_times[j + 1] <= t:
            j += 1
        if fix_times and fix_times[j] <= t:
            out.append((t - fix_times[j]) / 1e6)
    return out


def stats(xs: list[float]) -> dict[str, float]:
    s = sorted(xs)
    if not s:
        return {"n": 0}
    return {"n": len(s), "median": statistics.median(s), "p99": s[min(len(s) - 1,
                                                                       int(0.99 * len(s)))],
            "max": s[-1], "min": s[0]}


def mission_setpoints(times: list[int], period_ns: int) -> list[int]:
    """The longest run of setpoints no more than 3 periods apart: the mission loop's."""
    best: list[int] = []
    run: list[int] = []
    for t in times:
        if run and t - run[-1] > 3 * period_ns:
            best = max(best, run, key=len)
            run = []
        run.append(t)
    return max(best, run, key=len)


def analyse(records: list[tuple[int, str, int]], log: dict[str, list[Any]],
            rate: float) -> dict[str, Any]:
    period_ns = int(1e9 / rate)
    wire_fix = [t for t, d, i in records if d == "to lpmav" and i == LANDING_TARGET]
    # the mission loop's setpoints: from its first control step to its last (the climb's and
    # the hold's hover stream are not computed from fixes); wire and log share time.time_ns
    first, last = (min(log["steps"]), max(log["steps"]) + period_ns) if log["steps"] else (0, 0)
    wire_sp = mission_setpoints([t for t, d, i in records if d == "to mock" and i == SETPOINT
                                 and first - period_ns <= t <= last], period_ns)
    log_sp = mission_setpoints([t for t in log["out_sp"] if first - period_ns <= t <= last],
                               period_ns)
    jit_wire = [(b - a - period_ns) / 1e6 for a, b in itertools.pairwise(wire_sp)]
    jit_log = [(b - a - period_ns) / 1e6 for a, b in itertools.pairwise(log_sp)]
    bursts = [t for k, t in enumerate(wire_fix) if k == 0 or t - wire_fix[k - 1] > 2_000_000]
    fix_period = [(b - a) / 1e6 for a, b in itertools.pairwise(bursts)]
    return {
        "setpoints": len(wire_sp),
        "fix_burst_interval_ms": stats(fix_period),
        "fix_burst_span_ms": stats(_spans(wire_fix)),
        "fix_to_setpoint_wire_ms": stats(newest_before(wire_fix, wire_sp)),
        "fix_to_setpoint_log_ms": stats(newest_before(log["in_fix"], log_sp)),
        "fix_age_at_step_ms": stats([1e3 * a for a in log["ages"] if a is not None]),
        "jitter_wire_ms": stats([abs(j) for j in jit_wire]),
        "jitter_log_ms": stats([abs(j) for j in jit_log]),
        "interval_wire_ms": stats([j + 1e3 / rate for j in jit_wire]),
        "_raw": {"fix_to_setpoint_wire_ms": newest_before(wire_fix, wire_sp),
                 "fix_to_setpoint_log_ms": newest_before(log["in_fix"], log_sp),
                 "fix_age_at_step_ms": [1e3 * a for a in log["ages"] if a is not None],
                 "jitter_wire_ms": [abs(j) for j in jit_wire],
                 "jitter_log_ms": [abs(j) for j in jit_log],
                 "fix_burst_interval_ms": fix_period, "fix_burst_span_ms": _spans(wire_fix)},
    }


LOOP_LINE = re.compile(r"\(max ([\d.]+) ms late, p99 ([\d.]+) ms\); work p50 ([\d.]+) ms, p99 "
                       r"([\d.]+) ms, max ([\d.]+) ms")


def loop_line(output: str) -> dict[str, float]:
    """lpmav's own ``loop`` summary (ms): tick lateness p99/max, work p50/p99/max."""
    m = LOOP_LINE.search(output)
    if m is None:
        return {}
    keys = ("late_max_ms", "late_p99_ms", "work_p50_ms", "work_p99_ms", "work_max_ms")
    return dict(zip(keys, map(float, m.groups())))


def _spans(fix_times: list[int]) -> list[float]:
    """Duration of each burst of fixes (one camera frame: gaps under 2 ms), ms."""
    out, first = [], None
    for k, t in enumerate(fix_times):
        if k == 0 or t - fix_times[k - 1] > 2_000_000:
            if first is not None:
                out.append((fix_times[k - 1] - first) / 1e6)
            first = t
    return out


def main(argv: list[str] | None = None) -> int:
    """Fly, measure and print the report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gains", type=Path, default=ROOT / "missions" / "building.gains.json")
    p.add_argument("--world", type=Path, default=ROOT / "missions" / "building.yaml")
    p.add_argument("--rate", type=float, default=50.0, help="lpmav fly --rate (Hz)")
    p.add_argument("--fix-rate", type=float, default=50.0, help="sitl_mock --fix-rate (Hz)")
    p.add_argument("--flights", type=int, default=3)
    p.add_argument("--timeout", type=float, default=240.0, help="seconds per flight")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    args.gains = gains_for(args.gains)
    results = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        for k in range(args.flights):
            records, log, output = fly(args.gains, args.world, args.rate, args.fix_rate, Path(d),
                                       k, args.timeout)
            r = analyse(records, read_log(log), args.rate)
            r["loop"] = loop_line(output)
            r["load"] = os.getloadavg()[0]
            results.append(r)
            print(f"flight {k}: {r['setpoints']} setpoints; fix-to-setpoint wire median "
                  f"{r['fix_to_setpoint_wire_ms']['median']:.2f} p99 "
                  f"{r['fix_to_setpoint_wire_ms']['p99']:.2f} ms; jitter wire p99 "
                  f"{r['jitter_wire_ms']['p99']:.2f} ms, log p99 {r['jitter_log_ms']['p99']:.2f} ms",
                  file=sys.stderr, flush=True)
    keys = ["fix_to_setpoint_wire_ms", "fix_to_setpoint_log_ms", "fix_age_at_step_ms",
            "jitter_wire_ms", "jitter_log_ms", "fix_burst_interval_ms", "fix_burst_span_ms"]
    pooled = {key: stats([x for r in results for x in r["_raw"][key]]) for key in keys}
    print(f"{'figure (ms)':<26}{'all':>22}" + "".join(f"{'flight ' + str(k):>22}" for k in
                                                      range(len(results))))
    for key in keys:
        cells = [f"{r[key]['median']:.2f} / {r[key]['p99']:.2f} / {r[key]['max']:.1f}"
                 for r in [pooled, *results]]
        print(f"{key:<26}" + "".join(f"{c:>22}" for c in cells))
    for key in ("late_p99_ms", "late_max_ms", "work_p50_ms", "work_p99_ms", "work_max_ms"):
        cells = [f"{r['loop'][key]:.2f}" if key in r["loop"] else "-" for r in results]
        print(f"{'loop ' + key:<26}{'':>22}" + "".join(f"{c:>22}" for c in cells))
    print(f"(median / p99 / max; loop: lpmav's own histogram); {args.rate:g} Hz loop, "
          f"{args.fix_rate:g} Hz fixes; load before {load_before[0]:.2f}, after each flight "
          + ", ".join(f"{r['load']:.2f}" for r in results))
    print(machine_line())
    if args.json:
        for r in results:
            r.pop("_raw")
        args.json.write_text(json.dumps({"all": pooled, "flights": results}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
