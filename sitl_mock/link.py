"""The mock's MAVLink connection, with packet loss, latency, reordering and duplicates both ways.

Loss and latency are network faults, so they act per packet on the wall clock: ``--latency MS``
delays every packet by MS milliseconds of wall time in each direction, ``--loss P`` drops each
packet with probability P in each direction. ``--reorder P[,MS]`` holds a packet back MS more
(default 30 ms) with probability P, so later packets overtake it; ``--duplicate P`` delivers a
packet twice (the copy 1 ms later) with probability P. The clock is passed in. While ``cut`` is
set (the ``--link-cut`` test hook, timed by the runner on vehicle time) every packet is dropped
both ways: those sent or received meanwhile, and those still in flight (delayed) when it is due.

``--signing-key FILE`` turns on MAVLink 2 signing as an autopilot with a key installed: every
packet sent is signed, and every packet received unsigned, wrongly signed or replayed is refused
and counted in ``refused`` (by reason). The mock reads the key file itself (64 hex digits, or a
passphrase whose SHA-256 is the key, as MAVProxy's ``signing setup``), sharing no code with lpmav.
"""
from __future__ import annotations

import hashlib
import heapq
import hmac
import itertools
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink import mavutil  # the package sets MAVLINK20 before this import

#: Connection schemes the mock accepts (pymavlink's names; tcpin serves TCP like SITL's 5760).
SCHEMES = ("udpout", "udpin", "udp", "tcpin", "tcp")
#: Delay of a duplicate after its original (s, wall clock).
DUPLICATE_GAP_S = 0.001


class LinkError(Exception):
    """The connection string is wrong or the socket cannot be opened."""


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """Per-direction packet faults: loss, latency, reordering and duplicate probabilities.

    Times are wall-clock seconds.
    """

    loss: float = 0.0
    latency_s: float = 0.0
    reorder: float = 0.0
    reorder_s: float = 0.03
    duplicate: float = 0.0


def check_address(conn: str) -> str:
    """Validate ``scheme:host:port``; returns it unchanged. Raises LinkError.

    >>> check_address("tcpin:127.0.0.1:5760")
    'tcpin:127.0.0.1:5760'
    """
    parts = conn.split(":")
    if len(parts) != 3 or parts[0] not in SCHEMES:
        raise LinkError(f"--link {conn!r}: expected SCHEME:HOST:PORT with SCHEME one of "
                        f"{', '.join(SCHEMES)} (e.g. udpout:127.0.0.1:14550)")
    if not parts[2].isdigit() or not 0 < int(parts[2]) < 65536:
        raise LinkError(f"--link {conn!r}: port must be a number from 1 to 65535")
    return conn


def read_key(path: Path) -> bytes:
    """The 32-byte signing key of a key file: 64 hex digits, else SHA-256 of the passphrase
    (one that is not all hex digits).

    Raises LinkError with a one-line reason.
    """
    try:
        text = path.read_bytes().decode("utf-8").strip()
    except (OSError, UnicodeDecodeError) as e:
        raise LinkError(f"--signing-key {path}: cannot read it as text ({e})") from None
    if not text or "\n" in text:
        raise LinkError(f"--signing-key {path}: expected one line: 64 hex digits or a passphrase")
    if all(c in "0123456789abcdefABCDEF" for c in text):
        if len(text) != 64:
            raise LinkError(f"--signing-key {path}: {len(text)} hex digits; a key is 64")
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


#: A new signed stream may start at most one minute (in 10 us units) behind the mock's clock, as
#: the MAVLink 2 signing spec says: older is a replay of a capture from an earlier session.
NEW_STREAM_SLACK = 6_000_000


class _Verifier:
    """Checks a signed frame: signature first, then that its timestamp is newer on its stream
    (and, on a new stream, at most NEW_STREAM_SLACK behind the mock's own timestamp)."""

    def __init__(self, key: bytes, mav: Any) -> None:
        self.key, self.mav = key, mav
        self.last: dict[tuple[int, int, int], int] = {}
        self.why = ""

    def __call__(self, msgbuf: bytearray, system: int, component: int) -> bool:
        digest = hashlib.sha256(self.key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            self.why = "wrong signature"
            return False
        stamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        stream = (msgbuf[-13], system, component)
        if stamp <= self.last.get(stream, -1):
            self.why = "replayed signature"
            return False
        if stream not in self.last and stamp + NEW_STREAM_SLACK < self.mav.signing.timestamp:
            self.why = "old signature on a new stream"
            return False
        self.last[stream] = stamp
        self.mav.signing.timestamp = max(self.mav.signing.timestamp, stamp)
        return True


class Link:
    """A pymavlink connection that delays, reorders, duplicates and drops packets."""

    def __init__(self, conn: str, *, sysid: int, compid: int, faults: LinkFaults,
                 seed: int | None, signing_key: bytes | None = None) -> None:
        check_address(conn)
        try:
            self._conn: Any = mavutil.mavlink_connection(
                conn, source_system=sysid, source_component=compid, dialect="ardupilotmega",
                autoreconnect=True)
        except (OSError, ValueError) as e:
            raise LinkError(f"--link {conn}: cannot open: {e}") from None
        self._conn.mav.robust_parsing = True
        self.faults = faults
        self._rng = random.Random(None if seed is None else seed + 7919)
        self._order_rng = random.Random(None if seed is None else seed + 104729)
        self._outbox: list[tuple[float, int, bytes]] = []
        self._inbox: list[tuple[float, int, Any]] = []
        self._count = itertools.count()
        self.cut = False
        self.refused: dict[str, int] = {}
        self._verifier: _Verifier | None = None
        if signing_key is not None:
            self._setup_signing(signing_key)

    def _setup_signing(self, key: bytes) -> None:
        mav = self._conn.mav
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.allow_unsigned_callback = None
        mav.signing.link_id = 0
        mav.signing.timestamp = int(max(0.0, time.time() - 1420070400) * 100_000)
        self._verifier = _Verifier(key, mav)
        mav.check_signature = self._verifier

    def send(self, msg: Any, now: float, *, component: int | None = None) -> None:
        """Queue ``msg`` (from ``component``, default the autopilot's) for sending."""
        mav = self._conn.mav
        own = mav.srcComponent
        if component is not None:
            mav.srcComponent = component
        try:
            data = msg.pack(mav)
        finally:
            mav.srcComponent = own
        mav.seq = (mav.seq + 1) % 256   # as MAVLink.send does, so lost packets leave seq gaps
        if self._lost() or self.cut:
            return
        for due in self._arrivals(now):
            if due <= now:
                self._conn.write(data)
            else:
                heapq.heappush(self._outbox, (due, next(self._count), data))

    def receive(self, now: float) -> list[Any]:
        """Messages whose (delayed) arrival time has come; lost ones never arrive."""
        while True:
            try:
                msg = self._conn.recv_msg()
            except OSError:
                msg = None
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self._refuse(msg)
                continue
            if self._lost() or self.cut:
                continue
            for due in self._arrivals(now):
                heapq.heappush(self._inbox, (due, next(self._count), msg))
        ready = []
        while self._inbox and self._inbox[0][0] <= now:
            msg = heapq.heappop(self._inbox)[2]
            if not self.cut:
                ready.append(msg)
        return ready

    def _arrivals(self, now: float) -> list[float]:
        """When a packet sent at ``now`` arrives: once, or twice if duplicated."""
        f = self.faults
        due = now + f.latency_s
        if f.reorder > 0 and self._order_rng.random() < f.reorder:
            due += f.reorder_s
        if f.duplicate > 0 and self._order_rng.random() < f.duplicate:
            return [due, due + DUPLICATE_GAP_S]
        return [due]

    def _refuse(self, msg: Any) -> None:
        reason = str(getattr(msg, "reason", ""))
        if reason == "Invalid signature":
            data = bytes(msg.data)
            signed = len(data) > 2 and data[0] == 0xFD and data[2] & 1
            why = (self._verifier.why if self._verifier else "") if signed else "unsigned"
        elif "CRC" in reason:
            why = "bad CRC"
        else:
            why = "malformed"
        self.refused[why or "wrong signature"] = self.refused.get(why or "wrong signature", 0) + 1

    def restart(self) -> None:
        """The autopilot rebooted: sequence numbers start again, queued packets are gone."""
        self._conn.mav.seq = 0
        self._outbox.clear()

    def flush(self, now: float) -> None:
        """Write the queued packets that are due."""
        while self._outbox and self._outbox[0][0] <= now:
            data = heapq.heappop(self._outbox)[2]
            if not self.cut:
                self._conn.write(data)

    def next_due(self) -> float | None:
        """Wall time of the next queued packet in either direction, if any."""
        times = [q[0][0] for q in (self._outbox, self._inbox) if q]
        return min(times) if times else None

    def fileno(self) -> int | None:
        """The socket to wait on (the listening socket of a TCP server with no client yet)."""
        fd = getattr(self._conn, "fd", None)
        return fd if isinstance(fd, int) and fd >= 0 else None

    def close(self) -> None:
        """Close the connection; queued packets are dropped."""
        try:
            self._conn.close()
        except OSError:
            pass

    def _lost(self) -> bool:
        return self.faults.loss > 0 and self._rng.random() < self.faults.loss
