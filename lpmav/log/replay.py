"""``lpmav replay``: read a flight or simulation log, summarise it, re-check it, plot it, export it.

Pure functions returning values; the only I/O is ``read`` (the log), ``write_csv`` and ``plot``.
The log is read by a linear scan of its records (no summary, no index), so a file whose recorder
was killed reads up to its last complete chunk, and is reported as truncated.

``check`` re-runs ``lpmav.onboard.control.Controller`` from the gain table stored in the log, with the
controller parameters stored in its metadata, on the recorded inputs of every step, in order, and
compares every field of the recorded command: the loop is deterministic, so they must be equal.
"""
from __future__ import annotations

import bisect
import csv
import io
import itertools
import json
import math
import os
import struct
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from . import recorder as L
from ..onboard.control import Command, Controller, ControllerConfig
from ..errors import GainsError, LogError
from ..gains import GainTable, from_dict
from ..polygon import Point
from ..onboard.monitor import MIN_TICKS

Progress = Callable[[int, int], None]
Fix = tuple[float, float]
Vec3 = tuple[float, float, float]

_NS = 1e-9


# --- values -----------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class ControlRecord:
    """One recorded ``Controller.step``: its inputs (in the order given), command, setpoint."""

    t_ns: int
    run: int
    step: int
    reset: bool
    fixes: tuple[tuple[int, Fix], ...]
    velocity: Fix | None
    command: Command
    sent: Vec3 | None  # (v_north, v_east, v_down) m/s
    target: Vec3 | None = None  # final approach: the position target (p_north, p_east, p_down) m


@dataclass(frozen=True, slots=True)
class StateRecord:
    """Vehicle state, mission frame: ENU m and m/s; roll, pitch, yaw rad (NaN if unknown)."""

    t_ns: int
    run: int
    position: Vec3
    velocity: Vec3
    attitude: Vec3
    mode: str
    armed: bool


@dataclass(frozen=True, slots=True)
class FixesRecord:
    """Fixes as received: (landmark id, d_east, d_north, age_s)."""

    t_ns: int
    run: int
    fixes: tuple[tuple[int, float, float, float], ...]


@dataclass(frozen=True, slots=True)
class EventRecord:
    """An event (mode, cell, status, armed, failsafe, statustext, outcome, end, ...)."""

    t_ns: int
    run: int
    kind: str
    level: str
    text: str


@dataclass(frozen=True, slots=True)
class FlightLog:
    """Everything ``replay`` uses from one log. Records are in file (= time) order."""

    source: str
    metadata: tuple[tuple[str, str], ...]
    end_metadata: tuple[tuple[str, str], ...]
    table: GainTable | None
    gains_json: bytes | None
    mission_yaml: bytes | None
    world_cells: tuple[tuple[Point, ...], ...] | None
    world_goal: Point | None
    controls: tuple[ControlRecord, ...]
    states: tuple[StateRecord, ...]
    fixes: tuple[FixesRecord, ...]
    events: tuple[EventRecord, ...]
    setpoint_frames: tuple[int, ...]  # times of SET_POSITION_TARGET_LOCAL_NED frames sent
    counts: tuple[tuple[str, int], ...]
    truncated: bool
    problem: str | None  # why the scan stopped before the end of a finished file
    size_bytes: int
    #: the certificate monitor's checks: (t_ns, cell, residual m, margin + noise allowance m or None)
    monitor: tuple[tuple[int, int, float, float | None], ...] = ()

    def meta(self, key: str, default: str | None = None) -> str | None:
        """A value of the ``lpmav`` metadata."""
        return dict(self.metadata).get(key, default)

    @property
    def kind(self) -> str:
        """``fly`` or ``sim``."""
        return self.meta("kind") or "fly"


# --- reading ----------------------------------------------------------------------------------

class _Collector:
    """Accumulates a scan; decodes the messages replay uses and counts the others."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.attachments: dict[str, bytes] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[str, int] = {}
        self.controls: list[ControlRecord] = []
        self.states: list[StateRecord] = []
        self.fixes: list[FixesRecord] = []
        self.events: list[EventRecord] = []
        self.setpoint_frames: list[int] = []
        self.monitor: list[tuple[int, int, float, float | None]] = []
        self.footer = False

    def add(self, record: object) -> None:
        if isinstance(record, Message):
            self.message(record)
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Attachment):
            self.attachments[record.name] = record.data
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Footer):
            self.footer = True

    def message(self, m: Message) -> None:
        channel = self.channels.get(m.channel_id)
        if channel is None:
            raise LogError(self.source, f"message on unknown channel {m.channel_id}")
        topic = channel.topic
        n = self.counts.get(topic, 0)
        self.counts[topic] = n + 1
        decode = _DECODERS.get(topic)
        if decode is None:
            return
        try:
            decode(self, m.log_time, json.loads(m.data))
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise LogError(self.source, f"{topic} message {n}: not a valid lpmav record "
                           f"({type(e).__name__}: {e})") from None


def _f(x: Any) -> float:
    return math.nan if x is None else float(x)


def _pair(x: Sequence[Any] | None) -> Fix | None:
    return None if x is None else (float(x[0]), float(x[1]))


def _control(c: _Collector, t: int, d: dict[str, Any]) -> None:
    cmd = d["command"]
    velocity, u = _pair(cmd["velocity"]), _pair(cmd["u"])
    assert velocity is not None and u is not None
    exit_m = cmd["exit_distance_m"]
    command = Command(velocity=velocity, accel=_pair(cmd["accel"]), cell=cmd["cell"],
                      status=cmd["status"], u=u,
                      exit_distance_m=None if exit_m is None else float(exit_m))
    inputs, sent = d["inputs"], d["sent"]
    c.controls.append(ControlRecord(
        t_ns=t, run=int(d["run"]), step=int(d["step"]), reset=bool(d["reset"]),
        fixes=tuple((int(k), (float(v[0]), float(v[1]))) for k, v in inputs["fixes"].items()),
        velocity=_pair(inputs["velocity"]), command=command,
        sent=None if sent is None else (float(sent["v_north"]), float(sent["v_east"]),
                                        float(sent["v_down"])),
        target=None if sent is None or "p_north" not in sent else (
            float(sent["p_north"]), float(sent["p_east"]), float(sent["p_down"]))))


def _state(c: _Collector, t: int, d: dict[str, Any]) -> None:
    p, v, a = d["position"], d["velocity"], d["attitude"]
    c.states.append(StateRecord(
        t_ns=t, run=int(d["run"]), position=(_f(p["east"]), _f(p["north"]), _f(p["up"])),
        velocity=(_f(v["east"]), _f(v["north"]), _f(v["up"])),
        attitude=(_f(a["roll"]), _f(a["pitch"]), _f(a["yaw"])), mode=str(d["mode"]),
        armed=bool(d["armed"])))


def _fixes(c: _Collector, t: int, d: dict[str, Any]) -> None:
    c.fixes.append(FixesRecord(t_ns=t, run=int(d["run"]), fixes=tuple(
        (int(f["id"]), float(f["d_east"]), float(f["d_north"]), float(f["age_s"]))
        for f in d["fixes"])))


#: SET_POSITION_TARGET_LOCAL_NED, the setpoint on the wire.
SETPOINT_MSGID = 84


def _mavlink_out(c: _Collector, t: int, d: dict[str, Any]) -> None:
    if d["msgid"] == SETPOINT_MSGID:
        c.setpoint_frames.append(t)


def _event(c: _Collector, t: int, d: dict[str, Any]) -> None:
    c.events.append(EventRecord(t_ns=t, run=int(d["run"]), kind=str(d["kind"]),
                                level=str(d["level"]), text=str(d["text"])))


def _monitor(c: _Collector, t: int, d: dict[str, Any]) -> None:
    if int(d.get("ticks", MIN_TICKS)) < MIN_TICKS:
        return  # the monitor's window was not full yet: it judged nothing
    margin = d["margin_m"]  # the threshold: the margin plus the fix-noise allowance (if logged)
    c.monitor.append((t, int(d["cell"]), float(d["residual_m"]),
                      None if margin is None else float(margin) + float(d.get("noise_m", 0.0))))


_DECODERS: dict[str, Callable[[_Collector, int, dict[str, Any]], None]] = {
    L.TOPIC_CONTROL: _control, L.TOPIC_STATE: _state, L.TOPIC_FIXES: _fixes,
    L.TOPIC_EVENTS: _event, L.TOPIC_MAVLINK_OUT: _mavlink_out, L.TOPIC_MONITOR: _monitor}


def read(path: str | Path, *, progress: Progress | None = None) -> FlightLog:
    """Read a log made by ``lpmav.log.recorder.Recorder``. Raises LogError if it is not one.

    ``progress(bytes_read, total_bytes)`` is called as the scan goes.
    """
    path = Path(path)
    collector = _Collector(path.name)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            problem = _scan(f, size, collector, progress)
    except OSError as e:
        raise LogError(path.name, e.strerror or str(e)) from None
    return _flight(collector, problem, size)


def _scan(f: io.BufferedReader, size: int, c: _Collector,
          progress: Progress | None) -> str | None:
    """Feed every readable record to ``c``; the reason reading stopped early, if it did."""
    records: Iterator[object] = StreamReader(f, validate_crcs=True,
                                             record_size_limit=1 << 30).records
    k = 0
    try:
        for record in records:
            c.add(record)
            k += 1
            if progress is not None and k % 2048 == 0:
                progress(f.tell(), size)
    except McapError as e:
        if k == 0:
            raise LogError(c.source, f"not an MCAP file ({e})") from None
        return _why(e, f, size)
    except (struct.error, ValueError, EOFError) as e:  # a record cut short, a partial chunk
        if k == 0:
            raise LogError(c.source, "not an MCAP file (too short)") from None
        return _why(e, f, size)
    except Exception as e:  # decompressors raise their own types on a cut chunk
        if k == 0 or type(e).__module__.split(".")[0] not in ("zstandard", "lz4", "_lz4"):
            raise
        return _why(e, f, size)
    finally:
        if progress is not None:
            progress(size, size)
    return None


def _why(e: Exception, f: io.BufferedReader, size: int) -> str:
    if f.tell() >= size:
        return "the file ends before its summary and footer"
    return f"unreadable record before byte {f.tell()} of {size} ({type(e).__name__}: {e})"


def _flight(c: _Collector, problem: str | None, size: int) -> FlightLog:
    meta = c.metadata.get("lpmav")
    if meta is None:
        raise LogError(c.source, "cut short before its first records: nothing was recorded"
                       if problem is not None else "not an lpmav log: no 'lpmav' metadata record")
    if meta.get("format") != L.FORMAT:
        raise LogError(c.source, f"log format {meta.get('format')!r} is not supported (this "
                       f"lpmav reads format {L.FORMAT})")
    gains_json = c.attachments.get("gains.json")
    table = None
    if gains_json is not None:
        try:
            table = from_dict(json.loads(gains_json), source=f"{c.source}:gains.json")
        except (ValueError, GainsError) as e:
            raise LogError(c.source, f"the stored gain table is unreadable: {e}") from None
    world_cells, world_goal = _world(c)
    return FlightLog(
        source=c.source, metadata=tuple(sorted(meta.items())),
        end_metadata=tuple(sorted(c.metadata.get("lpmav.end", {}).items())), table=table,
        gains_json=gains_json, mission_yaml=c.attachments.get("mission.yaml"),
        world_cells=world_cells, world_goal=world_goal, controls=tuple(c.controls),
        states=tuple(c.states), fixes=tuple(c.fixes), events=tuple(c.events),
        setpoint_frames=tuple(c.setpoint_frames), counts=tuple(sorted(c.counts.items())), truncated=not c.footer, problem=problem,
        size_bytes=size, monitor=tuple(c.monitor))


def _world(c: _Collector) -> tuple[tuple[tuple[Point, ...], ...] | None, Point | None]:
    raw = c.attachments.get("world.json")
    if raw is None:
        return None, None
    try:
        w = json.loads(raw)
        cells = tuple(tuple((float(p[0]), float(p[1])) for p in cell) for cell in w["cells"])
        goal = w.get("goal")
        return cells, (float(goal[0]), float(goal[1])) if goal is not None else None
    except (ValueError, KeyError, TypeError, IndexError) as e:
        raise LogError(c.source, f"world.json: unreadable ({e})") from None


# --- summary ----------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class CellVisit:
    """A stretch of steps in one cell (None: lost), from ``start_s`` for ``duration_s``."""

    cell: int | None
    start_s: float
    duration_s: float


@dataclass(frozen=True, slots=True)
class Dropout:
    """A landmark the current cell needs, unheard from ``start_s`` for ``duration_s``."""

    landmark: int
    cell: int
    start_s: float
    duration_s: float


@dataclass(frozen=True, slots=True)
class RunSummary:
    """One run (a flight, or one start of a simulation). Times in s from the run's start."""

    run: int
    start: Point | None
    duration_s: float
    distance_m: float
    cells: tuple[CellVisit, ...]
    min_clearance_m: float | None  # negative: outside the free space
    min_clearance_at_s: float | None
    steps: int
    setpoints: int
    setpoint_rate_hz: float | None
    worst_setpoint_gap_s: float | None
    worst_gap_at_s: float | None
    wire_setpoints: int  # SET_POSITION_TARGET_LOCAL_NED frames sent (flights)
    wire_worst_gap_s: float | None
    wire_gap_at_s: float | None
    dropouts: tuple[Dropout, ...]
    stale_steps: int
    stale_stretches: int
    lost_steps: int
    failsafes: tuple[tuple[float, str], ...]
    outcome: str | None


@dataclass(frozen=True, slots=True)
class Summary:
    """What ``lpmav replay`` prints."""

    source: str
    kind: str
    mission: str
    metadata: tuple[tuple[str, str], ...]
    runs: tuple[RunSummary, ...]
    outcome: str | None
    truncated: bool
    problem: str | None
    counts: tuple[tuple[str, int], ...]
    duration_s: float
    clearance_m: float | None
    monitor: str | None = None  # the certificate monitor's line (flights with landmark fixes)


def summarize(flight: FlightLog, *, dropout_s: float | None = None) -> Summary:
    """Summarise every run of a log.

    ``dropout_s``: a needed landmark unheard longer than this is a dropout (default: the
    ``fix_timeout_s`` metadata, else max(0.5 s, 3 periods)).
    """
    period = controller_config(flight).period_s
    if dropout_s is None:
        dropout_s = float(flight.meta("fix_timeout_s") or max(0.5, 3 * period))
    groups = by_run(flight)
    free = _free_space(flight)
    needed = _needed(flight.table)
    wire = flight.setpoint_frames if flight.kind == "fly" else ()
    runs = tuple(_run_summary(r, *groups[r], free, needed, dropout_s, wire if r == 0 else ())
                 for r in sorted(groups))
    times = timestamps(flight.controls, flight.states, flight.events)
    end = [e for e in flight.events if e.kind == "end"]
    return Summary(
        source=flight.source, kind=flight.kind,
        mission=flight.table.mission if flight.table else flight.meta("mission") or "?",
        metadata=flight.metadata, runs=runs, outcome=end[-1].text if end else None,
        truncated=flight.truncated, problem=flight.problem, counts=flight.counts,
        duration_s=(max(times) - min(times)) * _NS if times else 0.0,
        clearance_m=flight.table.params.clearance if flight.table else None,
        monitor=monitor_line(flight.monitor))


def monitor_line(checks: Sequence[tuple[int, int, float, float | None]]) -> str | None:
    """What the certificate monitor saw: the cells whose landmarks were farther from the table's
    layout than their certified margin, and the worst residual (None: no checks recorded)."""
    if not checks:
        return None
    over: dict[int, float] = {}
    for _, cell, residual, margin in checks:
        if margin is not None and residual > margin:
            over[cell] = max(over.get(cell, 0.0), residual)
    worst = max(checks, key=lambda c: c[2])
    head = (f"certificate monitor: {len(checks)} checks, worst residual {worst[2]:.3f} m in cell "
            f"{worst[1]} (margin + noise allowance {_s(worst[3], ' m', '.3f')})")
    if not over:
        return head + "; within every cell's margin"
    return head + "; beyond the margin in " + ", ".join(
        f"cell {c} ({r:.2f} m)" for c, r in sorted(over.items()))


_Group = tuple[list[ControlRecord], list[StateRecord], list[FixesRecord], list[EventRecord]]


def by_run(flight: FlightLog) -> dict[int, _Group]:
    groups: dict[int, _Group] = {}

    def group(run: int) -> _Group:
        return groups.setdefault(run, ([], [], [], []))

    for c in flight.controls:
        group(c.run)[0].append(c)
    for s in flight.states:
        group(s.run)[1].append(s)
    for f in flight.fixes:
        group(f.run)[2].append(f)
    for e in flight.events:
        if e.kind != "end" or not groups:
            group(e.run)[3].append(e)
        else:  # the log's end event belongs to the last run
            groups[max(groups)][3].append(e)
    return groups


def timestamps(*groups: Sequence[ControlRecord] | Sequence[StateRecord] | Sequence[EventRecord]
           ) -> list[int]:
    return [x.t_ns for g in groups for x in g]


def _free_space(flight: FlightLog) -> Any:
    """The free space (shapely): union of the world's cells if recorded, else the table's."""
    from ..freespace import cells_union  # shapely: only when measuring (lpmav.log's rule)

    cells = flight.world_cells or (tuple(c.vertices for c in flight.table.cells)
                                   if flight.table else ())
    return cells_union(cells) if cells else None


def _needed(table: GainTable | None) -> dict[int, frozenset[int]]:
    """Landmarks each cell's law reads (its vertices and its K1 columns)."""
    if table is None:
        return {}
    index = {p: i for i, p in enumerate(table.landmarks)}
    return {c.id: frozenset(c.landmark_ids) | {index[v] for v in c.vertices if v in index}
            for c in table.cells}


def _run_summary(run: int, controls: list[ControlRecord], states: list[StateRecord],
                 fixes: list[FixesRecord], events: list[EventRecord], free: Any,
                 needed: dict[int, frozenset[int]], dropout_s: float,
                 wire: Sequence[int]) -> RunSummary:
    times = timestamps(controls, states, events)
    t0 = min(times) if times else 0
    clear, clear_at = _clearance(states, free, t0)
    rate, gap, gap_at, n_sent = _setpoints([c.t_ns for c in controls if c.sent is not None], t0)
    _, wire_gap, wire_at, n_wire = _setpoints(wire, t0)
    stale = [c.command.status == "stale" for c in controls]
    outcome = [e.text for e in events if e.kind == "outcome"] or \
        [e.text for e in events if e.kind == "end"]
    return RunSummary(
        run=run, start=(states[0].position[0], states[0].position[1]) if states else None,
        duration_s=(max(times) - t0) * _NS if times else 0.0,
        distance_m=_distance(states), cells=_visits(controls, t0),
        min_clearance_m=clear, min_clearance_at_s=clear_at, steps=len(controls),
        setpoints=n_sent, setpoint_rate_hz=rate, worst_setpoint_gap_s=gap, worst_gap_at_s=gap_at,
        wire_setpoints=n_wire, wire_worst_gap_s=wire_gap, wire_gap_at_s=wire_at,
        dropouts=_dropouts(controls, fixes, needed, dropout_s, t0), stale_steps=sum(stale),
        stale_stretches=sum(1 for k, s in enumerate(stale) if s and (k == 0 or not stale[k - 1])),
        lost_steps=sum(c.command.status == "lost" for c in controls),
        failsafes=tuple(((e.t_ns - t0) * _NS, e.text) for e in events if e.kind == "failsafe"),
        outcome=outcome[-1] if outcome else None)


def _distance(states: Sequence[StateRecord]) -> float:
    """Horizontal path length (m), skipping unknown positions."""
    pts = [s.position[:2] for s in states if math.isfinite(s.position[0] + s.position[1])]
    return sum(math.dist(a, b) for a, b in itertools.pairwise(pts))


def _clearance(states: Sequence[StateRecord], free: Any,
               t0: int) -> tuple[float | None, float | None]:
    """Least distance (m) from the recorded positions to the walls; negative outside."""
    pts = [(s.position[0], s.position[1], s.t_ns) for s in states
           if math.isfinite(s.position[0] + s.position[1])]
    if free is None or not pts:
        return None, None
    import numpy as np
    import shapely

    xy = np.array([(p[0], p[1]) for p in pts])
    d = shapely.distance(free.boundary, shapely.points(xy))
    d = np.where(shapely.contains_xy(free, xy[:, 0], xy[:, 1]), d, -d)
    k = int(np.argmin(d))
    return float(d[k]), (pts[k][2] - t0) * _NS


def _setpoints(t: Sequence[int],
               t0: int) -> tuple[float | None, float | None, float | None, int]:
    """(rate Hz, worst gap s, when it began, count) of setpoints sent at times ``t`` (ns)."""
    if len(t) < 2:
        return None, None, None, len(t)
    gaps = [b - a for a, b in itertools.pairwise(t)]
    k = max(range(len(gaps)), key=gaps.__getitem__)
    return ((len(t) - 1) / ((t[-1] - t[0]) * _NS) if t[-1] > t[0] else None,
            gaps[k] * _NS, (t[k] - t0) * _NS, len(t))


def _visits(controls: Sequence[ControlRecord], t0: int) -> tuple[CellVisit, ...]:
    out: list[CellVisit] = []
    start: int | None = None
    cell: int | None = None
    for c in controls:
        if start is None or c.command.cell != cell:
            if start is not None:
                out.append(CellVisit(cell, (start - t0) * _NS, (c.t_ns - start) * _NS))
            start, cell = c.t_ns, c.command.cell
    if start is not None:
        out.append(CellVisit(cell, (start - t0) * _NS, (controls[-1].t_ns - start) * _NS))
    return tuple(out)


def _dropouts(controls: Sequence[ControlRecord], fixes: Sequence[FixesRecord],
              needed: dict[int, frozenset[int]], dropout_s: float, t0: int) -> tuple[Dropout, ...]:
    """Gaps longer than ``dropout_s`` in a landmark's fixes while the current cell needed it.

    Fixes as received when recorded (flights), else the controller's inputs (simulations).
    """
    heard: dict[int, set[int]] = {}
    for f in fixes:
        for lid, _, _, age_s in f.fixes:  # a fix re-recorded with its age is not heard again
            heard.setdefault(lid, set()).add(f.t_ns - round(age_s * 1e9))
    if not fixes:
        for c in controls:
            for lid, _ in c.fixes:
                heard.setdefault(lid, set()).add(c.t_ns)
    t_ctl = [c.t_ns for c in controls]
    limit = int(dropout_s * 1e9)
    out = []
    for lid, when in heard.items():
        for a, b in itertools.pairwise(sorted(when)):
            if b - a <= limit or not t_ctl:
                continue
            k = bisect.bisect_right(t_ctl, a + limit) - 1
            cell = controls[k].command.cell if k >= 0 else None
            if cell is not None and lid in needed.get(cell, ()):
                out.append(Dropout(lid, cell, (a - t0) * _NS, (b - a) * _NS))
    return tuple(sorted(out, key=lambda d: (d.start_s, d.landmark)))


# --- check ------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Mismatch:
    """A command field that differs: recorded vs re-computed."""

    run: int
    step: int
    t_s: float
    field: str
    recorded: object
    replayed: object
    difference: float  # largest absolute difference of the field's numbers; inf if not numeric


@dataclass(frozen=True, slots=True)
class CheckResult:
    """``replay --check``: how many steps were re-run and where they differ."""

    steps: int
    differing_steps: int
    first: Mismatch | None
    largest: Mismatch | None

    @property
    def ok(self) -> bool:
        """Identical commands on at least one step."""
        return self.steps > 0 and self.differing_steps == 0

    @property
    def largest_difference(self) -> float:
        """Largest absolute difference over every compared number (0.0 when identical)."""
        return self.largest.difference if self.largest is not None else 0.0


def controller_config(flight: FlightLog) -> ControllerConfig:
    """The settings of the Controller that flew (its ``config``, recorded in the metadata); a
    log from before a setting existed has no key for it: the setting's default, as then."""
    try:
        return ControllerConfig.from_metadata(flight.meta)
    except ValueError as e:
        raise LogError(flight.source, f"metadata lpmav: bad controller settings: {e}") from None


_FIELDS = ("cell", "status", "velocity", "accel", "u", "exit_distance_m")


def check(flight: FlightLog) -> CheckResult:
    """Re-run the controller on every recorded step and compare. Raises LogError if impossible."""
    table = flight.table
    if table is None:
        raise LogError(flight.source, "no gain table stored in the log (gains.json): cannot check")
    config = controller_config(flight)
    controllers: dict[int, Controller] = {}
    first_t: dict[int, int] = {}
    steps = differing = 0
    first = largest = None
    for rec in flight.controls:
        ctl = controllers.get(rec.run)
        if ctl is None:
            ctl = controllers[rec.run] = Controller(table, config=config)
            first_t[rec.run] = rec.t_ns
        if rec.reset:
            ctl.reset()
        try:
            replayed = ctl.step(dict(rec.fixes), rec.velocity)
        except (ValueError, KeyError, IndexError) as e:
            raise LogError(flight.source, f"run {rec.run} step {rec.step}: the controller "
                           f"rejects the recorded inputs: {e}") from None
        steps += 1
        found = _compare(rec, replayed, (rec.t_ns - first_t[rec.run]) * _NS)
        if found:
            differing += 1
            first = first or found[0]
            worst = max(found, key=lambda m: m.difference)
            if largest is None or worst.difference > largest.difference:
                largest = worst
    return CheckResult(steps=steps, differing_steps=differing, first=first, largest=largest)


def _compare(rec: ControlRecord, replayed: Command, t_s: float) -> list[Mismatch]:
    out = []
    for name in _FIELDS:
        a, b = getattr(rec.command, name), getattr(replayed, name)
        if a != b:
            out.append(Mismatch(rec.run, rec.step, t_s, name, a, b, _difference(name, a, b)))
    return out


def _difference(name: str, a: object, b: object) -> float:
    """Largest absolute difference of a numeric field; inf for cell, status, or None vs value."""
    if name == "exit_distance_m" and isinstance(a, float) and isinstance(b, float):
        return abs(a - b)
    if isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b) and \
            name in ("velocity", "accel", "u"):
        return max(abs(float(x) - float(y)) for x, y in zip(a, b))
    return math.inf


# --- CSV --------------------------------------------------------------------------------------

#: Columns of ``--csv``: units in the names (``_m``, ``_m_s``, ``_m_s2``, ``_deg``, ``_s``), east
#: before north everywhere. ``u_*`` is the law's raw output: m/s for order 1 (``CSV_COLUMNS``),
#: m/s^2 for order 2 (``CSV_COLUMNS_ORDER2``).
CSV_COLUMNS = (
    "run", "step", "t_s", "cell", "status", "u_east_m_s", "u_north_m_s", "cmd_v_east_m_s",
    "cmd_v_north_m_s", "cmd_a_east_m_s2", "cmd_a_north_m_s2", "exit_distance_m",
    "sent_v_east_m_s", "sent_v_north_m_s", "sent_v_up_m_s", "target_east_m", "target_north_m",
    "target_up_m", "fixes", "state_t_s", "east_m",
    "north_m", "up_m", "v_east_m_s", "v_north_m_s", "v_up_m_s", "roll_deg", "pitch_deg",
    "heading_deg", "mode", "armed")
CSV_COLUMNS_ORDER2 = ("run", "step", "t_s", "cell", "status", "u_east_m_s2", "u_north_m_s2",
                      *CSV_COLUMNS[7:])


def csv_columns(flight: FlightLog) -> tuple[str, ...]:
    """The header of ``flight``'s CSV (the unit of ``u`` follows the table's order)."""
    return CSV_COLUMNS_ORDER2 if flight.table is not None and flight.table.order == 2 \
        else CSV_COLUMNS


def _g(x: float | None) -> str:
    """A number as ``%.6g``; empty for an unknown one (None or NaN telemetry).

    >>> _g(0.8500000000000001), _g(-1.25e-7), _g(math.nan), _g(None)
    ('0.85', '-1.25e-07', '', '')
    """
    return "" if x is None or math.isnan(x) else f"{x:.6g}"


def _attitude_deg(flu: Vec3) -> tuple[str, str, str]:
    """The log's FLU attitude (rad; yaw counter-clockwise from mission east) as roll and pitch in
    MAVLink's sense (right wing down, nose up positive) and heading (clockwise from mission
    north, as the mock's truth.csv ``yaw_deg``), degrees."""
    roll, pitch, yaw = flu
    heading = None if math.isnan(yaw) else (90.0 - math.degrees(yaw) + 180.0) % 360.0 - 180.0
    return _g(math.degrees(roll)), _g(-math.degrees(pitch)), _g(heading)


def csv_rows(flight: FlightLog) -> Iterator[tuple[object, ...]]:
    """One row per control step, with the latest state of its run (columns: ``csv_columns``)."""
    latest: dict[int, StateRecord] = {}
    states = iter(flight.states)
    pending = next(states, None)
    first = {run: min(timestamps(g[0], g[1], g[3])) for run, g in by_run(flight).items()}
    for c in flight.controls:
        while pending is not None and pending.t_ns <= c.t_ns:
            latest[pending.run] = pending
            pending = next(states, None)
        t0 = first[c.run]
        cmd, s = c.command, latest.get(c.run)
        state: tuple[object, ...] = (
            (_g((s.t_ns - t0) * _NS), *map(_g, s.position), *map(_g, s.velocity),
             *_attitude_deg(s.attitude), s.mode, int(s.armed)) if s is not None else ("",) * 12)
        # the setpoint as sent: the vehicle's local frame (NED on the wire), here east, north, up
        sent = (_g(c.sent[1]), _g(c.sent[0]), _g(-c.sent[2])) if c.sent else ("", "", "")
        target = ((_g(c.target[1]), _g(c.target[0]), _g(-c.target[2])) if c.target
                  else ("", "", ""))
        yield (c.run, c.step, _g((c.t_ns - t0) * _NS), "" if cmd.cell is None else cmd.cell,
               cmd.status, *map(_g, cmd.u), *map(_g, cmd.velocity),
               *(map(_g, cmd.accel) if cmd.accel else ("", "")), _g(cmd.exit_distance_m),
               *sent, *target, len(c.fixes), *state)


def write_csv(flight: FlightLog, path: str | Path) -> int:
    """Write ``csv_rows`` with a header; returns the number of rows. Raises LogError."""
    path = Path(path)
    try:
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(csv_columns(flight))
            n = 0
            for row in csv_rows(flight):
                w.writerow(row)
                n += 1
    except OSError as e:
        raise LogError(str(path), e.strerror or str(e)) from None
    return n


# --- text -------------------------------------------------------------------------------------

def _s(x: float | None, unit: str = " s", fmt: str = ".1f") -> str:
    return "?" if x is None else f"{x:{fmt}}{unit}"


def format_summary(summary: Summary) -> str:
    """The summary as the lines ``lpmav replay`` prints."""
    meta = dict(summary.metadata)
    head = (f"{summary.source}: {summary.kind} log of {summary.mission!r}, lpmav "
            f"{meta.get('lpmav_version', '?')}, started {meta.get('start_time', '?')}")
    if summary.kind == "fly" and "link" in meta:
        head += f"; {meta.get('autopilot', 'autopilot unknown')} over {meta['link']}"
    lines = [head]
    if summary.truncated:
        lines.append(f"TRUNCATED: the log was not closed (the recorder was killed or crashed): "
                     f"{summary.problem or 'no footer'}; read {summary.duration_s:.1f} s")
    else:
        lines.append(f"ended: {summary.outcome or '?'}")
    if summary.kind == "sim":
        lines += _sim_lines(summary)
    else:
        for r in summary.runs:
            lines += _run_lines(r, summary.clearance_m)
    if summary.monitor is not None:
        lines.append(summary.monitor)
    counts = dict(summary.counts)
    lines.append("messages: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    return "\n".join(lines)


def _run_lines(r: RunSummary, clearance: float | None) -> list[str]:
    cl = "" if clearance is None else f" (mission clearance {clearance:g} m)"
    out = [f"duration {r.duration_s:.1f} s, distance flown {r.distance_m:.2f} m, "
           f"min wall clearance {_s(r.min_clearance_m, ' m', '.3f')}{cl}"
           + (f" at {r.min_clearance_at_s:.1f} s" if r.min_clearance_at_s is not None else ""),
           f"setpoints: {r.setpoints} of {r.steps} steps"
           + (f" at {r.setpoint_rate_hz:.1f} Hz, worst gap {r.worst_setpoint_gap_s:.3f} s at "
              f"{r.worst_gap_at_s:.1f} s" if r.setpoint_rate_hz and r.worst_setpoint_gap_s
              is not None and r.worst_gap_at_s is not None else ""),
           *([(f"setpoint frames on the wire: {r.wire_setpoints}, worst gap "
               f"{r.wire_worst_gap_s:.3f} s at {r.wire_gap_at_s:.1f} s")]
             if r.wire_worst_gap_s is not None and r.wire_gap_at_s is not None else []),
           "cells: " + (" -> ".join(f"{'lost' if v.cell is None else v.cell} ({v.duration_s:.1f} s)"
                                    for v in r.cells) or "none")]
    drops = "; ".join(f"landmark {d.landmark} in cell {d.cell} for {d.duration_s:.2f} s at "
                      f"{d.start_s:.1f} s" for d in r.dropouts[:8])
    more = f"; ... {len(r.dropouts) - 8} more" if len(r.dropouts) > 8 else ""
    out.append(f"fix dropouts: {len(r.dropouts)}" + (f" ({drops}{more})" if drops else "")
               + f"; stale steps {r.stale_steps} in {r.stale_stretches} stretch(es), "
               f"lost steps {r.lost_steps}")
    out.append("failsafes: " + ("; ".join(f"{t:.1f} s {text}" for t, text in r.failsafes)
                                or "none"))
    return out


def _sim_lines(summary: Summary) -> list[str]:
    runs = summary.runs
    ok = [r for r in runs if r.outcome in ("goal", "lap")]
    clear = [r.min_clearance_m for r in runs if r.min_clearance_m is not None]
    lines = [f"{len(runs)} runs, {len(ok)} reached the goal or finished the lap"
             + (f", min wall clearance {min(clear):.3f} m" if clear else "")]
    for r in runs:
        start = f"[{r.start[0]:.2f}, {r.start[1]:.2f}]" if r.start else "?"
        cells = "-".join("lost" if v.cell is None else str(v.cell) for v in r.cells)
        lines.append(f"  run {r.run} from {start}: {r.outcome or '?'} after {r.duration_s:.1f} s, "
                     f"{r.distance_m:.2f} m, clearance {_s(r.min_clearance_m, ' m', '.3f')}, "
                     f"cells {cells}" + (f", {len(r.dropouts)} dropouts" if r.dropouts else ""))
    return lines


def format_check(result: CheckResult) -> str:
    """The ``--check`` verdict as text."""
    if result.steps == 0:
        return "check: no control steps recorded: nothing to check"
    if result.ok:
        return f"check: {result.steps} steps re-run: every command identical"
    f, g = result.first, result.largest
    assert f is not None and g is not None
    worst = (f"{g.difference:.3g}" if math.isfinite(g.difference)
             else f"{g.field} differs, not only numbers")
    return (f"check: {result.differing_steps} of {result.steps} steps differ; first at run "
            f"{f.run} step {f.step} ({f.t_s:.2f} s): {f.field} recorded {f.recorded!r}, "
            f"re-run {f.replayed!r}; largest difference {worst} ({g.field} at run "
            f"{g.run} step {g.step})")


def report(path: str | Path, *, check_commands: bool = False,
           figure: Callable[[FlightLog, Summary], str] | None = None,
           csv_path: str | Path | None = None,
           progress: Progress | None = None) -> tuple[str, int]:
    """Everything ``lpmav replay`` does: (text to print, exit status). Raises LogError.

    ``figure(flight, summary)`` draws the flight and says what it wrote (the CLI passes
    ``lpmav.plot.flight_figure``: the figure module reads records, replay does not import it).
    """
    flight = read(path, progress=progress)
    summary = summarize(flight)
    text = [format_summary(summary)]
    status = 0
    if check_commands:
        result = check(flight)
        text.append(format_check(result))
        status = 0 if result.ok else 1
    if csv_path is not None:
        n = write_csv(flight, csv_path)
        text.append(f"wrote {csv_path} ({n} rows)")
    if figure is not None:
        text.append(figure(flight, summary))
    return "\n".join(text), status
