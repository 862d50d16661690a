"""The flight recorder: MCAP topics, their JSON schemas, and a ``Recorder`` that survives a kill.

One MCAP file per run, JSON messages described by JSON Schema (message encoding ``json``, schema
encoding ``jsonschema``), so that Foxglove and any MCAP reader open it without lpmav:

=====================  =========================  =============================================
topic                  schema                     one message per
=====================  =========================  =============================================
/lpmav/fixes           lpmav.Fixes                batch of fixes as received, with their age
/lpmav/control         lpmav.Control              ``Controller.step``: its exact inputs, the
                                                  command, and the setpoint actually sent
/lpmav/state           lpmav.State                vehicle state from telemetry
/lpmav/events          lpmav.Event                mode change, cell transition, failsafe, ...
/lpmav/mavlink/in      lpmav.MavlinkFrame         raw MAVLink frame received
/lpmav/mavlink/out     lpmav.MavlinkFrame         raw MAVLink frame sent
/lpmav/map             foxglove.SceneUpdate       floor plan, cells, landmarks, goal (at open,
                                                  then every 10 s)
/lpmav/active_cell     foxglove.SceneUpdate       the current cell, on every cell transition
/tf                    foxglove.FrameTransform    vehicle pose, map -> base_link (per state)
/lpmav/pose            foxglove.PosesInFrame      vehicle pose in map (per state)
/lpmav/log             foxglove.Log               every event, as a log line
/lpmav/monitor         lpmav.Monitor              step with landmark fixes: the certificate
                                                  monitor's residual and the cell's margin
=====================  =========================  =============================================

Attachments: ``gains.json`` (the gain table, byte for byte), ``mission.yaml`` when known, and
``world.json`` (the world's cells) for simulations in a deformed world. Metadata ``lpmav``: format,
kind (fly or sim), lpmav version, link, autopilot, command line, start time, and the controller's
settings (``ControllerConfig``: ``period_s``, ``hysteresis_m``, ``goal_tolerance_m``,
``response_time_s``) so that ``lpmav replay --check`` rebuilds the same ``Controller``. Metadata
``lpmav.end`` and a final ``end`` event carry the outcome; a file without them was not closed
(killed or crashed).

Crash safety: the chunk in progress is closed and the file object flushed at least every
``flush_interval_s`` (0.25 s) of the recorder's clock, so a SIGKILL loses at most that much plus
one batch; the data before is readable by a linear scan (``mcap.reader.NonSeekingReader``)
without the summary, which only ``close`` writes. Nothing is fsynced: a killed process loses
nothing the kernel already has, only a power cut would.

On the onboard path: no scipy, shapely or numpy; the encoders are plain dicts for ``json``.
"""
from __future__ import annotations

import atexit
import base64
import json
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Literal

from mcap.writer import CompressionType, Writer

from .. import __version__
from ..onboard.control import Command, ControllerConfig
from ..errors import LogError
from ..gains import GainTable, GoalObjective, to_dict

if TYPE_CHECKING:
    from typing_extensions import Self

log = logging.getLogger(__name__)

#: Version of the recording layout (topics, schemas, metadata keys) that ``replay`` reads.
FORMAT = "1"

TOPIC_FIXES = "/lpmav/fixes"
TOPIC_CONTROL = "/lpmav/control"
TOPIC_STATE = "/lpmav/state"
TOPIC_EVENTS = "/lpmav/events"
TOPIC_MAVLINK_IN = "/lpmav/mavlink/in"
TOPIC_MAVLINK_OUT = "/lpmav/mavlink/out"
TOPIC_MAP = "/lpmav/map"
TOPIC_ACTIVE_CELL = "/lpmav/active_cell"
TOPIC_TF = "/tf"
TOPIC_POSE = "/lpmav/pose"
TOPIC_LOG = "/lpmav/log"
TOPIC_MONITOR = "/lpmav/monitor"

#: Foxglove frame of the mission (ENU, metres) and of the vehicle.
MAP_FRAME = "map"
VEHICLE_FRAME = "base_link"

Level = Literal["info", "warning", "error"]
#: foxglove.LogLevel values.
LOG_LEVELS: dict[str, int] = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}

MAVLINK_DIRECTIONS = ("in", "out")
DEFAULT_FLUSH_INTERVAL_S = 0.25
DEFAULT_CHUNK_SIZE = 256 * 1024
#: The floor plan is written again this often (ns of log time), with each state.
MAP_REPEAT_NS = 10_000_000_000


# --- JSON Schemas -----------------------------------------------------------------------------
# Foxglove's schemas are matched by name ("foxglove.SceneUpdate", ...); the field names, shapes and
# required lists below follow Foxglove's published JSON schemas (timestamps as {sec, nsec}).

def _obj(title: str, props: dict[str, Any], required: Sequence[str] | None = None,
         description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props,
                           "required": list(props if required is None else required)}
    if description:
        out["description"] = description
    return out


def _num(description: str = "") -> dict[str, Any]:
    return {"type": "number", "description": description} if description else {"type": "number"}


def _enum(title: str, names: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


def _time_schema(description: str) -> dict[str, Any]:
    return {"type": "object", "title": "time", "description": description,
            "properties": {"sec": {"type": "integer", "minimum": 0},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
            "required": ["sec", "nsec"]}


def _duration_schema() -> dict[str, Any]:
    return {"type": "object", "title": "duration",
            "properties": {"sec": {"type": "integer"},
                           "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}},
            "required": ["sec", "nsec"]}


def _xyz(title: str = "foxglove.Vector3") -> dict[str, Any]:
    return _obj(title, {"x": _num(), "y": _num(), "z": _num()})


def _quaternion() -> dict[str, Any]:
    return _obj("foxglove.Quaternion", {"x": _num(), "y": _num(), "z": _num(), "w": _num()})


def _pose() -> dict[str, Any]:
    return _obj("foxglove.Pose", {"position": _xyz(), "orientation": _quaternion()})


def _color() -> dict[str, Any]:
    return _obj("foxglove.Color", {"r": _num(), "g": _num(), "b": _num(), "a": _num()})


def _array(items: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": items}


def _indices() -> dict[str, Any]:
    return _array({"type": "integer", "minimum": 0})


def _primitives() -> dict[str, dict[str, Any]]:
    """The SceneEntity primitive arrays, each with its item schema."""
    pose, color, vec = _pose(), _color(), _xyz()
    points = _array(_xyz("foxglove.Point3"))
    boolean, string = {"type": "boolean"}, {"type": "string"}
    return {
        "arrows": _array(_obj("foxglove.ArrowPrimitive", {
            "pose": pose, "shaft_length": _num(), "shaft_diameter": _num(),
            "head_length": _num(), "head_diameter": _num(), "color": color})),
        "cubes": _array(_obj("foxglove.CubePrimitive", {"pose": pose, "size": vec,
                                                        "color": color})),
        "spheres": _array(_obj("foxglove.SpherePrimitive", {"pose": pose, "size": vec,
                                                            "color": color})),
        "cylinders": _array(_obj("foxglove.CylinderPrimitive", {
            "pose": pose, "size": vec, "bottom_scale": _num(), "top_scale": _num(),
            "color": color})),
        "lines": _array(_obj("foxglove.LinePrimitive", {
            "type": _enum("foxglove.LineType", ("LINE_STRIP", "LINE_LOOP", "LINE_LIST")),
            "pose": pose, "thickness": _num(), "scale_invariant": boolean, "points": points,
            "color": color, "colors": _array(color), "indices": _indices()})),
        "triangles": _array(_obj("foxglove.TriangleListPrimitive", {
            "pose": pose, "points": points, "color": color, "colors": _array(color),
            "indices": _indices()})),
        "texts": _array(_obj("foxglove.TextPrimitive", {
            "pose": pose, "billboard": boolean, "font_size": _num(), "scale_invariant": boolean,
            "color": color, "text": string})),
        "models": _array(_obj("foxglove.ModelPrimitive", {
            "pose": pose, "scale": vec, "color": color, "override_color": boolean,
            "url": string, "media_type": string,
            "data": {"type": "string", "contentEncoding": "base64"}})),
    }


def scene_update_schema() -> dict[str, Any]:
    """``foxglove.SceneUpdate``: entities to add or replace, and deletions."""
    entity = _obj("foxglove.SceneEntity", {
        "timestamp": _time_schema("Timestamp of the entity"),
        "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": _duration_schema(), "frame_locked": {"type": "boolean"},
        "metadata": _array(_obj("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                          "value": {"type": "string"}})),
        **_primitives()})
    deletion = _obj("foxglove.SceneEntityDeletion", {
        "timestamp": _time_schema("Only matching entities earlier than this are deleted"),
        "type": _enum("foxglove.SceneEntityDeletionType", ("MATCHING_ID", "ALL")),
        "id": {"type": "string"}})
    return _obj("foxglove.SceneUpdate", {"deletions": _array(deletion),
                                         "entities": _array(entity)},
                description="An update to the entities displayed in a 3D scene")


def frame_transform_schema() -> dict[str, Any]:
    """``foxglove.FrameTransform``: the child frame's pose in the parent frame."""
    return _obj("foxglove.FrameTransform", {
        "timestamp": _time_schema("Timestamp of transform"),
        "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _xyz(), "rotation": _quaternion()})


def poses_in_frame_schema() -> dict[str, Any]:
    """``foxglove.PosesInFrame``: timestamped poses in a frame."""
    return _obj("foxglove.PosesInFrame", {"timestamp": _time_schema("Timestamp of pose"),
                                          "frame_id": {"type": "string"},
                                          "poses": _array(_pose())})


def log_schema() -> dict[str, Any]:
    """``foxglove.Log``: a log line with its level."""
    return _obj("foxglove.Log", {
        "timestamp": _time_schema("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel",
                       ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")),
        "message": {"type": "string"}, "name": {"type": "string"},
        "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}})


def _pair(nullable: bool = False) -> dict[str, Any]:
    pair = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    return {"oneOf": [pair, {"type": "null"}]} if nullable else pair


def _maybe(schema: dict[str, Any]) -> dict[str, Any]:
    return {"oneOf": [schema, {"type": "null"}]}


def _tele(*names: str) -> dict[str, Any]:
    # telemetry may carry NaN for unknown values; it is recorded as null
    return _obj("", {n: {"type": ["number", "null"]} for n in names})


def _lpmav_schemas() -> dict[str, dict[str, Any]]:
    stamp = _time_schema("log time")
    run = {"type": "integer", "minimum": 0, "description": "simulation run index; 0 in flight"}
    fix = _obj("lpmav.Fix", {"id": {"type": "integer", "minimum": 0},
                             "d_east": _num("landmark - vehicle, m"), "d_north": _num(),
                             "age_s": _num("age of the fix when recorded")})
    command = _obj("lpmav.Command", {
        "cell": {"type": ["integer", "null"]},
        "status": {"enum": ["ok", "goal", "lost", "stale"]},
        "velocity": _pair(), "accel": _pair(nullable=True), "u": _pair(),
        "exit_distance_m": {"type": ["number", "null"]}})
    sent = _obj("lpmav.Setpoint", {"v_north": _num(), "v_east": _num(), "v_down": _num(),
                                   "p_north": _num("final approach: position target, local "
                                                   "NED m"), "p_east": _num(),
                                   "p_down": _num()},
                required=["v_north", "v_east", "v_down"],
                description="the velocity setpoint sent (NED m/s); in the final approach also "
                            "the position target (the velocity is then its feed-forward)")
    mav = _obj("lpmav.MavlinkFrame", {
        "timestamp": stamp, "direction": {"enum": list(MAVLINK_DIRECTIONS)},
        "msgid": {"type": "integer", "minimum": 0},
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255},
        "frame": {"type": "string", "contentEncoding": "base64",
                  "description": "the raw MAVLink frame, as on the wire"}})
    return {
        "lpmav.Fixes": _obj("lpmav.Fixes", {"timestamp": stamp, "run": run,
                                            "fixes": _array(fix)},
                            description="landmark fixes as received (ENU m)"),
        "lpmav.Control": _obj("lpmav.Control", {
            "timestamp": stamp, "run": run, "step": {"type": "integer", "minimum": 0},
            "reset": {"type": "boolean", "description": "Controller.reset() before this step"},
            "inputs": _obj("lpmav.ControlInputs", {
                "fixes": {"type": "object", "additionalProperties": _pair(),
                          "propertyNames": {"pattern": "^[0-9]+$"},
                          "description": "landmark id -> (d_east, d_north), as given to step"},
                "velocity": _pair(nullable=True)}),
            "command": command, "sent": _maybe(sent)},
            description="one Controller.step: exact inputs, command, setpoint sent"),
        "lpmav.State": _obj("lpmav.State", {
            "timestamp": stamp, "run": run,
            "position": _tele("east", "north", "up"),
            "velocity": _tele("east", "north", "up"),
            "attitude": _tele("roll", "pitch", "yaw"),
            "mode": {"type": "string"}, "armed": {"type": "boolean"}},
            description="vehicle state in the mission frame (ENU m, m/s; FLU rad, yaw from east)"),
        "lpmav.Event": _obj("lpmav.Event", {
            "timestamp": stamp, "run": run, "kind": {"type": "string"},
            "level": {"enum": ["info", "warning", "error"]}, "text": {"type": "string"}}),
        "lpmav.MavlinkFrame": mav,
        "lpmav.Monitor": _obj("lpmav.Monitor", {
            "timestamp": stamp, "run": run, "cell": {"type": "integer", "minimum": 0},
            "residual_m": _num("largest landmark distance after the best rigid fit of the "
                               "table's layout to the fixes, averaged over the last ticks"),
            "margin_m": {"type": ["number", "null"],
                         "description": "the cell's certified margins.wall_m"},
            "landmarks": {"type": "integer", "minimum": 0},
            "noise_m": _num("the allowance for fix noise left in the averaged residual; a "
                            "cell warns beyond margin_m + noise_m"),
            "ticks": {"type": "integer", "minimum": 0,
                      "description": "ticks averaged; the monitor judges only full windows"}},
            required=("timestamp", "run", "cell", "residual_m", "margin_m", "landmarks"),
            description="the certificate monitor, every step with landmark fixes"),
    }


def schemas() -> dict[str, dict[str, Any]]:
    """Every schema this recorder writes, by schema name."""
    return {**_lpmav_schemas(),
            "foxglove.SceneUpdate": scene_update_schema(),
            "foxglove.FrameTransform": frame_transform_schema(),
            "foxglove.PosesInFrame": poses_in_frame_schema(),
            "foxglove.Log": log_schema()}


#: topic -> schema name.
CHANNELS: dict[str, str] = {
    TOPIC_FIXES: "lpmav.Fixes", TOPIC_CONTROL: "lpmav.Control", TOPIC_STATE: "lpmav.State",
    TOPIC_EVENTS: "lpmav.Event", TOPIC_MAVLINK_IN: "lpmav.MavlinkFrame",
    TOPIC_MAVLINK_OUT: "lpmav.MavlinkFrame", TOPIC_MAP: "foxglove.SceneUpdate",
    TOPIC_ACTIVE_CELL: "foxglove.SceneUpdate", TOPIC_TF: "foxglove.FrameTransform",
    TOPIC_POSE: "foxglove.PosesInFrame", TOPIC_LOG: "foxglove.Log",
    TOPIC_MONITOR: "lpmav.Monitor",
}


# --- message values (pure) --------------------------------------------------------------------

def stamp(t_ns: int) -> dict[str, int]:
    """A Foxglove time from nanoseconds.

    >>> stamp(1_500_000_001)
    {'sec': 1, 'nsec': 500000001}
    """
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quaternion(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    """Quaternion (x, y, z, w) of the Z-Y-X Euler angles (rad)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return {"x": sr * cp * cy - cr * sp * sy, "y": cr * sp * cy + sr * cp * sy,
            "z": cr * cp * sy - sr * sp * cy, "w": cr * cp * cy + sr * sp * sy}


def command_dict(cmd: Command) -> dict[str, Any]:
    """The JSON form of a ``Command`` (every field)."""
    return {"cell": cmd.cell, "status": cmd.status, "velocity": cmd.velocity,
            "accel": cmd.accel, "u": cmd.u, "exit_distance_m": cmd.exit_distance_m}


def log_line(t_ns: int, kind: str, text: str, level: str) -> dict[str, Any]:
    """A ``foxglove.Log`` message for an event."""
    return {"timestamp": stamp(t_ns), "level": LOG_LEVELS.get(level, 0),
            "message": f"{kind}: {text}", "name": "lpmav", "file": "", "line": 0}


_IDENTITY = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
             "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _entity(t_ns: int, eid: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {"timestamp": stamp(t_ns), "frame_id": MAP_FRAME, "id": eid,
                           "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False,
                           "metadata": []}
    for name in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
                 "models"):
        out[name] = primitives.get(name, [])
    return out


def _p3(p: Sequence[float], z: float = 0.0) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": z}


def _line(kind: int, points: list[dict[str, float]], thickness: float,
          color: dict[str, float]) -> dict[str, Any]:
    return {"type": kind, "pose": _IDENTITY, "thickness": thickness, "scale_invariant": False,
            "points": points, "color": color, "colors": [], "indices": []}


def _fill(cells: Sequence[Sequence[Sequence[float]]], color: dict[str, float],
          z: float) -> dict[str, Any]:
    pts = [_p3(p, z) for poly in cells for k in range(1, len(poly) - 1)
           for p in (poly[0], poly[k], poly[k + 1])]  # a fan per convex cell
    return {"pose": _IDENTITY, "points": pts, "color": color, "colors": [], "indices": []}


def _text(p: Sequence[float], text: str, size: float, color: dict[str, float]) -> dict[str, Any]:
    return {"pose": {"position": _p3(p, 0.05), "orientation": _IDENTITY["orientation"]},
            "billboard": True, "font_size": size, "scale_invariant": False, "color": color,
            "text": text}


def _sphere(p: Sequence[float], size: float, color: dict[str, float]) -> dict[str, Any]:
    return {"pose": {"position": _p3(p), "orientation": _IDENTITY["orientation"]},
            "size": {"x": size, "y": size, "z": size}, "color": color}


def floor_plan(t_ns: int, table: GainTable,
               world_cells: Sequence[Sequence[Sequence[float]]] | None = None,
               goal: Sequence[float] | None = None) -> dict[str, Any]:
    """The ``foxglove.SceneUpdate`` of the floor plan: free space, walls, cells, landmarks, goal.

    ``world_cells`` (the cells of a deformed world, in table order) replace the table's cells.
    """
    cells: list[Sequence[Sequence[float]]] = [c.vertices for c in table.cells]
    if world_cells is not None and len(world_cells) == len(table.cells):
        cells = list(world_cells)
    walls: list[dict[str, float]] = []
    outlines, labels = [], []
    for c, poly in zip(table.cells, cells):
        nbr = dict(c.neighbors)
        n = len(poly)
        for k in range(n):
            if k not in nbr:
                walls += [_p3(poly[k]), _p3(poly[(k + 1) % n])]
        outlines.append(_line(1, [_p3(p, 0.01) for p in poly], 0.02, _rgba(0.6, 0.65, 0.72)))
        mid = (sum(p[0] for p in poly) / n, sum(p[1] for p in poly) / n)
        labels.append(_text(mid, str(c.id), 0.3, _rgba(0.35, 0.35, 0.35)))
    vertices = {(float(p[0]), float(p[1])) for poly in cells for p in poly}
    entities = [
        _entity(t_ns, "free_space", triangles=[_fill(cells, _rgba(0.95, 0.96, 0.98, 0.8), 0.0)]),
        _entity(t_ns, "walls", lines=[_line(2, walls, 0.08, _rgba(0.13, 0.13, 0.13))]),
        _entity(t_ns, "cells", lines=outlines, texts=labels),
        _entity(t_ns, "landmarks", spheres=[_sphere(p, 0.12, _rgba(0.85, 0.5, 0.17))
                                            for p in sorted(vertices)]),
    ]
    if goal is None and isinstance(table.objective, GoalObjective):
        goal = table.objective.point
    if goal is not None:
        entities.append(_entity(t_ns, "goal", spheres=[_sphere(goal, 0.3, _rgba(0.75, 0.22, 0.17))],
                                texts=[_text((goal[0], goal[1] + 0.35), "goal", 0.3,
                                             _rgba(0.75, 0.22, 0.17))]))
    return {"deletions": [], "entities": entities}


def active_cell(t_ns: int, cell: Sequence[Sequence[float]] | None) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` that highlights the current cell, or deletes it when lost."""
    if cell is None:
        return {"deletions": [{"timestamp": stamp(t_ns), "type": 0, "id": "active_cell"}],
                "entities": []}
    tri = _fill([cell], _rgba(0.98, 0.65, 0.2, 0.35), 0.01)
    return {"deletions": [], "entities": [_entity(t_ns, "active_cell", triangles=[tri])]}


# --- encoding ---------------------------------------------------------------------------------

_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False, check_circular=False).encode


def dumps(obj: object) -> bytes:
    """Compact JSON (floats in full precision: ``repr`` round-trips).

    A non-finite float, which JSON cannot hold, is written as null; numpy scalars as numbers.
    """
    try:
        return _encode(obj).encode()
    except (ValueError, TypeError):
        return _encode(_plain(obj)).encode()


def _plain(obj: Any) -> Any:
    if isinstance(obj, (str, bool, int)) or obj is None:
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {k if isinstance(k, str) else str(_plain(k)): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if hasattr(obj, "__index__"):
        return int(obj)
    if hasattr(obj, "__float__"):
        return _plain(float(obj))
    return str(obj)


def flight_metadata(*, link: str, autopilot: str, argv: Sequence[str],
                    start_ns: int) -> dict[str, str]:
    """The ``lpmav`` metadata a flight records (all values strings, as MCAP wants).

    The command line is recorded with secrets redacted (``redact_argv``).
    """
    return {"lpmav_version": __version__, "link": link, "autopilot": autopilot,
            "command_line": " ".join(redact_argv(argv)), "start_time": iso_time(start_ns)}


#: Options whose value is a secret, or names one: never written to a log.
SECRET_OPTIONS = ("--signing-key",)
REDACTED = "<redacted>"


def redact_argv(argv: Sequence[str]) -> list[str]:
    """``argv`` with the value of every SECRET_OPTIONS option replaced by REDACTED.

    >>> redact_argv(["lpmav", "fly", "--signing-key", "k.txt", "--signing-key=x", "t.json"])
    ['lpmav', 'fly', '--signing-key', '<redacted>', '--signing-key=<redacted>', 't.json']
    """
    out: list[str] = []
    hide_next = False
    for arg in argv:
        if hide_next:
            out.append(REDACTED)
            hide_next = False
            continue
        option, eq, _ = arg.partition("=")
        if option in SECRET_OPTIONS:
            out.append(f"{option}={REDACTED}" if eq else arg)
            hide_next = not eq
        else:
            out.append(arg)
    return out


def iso_time(t_ns: int) -> str:
    """UTC ISO 8601 of a Unix time in ns.

    >>> iso_time(0)
    '1970-01-01T00:00:00.000Z'
    """
    dt = datetime.fromtimestamp(t_ns / 1e9, tz=timezone.utc)
    return dt.strftime("%Y-%m-%dT%H:%M:%S.") + f"{dt.microsecond // 1000:03d}Z"


def default_path(start_ns: int, directory: str | Path = ".") -> Path:
    """``lpmav-YYYYmmdd-HHMMSS.mcap`` (UTC) in ``directory``: the default log of ``lpmav fly``."""
    dt = datetime.fromtimestamp(start_ns / 1e9, tz=timezone.utc)
    return Path(directory) / f"lpmav-{dt.strftime('%Y%m%d-%H%M%S')}.mcap"


# --- the recorder -----------------------------------------------------------------------------

_UNSET = object()


class Recorder:
    """Records one run into an MCAP file; finishes the file on ``close`` (and at exit).

    Parameters
    ----------
    path : the file to write (replaced if it exists).
    table : the gain table flown (drawn as the floor plan; stored as ``gains.json``).
    controller : the flying ``Controller``'s ``config``, recorded for ``--check``.
    metadata : extra ``lpmav`` metadata, e.g. from ``flight_metadata`` (values made strings).
    gains_json : the gain table file's bytes; default: the table serialised.
    mission_yaml : the mission file's bytes, when known.
    world_cells, world_goal : the world really flown (simulation in a deformed world), ENU m.
    kind : ``"fly"`` or ``"sim"``.
    start_ns : time of the records written at open (default ``clock()``); messages' ``t_ns``
        must be on the same time base (Unix ns with the default clock).
    clock : ns clock that paces flushing (``time.time_ns``; any monotonic ns clock works).
    flush_interval_s : close the chunk and flush the file at least this often.

    Every recording method takes the caller's ``t_ns`` as log and publish time, and may be called
    from several threads (e.g. ``mavlink`` from a reader thread). They never raise
    on I/O: the first ``OSError`` is logged, kept in ``error``, and recording stops, so that a
    full disk does not stop a flight. The recorder adds ``cell`` and ``status`` events when the
    command's cell or status changes, and ``mode`` and ``armed`` events when the state's do.
    """

    def __init__(self, path: str | Path, table: GainTable, *, controller: ControllerConfig,
                 metadata: Mapping[str, object] | None = None, gains_json: bytes | None = None,
                 mission_yaml: bytes | None = None,
                 world_cells: Sequence[Sequence[Sequence[float]]] | None = None,
                 world_goal: Sequence[float] | None = None,
                 kind: Literal["fly", "sim"] = "fly", start_ns: int | None = None,
                 clock: Callable[[], int] = time.time_ns,
                 flush_interval_s: float = DEFAULT_FLUSH_INTERVAL_S,
                 chunk_size: int = DEFAULT_CHUNK_SIZE) -> None:
        self.path = Path(path)
        self.table = table
        self.error: OSError | None = None
        self._clock = clock
        self._flush_ns = int(flush_interval_s * 1e9)
        self._chunk_size = int(chunk_size)
        self._closed = False
        self._lock = threading.RLock()  # the loop and a MAVLink reader thread may both record
        self._counts = {topic: 0 for topic in CHANNELS}
        self._steps: dict[int, int] = {}
        self._cell: dict[int, object] = {}
        self._status: dict[int, object] = {}
        self._mode: dict[int, object] = {}
        self._armed: dict[int, object] = {}
        self._polygons = ([tuple(c) for c in world_cells]
                          if world_cells is not None and len(world_cells) == len(table.cells)
                          else [c.vertices for c in table.cells])
        self.start_ns = int(clock() if start_ns is None else start_ns)
        self._last_t = self.start_ns
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - held until close
        except OSError as e:
            raise LogError(str(self.path), f"cannot write the flight log: "
                           f"{e.strerror or e}") from None
        try:
            self._open(table, controller, kind, metadata,
                       gains_json, mission_yaml, world_cells, world_goal)
        except OSError as e:
            self._file.close()
            raise LogError(str(self.path), f"cannot write the flight log: "
                           f"{e.strerror or e}") from None
        atexit.register(self._at_exit)

    def _open(self, table: GainTable, controller: ControllerConfig, kind: str,
              metadata: Mapping[str, object] | None,
              gains_json: bytes | None, mission_yaml: bytes | None,
              world_cells: Sequence[Sequence[Sequence[float]]] | None,
              world_goal: Sequence[float] | None) -> None:
        """Header, schemas, channels, attachments, metadata and the floor plan; then flush."""
        w = self._writer = Writer(self._file, chunk_size=self._chunk_size,
                                  compression=CompressionType.ZSTD)
        w.start(profile="", library=f"lpmav/{__version__}")
        ids = {name: w.register_schema(name, "jsonschema", dumps(s))
               for name, s in schemas().items()}
        self._ch = {topic: w.register_channel(topic, "json", ids[name])
                    for topic, name in CHANNELS.items()}
        t0 = self.start_ns
        meta = {"format": FORMAT, "kind": kind, "lpmav_version": __version__,
                "mission": table.mission, "order": str(table.order),
                **controller.metadata(), "start_time_ns": str(t0), "start_time": iso_time(t0)}
        meta.update({k: str(v) for k, v in (metadata or {}).items()})
        w.add_metadata("lpmav", meta)
        w.add_attachment(t0, t0, "gains.json", "application/json",
                         gains_json if gains_json is not None else dumps(to_dict(table)))
        if mission_yaml is not None:
            w.add_attachment(t0, t0, "mission.yaml", "application/yaml", mission_yaml)
        if world_cells is not None:
            world = {"cells": [[list(map(float, p)) for p in c] for c in world_cells],
                     "goal": list(map(float, world_goal)) if world_goal is not None else None}
            w.add_attachment(t0, t0, "world.json", "application/json", dumps(world))
        self._map = dumps(floor_plan(t0, table, world_cells, world_goal))
        self._map_t = t0
        self._write_bytes(TOPIC_MAP, t0, self._map)
        self.flush()

    # --- recording ----------------------------------------------------------------------------

    def fixes(self, t_ns: int, fixes: Mapping[int, tuple[float, float]],
              ages_s: Mapping[int, float], *, run: int = 0) -> None:
        """Fixes as received: ``{landmark id: (d_east, d_north)}`` (landmark - vehicle, m), ages.

        Either each batch as it arrives, or once per step the latest fix of every landmark with
        its age: replay dates each fix at ``t_ns - age``, so a repeated old fix is not news.
        """
        items = [{"id": i, "d_east": d[0], "d_north": d[1], "age_s": ages_s.get(i, 0.0)}
                 for i, d in fixes.items()]
        self._write(TOPIC_FIXES, t_ns, {"timestamp": stamp(t_ns), "run": run, "fixes": items})

    def control(self, t_ns: int, fixes: Mapping[int, tuple[float, float]],
                velocity: tuple[float, float] | None, cmd: Command,
                sent: tuple[float, float, float] | None, *, run: int = 0,
                reset: bool = False, target: tuple[float, float, float] | None = None) -> None:
        """One ``Controller.step``: its exact inputs, its command, and the setpoint sent.

        ``fixes`` and ``velocity`` are exactly what ``step`` got (after the staleness filter);
        ``sent`` is ``(v_north, v_east, v_down)`` m/s as sent, None when nothing was sent;
        ``reset`` says ``Controller.reset()`` was called just before this step.
        """
        step = self._steps.get(run, 0)
        self._steps[run] = step + 1
        msg: dict[str, Any] = {"timestamp": stamp(t_ns), "run": run, "step": step, "reset": reset,
               "inputs": {"fixes": fixes if isinstance(fixes, dict) else dict(fixes),
                          "velocity": velocity},
               "command": command_dict(cmd),
               "sent": None if sent is None else {"v_north": sent[0], "v_east": sent[1],
                                                  "v_down": sent[2]}}
        if target is not None and msg["sent"] is not None:
            msg["sent"].update(p_north=target[0], p_east=target[1], p_down=target[2])
        self._write(TOPIC_CONTROL, t_ns, msg)
        if cmd.cell != self._cell.get(run, _UNSET):
            self._cell_changed(t_ns, run, cmd)
        if cmd.status != self._status.get(run, _UNSET):
            self._status[run] = cmd.status
            level: Level = "warning" if cmd.status in ("stale", "lost") else "info"
            self._event(t_ns, "status", cmd.status, level, run)

    def monitor(self, t_ns: int, cell: int, residual_m: float, margin_m: float | None,
                landmarks: int, *, run: int = 0, noise_m: float = 0.0,
                ticks: int | None = None) -> None:
        """The certificate monitor's check of one step (lpmav.onboard.monitor)."""
        self._write(TOPIC_MONITOR, t_ns, {"timestamp": stamp(t_ns), "run": run, "cell": cell,
                                          "residual_m": residual_m, "margin_m": margin_m,
                                          "landmarks": landmarks, "noise_m": noise_m,
                                          **({} if ticks is None else {"ticks": ticks})})

    def _cell_changed(self, t_ns: int, run: int, cmd: Command) -> None:
        before = self._cell.get(run, _UNSET)
        self._cell[run] = cmd.cell
        was = "start" if before is _UNSET else "lost" if before is None else f"cell {before}"
        now = f"cell {cmd.cell}" if cmd.cell is not None else "lost"
        self._event(t_ns, "cell", f"{was} -> {now}", "info" if cmd.cell is not None else
                    "warning", run)
        poly = self._polygons[cmd.cell] if cmd.cell is not None and \
            0 <= cmd.cell < len(self._polygons) else None
        self._write(TOPIC_ACTIVE_CELL, t_ns, active_cell(t_ns, poly))

    def state(self, t_ns: int, position_enu: Sequence[float], velocity_enu: Sequence[float],
              attitude_rpy: Sequence[float], mode: str, armed: bool, *, run: int = 0) -> None:
        """Vehicle state in the mission frame: position (east, north, up) m, velocity m/s,
        attitude (roll, pitch, yaw) rad in ENU/FLU (yaw counter-clockwise from east); the
        autopilot's mode name and armed flag. Also the Foxglove pose (/tf and /lpmav/pose)."""
        e, n, u = position_enu
        ve, vn, vu = velocity_enu
        roll, pitch, yaw = attitude_rpy
        ts = stamp(t_ns)
        self._write(TOPIC_STATE, t_ns, {
            "timestamp": ts, "run": run, "position": {"east": e, "north": n, "up": u},
            "velocity": {"east": ve, "north": vn, "up": vu},
            "attitude": {"roll": roll, "pitch": pitch, "yaw": yaw}, "mode": mode,
            "armed": bool(armed)})
        if t_ns - self._map_t >= MAP_REPEAT_NS:  # for viewers that do not look back in time
            self._map_t = t_ns
            self._write_bytes(TOPIC_MAP, t_ns, self._map)
        q = quaternion(roll, pitch, yaw) if math.isfinite(roll + pitch + yaw) else \
            _IDENTITY["orientation"]
        pos = {"x": e, "y": n, "z": u}
        self._write(TOPIC_TF, t_ns, {"timestamp": ts, "parent_frame_id": MAP_FRAME,
                                     "child_frame_id": VEHICLE_FRAME, "translation": pos,
                                     "rotation": q})
        self._write(TOPIC_POSE, t_ns, {"timestamp": ts, "frame_id": MAP_FRAME,
                                       "poses": [{"position": pos, "orientation": q}]})
        if mode != self._mode.get(run, _UNSET):
            before = self._mode.get(run, _UNSET)
            self._mode[run] = mode
            self._event(t_ns, "mode", mode if before is _UNSET else f"{before} -> {mode}",
                        "info", run)
        if bool(armed) != self._armed.get(run, _UNSET):
            self._armed[run] = bool(armed)
            self._event(t_ns, "armed", "armed" if armed else "disarmed", "info", run)

    def event(self, t_ns: int, kind: str, text: str, level: Level = "info", *,
              run: int = 0) -> None:
        """An event: ``kind`` is e.g. ``failsafe``, ``operator``, ``statustext``, ``takeoff``.

        The recorder itself adds ``cell``, ``status``, ``mode``, ``armed`` and, on ``close``,
        ``end``; a simulation log adds ``outcome`` for each run.
        """
        self._event(t_ns, kind, text, level, run)

    def _event(self, t_ns: int, kind: str, text: str, level: str, run: int) -> None:
        if level not in ("info", "warning", "error"):
            level = "info"
        self._write(TOPIC_EVENTS, t_ns, {"timestamp": stamp(t_ns), "run": run, "kind": kind,
                                         "level": level, "text": text})
        self._write(TOPIC_LOG, t_ns, log_line(t_ns, kind, text, level))

    def mavlink(self, t_ns: int, direction: Literal["in", "out"], msgid: int, sysid: int,
                compid: int, frame: bytes) -> None:
        """A raw MAVLink frame, received (``in``) or sent (``out``), bytes as on the wire."""
        topic = TOPIC_MAVLINK_IN if direction == "in" else TOPIC_MAVLINK_OUT
        self._write(topic, t_ns, {"timestamp": stamp(t_ns), "direction": direction,
                                  "msgid": msgid, "sysid": sysid, "compid": compid,
                                  "frame": base64.b64encode(frame).decode("ascii")})

    # --- I/O ----------------------------------------------------------------------------------

    def _write(self, topic: str, t_ns: int, msg: object) -> None:
        self._write_bytes(topic, t_ns, dumps(msg))  # encoding, most of the cost, needs no lock

    def _write_bytes(self, topic: str, t_ns: int, data: bytes) -> None:
        with self._lock:
            if self._closed or self.error is not None:
                return
            seq = self._counts[topic]
            self._counts[topic] = seq + 1
            self._last_t = max(self._last_t, t_ns)
            try:
                self._writer.add_message(self._ch[topic], t_ns, data, t_ns, seq)
                now = self._clock()
                # with flush_if_due called by its owner, flush here only when it is overdue
                due = self._flush_ns * (2 if self._paced else 1)
                if now - self._flushed_at >= due or now < self._flushed_at:
                    self.flush()
            except OSError as e:
                self._fail(e)

    def flush_if_due(self) -> None:
        """Flush now if ``flush_interval_s`` has passed. A caller with a deadline (the onboard
        loop, just after sending a setpoint) calls this so that flushes happen when it can
        afford them; from the first call on, writes flush by themselves only when overdue."""
        self._paced = True
        now = self._clock()
        if now - self._flushed_at >= self._flush_ns or now < self._flushed_at:
            self.flush()

    _paced = False

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written to the OS (no fsync)."""
        with self._lock:
            if self._closed or self.error is not None:
                return
            try:
                _flush(self._writer)
                self._file.flush()
            except OSError as e:
                self._fail(e)
            self._flushed_at = self._clock()

    _flushed_at = 0

    def _fail(self, e: OSError) -> None:
        if self.error is None:
            self.error = e
            log.error("%s: flight log stopped: %s", self.path, e.strerror or e)

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far, by topic."""
        return dict(self._counts)

    def close(self, outcome: str = "closed", *, level: Level = "info",
              t_ns: int | None = None, rejected: Mapping[str, int] | None = None) -> None:
        """Record how the run ended, write the summary and finish the file. Safe to call twice.

        ``t_ns`` defaults to the latest message time. ``rejected`` (reason -> count: what the
        link refused) goes into the ``lpmav.end`` metadata as JSON, key ``rejected``.
        """
        with self._lock:
            if self._closed:
                return
            t = self._last_t if t_ns is None else t_ns
            self._event(t, "end", outcome, level, 0)
            self._closed = True
            atexit.unregister(self._at_exit)
            try:
                if self.error is None:
                    end = {"outcome": outcome, "end_time_ns": str(t),
                           "messages": str(sum(self._counts.values()))}
                    if rejected:
                        end["rejected"] = json.dumps(dict(sorted(rejected.items())))
                    self._writer.add_metadata("lpmav.end", end)
                    self._writer.finish()  # type: ignore[no-untyped-call]
                self._file.close()
            except OSError as e:
                self._fail(e)

    def _at_exit(self) -> None:
        self.close("exited without closing the log", level="error")

    def __enter__(self) -> Self:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: object) -> None:
        if kind is None:
            self.close()
        else:
            self.close(f"aborted: {kind.__name__}: {exc}", level="error")


def _flush(writer: Writer) -> None:
    """Finish the open chunk (mcap >= 1.6 has ``Writer.flush``; older ones only privately)."""
    if hasattr(writer, "flush"):
        writer.flush()  # type: ignore[no-untyped-call]
    else:  # pragma: no cover - mcap < 1.6
        writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
        writer._Writer__flush()  # type: ignore[attr-defined]
