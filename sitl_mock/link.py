"""The mock's MAVLink connection, with packet loss and latency both ways.

Loss and latency are network faults, so they act per packet on the wall clock: ``--latency MS``
delays every packet by MS milliseconds of wall time in each direction (order kept), ``--loss P``
drops each packet with probability P in each direction. The clock is passed in. While ``cut`` is
set (the ``--link-cut`` test hook, timed by the runner on vehicle time) every packet is dropped
both ways: those sent or received meanwhile, and those still in flight (delayed) when it is due.
"""
from __future__ import annotations

import random
from collections import deque
from dataclasses import dataclass
from typing import Any

from pymavlink import mavutil  # the package sets MAVLINK20 before this import

#: Connection schemes the mock accepts (pymavlink's names; tcpin serves TCP like SITL's 5760).
SCHEMES = ("udpout", "udpin", "udp", "tcpin", "tcp")


class LinkError(Exception):
    """The connection string is wrong or the socket cannot be opened."""


@dataclass(frozen=True, slots=True)
class LinkFaults:
    """Per-direction packet loss probability and one-way latency (wall-clock seconds)."""

    loss: float = 0.0
    latency_s: float = 0.0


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


class Link:
    """A pymavlink connection that delays and drops packets; messages are pymavlink objects."""

    def __init__(self, conn: str, *, sysid: int, compid: int, faults: LinkFaults,
                 seed: int | None) -> None:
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
        self._outbox: deque[tuple[float, bytes]] = deque()
        self._inbox: deque[tuple[float, Any]] = deque()
        self.cut = False

    def send(self, msg: Any, now: float) -> None:
        """Queue ``msg`` for sending; it leaves after the latency unless it is lost."""
        mav = self._conn.mav
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256   # as MAVLink.send does, so lost packets leave seq gaps
        if self._lost() or self.cut:
            return
        if self.faults.latency_s <= 0:
            self._conn.write(data)
        else:
            self._outbox.append((now + self.faults.latency_s, data))

    def receive(self, now: float) -> list[Any]:
        """Messages whose (delayed) arrival time has come; lost ones never arrive."""
        while True:
            try:
                msg = self._conn.recv_msg()
            except OSError:
                msg = None
            if msg is None:
                break
            if msg.get_type() != "BAD_DATA" and not self._lost() and not self.cut:
                self._inbox.append((now + self.faults.latency_s, msg))
        ready = []
        while self._inbox and self._inbox[0][0] <= now:
            msg = self._inbox.popleft()[1]
            if not self.cut:
                ready.append(msg)
        return ready

    def flush(self, now: float) -> None:
        """Write the queued packets that are due."""
        while self._outbox and self._outbox[0][0] <= now:
            data = self._outbox.popleft()[1]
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
