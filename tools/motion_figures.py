"""How a vehicle follows lpmav's velocity setpoints, measured from ``lpmav fly`` logs: the figures
of issue 15's table, for a real autopilot's log or for the mock's motion presets.

    python tools/motion_figures.py flight1.mcap flight2.mcap      # any fly logs
    python tools/motion_figures.py --mock ideal ardupilot px4sih  # fly the mock, then measure

For each log, over the mission's ticks that sent a velocity setpoint while airborne (above 1 m, in
GUIDED/OFFBOARD):

- ``est-cmd``: |velocity estimate - commanded velocity| (the autopilot's LOCAL_POSITION_NED
  velocity at the tick vs the setpoint sent at it), median and p90, m/s;
- ``tau``: the time constant of the first-order model v' = (v_cmd - v) / tau that best fits the
  velocity estimate (least squares over 0.05-4 s, re-started at every gap), and its rms residual;
- ``drift``: |position estimate change - integrated velocity estimate| over 10 s windows (one
  starting every second), median and max, m.

``--mock`` plans ``tests/sitl/room.yaml`` (the SITL tests' room), runs ``python -m sitl_mock
--preset P`` at speed 1 from (3, 6) and ``lpmav fly --fixes pose --on-goal land --no-approach``
on it, all
presets at once, and measures their logs. Prints one line per log. ``--no-approach``: the
final approach hands the autopilot a position target, whose velocity field is then only a
feed-forward, so est-cmd means something only on pure velocity setpoints (measure real flights
flown with ``--no-approach`` too).
"""
from __future__ import annotations

import argparse
import csv
import itertools
import math
import socket
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOM = REPO / "tests" / "sitl" / "room.yaml"
WINDOW_S = 10.0


def rows_of(log: Path, tmp: Path) -> list[dict[str, str]]:
    out = tmp / f"{log.stem}.csv"
    r = subprocess.run([sys.executable, "-m", "lpmav", "replay", str(log), "--csv", str(out)],
                       capture_output=True, text=True, timeout=300, check=False)
    if r.returncode != 0:
        raise SystemExit(f"error: {log}: lpmav replay failed: {r.stderr.strip()}")
    with open(out, encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _f(row: dict[str, str], key: str) -> float | None:
    v = row.get(key, "")
    try:
        return float(v) if v not in ("", None) else None
    except ValueError:
        return None


def segments(rows: list[dict[str, str]]) -> list[list[tuple[float, ...]]]:
    """Runs of consecutive usable ticks: (t, v_cmd_e, v_cmd_n, v_e, v_n, east, north)."""
    segs: list[list[tuple[float, ...]]] = []
    cur: list[tuple[float, ...]] = []
    last_t = -math.inf
    for r in rows:
        vals = [_f(r, k) for k in ("t_s", "sent_v_east", "sent_v_north", "v_east", "v_north",
                                   "east", "north", "up")]
        ok = (all(v is not None for v in vals) and r.get("mode") in ("GUIDED", "OFFBOARD")
              and r.get("armed") == "1" and (vals[7] or 0.0) > 1.0)
        t = vals[0]
        if not ok or t is None or t - last_t > 0.5:
            if len(cur) > 10:
                segs.append(cur)
            cur = []
        if ok:
            cur.append(tuple(v for v in vals[:7] if v is not None))
            last_t = vals[0] or last_t
    if len(cur) > 10:
        segs.append(cur)
    return segs


def est_vs_cmd(segs: list[list[tuple[float, ...]]]) -> tuple[float, float]:
    e = sorted(math.hypot(s[3] - s[1], s[4] - s[2]) for seg in segs for s in seg)
    return statistics.median(e), e[int(0.9 * (len(e) - 1))]


def fit_tau(segs: list[list[tuple[float, ...]]]) -> tuple[float, float]:
    best = (math.inf, 0.0)
    for i in range(100):
        tau = 0.05 * 1.05 ** i
        if tau > 4.0:
            break
        sq, n = 0.0, 0
        for seg in segs:
            ve, vn = seg[0][3], seg[0][4]
            for a, b in itertools.pairwise(seg):
                k = 1.0 - math.exp(-(b[0] - a[0]) / tau)
                ve += k * (a[1] - ve)
                vn += k * (a[2] - vn)
                sq += (ve - b[3]) ** 2 + (vn - b[4]) ** 2
                n += 1
        rms = math.sqrt(sq / max(n, 1))
        if rms < best[0]:
            best = (rms, tau)
    return best[1], best[0]


def drift(segs: list[list[tuple[float, ...]]]) -> tuple[float, float] | None:
    d: list[float] = []
    for seg in segs:
        j = 0
        start_t = seg[0][0]
        while True:
            i = next((k for k in range(j, len(seg)) if seg[k][0] >= start_t), None)
            if i is None:
                break
            end = next((k for k in range(i, len(seg)) if seg[k][0] >= seg[i][0] + WINDOW_S), None)
            if end is None:
                break
            ie = in_ = 0.0
            for a, b in zip(seg[i:end], seg[i + 1:end + 1]):
                dt = b[0] - a[0]
                ie += 0.5 * (a[3] + b[3]) * dt
                in_ += 0.5 * (a[4] + b[4]) * dt
            d.append(math.hypot(seg[end][5] - seg[i][5] - ie, seg[end][6] - seg[i][6] - in_))
            j, start_t = i, seg[i][0] + 1.0
    if not d:
        return None
    return statistics.median(d), max(d)


def measure(log: Path, tmp: Path) -> str:
    segs = segments(rows_of(log, tmp))
    if not segs:
        return f"{log.name}: no airborne velocity setpoints"
    med, p90 = est_vs_cmd(segs)
    tau, res = fit_tau(segs)
    dr = drift(segs)
    n = sum(len(s) for s in segs)
    dtext = f"drift/10 s median {dr[0]:.2f} max {dr[1]:.2f} m" if dr else "drift: under 10 s"
    return (f"{log.name}: {n} ticks; est-cmd median {med:.3f} p90 {p90:.3f} m/s; tau {tau:.2f} s "
            f"(residual {res:.3f} m/s rms); {dtext}")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fly_mock(presets: list[str], tmp: Path, seed: int) -> list[Path]:
    gains, world = tmp / "room.gains.json", tmp / "room.world.yaml"
    subprocess.run([sys.executable, "-m", "lpmav", "plan", str(ROOM), "-o", str(gains),
                    "--export-cells", str(world), "-q"], check=True, timeout=120)
    runs = []
    for p in presets:
        port = _free_udp_port()
        with open(tmp / f"{p}.mock.err", "w") as err, open(tmp / f"{p}.fly.out", "w") as out:
            mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", str(world), "--link",
                                     f"udpout:127.0.0.1:{port}", "--preset", p, "--start", "3,6",
                                     "--seed", str(seed), "--truth", str(tmp / f"{p}.truth.csv")],
                                    stderr=err)
            log = tmp / f"mock-{p}.mcap"
            fly = subprocess.Popen([sys.executable, "-m", "lpmav", "fly", str(gains), "--link",
                                    f"udp:127.0.0.1:{port}", "--fixes", "pose", "--on-goal",
                                    "land", "--no-approach", "--log", str(log)], stdout=out,
                                   stderr=subprocess.STDOUT)
        runs.append((mock, fly, log))
    logs = []
    for mock, fly, log in runs:
        try:
            fly.wait(timeout=400)
        except subprocess.TimeoutExpired:
            fly.terminate()
            fly.wait(timeout=10)
        mock.terminate()
        mock.wait(timeout=10)
        logs.append(log)
        said = (tmp / f"{log.stem.removeprefix('mock-')}.fly.out").read_text(encoding="utf-8")
        last = (said.strip().splitlines() or ["(no output)"])[-1]
        print(f"{log.name}: lpmav fly exit {fly.returncode}: {last}",
              flush=True)
    return logs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("logs", nargs="*", type=Path, metavar="LOG.mcap")
    p.add_argument("--mock", nargs="+", metavar="PRESET", help="fly the mock with these presets")
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args(argv)
    if not a.logs and not a.mock:
        p.error("give fly logs or --mock PRESET...")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        logs = list(a.logs) + (fly_mock(a.mock, tmp, a.seed) if a.mock else [])
        for log in logs:
            if not log.exists():
                print(f"error: {log}: no such file", file=sys.stderr)
                return 2
            print(measure(log, tmp), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
