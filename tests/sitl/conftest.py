"""Real autopilots in the loop: ArduCopter SITL and PX4 SIH from ``../shared/sitl`` (beside the
repository), skipped when that folder is absent.

Both run in real time and need ~40 s before they can arm, so the flights run concurrently: the
session fixture ``flights`` starts one chain of flights per SITL instance (N = 4..7) in a thread at
once, and each test waits for the flight it judges. Every judgement comes from a MAVLink link of the
autopilot's own (``Observer``: ArduPilot's SERIAL0 TCP port, PX4's gimbal link), never from what
lpmav logged: the autopilot's position estimate, mode and arming state, in the mission frame of the
``--origin`` the flight was given. Every process (SITLs, lpmav, relays, fix senders) is killed by the
fixture's finalizer, also when a test fails.
"""
from __future__ import annotations

import bisect
import math
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[2]
SHARED_SITL = Path(__file__).parents[2].parent / "shared" / "sitl"
ROOM = Path(__file__).resolve().parent / "room.yaml"

#: The radius PX4's map projection uses (m).
EARTH_RADIUS_M = 6371000.0
#: HEARTBEAT.autopilot of each flavor.
AUTOPILOT_ID = {"ardupilot": mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                "px4": mavutil.mavlink.MAV_AUTOPILOT_PX4}


def sitl_missing() -> str | None:
    """Why the SITL tests cannot run here, or None."""
    for need in ("ardupilot/arducopter", "ardupilot/copter.parm", "px4/bin/px4", "px4/etc"):
        if not (SHARED_SITL / need).exists():
            return (f"real-autopilot SITL not found: {SHARED_SITL / need} is absent (these tests "
                    "need ../shared/sitl beside the repository)")
    return None


# --- processes ------------------------------------------------------------------------------

class Procs:
    """Every process a session started; ``kill_all`` ends them (SIGTERM, then SIGKILL)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[bytes]] = []
        self.lock = threading.Lock()
        self.closed = False

    def start(self, args: list[str], *, cwd: Path, out: Path,
              env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
        with self.lock:
            if self.closed:
                raise RuntimeError("session is shutting down")
            with open(out, "wb") as f:
                p = subprocess.Popen(args, cwd=cwd, stdout=f, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env, start_new_session=True)
            self.procs.append(p)
            return p

    @staticmethod
    def stop(p: subprocess.Popen[bytes], timeout: float = 5.0) -> int:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=timeout)
        return int(p.returncode)

    def kill_all(self) -> None:
        with self.lock:
            self.closed = True
            procs = list(self.procs)
        for p in procs:
            try:
                self.stop(p, timeout=3.0)
            except Exception:  # noqa: BLE001 -- keep killing the others
                p.kill()


def start_ardupilot(procs: Procs, d: Path, n: int, *extra: str) -> subprocess.Popen[bytes]:
    """ArduCopter SITL instance ``n`` as ``run-ardupilot DIR N`` does, plus ``extra`` arguments
    (e.g. ``--serial1 udpclient:127.0.0.1:PORT``)."""
    d.mkdir(parents=True, exist_ok=True)
    ap = SHARED_SITL / "ardupilot"
    return procs.start([str(ap / "arducopter"), "--model", "+", "--speedup", "1", "--defaults",
                        str(ap / "copter.parm"), "-I", str(n), "--home", "42.3898,-71.1476,14,0",
                        "-w", *extra], cwd=d, out=d / "sitl.log")


#: Where PX4 SIH's estimator takes its position from in the flights: ``mocap`` (default: an
#: indoor position source, ``tools/mocap_sender.py`` feeding SIH's ground truth back as external
#: vision, GPS not fused), or ``gps`` (SIH's simulated GPS, PX4's defaults: its estimate slides
#: 0.2-0.5 m against the truth, README "Flying a real autopilot"). LPMAV_SITL_PX4_POSITION=gps
#: flies the latter.
PX4_POSITION = os.environ.get("LPMAV_SITL_PX4_POSITION", "mocap")
#: PX4's parameters for the mocap: fuse external vision's position (EKF2_EV_CTRL bits 0, 1),
#: not GPS, height from vision (read at boot only), the sender's latency (ms) and accuracy (m).
PX4_MOCAP_PARAMS = {"EKF2_GPS_CTRL": "0", "EKF2_EV_CTRL": "3", "EKF2_HGT_REF": "3",
                    "EKF2_EV_DELAY": "15", "EKF2_EVP_NOISE": "0.02"}
MOCAP_EXTRA: list[str] = []
#: SIH's display link, which carries its ground truth (HIL_STATE_QUATERNION): PX4 on 19450+N
#: sends to 19410+N (PX4's px4-rc.mavlink for sihsim).
SIH_TRUTH_PORT = 19410


def start_px4(procs: Procs, d: Path, n: int,
              position: str = PX4_POSITION) -> subprocess.Popen[bytes]:
    """PX4 SIH instance ``n`` as ``run-px4 DIR N`` does. PX4's start scripts call its modules by
    their ``px4-NAME`` links on PATH; this gives them a bin folder of real symbolic links (the
    shared copy may hold them as plain files). ``position`` "mocap": PX4's own hook for user
    parameters, ``px4-rc.params`` (sourced from PATH after the airframe's defaults), sets
    PX4_MOCAP_PARAMS, and ``tools/mocap_sender.py`` feeds the ground truth back to it."""
    if position not in ("mocap", "gps"):
        raise ValueError(f"LPMAV_SITL_PX4_POSITION: expected mocap or gps, got {position!r}")
    bin_dir = d / "bin"
    bin_dir.mkdir(parents=True, exist_ok=True)
    (d / "rootfs").mkdir(exist_ok=True)
    src = SHARED_SITL / "px4" / "bin"
    (bin_dir / "px4").symlink_to(src / "px4")
    for f in src.iterdir():
        if f.name.startswith("px4-"):
            if f.suffix == ".sh":
                (bin_dir / f.name).write_bytes(f.read_bytes())
            else:
                (bin_dir / f.name).symlink_to("px4")
    params = PX4_MOCAP_PARAMS if position == "mocap" else {}
    (bin_dir / "px4-rc.params").write_text(
        "#!/bin/sh\n" + "".join(f"param set {k} {v}\n" for k, v in params.items()),
        encoding="utf-8")
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ.get('PATH', '')}",
           "PX4_SYS_AUTOSTART": "10040", "PX4_SIM_MODEL": "sihsim_quadx",
           "PX4_SIMULATOR": "sihsim", "HEADLESS": "1"}
    px4 = procs.start([str(bin_dir / "px4"), "-d", "-i", str(n), "-w", str(d / "rootfs"),
                       str(SHARED_SITL / "px4" / "etc")], cwd=d, out=d / "px4.log", env=env)
    if position == "mocap":
        procs.start([sys.executable, str(REPO / "tools" / "mocap_sender.py"), "--link",
                     f"udpin:127.0.0.1:{SIH_TRUTH_PORT + n}", "--rate", "50", "--noise", "0.005",
                     "--latency-ms", "10-20", "--seed", str(n), *MOCAP_EXTRA],
                    cwd=d, out=d / "mocap_sender.out")
    return px4


# --- the observer: the autopilot's own account ----------------------------------------------

@dataclass
class Observer:
    """Reads one autopilot link in a thread: LOCAL_POSITION_NED samples ``(t, north, east, down,
    vn, ve)``, heartbeats ``(t, mode, armed)`` and STATUSTEXTs ``(t, text)``; ``t`` is
    ``time.monotonic()`` at arrival. Also the pilot: ``command`` sends COMMAND_LONG."""

    url: str
    flavor: str
    samples: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    beats: list[tuple[float, str, bool]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    acks: list[tuple[float, int, int]] = field(default_factory=list)
    target: tuple[int, int] | None = None
    stop: bool = False
    #: PX4 SIH's ground truth (HIL_STATE_QUATERNION: the simulator's own state, not the
    #: estimate) ``(t, lat_deg, lon_deg, alt_m, vn, ve)``, and the estimator's origin
    #: (GPS_GLOBAL_ORIGIN) ``(lat_deg, lon_deg)`` that puts it in the estimate's local frame.
    truth: list[tuple[float, float, float, float, float, float]] = field(default_factory=list)
    ekf_origin: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        self.conn: Any = None
        self.send_lock = threading.Lock()
        self.ready = threading.Event()
        self.started = time.monotonic()
        self.thread = threading.Thread(target=self._run, name=f"observer {self.url}", daemon=True)
        self.thread.start()

    def _connect(self) -> Any:
        deadline = time.monotonic() + 20.0
        while True:  # a TCP SITL port opens a moment after the process starts
            try:
                return mavutil.mavlink_connection(self.url, source_system=246,
                                                  source_component=190)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def _run(self) -> None:
        try:
            self.conn = self._connect()
        except OSError as e:
            self.texts.append((time.monotonic(), f"observer could not connect: {e}"))
            return
        self.ready.set()
        next_ask = 0.0
        while not self.stop:
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.1)
            except (OSError, ConnectionError):
                time.sleep(0.1)
                continue
            now = time.monotonic()
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                if msg.autopilot != AUTOPILOT_ID[self.flavor]:
                    continue
                self.target = (msg.get_srcSystem(), msg.get_srcComponent())
                armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self.beats.append((now, mavutil.mode_string_v10(msg), armed))
                if now > next_ask:  # LOCAL_POSITION_NED at 50 Hz (ArduPilot streams less)
                    self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 20000)
                    if self.flavor == "px4":  # SIH's ground truth, and the estimator's origin
                        self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 115, 20000)
                        self.command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 49)
                    next_ask = now + 5.0
            elif self.target is None or msg.get_srcSystem() != self.target[0]:
                continue
            elif kind == "LOCAL_POSITION_NED":
                self.samples.append((now, msg.x, msg.y, msg.z, msg.vx, msg.vy))
            elif kind == "HIL_STATE_QUATERNION":
                self.truth.append((now, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                                   msg.vx * 0.01, msg.vy * 0.01))
            elif kind == "GPS_GLOBAL_ORIGIN":
                self.ekf_origin = (msg.latitude * 1e-7, msg.longitude * 1e-7)
            elif kind == "STATUSTEXT":
                self.texts.append((now, msg.text))
            elif kind == "COMMAND_ACK":
                self.acks.append((now, msg.command, msg.result))

    def command(self, command: int, *params: float) -> None:
        assert self.target is not None, "no autopilot heartbeat yet"
        p = [*params, *[0.0] * (7 - len(params))]
        with self.send_lock:
            self.conn.mav.command_long_send(self.target[0], self.target[1], command, 0, *p)

    def send(self, fn: Callable[[Any], None]) -> None:
        with self.send_lock:
            fn(self.conn.mav)

    def close(self) -> None:
        self.stop = True
        self.thread.join(timeout=2.0)
        if self.conn is not None:
            self.conn.close()

    # --- queries -----------------------------------------------------------------------------

    def wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"{self.flavor}: {what} not within {timeout:g} s")
            time.sleep(0.1)

    def state(self) -> tuple[str, bool] | None:
        return (self.beats[-1][1], self.beats[-1][2]) if self.beats else None

    def truth_local(self) -> list[tuple[float, float, float]]:
        """The ground truth ``(t, north, east)`` in the estimator's local frame (flat earth
        about its origin; empty without an origin or a ground truth)."""
        if self.ekf_origin is None:
            return []
        lat0, lon0 = self.ekf_origin
        k = math.pi / 180 * EARTH_RADIUS_M
        c = math.cos(math.radians(lat0))
        return [(t, (lat - lat0) * k, (lon - lon0) * k * c) for t, lat, lon, *_ in self.truth]

    def position(self) -> tuple[float, float, float] | None:
        """Latest (east, north, up) in the local frame."""
        if not self.samples:
            return None
        _, n, e, d, _, _ = self.samples[-1]
        return e, n, -d

    def wait_settled(self, timeout: float, spread_m: float = 0.3, window_s: float = 5.0,
                     after_s: float = 38.0) -> None:
        """Until ``after_s`` since the observer started and the position estimate has moved
        less than ``spread_m`` over ``window_s`` (PX4's wanders by tens of metres for ~35 s while
        its estimator converges, with quiet spells)."""
        t_start = self.started
        self.wait(lambda: time.monotonic() > t_start + after_s, timeout, "the estimator's time")
        def settled() -> bool:
            now = time.monotonic()
            w = [s for s in self.samples if s[0] > now - window_s]
            if len(w) < 10 or not self.samples or self.samples[0][0] > now - window_s:
                return False
            return (max(s[1] for s in w) - min(s[1] for s in w) < spread_m
                    and max(s[2] for s in w) - min(s[2] for s in w) < spread_m)
        self.wait(settled, timeout, f"position estimate steady within {spread_m} m")


# --- flights --------------------------------------------------------------------------------

@dataclass
class Flight:
    """One ``lpmav fly`` run and what the observer saw meanwhile (mission frame)."""

    name: str
    args: list[str]
    origin: tuple[float, float]
    rc: int | None = None
    out: str = ""
    lines: list[tuple[float, str]] = field(default_factory=list)
    t0: float = 0.0
    t1: float = 0.0
    track: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, x, y, up
    truth: list[tuple[float, float, float]] = field(default_factory=list)  # t, x, y (PX4 SIH)
    beats: list[tuple[float, str, bool]] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    notes: dict[str, Any] = field(default_factory=dict)
    dir: Path = Path()

    def line_time(self, needle: str) -> float | None:
        return next((t for t, s in self.lines if needle in s), None)

    def describe(self) -> str:
        tail = "\n".join(s for _, s in self.lines[-25:])
        return f"{self.name}: lpmav exit {self.rc}, files in {self.dir}\n{tail}"


def run_fly(procs: Procs, d: Path, name: str, obs: Observer, gains: Path, link: str,
            origin: tuple[float, float], *args: str, timeout: float = 240.0,
            during: Callable[[Flight], None] | None = None) -> Flight:
    """Run ``lpmav fly`` to its end (killed after ``timeout`` s), timestamping its output lines;
    ``during(flight)`` is called every 0.1 s while it runs (pilot actions, link cuts)."""
    d.mkdir(parents=True, exist_ok=True)
    argv = [sys.executable, "-m", "lpmav", "fly", str(gains), "--link", link,
            f"--origin={origin[0]:.3f},{origin[1]:.3f}", "--log", str(d / f"{name}.mcap"), *args]
    fl = Flight(name, argv, origin, dir=d)
    out = d / f"{name}.out"
    fl.t0 = time.monotonic()
    p = procs.start(argv, cwd=d, out=out)
    seen = 0
    while True:
        done = p.poll() is not None
        text = out.read_text(encoding="utf-8", errors="replace")
        new = text[seen:]
        cut = new.rfind("\n") + 1 if not done else len(new)
        now = time.monotonic()
        for line in new[:cut].splitlines():
            fl.lines.append((now, line))
        seen += cut
        if done:
            break
        if now - fl.t0 > timeout:
            fl.lines.append((now, f"(test: lpmav killed after {timeout:g} s)"))
            Procs.stop(p)
            continue
        if during is not None:
            during(fl)
        time.sleep(0.1)
    fl.t1 = time.monotonic()
    fl.rc = p.returncode
    fl.out = out.read_text(encoding="utf-8", errors="replace")
    ox, oy = origin
    fl.track = [(t, e - ox, n - oy, -dn) for t, n, e, dn, _, _ in obs.samples
                if fl.t0 <= t <= fl.t1]
    with open(d / f"{name}.observed.csv", "w", encoding="utf-8") as f:
        f.write("t_s,x,y,up\n")  # the autopilot's estimate, mission frame, t from lpmav's start
        f.writelines(f"{t - fl.t0:.3f},{x:.3f},{y:.3f},{up:.3f}\n" for t, x, y, up in fl.track)
    fl.truth = [(t, e - ox, n - oy) for t, n, e in obs.truth_local() if fl.t0 <= t <= fl.t1]
    if fl.truth:
        with open(d / f"{name}.truth.csv", "w", encoding="utf-8") as f:
            f.write("t_s,x,y\n")  # SIH's ground truth, mission frame, t from lpmav's start
            f.writelines(f"{t - fl.t0:.3f},{x:.3f},{y:.3f}\n" for t, x, y in fl.truth)
    fl.beats = [b for b in obs.beats if fl.t0 <= b[0] <= fl.t1]
    with open(d / f"{name}.heartbeats.csv", "w", encoding="utf-8") as f:
        f.write("t_s,mode,armed\n")
        f.writelines(f"{t - fl.t0:.3f},{m},{int(a)}\n" for t, m, a in fl.beats)
    fl.texts = [x for x in obs.texts if fl.t0 <= x[0] <= fl.t1]
    return fl


def origin_for(obs: Observer, start: tuple[float, float]) -> tuple[float, float]:
    """The ``--origin`` that puts the vehicle's current local position at mission ``start``."""
    pos = obs.position()
    assert pos is not None, f"{obs.flavor}: no position estimate"
    return pos[0] - start[0], pos[1] - start[1]


# --- the session: chains of flights, one per SITL instance ----------------------------------

class Flights:
    """Results by flight name; ``get`` waits for one (the chains run in threads)."""

    def __init__(self) -> None:
        self.results: dict[str, Flight | BaseException] = {}
        self.events: dict[str, threading.Event] = {}
        self.chains: dict[str, list[str]] = {}
        self.lock = threading.Lock()

    def event(self, name: str) -> threading.Event:
        with self.lock:
            return self.events.setdefault(name, threading.Event())

    def put(self, name: str, value: Flight | BaseException) -> None:
        self.results[name] = value
        self.event(name).set()

    def fail_rest(self, chain: str, err: BaseException) -> None:
        for name in self.chains[chain]:
            if name not in self.results:
                self.put(name, err)

    def get(self, name: str, timeout: float = 600.0) -> Flight:
        if not self.event(name).wait(timeout):
            pytest.fail(f"flight {name} did not finish within {timeout:g} s")
        r = self.results[name]
        if isinstance(r, BaseException):
            pytest.fail(f"flight {name} could not run: {r!r}")
        return r


@pytest.fixture(scope="session")
def sitl_session(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Procs, Path, Path]]:
    why = sitl_missing()
    if why:
        pytest.skip(why)
    root = tmp_path_factory.mktemp("sitl")
    gains = root / "room.gains.json"
    template = root / "room.world.yaml"
    r = subprocess.run([sys.executable, "-m", "lpmav", "plan", str(ROOM), "-o", str(gains), "-q",
                        "--export-cells", str(template)],
                       cwd=REPO, capture_output=True, text=True, timeout=120, check=False)
    assert r.returncode == 0, r.stderr
    deform_world(template, root / DEFORMED)
    procs = Procs()
    try:
        yield procs, root, gains
    finally:
        procs.kill_all()


Chain = Callable[[Procs, Path, Path, "Flights"], None]


def run_chains(procs: Procs, root: Path, gains: Path,
               chains: dict[str, tuple[list[str], Chain]]) -> Flights:
    """Start every chain (its flight names, its body) in a thread of its own; each body puts its
    flights' results, and a chain that raises fails the flights it had not finished."""
    flights = Flights()
    for chain, (names, fn) in chains.items():
        flights.chains[chain] = names

        def body(chain: str = chain, fn: Chain = fn) -> None:
            try:
                fn(procs, root / chain, gains, flights)
            except BaseException as e:  # noqa: BLE001 -- reported by the tests that wait
                flights.fail_rest(chain, e)
            else:
                flights.fail_rest(chain, RuntimeError(f"chain {chain} ended without a result"))

        threading.Thread(target=body, name=f"chain {chain}", daemon=True).start()
    return flights


#: The deformed room some flights' camera sees (in the session folder).
DEFORMED = "room.pillar-enlarged.yaml"
#: How far the pillar's faces move out in it (m).
PILLAR_GROWTH_M = 0.1


def deform_world(template: Path, out: Path) -> None:
    """The room with its pillar 0.1 m larger on every side: each vertex on the pillar's boundary
    (of the pillar and of every cell) moves out along the faces it lies on; the rest stay."""
    import yaml

    w = yaml.safe_load(template.read_text(encoding="utf-8"))
    pillar = w["map"]["obstacles"][0]
    x0, x1 = min(p[0] for p in pillar), max(p[0] for p in pillar)
    y0, y1 = min(p[1] for p in pillar), max(p[1] for p in pillar)
    g = PILLAR_GROWTH_M

    def move(p: list[float]) -> list[float]:
        x, y = p
        on_x = y0 - 1e-9 <= y <= y1 + 1e-9
        on_y = x0 - 1e-9 <= x <= x1 + 1e-9
        dx = -g if (abs(x - x0) < 1e-9 and on_x) else g if (abs(x - x1) < 1e-9 and on_x) else 0
        dy = -g if (abs(y - y0) < 1e-9 and on_y) else g if (abs(y - y1) < 1e-9 and on_y) else 0
        return [x + dx, y + dy]

    w["map"]["obstacles"] = [[move(p) for p in o] for o in w["map"]["obstacles"]]
    w["map"]["cells"] = [[move(p) for p in c] for c in w["map"]["cells"]]
    w["name"] = f"{w['name']}.pillar-enlarged"
    out.write_text(yaml.safe_dump(w, sort_keys=False), encoding="utf-8")


# --- judging --------------------------------------------------------------------------------

def clearance_fn(mission: Path) -> Callable[[float, float], float]:
    """Signed distance (m) from a mission-frame point to the nearest wall: negative outside the
    free space (outside the boundary or inside an obstacle)."""
    import yaml
    from shapely.geometry import Point, Polygon

    m = yaml.safe_load(mission.read_text(encoding="utf-8"))["map"]
    free = Polygon(m["boundary"], [o for o in m.get("obstacles", [])])

    def f(x: float, y: float) -> float:
        p = Point(x, y)
        d = float(free.exterior.distance(p))
        for ring in free.interiors:
            d = min(d, ring.distance(p))
        return d if free.contains(p) else -d
    return f


def airborne(fl: Flight, min_up: float = 0.5) -> list[tuple[float, float, float, float]]:
    """The track while the autopilot reported itself armed (its heartbeats) and above
    ``min_up`` (PX4's estimate wanders, also in height, while its estimator converges)."""
    times = [t for t, _, _ in fl.beats]
    out = []
    for s in fl.track:
        i = bisect.bisect_right(times, s[0]) - 1
        if i >= 0 and fl.beats[i][2] and s[3] > min_up:
            out.append(s)
    return out


def arrival(fl: Flight, goal: tuple[float, float]) -> dict[str, float]:
    """Where the flight ends: the median distance to the goal while the vehicle is held there,
    from lpmav's "goal reached" until it has descended below half the mission altitude
    (``held_m``; issue 15: "flights end with the vehicle held within ..."); the median over the
    1 s before "goal reached" (``before_m``, what lpmav's own tolerance judged); the time from
    first within 1 m to "goal reached", and the whole flight's time."""
    t_goal = fl.line_time("goal reached")
    assert t_goal is not None, fl.describe()
    before = sorted(math.hypot(x - goal[0], y - goal[1]) for t, x, y, _ in fl.track
                    if t_goal - 1.0 <= t <= t_goal)
    assert before, f"{fl.name}: no position samples before goal reached"
    top = max(up for _, _, _, up in fl.track)
    after = []
    for t, x, y, up in fl.track:
        if t < t_goal:
            continue
        if up < 0.5 * top:
            break
        after.append(math.hypot(x - goal[0], y - goal[1]))
    assert after, f"{fl.name}: no position samples after goal reached"
    t_end = next((t for t, _, _, up in fl.track if t >= t_goal and up < 0.5 * top), fl.t1)
    truth = sorted(math.hypot(x - goal[0], y - goal[1]) for t, x, y in fl.truth
                   if t_goal <= t <= t_end)  # PX4 SIH's ground truth, the same stretch
    after.sort()
    first_1m = next((t for t, x, y, _ in airborne(fl)
                     if math.hypot(x - goal[0], y - goal[1]) < 1.0), None)
    assert first_1m is not None, fl.describe()
    return {"held_m": after[len(after) // 2], "held_max_m": after[-1],
            "held_truth_m": truth[len(truth) // 2] if truth else math.nan,
            "before_m": before[len(before) // 2],
            "within_1m_to_goal_s": t_goal - first_1m, "goal_s": t_goal - fl.t0,
            "flight_s": fl.t1 - fl.t0}


def setpoint_rate(fl: Flight) -> float | None:
    """lpmav's own count of ticks and rate from its ``loop:`` line (ticks / seconds flown)."""
    import re
    m = re.search(r"loop: (\d+) ticks at ([\d.]+) Hz", fl.out)
    return float(m.group(2)) if m else None


def record(root: Path, line: str) -> None:
    """Append a measured figure to the session's ``figures.txt`` (and print it: ``pytest -s``)."""
    with open(root / "figures.txt", "a", encoding="utf-8") as f:
        f.write(line + "\n")
    print(line)
