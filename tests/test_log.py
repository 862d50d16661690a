"""The flight recorder: channels, schemas (lpmav's and Foxglove's), counts, crash safety."""
from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader
from mcap.stream_reader import StreamReader

from lpmav import gains, mission
from lpmav.log import recorder as log
from lpmav.plan import planner as plan
from lpmav.log import replay
from lpmav.onboard.control import Command, Controller, ControllerConfig
from lpmav.errors import LogError

MISSION = {"lpmav": 1, "name": "t",
           "map": {"boundary": [[0, 0], [10, 0], [10, 8], [0, 8]],
                   "obstacles": [[[4, 3], [6, 3], [6, 5], [4, 5]]], "max_cell_size": 5},
           "objective": {"goal": [9, 7]},
           "vehicle": {"order": 1, "max_speed": 1.0, "clearance": 0.2},
           "controller": {"w_l": 5}}
T0 = 1_700_000_000_000_000_000
DT = 50_000_000


@functools.cache
def table() -> gains.GainTable:
    return plan.plan(mission.parse(MISSION, source="t.yaml")).table


class FakeClock:
    """The recorder's pacing clock, driven by the synthetic flight's time."""

    def __init__(self) -> None:
        self.now = T0

    def __call__(self) -> int:
        return self.now


def gains_bytes() -> bytes:
    return (json.dumps(gains.to_dict(table()), indent=1) + "\n").encode()


def fly(path: Path, steps: int = 200) -> tuple[dict[str, int], dict[str, int]]:
    """A synthetic flight: a real Controller on fixes from a moving point; returns calls made."""
    t = table()
    clock = FakeClock()
    ctl = Controller(t, 0.05)
    rec = log.Recorder(path, t, controller=ControllerConfig(), gains_json=gains_bytes(),
                       mission_yaml=b"name: t\n", start_ns=T0, clock=clock,
                       metadata=log.flight_metadata(link="udp:127.0.0.1:14550",
                                                    autopilot="ardupilot",
                                                    argv=["lpmav", "fly", "t.gains.json"],
                                                    start_ns=T0))
    calls: dict[str, int] = {"fixes": 0, "control": 0, "monitor": 0, "state": 0, "in": 0, "out": 0,
                             "event": 0}
    p = [1.0, 1.0]
    for k in range(steps):
        clock.now = now = T0 + k * DT
        fixes = {i: (q[0] - p[0], q[1] - p[1]) for i, q in enumerate(t.landmarks)}
        rec.fixes(now, fixes, {i: 0.02 for i in fixes})
        cmd = ctl.step(fixes)
        rec.control(now, fixes, None, cmd, (cmd.velocity[1], cmd.velocity[0], 0.0),
                    target=(p[1], p[0], -1.5) if k % 2 else None)  # a final-approach target
        rec.monitor(now, cmd.cell if cmd.cell is not None else 0, 0.01 * k, 0.4, 4)
        rec.state(now, (p[0], p[1], 1.5), (cmd.velocity[0], cmd.velocity[1], 0.0),
                  (0.0, 0.01, 0.5), "GUIDED", True)
        rec.mavlink(now, "in", 32, 1, 1, bytes(range(40)))
        rec.mavlink(now, "out", 84, 255, 190, b"\xfd\x35" + bytes(51))
        for key in ("fixes", "control", "monitor", "state", "in", "out"):
            calls[key] += 1
        if k == 20:
            rec.event(now, "statustext", "EKF3 IMU0 is using GPS", "info")
            rec.event(now, "failsafe", "fixes stale: hovering", "warning")
            calls["event"] += 2
        p = [p[0] + cmd.velocity[0] * 0.05, p[1] + cmd.velocity[1] * 0.05]
    rec.close("goal")
    rec.close("twice")  # safe
    return calls, rec.counts


def messages(path: Path) -> list[tuple[str, str, str, bytes, int]]:
    """(topic, schema name, schema data, message data, log time) read without the summary."""
    with open(path, "rb") as f:
        return [(c.topic, s.name if s else "", s.data.decode() if s else "", m.data, m.log_time)
                for s, c, m in NonSeekingReader(f).iter_messages(log_time_order=False)]


def test_round_trip_every_channel_valid_and_counted(tmp_path: Path) -> None:
    """Every channel present, every message valid against its schema, counts as sent."""
    path = tmp_path / "f.mcap"
    calls, counts = fly(path)
    msgs = messages(path)
    by_topic: dict[str, int] = {}
    validators: dict[str, jsonschema.Draft202012Validator] = {}
    for topic, name, schema, data, _ in msgs:
        assert name == log.CHANNELS[topic]
        if name not in validators:
            s = json.loads(schema)
            jsonschema.Draft202012Validator.check_schema(s)
            validators[name] = jsonschema.Draft202012Validator(s)
        validators[name].validate(json.loads(data))
        by_topic[topic] = by_topic.get(topic, 0) + 1
    assert set(by_topic) == set(log.CHANNELS), "every channel has messages"
    assert by_topic == counts
    n = calls["control"]
    assert by_topic[log.TOPIC_FIXES] == calls["fixes"] == n
    assert by_topic[log.TOPIC_CONTROL] == by_topic[log.TOPIC_STATE] == n
    assert by_topic[log.TOPIC_TF] == by_topic[log.TOPIC_POSE] == calls["state"]
    assert by_topic[log.TOPIC_MAVLINK_IN] == calls["in"]
    assert by_topic[log.TOPIC_MAVLINK_OUT] == calls["out"]
    assert by_topic[log.TOPIC_MONITOR] == calls["monitor"]
    assert by_topic[log.TOPIC_MAP] == 1 + (n - 1) * DT // log.MAP_REPEAT_NS
    assert by_topic[log.TOPIC_EVENTS] == by_topic[log.TOPIC_LOG] >= calls["event"] + 1


def test_attachments_metadata_and_summary(tmp_path: Path) -> None:
    """Gains and mission stored byte for byte; metadata; a summary section a seeking reader uses."""
    from mcap.reader import make_reader

    path = tmp_path / "f.mcap"
    _, counts = fly(path, steps=30)
    with open(path, "rb") as f:
        reader = make_reader(f)
        attachments = {a.name: (a.media_type, a.data) for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()
    assert attachments["gains.json"] == ("application/json", gains_bytes())
    assert attachments["mission.yaml"] == ("application/yaml", b"name: t\n")
    meta = metadata["lpmav"]
    for key in ("lpmav_version", "link", "autopilot", "command_line", "start_time", "period_s"):
        assert meta[key], key
    assert meta["link"] == "udp:127.0.0.1:14550" and meta["autopilot"] == "ardupilot"
    assert meta["command_line"] == "lpmav fly t.gains.json" and float(meta["period_s"]) == 0.05
    assert metadata["lpmav.end"]["outcome"] == "goal"
    assert summary is not None
    assert summary.statistics.message_count == sum(counts.values())
    for schema in summary.schemas.values():
        assert schema.encoding == "jsonschema"
    for channel in summary.channels.values():
        assert channel.message_encoding == "json"


def test_foxglove_schema_names_and_required_fields() -> None:
    """The names Foxglove matches on, and the fields its JSON schemas require."""
    s = log.schemas()
    time_required = ["sec", "nsec"]
    scene = s["foxglove.SceneUpdate"]
    assert scene["title"] == "foxglove.SceneUpdate"
    assert scene["required"] == ["deletions", "entities"]
    entity = scene["properties"]["entities"]["items"]
    assert entity["required"] == ["timestamp", "frame_id", "id", "lifetime", "frame_locked",
                                  "metadata", "arrows", "cubes", "spheres", "cylinders", "lines",
                                  "triangles", "texts", "models"]
    assert entity["properties"]["timestamp"]["required"] == time_required
    line = entity["properties"]["lines"]["items"]
    assert line["required"] == ["type", "pose", "thickness", "scale_invariant", "points",
                                "color", "colors", "indices"]
    assert [c["const"] for c in line["properties"]["type"]["oneOf"]] == [0, 1, 2]
    tri = entity["properties"]["triangles"]["items"]
    assert tri["required"] == ["pose", "points", "color", "colors", "indices"]
    text = entity["properties"]["texts"]["items"]
    assert text["required"] == ["pose", "billboard", "font_size", "scale_invariant", "color",
                                "text"]
    tf = s["foxglove.FrameTransform"]
    assert tf["required"] == ["timestamp", "parent_frame_id", "child_frame_id", "translation",
                              "rotation"]
    assert tf["properties"]["rotation"]["required"] == ["x", "y", "z", "w"]
    poses = s["foxglove.PosesInFrame"]
    assert poses["required"] == ["timestamp", "frame_id", "poses"]
    assert poses["properties"]["poses"]["items"]["required"] == ["position", "orientation"]
    lg = s["foxglove.Log"]
    assert lg["required"] == ["timestamp", "level", "message", "name", "file", "line"]
    levels = {c["title"]: c["const"] for c in lg["properties"]["level"]["oneOf"]}
    assert levels == {"UNKNOWN": 0, "DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}
    assert log.log_line(0, "failsafe", "x", "warning")["level"] == 3
    for name, schema in s.items():
        assert schema["title"] == name
        jsonschema.Draft202012Validator.check_schema(schema)


def test_foxglove_messages_have_the_right_shapes(tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    fly(path, steps=10)
    msgs = {topic: json.loads(data) for topic, _, _, data, t in messages(path)}
    plan_ = msgs[log.TOPIC_MAP]
    ids = {e["id"] for e in plan_["entities"]}
    assert {"walls", "cells", "free_space", "landmarks", "goal"} <= ids
    assert all(e["frame_id"] == log.MAP_FRAME for e in plan_["entities"])
    tf = msgs[log.TOPIC_TF]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("map", "base_link")
    assert set(tf["timestamp"]) == {"sec", "nsec"}
    q = tf["rotation"]
    assert math.isclose(q["x"] ** 2 + q["y"] ** 2 + q["z"] ** 2 + q["w"] ** 2, 1.0)
    assert math.isclose(q["z"], math.sin(0.25), rel_tol=1e-3)  # yaw 0.5 rad about up


def test_floats_round_trip_exactly_and_nan_becomes_null() -> None:
    x = [0.1 + 0.2, 1 / 3, -2.5e-17, 123456.789012345678]
    assert json.loads(log.dumps({"x": x})) == {"x": x}
    assert json.loads(log.dumps({"v": (math.nan, 1.0), 3: math.inf})) == {"v": [None, 1.0],
                                                                         "3": None}
    np = pytest.importorskip("numpy")
    assert json.loads(log.dumps({np.int64(4): [np.float64(0.5), np.int32(2)]})) == {"4": [0.5, 2]}


def test_unwritable_path_is_a_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError) as e:
        log.Recorder(tmp_path / "no" / "such" / "dir.mcap", table(), controller=ControllerConfig())
    assert e.value.exit_status == 2
    assert "dir.mcap" in str(e.value) and "cannot write the flight log" in str(e.value)


def test_write_errors_stop_recording_without_raising(tmp_path: Path) -> None:
    """A full disk must not stop a flight: the first OSError is kept, later calls are no-ops."""
    rec = log.Recorder(tmp_path / "f.mcap", table(), controller=ControllerConfig(), start_ns=T0)

    def broken(*_: object) -> int:
        raise OSError(28, "No space left on device")

    rec._file.write = broken  # type: ignore[method-assign]
    cmd = Command((0.0, 0.0), None, None, "lost", (0.0, 0.0), None)
    for k in range(3):
        rec.control(T0 + k, {}, None, cmd, None)
        rec.flush()
    rec.close("aborted")
    assert isinstance(rec.error, OSError) and rec.error.errno == 28


def test_recording_from_two_threads(tmp_path: Path) -> None:
    """The loop records controls while a reader thread records MAVLink frames."""
    import threading

    path = tmp_path / "t.mcap"
    rec = log.Recorder(path, table(), controller=ControllerConfig(), start_ns=T0)
    cmd = Command((0.0, 0.0), None, None, "lost", (0.0, 0.0), None)

    def reader() -> None:
        for k in range(2000):
            rec.mavlink(T0 + k, "in", 32, 1, 1, bytes(40))

    thread = threading.Thread(target=reader)
    thread.start()
    for k in range(2000):
        rec.control(T0 + k, {}, None, cmd, None)
    thread.join()
    rec.close("done")
    topics = [t for t, *_ in messages(path)]
    assert topics.count(log.TOPIC_MAVLINK_IN) == topics.count(log.TOPIC_CONTROL) == 2000


CHILD = textwrap.dedent("""
    import sys, time
    from lpmav import gains
    from lpmav.log import recorder as log
    from lpmav.onboard.control import Command, ControllerConfig
    rec = log.Recorder(sys.argv[2], gains.load(sys.argv[1]),
                       controller=ControllerConfig(period_s=0.01))
    cmd = Command((0.1, 0.2), None, 0, "ok", (0.1, 0.2), 1.0)
    k = 0
    while True:
        now = time.time_ns()
        rec.control(now, {0: (1.0, 2.0), 1: (0.5, -1.0)}, None, cmd, (0.2, 0.1, 0.0))
        rec.state(now, (1.0, 2.0, 1.5), (0.1, 0.2, 0.0), (0.0, 0.0, 0.3), "GUIDED", True)
        k += 1
        if k == 30:
            print("running", flush=True)
        if sys.argv[3] == "exit" and k == 60:
            sys.exit(0)  # without close: the atexit hook finishes the file
        time.sleep(0.01)
""")


def _child(tmp_path: Path, mode: str) -> tuple[subprocess.Popen[str], Path]:
    gains_path, path = tmp_path / "t.gains.json", tmp_path / f"{mode}.mcap"
    gains.save(table(), gains_path)
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(gains_path), str(path), mode],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "running"
    return proc, path


def test_sigkill_leaves_a_readable_log(tmp_path: Path) -> None:
    """Killed mid-flight: a linear read without the summary gets all but the last second."""
    proc, path = _child(tmp_path, "kill")
    try:
        time.sleep(1.2)
        killed_ns = time.time_ns()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()  # type: ignore[union-attr]
    steps, times, stopped = [], [], None
    with open(path, "rb") as f:
        try:
            for _, channel, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                if channel.topic == log.TOPIC_CONTROL:
                    steps.append(json.loads(m.data)["step"])
                    times.append(m.log_time)
        except McapError as e:  # the cut end (EndOfFile)
            stopped = e
    assert stopped is not None, "no footer: the reader must hit the cut end"
    assert steps == list(range(len(steps))) and len(steps) >= 30
    lost_s = (killed_ns - times[-1]) / 1e9
    assert 0 <= lost_s < 1.0, f"a kill lost {lost_s:.2f} s"
    flight = replay.read(path)
    assert flight.truncated and len(flight.controls) == len(steps)
    text = replay.format_summary(replay.summarize(flight))
    assert "TRUNCATED" in text


def test_exit_without_close_finishes_the_file(tmp_path: Path) -> None:
    proc, path = _child(tmp_path, "exit")
    assert proc.wait(timeout=20) == 0
    proc.stdout.close()  # type: ignore[union-attr]
    with open(path, "rb") as f:
        records = list(StreamReader(f).records)
    assert type(records[-1]).__name__ == "Footer"
    flight = replay.read(path)
    assert not flight.truncated and dict(flight.end_metadata)["outcome"] == \
        "exited without closing the log"


def test_onboard_path_imports_no_scipy_or_shapely() -> None:
    code = "import sys, lpmav.log.recorder; print(sorted(m for m in ('scipy', 'shapely') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
