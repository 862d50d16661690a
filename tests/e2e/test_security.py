"""Security and malformed input on the MAVLink link: signing, rogue senders, bad frames.

Unit level: ``lpmav.onboard.link.Link`` fed datagrams on loopback (counted reasons, replay protection,
the autopilot's address pinned). End to end (``lpmav fly`` against the mock, judged from its
``--truth`` as in ``test_fly.py``, whose launcher and judges are reused): a UDP ``Relay`` sits
between the mock and lpmav as a radio both share; it forwards both ways, keeps what it carried (to
replay it later) and injects frames *from the autopilot's own address*, where only signing and
content checks can tell them apart; a second socket is a rogue sender on another address (a
second vehicle, a ground station, or one posing as the autopilot). In every flight that must
succeed, the vehicle reaches the goal without touching a wall, every injected frame is counted
(lpmav's ``ignored:`` line) and recorded (``rejected`` events in the log), and no injected fix
is among the logged controller inputs.
"""
from __future__ import annotations

import base64
import hashlib
import math
import re
import select
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from mcap.stream_reader import StreamReader
from pymavlink.dialects.v20 import ardupilotmega as MAV

from lpmav import cli
from lpmav.log import replay
from lpmav.onboard import link as lpmav_link
from lpmav.onboard.link import Link, signing_timestamp

from sitl_mock.harness import MISSIONS, Flight, Launcher, Running
from sitl_mock.judge import free_udp_port, min_clearance

from .test_fly import assert_goal_reached

BUILDING = MISSIONS / "building.yaml"
PASSPHRASE = "correct horse battery staple 42"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
WRONG_KEY = hashlib.sha256(b"not the fleet key").digest()
#: values no genuine fix has: found among the controller's inputs only if an injection got in
MAGIC = (7.125, -3.375)
GUIDED, LOITER, LAND, STABILIZE = 4, 5, 9, 0
ARMED = MAV.MAV_MODE_FLAG_SAFETY_ARMED | MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


# --- frames ---------------------------------------------------------------------------------------

class Packer:
    """Packs MAVLink 2 frames as ``sysid:compid``; signed with ``key`` when given."""

    def __init__(self, sysid: int = 1, compid: int = 1, *, key: bytes | None = None,
                 timestamp: int | None = None) -> None:
        self.mav = MAV.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 0
            self.mav.signing.timestamp = signing_timestamp() if timestamp is None else timestamp

    def pack(self, msg: Any) -> bytes:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def heartbeat(self, custom_mode: int = GUIDED, base_mode: int = ARMED, *,
                  autopilot: int = MAV.MAV_AUTOPILOT_ARDUPILOTMEGA,
                  kind: int = MAV.MAV_TYPE_QUADROTOR) -> bytes:
        return self.pack(MAV.MAVLink_heartbeat_message(kind, autopilot, base_mode, custom_mode,
                                                       MAV.MAV_STATE_ACTIVE, 3))

    def fix(self, target: int, x: float, y: float, *, time_usec: int = 0,
            valid: int = 1) -> bytes:
        return self.pack(MAV.MAVLink_landing_target_message(
            time_usec, target, MAV.MAV_FRAME_LOCAL_NED, 0, 0, 1.0, 0, 0, x, y, -1.5,
            (1, 0, 0, 0), MAV.LANDING_TARGET_TYPE_VISION_FIDUCIAL, valid))

    def position(self, time_boot_ms: int, x: float, y: float, z: float = -1.5,
                 v: float = 0.0) -> bytes:
        return self.pack(MAV.MAVLink_local_position_ned_message(time_boot_ms, x, y, z, v, v, 0))

    def attitude(self, time_boot_ms: int, yaw: float) -> bytes:
        return self.pack(MAV.MAVLink_attitude_message(time_boot_ms, 0, 0, yaw, 0, 0, 0))

    def ack(self, command: int, result: int, target: tuple[int, int] = (255, 191)) -> bytes:
        return self.pack(MAV.MAVLink_command_ack_message(command, result, 0, 0, *target))

    def command(self, command: int, *params: float) -> bytes:
        p = [*params, *[0.0] * (7 - len(params))]
        return self.pack(MAV.MAVLink_command_long_message(1, 1, command, 0, *p))

    def setpoint(self, v_north: float, v_east: float) -> bytes:
        return self.pack(MAV.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, MAV.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, v_north, v_east, 0, 0, 0, 0, 0, 0))


def truncated(frame: bytes) -> bytes:
    return frame[:-5]


def bad_crc(frame: bytes) -> bytes:
    """The frame with its checksum (the last two bytes of an unsigned frame) broken."""
    return frame[:-2] + bytes([frame[-2] ^ 0x5A, frame[-1]])


def unknown_id(frame: bytes) -> bytes:
    """The frame relabelled as message id 60000 (no dialect has it)."""
    return frame[:7] + (60000).to_bytes(3, "little") + frame[10:]


GARBAGE = b"\x00\x01 not mavlink at all \x7f" * 4


def messages(data: bytes) -> list[Any]:
    """Decode a datagram without checking signatures (to pick frames to replay)."""
    m = MAV.MAVLink(None)
    m.robust_parsing = True
    try:
        return [x for x in m.parse_buffer(data) or [] if x.get_type() != "BAD_DATA"]
    except Exception:  # noqa: BLE001 - not ours to judge here
        return []


def signature(data: bytes) -> tuple[int, int] | None:
    """(link id, timestamp) of a signed frame, None if unsigned."""
    if len(data) < 13 or data[0] != 0xFD or not data[2] & 1:
        return None
    return data[-13], int.from_bytes(data[-12:-6], "little")


# --- the relay ------------------------------------------------------------------------------------

@dataclass
class Relay:
    """A UDP hop between the mock (``udpout`` to ``port``) and lpmav (listening on ``lpmav_port``).

    Forwards every datagram, keeps them (``from_mock``, ``from_lpmav``: arrival time, bytes), and
    ``to_lpmav``/``to_mock`` inject datagrams from its own address, which each side takes for
    the other's. While ``held`` is set, what the mock sends is dropped (lpmav hears no autopilot).
    """

    lpmav_port: int
    held: bool = False
    sock: socket.socket = field(init=False)
    mock: tuple[str, int] | None = None
    from_mock: list[tuple[float, bytes]] = field(default_factory=list)
    from_lpmav: list[tuple[float, bytes]] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.lpmav = ("127.0.0.1", self.lpmav_port)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            try:
                data, addr = self.sock.recvfrom(65535)
            except OSError:  # ECONNREFUSED once lpmav has exited
                continue
            if addr == self.lpmav:
                self.from_lpmav.append((time.monotonic(), data))
                if self.mock is not None:
                    self._send(data, self.mock)
            elif not self.held:
                self.mock = addr
                self.from_mock.append((time.monotonic(), data))
                self._send(data, self.lpmav)

    def _send(self, data: bytes, to: tuple[str, int]) -> None:
        try:
            self.sock.sendto(data, to)
        except OSError:
            pass

    def to_lpmav(self, *datagrams: bytes) -> None:
        for d in datagrams:
            self._send(d, self.lpmav)

    def to_mock(self, *datagrams: bytes) -> None:
        assert self.mock is not None
        for d in datagrams:
            self._send(d, self.mock)

    def captured(self, frames: list[tuple[float, bytes]], kind: str,
                 pred: Callable[[Any], bool] = lambda m: True) -> list[bytes]:
        """Captured datagrams holding exactly one ``kind`` message that satisfies ``pred``."""
        out = []
        for _, data in list(frames):
            msgs = messages(data)
            if len(msgs) == 1 and msgs[0].get_type() == kind and pred(msgs[0]):
                out.append(data)
        return out

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.sock.close()


@pytest.fixture
def relay() -> Iterator[Callable[[], Relay]]:
    """``relay()`` -> a running Relay to a fresh lpmav port; all closed afterwards."""
    made: list[Relay] = []

    def make() -> Relay:
        made.append(Relay(free_udp_port()))
        return made[-1]

    yield make
    for r in made:
        r.close()


def fly_via(launcher: Launcher, r: Relay, gains: Path, *, mock: tuple[str, ...] = (),
            fly: tuple[str, ...] = ()) -> Running:
    """A building flight from NEAR with the mock talking to lpmav through ``r`` (the later
    ``--link`` of each command line overrides the launcher's own)."""
    return launcher(BUILDING, gains, log=True, mock=(*mock, "--link", f"udpout:127.0.0.1:{r.port}"),
                    fly=(*fly, "--link", f"udp:127.0.0.1:{r.lpmav_port}"))


def keep_sending(run: Running, seconds: float, send: Callable[[int], None],
                 period_s: float = 0.05) -> int:
    """Call ``send(k)`` every ``period_s`` for ``seconds`` or until lpmav exits; rounds done."""
    end, k = time.monotonic() + seconds, 0
    while time.monotonic() < end and run.fly.poll() is None:
        send(k)
        k += 1
        time.sleep(period_s)
    return k


# --- judging the output and the log ---------------------------------------------------------------

def ignored(flight: Flight) -> dict[str, int]:
    """lpmav's ``ignored: N reason, ...`` line as {reason: N}."""
    line = next((ln for ln in flight.lines if ln.startswith("ignored: ")), "")
    return {m.group(2): int(m.group(1))
            for m in re.finditer(r"(\d+) (.+?)(?=, \d+ |$)", line[len("ignored: "):])}


def rejected_events(log: replay.FlightLog) -> str:
    return "\n".join(e.text for e in log.events if e.kind == "rejected")


def log_plaintext(path: Path) -> bytes:
    """Every byte a log holds once decompressed: messages, metadata, attachments, schemas."""
    parts: list[bytes] = []
    with path.open("rb") as f:
        for record in StreamReader(f, skip_magic=False).records:
            for name in ("data", "metadata", "name", "encoding", "media_type"):
                value = getattr(record, name, None)
                if isinstance(value, bytes):
                    parts.append(value)
                elif isinstance(value, str):
                    parts.append(value.encode())
                elif isinstance(value, dict):
                    parts.append(repr(value).encode())
    return b"\n".join(parts)


def assert_inputs_clean(log: replay.FlightLog, n_landmarks: int) -> int:
    """No logged controller input is an injected fix; returns the number of steps checked."""
    assert log.controls, "no controller steps logged"
    for c in log.controls:
        for lid, (de, dn) in c.fixes:
            assert 0 <= lid < n_landmarks, f"unknown landmark {lid} reached the controller"
            assert math.isfinite(de) and math.isfinite(dn) and max(abs(de), abs(dn)) < 100
            assert (round(de, 3), round(dn, 3)) not in (MAGIC, (MAGIC[1], MAGIC[0])), c
    return len(log.controls)


def secret_forms() -> dict[str, bytes]:
    return {"passphrase": PASSPHRASE.encode(), "key hex": KEY.hex().encode(),
            "key HEX": KEY.hex().upper().encode(), "key bytes": KEY,
            "key base64": base64.b64encode(KEY)}


def assert_no_secret(where: str, data: bytes) -> None:
    for name, form in secret_forms().items():
        assert form not in data, f"the {name} appears in {where}"


def write_key(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text + "\n", encoding="utf-8")
    path.chmod(mode)
    return path


# --- unit level: the link's parser ----------------------------------------------------------------

class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def wire() -> Iterator[Callable[..., tuple[Link, Callable[..., list[str]], list[str]]]]:
    """``wire(key=None, clock=...)`` -> (link listening on loopback, feed, reasons).

    ``feed(*datagrams, sender=0)`` sends them from sender socket 0 or 1 and returns the types
    of the messages the link passed on; ``reasons`` lists every refusal in order."""
    made: list[tuple[Link, list[socket.socket]]] = []

    def make(key: bytes | None = None, clock: Callable[[], float] = time.monotonic
             ) -> tuple[Link, Callable[..., list[str]], list[str]]:
        link = Link("udpin:127.0.0.1:0", signing_key=key, clock=clock)
        reasons: list[str] = []
        link.on_reject = lambda why, raw: reasons.append(why)
        port = link.conn.port.getsockname()[1]
        senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
        for s in senders:
            s.bind(("127.0.0.1", 0))
        made.append((link, senders))

        def feed(*datagrams: bytes, sender: int = 0) -> list[str]:
            for d in datagrams:
                senders[sender].sendto(d, ("127.0.0.1", port))
            out: list[str] = []
            start, deadline = len(reasons), time.monotonic() + 5.0
            while time.monotonic() < deadline:  # until every datagram is read (or refused)
                before = len(reasons)
                got = link.receive()
                out += [m.get_type() for m in got]
                done = len(out) + len(reasons) - start >= len(datagrams)
                if done and not got and before == len(reasons):
                    break
                link.wait_readable(0.02)
            return out
        return link, feed, reasons

    yield make
    for link, senders in made:
        link.close()
        for s in senders:
            s.close()


def test_link_counts_malformed_frames(wire: Any) -> None:
    """Truncated, bad-CRC, garbage and unknown-id datagrams are each counted under their own
    reason and passed on to nobody; good frames around them still arrive."""
    link, feed, reasons = wire()
    p = Packer()
    hb = p.heartbeat()
    assert feed(hb) == ["HEARTBEAT"]
    bad = {"truncated frame": truncated(p.heartbeat()), "bad CRC": bad_crc(p.position(5, 1, 2)),
           "bytes that are not a MAVLink frame": GARBAGE,
           "unknown message id": unknown_id(p.heartbeat())}
    for why, data in bad.items():
        reasons.clear()
        assert feed(data) == [], why
        assert reasons == [why]
    assert feed(p.heartbeat() + p.fix(0, 1.0, 2.0)) == ["HEARTBEAT", "LANDING_TARGET"]
    assert link.stats.ignored == dict.fromkeys(bad, 1)


def test_link_signing_refuses_unsigned_wrong_and_replayed(wire: Any) -> None:
    """With a key: unsigned and wrongly signed frames are refused; a frame seen before, or
    older than the newest of its stream, is refused as replayed; one forged far-future
    timestamp does not lock the genuine stream out (pymavlink's own check would)."""
    _, feed, reasons = wire(KEY)
    good = Packer(key=KEY)
    first = good.heartbeat()
    assert feed(first) == ["HEARTBEAT"]
    assert feed(Packer().heartbeat()) == []
    assert feed(Packer(key=WRONG_KEY).heartbeat()) == []
    assert feed(first) == []                                   # the same frame again
    old = Packer(key=KEY, timestamp=signature(first)[1] - 100)  # type: ignore[index]
    assert feed(old.fix(0, *MAGIC)) == []                      # captured earlier on this stream
    forged = Packer(key=WRONG_KEY, timestamp=signing_timestamp() + 10**9)
    assert feed(forged.heartbeat()) == []
    assert feed(good.heartbeat(), good.fix(0, 1.0, 2.0)) == ["HEARTBEAT", "LANDING_TARGET"]
    stale = Packer(7, 1, key=KEY, timestamp=signing_timestamp() - 120 * 100_000)
    assert feed(stale.heartbeat()) == []                       # a new stream two minutes old
    assert reasons == ["unsigned frame", "wrong signature",
                       "replayed signed frame (timestamp not newer)",
                       "replayed signed frame (timestamp not newer)", "wrong signature",
                       "signed frame more than a minute old"]


def test_link_pins_the_autopilot_address(wire: Any) -> None:
    """Once the autopilot is known, frames with its ids from another address are refused (a
    rogue posing as it), other ids pass (for the flight to judge), and the peer moves only
    after PEER_SILENT_S of silence."""
    clock = FakeClock()
    link, feed, reasons = wire(clock=clock)
    p = Packer(1, 1)
    assert feed(p.heartbeat()) == ["HEARTBEAT"]
    link.target_system, link.target_component = 1, 1
    assert feed(p.heartbeat()) == ["HEARTBEAT"] and link.peer is not None
    peer = link.peer
    assert feed(p.heartbeat(LOITER), p.fix(0, *MAGIC), sender=1) == []
    assert reasons == [lpmav_link.FROM_ANOTHER_ADDRESS] * 2
    assert feed(Packer(2, 1).heartbeat(), Packer(1, 100).fix(0, 1, 1), sender=1) == [
        "HEARTBEAT", "LANDING_TARGET"]
    assert link.peer == peer and link.conn.clients == {peer}
    clock.t += lpmav_link.PEER_SILENT_S + 0.1
    assert feed(p.heartbeat(), sender=1) == ["HEARTBEAT"]
    assert link.peer != peer


@pytest.mark.parametrize("content, why", [
    (None, "No such file"), ("", "expected one line"), ("a" * 63, "63 hexadecimal digits"),
    ("ab" * 33, "66 hexadecimal digits"), ("first secret\nsecond secret", "several lines")],
    ids=("missing", "empty", "63-hex", "66-hex", "two-lines"))
def test_bad_key_file(tmp_path: Path, tables: dict[str, Path], capsys: pytest.CaptureFixture[str],
                      content: str | None, why: str) -> None:
    """lpmav and the mock refuse a bad key file with one ``error:`` line, exit 2, quoting
    nothing of the file."""
    from sitl_mock.__main__ import main as mock_main
    key = tmp_path / "fleet.key"
    if content is not None:
        key.write_text(content, encoding="utf-8")
    status = cli.main(["fly", str(tables["building"]), "--link", "udp:127.0.0.1:1",
                       "--signing-key", str(key), "--no-log"])
    out = capsys.readouterr()
    assert status == 2 and out.out == ""
    lines = out.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: --signing-key ") and why in lines[0]
    for secret in (content or "").split():
        assert secret not in out.err
    mock_status = mock_main([str(BUILDING), "--link", "udpout:127.0.0.1:9",
                             "--signing-key", str(key)])
    err = capsys.readouterr().err.splitlines()
    assert mock_status == 2 and len(err) == 1 and err[0].startswith("error: --signing-key")
    for secret in (content or "").split():
        assert secret not in err[0]


# --- end to end -----------------------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("mock_key", [None, WRONG_KEY], ids=("unsigned-autopilot", "other-key"))
def test_signing_refuses_an_autopilot_without_the_key(launch: Launcher, tables: dict[str, Path],
                                                      tmp_path: Path, mock_key: bytes | None
                                                      ) -> None:
    """lpmav with a key hears only unsigned (or wrongly signed) heartbeats: it gives up after
    --connect-timeout with one line naming the cause, commands nothing, and leaks no key. A key
    file others may read draws a warning."""
    key = write_key(tmp_path / "fleet.key", PASSPHRASE, mode=0o644)
    mock: tuple[str, ...] = ()
    if mock_key is not None:
        mock = ("--signing-key", str(write_key(tmp_path / "other.key", mock_key.hex())))
    flight = launch(BUILDING, tables["building"], mock=mock,
                    fly=("--signing-key", str(key), "--connect-timeout", "3")
                    ).finish(timeout=30, settle_s=0.1)
    assert flight.status == 1, flight.out
    cause = "unsigned frame" if mock_key is None else "wrong signature"
    last = flight.lines[-1]
    assert re.match(r"aborted: no autopilot heartbeat on udp:127\.0\.0\.1:\d+ within 3 s \(\d+ "
                    rf"frames refused, most as {cause}: is --signing-key the autopilot's key", last)
    assert any(ln.startswith("warning: --signing-key") and "chmod 600" in ln
               for ln in flight.lines), flight.out
    assert "(0 setpoints)" in last and not flight.truth.armed.any()
    assert_no_secret("lpmav's output", flight.out.encode())
    print(last)


@pytest.mark.e2e
def test_signed_flight_refuses_forged_and_replayed_frames(launch: Launcher, relay: Any,
                                                         tables: dict[str, Path],
                                                         tmp_path: Path) -> None:
    """lpmav (passphrase file) and the mock (the same key as 64 hex digits) sign everything and
    the building is flown to the goal. Meanwhile, from the autopilot's own address: unsigned and
    wrongly signed heartbeats (LOITER, disarmed), fixes and acks, and replays of the mock's own
    frames captured earlier (its pre-flight heartbeats, its first fixes); and towards the mock,
    from lpmav's address: unsigned and wrongly signed LAND, disarm and full-speed setpoints, and
    replays of lpmav's own commands. Nothing of it is obeyed; lpmav counts and logs it, the mock
    counts it; after the flight a replayed GUIDED command does not take the vehicle out of
    LOITER. The key appears nowhere: output, mock output, log (decompressed), command line."""
    r = relay()
    fleet = write_key(tmp_path / "fleet.key", PASSPHRASE)
    mock_key = write_key(tmp_path / "mock.key", KEY.hex())
    run = fly_via(launch, r, tables["building"], mock=("--signing-key", str(mock_key)),
                  fly=("--signing-key", str(fleet), "--sysid", "1"))
    run.wait_line(r"^airborne:", timeout=40)
    hb_pre = r.captured(r.from_mock, "HEARTBEAT",
                        lambda m: not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
    fixes_old = r.captured(r.from_mock, "LANDING_TARGET")[:20]
    assert hb_pre and fixes_old, "nothing captured to replay"
    unsigned, wrong = Packer(), Packer(key=WRONG_KEY)
    lp_unsigned, lp_wrong = Packer(255, 191), Packer(255, 191, key=WRONG_KEY)

    def inject(k: int) -> None:
        for p in (unsigned, wrong):
            r.to_lpmav(p.heartbeat(LOITER, 0), p.fix(k % 4, *MAGIC), p.ack(
                MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_DENIED))
        r.to_lpmav(hb_pre[k % len(hb_pre)], fixes_old[k % len(fixes_old)])
        for p in (lp_unsigned, lp_wrong):
            r.to_mock(p.command(MAV.MAV_CMD_DO_SET_MODE, 1, LAND),
                      p.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196), p.setpoint(3.0, -3.0))
    rounds = keep_sending(run, 4.0, inject)
    assert rounds >= 20, "lpmav ended before the injections"
    assert run.fly.wait(timeout=60) is not None
    # the flight is over, the vehicle holds in LOITER: replay lpmav's GUIDED and takeoff commands
    mode_cmds = r.captured(r.from_lpmav, "COMMAND_LONG", lambda m: m.command ==
                           MAV.MAV_CMD_DO_SET_MODE and m.param2 == GUIDED)
    takeoffs = r.captured(r.from_lpmav, "COMMAND_LONG", lambda m: m.command ==
                          MAV.MAV_CMD_NAV_TAKEOFF)
    assert mode_cmds and takeoffs
    for _ in range(5):
        r.to_mock(*mode_cmds, *takeoffs)
        time.sleep(0.1)
    time.sleep(0.5)
    flight = run.finish(timeout=60, settle_s=0.3)
    assert_goal_reached(flight)
    truth = flight.truth
    assert set(truth.mode) <= {"STABILIZE", "GUIDED", "LOITER"}, "obeyed a forged LAND"
    loiter = truth.t[truth.mode.index("LOITER")]
    assert truth.modes_from(loiter) == {"LOITER"}, "obeyed a replayed GUIDED command"
    armed_from = truth.t[truth.armed.argmax()]
    assert truth.armed[truth.t >= armed_from].all(), "obeyed a forged disarm"
    counts = ignored(flight)
    for why in ("unsigned frame", "wrong signature", "replayed signed frame (timestamp not newer)"):
        assert counts.get(why, 0) >= rounds, (why, counts)
    mock_err = run.mock_err.read_text(encoding="utf-8")
    summary = mock_err.split("sitl_mock: refused ", 1)[-1].splitlines()[0]
    refused = {why: int(n) for n, why in re.findall(r"(\d+) ([a-z ]+?)(?:,|$)", summary)}
    assert refused.get("unsigned", 0) >= 3 * rounds, refused
    assert refused.get("wrong signature", 0) >= 3 * rounds, refused
    assert refused.get("replayed signature", 0) >= 5 * (len(mode_cmds) + len(takeoffs)), refused
    # the protocol: link id 0, 48-bit timestamps near the wall clock, increasing on each stream
    for frames in (r.from_lpmav, r.from_mock):
        sigs = [signature(d) for _, d in frames]
        assert all(s is not None and s[0] == 0 for s in sigs)
        stamps = [s[1] for s in sigs if s is not None]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
        assert abs(stamps[-1] - signing_timestamp()) < 120 * 100_000
    assert flight.log is not None
    log = replay.read(flight.log)
    assert "<redacted>" in (log.meta("command_line") or "")
    assert str(fleet) not in (log.meta("command_line") or "")
    text = rejected_events(log)
    for why in ("unsigned frame", "wrong signature", "replayed signed frame"):
        assert f"first {why}" in text, text
    steps = assert_inputs_clean(log, len(log.table.landmarks) if log.table else 0)
    assert_no_secret("lpmav's output", flight.out.encode())
    assert_no_secret("the mock's output", mock_err.encode())
    assert_no_secret("the flight log", log_plaintext(flight.log))
    assert_no_secret("the raw log file", flight.log.read_bytes())
    print(f"{rounds} injection rounds; lpmav ignored {counts}; mock refused {refused}; "
          f"{steps} controller steps clean; {flight.summary()}")


@pytest.mark.e2e
def test_rogue_senders_and_malformed_frames_do_not_steer(launch: Launcher, relay: Any,
                                                         tables: dict[str, Path]) -> None:
    """No signing. A second vehicle (system 2) and a ground station (255:190) on another
    address send heartbeats (LOITER), fixes, positions, mode commands and acks from before the
    connection on; once airborne the rogue also poses as the autopilot (1:1). From the
    autopilot's own address come truncated frames, bad CRCs, garbage, unknown message ids, NaN
    and infinite fixes, fixes of unknown landmarks and absurd ones, NaN and absurd positions and
    a NaN attitude whose times since boot would fake a reboot or freeze the telemetry. The
    flight still reaches the goal; every kind is counted, logged, and kept from the controller."""
    r = relay()
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue.bind(("127.0.0.1", 0))
    try:
        r.held = True  # the rogue vehicle is heard first
        run = fly_via(launch, r, tables["building"], fly=("--sysid", "1"))
        vehicle2, gcs, poser, auto = Packer(2, 1), Packer(255, 190), Packer(1, 1), Packer(1, 1)

        def from_rogue(*datagrams: bytes) -> None:
            for d in datagrams:
                try:
                    rogue.sendto(d, r.lpmav)
                except OSError:  # ECONNREFUSED: lpmav not listening (yet, or any more)
                    pass

        def second_vehicle(k: int) -> None:
            from_rogue(vehicle2.heartbeat(LOITER), vehicle2.position(10**6 + k, 3.0, 3.0),
                       vehicle2.fix(k % 4, *MAGIC), vehicle2.ack(MAV.MAV_CMD_DO_SET_MODE,
                                                                 MAV.MAV_RESULT_DENIED),
                       gcs.heartbeat(0, 0, autopilot=MAV.MAV_AUTOPILOT_INVALID,
                                     kind=MAV.MAV_TYPE_GCS),
                       gcs.command(MAV.MAV_CMD_DO_SET_MODE, 1, LAND))
        run.wait_line(r"^waiting for an autopilot heartbeat", timeout=30)
        keep_sending(run, 0.5, second_vehicle, period_s=0.1)
        r.held = False
        keep_sending(run, 1.0, second_vehicle, period_s=0.1)  # lpmav connects meanwhile
        run.wait_line(r"^airborne:", timeout=40)

        def inject(k: int) -> None:
            second_vehicle(k)
            from_rogue(poser.heartbeat(LOITER), poser.fix(k % 4, *MAGIC),
                       poser.position(0, 5.0, 5.0), poser.ack(MAV.MAV_CMD_DO_SET_MODE,
                                                              MAV.MAV_RESULT_DENIED))
            r.to_lpmav(truncated(auto.heartbeat()), bad_crc(auto.fix(1, *MAGIC)), GARBAGE,
                       unknown_id(auto.heartbeat()), auto.fix(0, math.nan, 1.0),
                       auto.fix(1, 1.0, math.inf), auto.fix(200, *MAGIC), auto.fix(2, 1e6, 0),
                       auto.fix(3, *MAGIC, valid=0), auto.position(0, math.nan, 0),
                       auto.position(0xFFFFFF00, 1e9, 0), auto.position(0xFFFFFF00, 1, 1, v=1e4),
                       auto.attitude(0, math.nan),
                       auto.ack(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_RESULT_DENIED, (255, 190)))
        rounds = keep_sending(run, 4.0, inject)
        assert rounds >= 20, "lpmav ended before the injections"
        flight = run.finish(timeout=60)
    finally:
        rogue.close()
    assert_goal_reached(flight)
    counts = ignored(flight)
    expected = {
        "heartbeat of an autopilot other than --sysid/--compid": 1,
        "from another system or component": 4 * rounds,   # system 2 and the GCS
        "fix not from the fix source (see --fix-source)": rounds,
        lpmav_link.FROM_ANOTHER_ADDRESS: 4 * rounds,
        "truncated frame": rounds, "bad CRC": rounds,
        "bytes that are not a MAVLink frame": rounds, "unknown message id": rounds,
        "fix rejected: absurd offset": 3 * rounds, "fix of an unknown landmark id": rounds,
        "fix rejected: position not valid": rounds,
        "non-finite LOCAL_POSITION_NED": rounds, "absurd LOCAL_POSITION_NED": 2 * rounds,
        "non-finite ATTITUDE": rounds, "COMMAND_ACK addressed to another system": rounds}
    short = {why: (counts.get(why, 0), n) for why, n in expected.items() if counts.get(why, 0) < n}
    assert not short, f"counted fewer than injected (got, want): {short}; all: {counts}"
    assert "rebooted" not in flight.out and "pilot took over" not in flight.out
    assert flight.log is not None
    log = replay.read(flight.log)
    text = rejected_events(log)
    missing = [why for why in expected if f"first {why}" not in text]
    assert not missing, f"no 'rejected' event for {missing}:\n{text}"
    steps = assert_inputs_clean(log, len(log.table.landmarks) if log.table else 0)
    print(f"{rounds} injection rounds; lpmav ignored {counts}; {steps} controller steps clean; "
          f"{flight.summary()}")


@pytest.mark.e2e
def test_fixes_from_a_companion_only_with_fix_source(launch: Launcher,
                                                     tables: dict[str, Path]) -> None:
    """The mock sends its fixes as component 100 (a companion camera). With --fix-source 1:100
    lpmav flies to the goal; without it those fixes are refused, so lpmav, airborne with no
    fixes, hovers and aborts after --lost-timeout, the vehicle held safe in LOITER."""
    gains = tables["building"]
    with_source = launch(BUILDING, gains, mock=("--fix-compid", "100"),
                         fly=("--fix-source", "1:100"))
    without = launch(BUILDING, gains, mock=("--fix-compid", "100"), fly=("--lost-timeout", "1"))
    ok = with_source.finish(timeout=60)
    refused = without.finish(timeout=60)
    assert_goal_reached(ok)
    assert "fix not from the fix source (see --fix-source)" not in ignored(ok)
    assert refused.status == 1, refused.out
    assert re.search(r"aborted: fixes (lost|stale) for 1\.\d s: abort", refused.lines[-1])
    assert ignored(refused).get("fix not from the fix source (see --fix-source)", 0) > 20
    min_clearance(refused.truth, refused.world)
    assert refused.truth.mode[-1] == "LOITER" and refused.truth.up[-1] > 1.0
    print(f"with --fix-source: {ok.summary()}\nwithout: {refused.summary()}")


@pytest.mark.e2e
def test_signed_mock_ignores_unsigned_commands(sitl: Any, tmp_path: Path) -> None:
    """The mock with a key answers no unsigned or wrongly signed command, nor one signed with
    its key but stamped two minutes back on a new stream (a capture of an earlier session): the
    vehicle stays disarmed. It obeys the same commands signed with its key now, and counts what
    it refused by reason."""
    key = write_key(tmp_path / "mock.key", KEY.hex())
    run = sitl(BUILDING, "--signing-key", str(key), "--speedup", "4", "--ready-after", "0",
               truth=False)
    run.wait("HEARTBEAT", timeout=10)
    arm = (MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    guided = (MAV.MAV_CMD_DO_SET_MODE, 1.0, float(GUIDED))
    tries = ((None, 0.0), (WRONG_KEY, 0.0), (KEY, -120.0), (KEY, 0.0))
    for signing, back_s in tries:
        if signing is not None:  # and still hear the mock, whatever its signatures
            run.conn.setup_signing(signing, sign_outgoing=True, link_id=0,
                                   initial_timestamp=signing_timestamp(time.time() + back_s),
                                   allow_unsigned_callback=lambda mav, msg_id: True)
        for command in (guided, arm):
            run.conn.mav.command_long_send(1, 1, *command[:1], 0, *command[1:],
                                           *[0.0] * (8 - len(command)))
            time.sleep(0.05)
        if (signing, back_s) != (KEY, 0.0):
            with pytest.raises(AssertionError, match="no COMMAND_ACK"):
                run.wait("COMMAND_ACK", timeout=1.0)
            hb = run.wait("HEARTBEAT", timeout=3)
            assert not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
        else:
            run.wait("HEARTBEAT", lambda m: bool(m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED),
                     timeout=5)
    assert run.stop() == 0
    err = run.proc.stderr.read().decode() if run.proc.stderr is not None else ""
    assert "refused 2 old signature on a new stream, 2 unsigned, 2 wrong signature" in err, err
