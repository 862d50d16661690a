"""MAVLink adapter: pure decode/encode helpers, and a ``Link`` that owns the pymavlink connection.

``decode`` turns each message into a frozen, typed one of ``lpmav.onboard.messages`` in the
mission frame (``--origin`` applied; LANDING_TARGET fixes in LOCAL_NED or turned from BODY_FRD by
the heading), and the setpoints take mission-frame vectors: NED exists here and in ``frames``
only. ``Link.decoded`` gives what arrived, decoded.

Messages from anyone but the configured autopilot (system and component id) are counted and
ignored; malformed or absurd fixes never reach the controller. MAVLink 2 throughout.

Everything the link refuses is counted by reason (``LinkStats``) and handed to ``on_reject``
(the flight records it): frames with a bad CRC or length, bytes that are no frame at all, unknown
message ids, and with signing (``Signing``) every frame unsigned, wrongly signed or replayed.
Over UDP each datagram is parsed on its own, so a truncated frame cannot swallow the next one, and
once the autopilot is known (``target_system``/``target_component``) the link sends only to the
address its heartbeats come from (the peer): another sender on the port hears nothing of the
flight, and a frame carrying the autopilot's ids from another address is refused (a rogue sender
cannot pose as the autopilot). The peer moves only after it has been silent ``PEER_SILENT_S``.
"""
from __future__ import annotations

import hashlib
import hmac
import math
import os
import select
import stat
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is imported: MAVLink 2 framing

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from . import frames, messages
from ..errors import LinkError, UsageError

Flavor = messages.Flavor

#: ArduPilot Copter modes (custom_mode) we use or report.
COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER",
                6: "RTL", 7: "CIRCLE", 9: "LAND", 16: "POSHOLD", 17: "BRAKE", 20: "GUIDED_NOGPS",
                21: "SMART_RTL"}
COPTER_MODE_IDS = {name: k for k, name in COPTER_MODES.items()}
#: PX4 main modes (bits 16-23 of custom_mode) and AUTO sub modes (bits 24-31).
PX4_MAIN = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
            7: "STABILIZED", 8: "RATTITUDE"}
PX4_AUTO_SUB = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
                8: "FOLLOW_TARGET", 9: "PRECLAND"}
PX4_MODE_IDS = {"OFFBOARD": (6, 0), "HOLD": (4, 3), "LAND": (4, 6), "POSCTL": (3, 0)}

#: SET_POSITION_TARGET_LOCAL_NED type_mask: use velocity only (ignore position, acceleration,
#: yaw, yaw rate) -- 3527 as ArduPilot and PX4 document; with acceleration: 3079.
MASK_VELOCITY = 3527
MASK_VELOCITY_ACCEL = 3079
#: Position and velocity (feed-forward), no acceleration, yaw or yaw rate: the final approach.
MASK_POSITION_VELOCITY = 3520


#: Message ids of the telemetry a flight asks for (SET_MESSAGE_INTERVAL), by name.
MESSAGE_IDS = {"LOCAL_POSITION_NED": mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
               "ATTITUDE": mav.MAVLINK_MSG_ID_ATTITUDE,
               "EXTENDED_SYS_STATE": mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
               "SYS_STATUS": mav.MAVLINK_MSG_ID_SYS_STATUS}


def flavor_of(heartbeat: Any) -> Flavor | None:
    """The autopilot flavor of a HEARTBEAT, or None for non-autopilots (GCS, cameras)."""
    if heartbeat.autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if heartbeat.autopilot == mav.MAV_AUTOPILOT_PX4:
        return "px4"
    return None


def mode_name(flavor: Flavor, custom_mode: int) -> str:
    """Human mode name of a custom_mode (e.g. GUIDED, OFFBOARD, HOLD)."""
    if flavor == "ardupilot":
        return COPTER_MODES.get(custom_mode, f"MODE{custom_mode}")
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        name = PX4_AUTO_SUB.get(sub, f"AUTO{sub}")
        return "HOLD" if name == "LOITER" else name
    return PX4_MAIN.get(main, f"MAIN{main}")


def guided_mode(flavor: Flavor) -> str:
    """The mode in which the autopilot follows our setpoints."""
    return "GUIDED" if flavor == "ardupilot" else "OFFBOARD"


def hold_mode(flavor: Flavor) -> str:
    """The mode that holds position when we stop (BRAKE stops at once, then we LOITER)."""
    return "LOITER" if flavor == "ardupilot" else "HOLD"


def set_mode_params(flavor: Flavor, name: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE param1..3 for a mode name."""
    flag = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if flavor == "ardupilot":
        return (flag, float(COPTER_MODE_IDS[name]), 0.0)
    main, sub = PX4_MODE_IDS[name]
    return (flag, float(main), float(sub))


#: A fix farther than this (m) is not an indoor landmark: rejected as absurd.
MAX_FIX_M = 1000.0
#: Telemetry beyond these is not an indoor vehicle (m, m/s): refused as absurd.
MAX_POSITION_M = 1.0e5
MAX_SPEED_M_S = 100.0

_LANDED: dict[int, messages.LandedState] = {
    mav.MAV_LANDED_STATE_ON_GROUND: "on_ground", mav.MAV_LANDED_STATE_IN_AIR: "in_air",
    mav.MAV_LANDED_STATE_TAKEOFF: "takeoff", mav.MAV_LANDED_STATE_LANDING: "landing"}


def decode(msg: Any, origin: frames.Origin, heading_rad: float | None) -> messages.Message:
    """One pymavlink message as the flight sees it (``lpmav.onboard.messages``), in the mission
    frame placed by ``origin``; ``heading_rad`` is the vehicle's heading in the mission frame
    (``Attitude.yaw``, None before any), which turns a body-frame fix. Content that cannot be
    used decodes to a ``Refused`` saying why; messages the flight does not read to ``Other``."""
    kind, ids = msg.get_type(), (msg.get_srcSystem(), msg.get_srcComponent())
    decoder = _DECODERS.get(kind)
    if decoder is None:
        return messages.Other(*ids, kind)
    out = decoder(msg, ids, origin, heading_rad)
    return messages.Refused(*ids, kind, out) if isinstance(out, str) else out


def _heartbeat(msg: Any, ids: tuple[int, int], origin: frames.Origin,
               heading_rad: float | None) -> messages.Heartbeat:
    flavor = flavor_of(msg)
    return messages.Heartbeat(*ids, flavor,
                              mode_name(flavor, msg.custom_mode) if flavor is not None else "?",
                              bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED))


def _local_position(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                    heading_rad: float | None) -> messages.LocalPosition | str:
    why = absurd_position(msg)
    if why is not None:
        return why
    east, north = frames.ned_position_to_mission(msg.x, msg.y, origin)
    v_east, v_north = frames.ned_velocity_to_mission(msg.vx, msg.vy, origin)
    return messages.LocalPosition(*ids, int(msg.time_boot_ms), east, north, -msg.z,
                                  v_east, v_north, -msg.vz)


def absurd_position(msg: Any) -> str | None:
    """Why a LOCAL_POSITION_NED cannot be an indoor vehicle's, or None when it can."""
    values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    if not all(math.isfinite(v) for v in values):
        return "non-finite LOCAL_POSITION_NED"
    if max(map(abs, values[:3])) > MAX_POSITION_M or max(map(abs, values[3:])) > MAX_SPEED_M_S:
        return "absurd LOCAL_POSITION_NED"
    return None


def _attitude(msg: Any, ids: tuple[int, int], origin: frames.Origin,
              heading_rad: float | None) -> messages.Attitude | str:
    if not all(math.isfinite(v) for v in (msg.roll, msg.pitch, msg.yaw)):
        return "non-finite ATTITUDE"
    # FRD body angles in NED -> FLU in the mission frame: yaw from mission east, CCW
    return messages.Attitude(*ids, int(msg.time_boot_ms), msg.roll, -msg.pitch,
                             frames.ned_heading_to_mission(msg.yaw, origin))


def _landing_target(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                    heading_rad: float | None) -> messages.LandmarkFix | str:
    why = _fix_problem(msg, heading_rad)
    if why is not None:
        return f"fix rejected: {why}"
    x, y = float(msg.x), float(msg.y)
    if msg.frame == mav.MAV_FRAME_LOCAL_NED:
        fix = frames.local_ned_fix_to_mission(x, y, origin)
    else:
        assert heading_rad is not None
        fix = frames.body_frd_fix_to_mission_by_heading(x, y, heading_rad)
    measured = msg.time_usec * 1e-6 if msg.time_usec > 0 else None
    return messages.LandmarkFix(*ids, int(msg.target_num), fix[0], fix[1], measured)


def _fix_problem(msg: Any, heading_rad: float | None) -> str | None:
    """Why a LANDING_TARGET gives no fix, or None."""
    if not msg.position_valid:
        return "position not valid"
    x, y = float(msg.x), float(msg.y)
    if not (math.isfinite(x) and math.isfinite(y)) or max(abs(x), abs(y)) > MAX_FIX_M:
        return "absurd offset"
    if msg.frame == mav.MAV_FRAME_BODY_FRD and heading_rad is None:
        return "body frame fix before any ATTITUDE"
    if msg.frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_FRD):
        return f"unsupported frame {msg.frame}"
    return None


def _sys_status(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                heading_rad: float | None) -> messages.SysStatus:
    return messages.SysStatus(*ids, int(msg.onboard_control_sensors_enabled),
                              int(msg.onboard_control_sensors_health))


def _extended_sys_state(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                        heading_rad: float | None) -> messages.ExtendedSysState:
    return messages.ExtendedSysState(*ids, _LANDED.get(msg.landed_state, "undefined"))


def _command_ack(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                 heading_rad: float | None) -> messages.CommandAck:
    return messages.CommandAck(*ids, int(msg.command), int(msg.result),
                               int(getattr(msg, "target_system", 0)),
                               int(getattr(msg, "target_component", 0)))


def _param_value(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                 heading_rad: float | None) -> messages.ParamValue:
    name = msg.param_id.rstrip("\x00") if isinstance(msg.param_id, str) else ""
    return messages.ParamValue(*ids, name, float(msg.param_value))


def _status_text(msg: Any, ids: tuple[int, int], origin: frames.Origin,
                 heading_rad: float | None) -> messages.StatusText:
    text = msg.text.rstrip("\x00") if isinstance(msg.text, str) else str(msg.text)
    return messages.StatusText(*ids, text, int(msg.severity))


_DECODERS: dict[str, Callable[[Any, tuple[int, int], frames.Origin, float | None],
                              messages.Message | str]] = {
    "HEARTBEAT": _heartbeat, "LOCAL_POSITION_NED": _local_position, "ATTITUDE": _attitude,
    "LANDING_TARGET": _landing_target, "SYS_STATUS": _sys_status,
    "EXTENDED_SYS_STATE": _extended_sys_state, "COMMAND_ACK": _command_ack,
    "PARAM_VALUE": _param_value, "STATUSTEXT": _status_text}


@dataclass(frozen=True, slots=True)
class Sent:
    """A setpoint as it went on the wire (local NED: ``v_ned`` m/s, ``p_ned`` m in the final
    approach), for the flight log, whose setpoints are recorded as sent."""

    v_ned: tuple[float, float, float]
    p_ned: tuple[float, float, float] | None = None


@dataclass
class LinkStats:
    """Counters of what the link ignored or rejected, by reason (a small fixed set of reasons)."""

    ignored: dict[str, int] = field(default_factory=dict)

    def count(self, reason: str) -> None:
        self.ignored[reason] = self.ignored.get(reason, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.ignored.values())


Tap = Callable[[str, Any, bytes], None]
#: ``on_reject(reason, raw)``: raw is the refused bytes when there are any.
Reject = Callable[[str, bytes], None]

#: Connection kinds that take HOST:PORT.
_NETWORK = ("udp", "udpin", "udpout", "udpbcast", "tcp", "tcpin")


def check_url(url: str) -> None:
    """Raise UsageError (one line: what is wrong, what is expected) for a connection string
    that cannot be opened as written; serial devices and files are left to the system.

    >>> check_url("udp:127.0.0.1:14550")
    >>> check_url("foo:bar")
    Traceback (most recent call last):
    lpmav.errors.UsageError: --link foo:bar: expected udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT or a serial device such as /dev/ttyACM0,57600
    """
    expected = ("expected udp:HOST:PORT (listen), udpout:HOST:PORT, tcp:HOST:PORT or a serial "
                "device such as /dev/ttyACM0,57600")
    kind, sep, rest = url.partition(":")
    if not sep or kind not in _NETWORK:
        if url.startswith(("/", "COM", "com")) or (not sep and Path(url.split(",")[0]).exists()):
            return
        raise UsageError(f"--link {url}: {expected}")
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise UsageError(f"--link {url}: expected {kind}:HOST:PORT with a port 1-65535")


# --- signing --------------------------------------------------------------------------------

#: MAVLink 2 signing timestamps: 10 us units since 2015-01-01 00:00 UTC.
_SIGNING_EPOCH_S = 1420070400
#: A new signed stream may start at most this far (10 us units: one minute) behind our clock.
_NEW_STREAM_SLACK = 6_000_000


def read_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key in a key file. Raises UsageError naming the file.

    The file holds one line: 64 hexadecimal digits (the key itself), or else a passphrase, whose
    SHA-256 is the key, as MAVProxy's ``signing setup PASSPHRASE`` derives it (so one passphrase
    file serves lpmav, the mock and an autopilot set up with MAVProxy; MAVProxy needs ASCII).
    Hexadecimal digits alone but not 64 of them are refused: a damaged key, not a passphrase.
    No message quotes the file's content.

    >>> import tempfile
    >>> with tempfile.NamedTemporaryFile("w", suffix=".key", delete=False) as f:
    ...     _ = f.write("correct horse battery staple\\n")
    >>> read_signing_key(f.name).hex()[:16]
    'c4bbcb1fbec99d65'
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise UsageError(f"--signing-key {path}: {e.strerror or e}") from None
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise UsageError(f"--signing-key {path}: not text; write the key as 64 hexadecimal "
                         "digits or a passphrase on one line") from None
    if not text or "\n" in text:
        raise UsageError(f"--signing-key {path}: expected one line (64 hexadecimal digits or a "
                         f"passphrase), got {'nothing' if not text else 'several lines'}")
    if all(c in "0123456789abcdefABCDEF" for c in text):
        if len(text) != 64:  # a key cut short or padded, not a passphrase: say so
            raise UsageError(f"--signing-key {path}: {len(text)} hexadecimal digits; a key is 64 "
                             "(32 bytes). A passphrase must not be all hexadecimal digits")
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def key_file_exposed(path: str | Path) -> bool:
    """Whether other users may read the key file (it should be mode 600, as an ssh key)."""
    try:
        return bool(Path(path).stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO))
    except OSError:
        return False


def signing_timestamp(now_s: float | None = None) -> int:
    """The MAVLink 2 signing timestamp of a wall-clock time (default: now)."""
    t = time.time() if now_s is None else now_s
    return int(max(0.0, t - _SIGNING_EPOCH_S) * 100_000)


class SignatureCheck:
    """Verifies incoming MAVLink 2 signatures; installed as the parser's ``check_signature``.

    pymavlink's own check records a stream's timestamp before it compares the signature, so one
    forged frame with a far-future timestamp would make every later genuine frame look replayed;
    this one records nothing until the signature holds. ``reason`` says why the last frame failed.
    """

    def __init__(self, key: bytes, mav_: Any) -> None:
        self._key, self._mav = bytes(key), mav_
        self.streams: dict[tuple[int, int, int], int] = {}
        self.reason = ""

    def __call__(self, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        expected = hashlib.sha256(self._key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(msgbuf[-6:])):
            self.reason = "wrong signature"
            return False
        stream = (link_id, src_system, src_component)
        last = self.streams.get(stream)
        if last is not None and timestamp <= last:
            self.reason = "replayed signed frame (timestamp not newer)"
            return False
        if last is None and timestamp + _NEW_STREAM_SLACK < self._mav.signing.timestamp:
            self.reason = "signed frame more than a minute old"
            return False
        self.streams[stream] = timestamp
        self._mav.signing.timestamp = max(self._mav.signing.timestamp, timestamp)
        return True


def _signed_flag(data: bytes | bytearray) -> bool:
    return len(data) > 2 and data[0] == mav.PROTOCOL_MARKER_V2 and bool(
        data[2] & mav.MAVLINK_IFLAG_SIGNED)


def _reset_parser(m: Any) -> None:
    """Empty pymavlink's parse buffer: what is left of one datagram never joins the next."""
    m.buf, m.buf_index, m.expected_length = bytearray(), 0, mav.HEADER_LEN_V1 + 2


def _bad_data_reason(msg: Any, check: SignatureCheck | None) -> str:
    """A short, fixed reason for a BAD_DATA from pymavlink's robust parser."""
    why = str(getattr(msg, "reason", ""))
    if why == "Invalid signature":
        if not _signed_flag(msg.data):
            return "unsigned frame"
        return check.reason if check is not None and check.reason else "wrong signature"
    if why.startswith(("Bad prefix", "invalid MAVLink prefix")):
        return "bytes that are not a MAVLink frame"
    if "CRC" in why:
        return "bad CRC"
    if "length" in why:
        return "bad frame length"
    if "incompat_flags" in why:
        return "unknown header flags"
    return "malformed frame"


# --- the link -------------------------------------------------------------------------------

class Port(Protocol):
    """What a flight uses of its link (``Link`` is one; a test's fake, without sockets, may be
    another): decoded messages in, commands and mission-frame setpoints out."""

    url: str
    stats: LinkStats
    on_reject: Reject | None
    target_system: int
    target_component: int
    origin: frames.Origin
    mav: Any  # only its srcSystem and srcComponent: lpmav's own ids

    def decoded(self, heading: Callable[[], float | None] = ...,
                ) -> Iterable[messages.Message]: ...
    def wait_readable(self, timeout_s: float) -> None: ...
    def reject(self, reason: str, raw: bytes = b"") -> None: ...
    def heartbeat(self) -> None: ...
    def request_param(self, name: str) -> None: ...
    def set_message_interval(self, msg_id: int, rate_hz: float) -> None: ...
    def set_mode(self, flavor: Flavor, name: str) -> None: ...
    def arm(self, arm: bool = True) -> None: ...
    def takeoff(self, altitude_m: float) -> None: ...
    def land(self) -> None: ...
    def velocity_setpoint(self, t_boot_ms: int, v: tuple[float, float, float],
                          accel: tuple[float, float] | None = None) -> Sent: ...
    def position_setpoint(self, t_boot_ms: int, p: tuple[float, float, float],
                          v: tuple[float, float, float]) -> Sent: ...


#: Datagrams read per ``receive`` at most, so a flood cannot hold the loop.
MAX_DATAGRAMS = 2000
_UDP_MAX = 65535
#: The autopilot's address may change (a restarted router) only after this much silence (s):
#: longer than a flight's heartbeat timeout, so no flight in progress changes its peer.
PEER_SILENT_S = 5.0
FROM_ANOTHER_ADDRESS = "the autopilot's ids from another address"


class Link:
    """One MAVLink connection (pymavlink connection string, e.g. ``udp:127.0.0.1:14550``).

    ``tap(direction, msg, raw_bytes)`` sees every message both ways (for the flight recorder);
    ``on_reject(reason, raw)`` every frame refused. With ``signing_key`` every message sent is
    signed and only correctly signed messages are received (MAVLink 2 signing, link id 0).
    """

    def __init__(self, url: str, *, source_system: int = 255, source_component: int = 191,
                 tap: Tap | None = None, signing_key: bytes | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 origin: frames.Origin = frames.Origin()) -> None:
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component,
                                                   dialect="ardupilotmega", autoreconnect=True)
        except Exception as e:  # noqa: BLE001 - pymavlink raises bare Exceptions and OSErrors alike
            raise LinkError(f"cannot open {url}: {e}") from None
        self.url = url
        self.mav = self.conn.mav
        self.mav.robust_parsing = True  # bad frames come back as BAD_DATA, with the reason
        self.stats = LinkStats()
        self.tap = tap
        self.on_reject: Reject | None = None
        self.target_system = 0
        self.target_component = 0
        self.signed = signing_key is not None
        self._check: SignatureCheck | None = None
        if signing_key is not None:
            self._setup_signing(signing_key)
        self._fd = getattr(self.conn, "fd", None)
        self._udp = isinstance(self.conn, mavutil.mavudp)
        self._server = self._udp and bool(self.conn.udp_server)
        self.peer: tuple[str, int] | None = None  # where the autopilot's heartbeats come from
        self._clock = clock
        self._peer_heard = -math.inf
        self.origin = origin  # where the mission frame lies in the vehicle's local frame

    def _setup_signing(self, key: bytes) -> None:
        if len(key) != 32:
            raise UsageError("a MAVLink 2 signing key is 32 bytes")
        self.conn.setup_signing(bytes(key), sign_outgoing=True, allow_unsigned_callback=None,
                                initial_timestamp=signing_timestamp(), link_id=0)
        self._check = SignatureCheck(bytes(key), self.mav)
        self.mav.check_signature = self._check  # see SignatureCheck: pymavlink's is unsafe

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    def wait_readable(self, timeout_s: float) -> None:
        """Sleep until data arrives or the timeout passes."""
        if timeout_s <= 0:
            return
        if self._fd is not None:
            try:
                select.select([self._fd], [], [], timeout_s)
                return
            except (OSError, ValueError):
                pass
        time.sleep(timeout_s)

    def reject(self, reason: str, raw: bytes = b"") -> None:
        """Count a refused frame or message (also for the flight's own checks)."""
        self.stats.count(reason)
        if self.on_reject is not None:
            self.on_reject(reason, raw)

    def receive(self) -> list[Any]:
        """Every message waiting, decoded; refused frames are counted, not returned."""
        if self._udp:
            return self._receive_datagrams()
        out = []
        for _ in range(10_000):
            try:
                msg = self.conn.recv_msg()
            except Exception:  # noqa: BLE001 - a serial or TCP read may fail in many ways
                self.reject("unparsable frame")
                continue
            if msg is None:
                break
            if self._accept(msg):
                out.append(msg)
        return out

    def decoded(self, heading: Callable[[], float | None] = lambda: None
                 ) -> Iterator[messages.Message]:
        """Every message waiting (``receive``), each decoded (``decode``) in the mission frame
        as it is taken, with the vehicle's heading then (``heading()``, mission frame): a
        body-frame fix after an ATTITUDE of the same read is turned by that ATTITUDE's heading
        once the flight has taken it."""
        for msg in self.receive():
            yield decode(msg, self.origin, heading())

    def _receive_datagrams(self) -> list[Any]:
        out: list[Any] = []
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = self.conn.port.recvfrom(_UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ECONNREFUSED after an ICMP port unreachable
                break
            if addr == self.peer:
                self._peer_heard = self._clock()
            accepted = [msg for msg in self._parse_datagram(data)
                        if self._from_peer(msg, addr) and self._accept(msg)]
            for msg in accepted:
                self._note_sender(msg, addr)
            out.extend(accepted)
            if self._server and self.peer is None and accepted:
                self.conn.clients.add(addr)  # until the autopilot is known, answer everyone
        return out

    def _from_peer(self, msg: Any, addr: tuple[str, int]) -> bool:
        """False (and counted) for a frame with the autopilot's ids from another address than
        the autopilot's, while the autopilot is heard (see PEER_SILENT_S)."""
        if (self.peer is None or addr == self.peer or msg.get_type() == "BAD_DATA"
                or (msg.get_srcSystem(), msg.get_srcComponent())
                != (self.target_system, self.target_component)
                or self._clock() - self._peer_heard > PEER_SILENT_S):
            return True
        self.reject(FROM_ANOTHER_ADDRESS, bytes(msg.get_msgbuf()[:64]))
        return False

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """The messages of one datagram; bytes left over are a truncated frame."""
        m = self.mav
        _reset_parser(m)
        try:
            msgs = m.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - robust parsing should not raise; a datagram is lost
            msgs = []
            self.reject("unparsable frame", data[:64])
        if m.buf_len() > 0:
            self.reject("truncated frame", bytes(m.buf[m.buf_index:m.buf_index + 64]))
        _reset_parser(m)
        return msgs

    def _accept(self, msg: Any) -> bool:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.reject(_bad_data_reason(msg, self._check), bytes(msg.data[:64]))
            return False
        if kind.startswith("UNKNOWN_"):
            self.reject("unknown message id", bytes(msg.get_msgbuf()[:64]))
            return False
        if self.tap is not None:
            self.tap("in", msg, bytes(msg.get_msgbuf()))
        return True

    def _note_sender(self, msg: Any, addr: tuple[str, int]) -> None:
        """Pin the autopilot's address once its heartbeat is heard; a server (``udp:``) then
        sends to it alone."""
        if not (self.target_system and msg.get_type() == "HEARTBEAT"
                and msg.get_srcSystem() == self.target_system
                and msg.get_srcComponent() == self.target_component):
            return
        if addr != self.peer:
            self.peer, self._peer_heard = addr, self._clock()
            if self._server:
                self.conn.clients = {addr}
                self.conn.clients_last_alive = {addr: time.time()}

    def send(self, msg: Any) -> None:
        """Send one message (built with ``self.mav.*_encode``), signed when signing is on."""
        try:
            self.mav.send(msg)
        except OSError as e:
            self.stats.count(f"send failed: {e.strerror or e}")
            return
        if self.tap is not None:
            self.tap("out", msg, bytes(msg.get_msgbuf()))

    # --- messages ---------------------------------------------------------------------------

    def heartbeat(self) -> None:
        """Our own heartbeat, as a companion computer."""
        self.send(self.mav.heartbeat_encode(mav.MAV_TYPE_ONBOARD_CONTROLLER,
                                            mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE))

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.target_system, self.target_component,
                                               command, 0, *p))

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ by name (the autopilot answers with PARAM_VALUE)."""
        self.send(self.mav.param_request_read_encode(self.target_system, self.target_component,
                                                     name.encode("ascii"), -1))

    def set_message_interval(self, msg_id: int, rate_hz: float) -> None:
        self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1e6 / rate_hz)

    def set_mode(self, flavor: Flavor, name: str) -> None:
        self.command(mav.MAV_CMD_DO_SET_MODE, *set_mode_params(flavor, name))

    def arm(self, arm: bool = True) -> None:
        self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def takeoff(self, altitude_m: float) -> None:
        self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, altitude_m)

    def land(self) -> None:
        self.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, 0.0)

    def velocity_setpoint(self, t_boot_ms: int, v: tuple[float, float, float],
                          accel: tuple[float, float] | None = None) -> Sent:
        """SET_POSITION_TARGET_LOCAL_NED with a mission-frame velocity ``v`` (east, north, up
        m/s) and, for order 2, a horizontal acceleration (east, north m/s^2)."""
        north, east = frames.mission_velocity_to_ned(v[:2], self.origin)
        v_ned = (north, east, 0.0 - v[2])  # 0.0 - : never a -0.0 on the wire
        a_ned = (0.0, 0.0, 0.0)
        if accel is not None:
            an, ae = frames.mission_velocity_to_ned(accel, self.origin)
            a_ned = (an, ae, 0.0)
        mask = MASK_VELOCITY if accel is None else MASK_VELOCITY_ACCEL
        self.send(self.mav.set_position_target_local_ned_encode(
            t_boot_ms & 0xFFFFFFFF, self.target_system, self.target_component,
            mav.MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, *v_ned, *a_ned, 0.0, 0.0))
        return Sent(v_ned)

    def position_setpoint(self, t_boot_ms: int, p: tuple[float, float, float],
                          v: tuple[float, float, float]) -> Sent:
        """SET_POSITION_TARGET_LOCAL_NED with a mission-frame position ``p`` (east, north, up m)
        and a velocity feed-forward ``v`` (east, north, up m/s): both autopilots then close
        their own position loop."""
        pn, pe = frames.mission_point_to_ned(p[:2], self.origin)
        vn, ve = frames.mission_velocity_to_ned(v[:2], self.origin)
        p_ned, v_ned = (pn, pe, 0.0 - p[2]), (vn, ve, 0.0 - v[2])
        self.send(self.mav.set_position_target_local_ned_encode(
            t_boot_ms & 0xFFFFFFFF, self.target_system, self.target_component,
            mav.MAV_FRAME_LOCAL_NED, MASK_POSITION_VELOCITY, *p_ned, *v_ned,
            0.0, 0.0, 0.0, 0.0, 0.0))
        return Sent(v_ned, p_ned)
