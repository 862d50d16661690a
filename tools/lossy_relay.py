"""A lossy UDP relay between an autopilot and a ground program, for flying through a bad link.

    python tools/lossy_relay.py --listen 127.0.0.1:22410 --to 127.0.0.1:22411 \
        --loss 0.2 --delay-ms 50-60 --cut-for 1.5 --seed 1

The autopilot sends to ``--listen`` (ArduPilot ``--serial1 udpclient:127.0.0.1:22410``; PX4's
offboard link sends to 14540+N); the relay forwards every datagram to ``--to`` (where ``lpmav fly
--link udp:127.0.0.1:22411`` listens) from a socket of its own, and sends what comes back to the
address the autopilot last sent from. Each datagram, each way, is dropped with probability
``--loss`` and otherwise delivered after a delay drawn uniformly from ``--delay-ms LO-HI`` (so
datagrams less than HI-LO apart may swap). ``--also HOST:PORT`` delivers what the autopilot
sends to a second listener too (a tee: an observer and a fix sender on one PX4 link), and what
either sends back goes to the autopilot. SIGUSR1 starts a cut: nothing passes either way for
``--cut-for`` seconds. SIGTERM or SIGINT stops the relay; it then prints one line of counts
(``relay: up N sent M dropped; down ...; cuts K``) and exits 0.
"""
from __future__ import annotations

import argparse
import heapq
import random
import select
import signal
import socket
import sys
import time
from types import FrameType

from sitl_mock.argtypes import ms_range


def _addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    try:
        return host or "127.0.0.1", int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}") from None


def _probability(text: str) -> float:
    p = float(text)
    if not 0.0 <= p < 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1), got {text!r}")
    return p


class Relay:
    """The relay's state; ``run`` serves until ``stop`` is set (by a signal)."""

    def __init__(self, listen: tuple[str, int], to: tuple[str, int], *, loss: float,
                 delay_s: tuple[float, float], cut_s: float, seed: int | None,
                 also: list[tuple[str, int]] | None = None) -> None:
        self.side_a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the autopilot's side
        self.side_a.bind(listen)
        self.side_b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the ground side
        self.side_b.bind(("127.0.0.1", 0))
        self.to, self.loss, self.delay_s, self.cut_s = to, loss, delay_s, cut_s
        self.also = list(also or [])
        self.rng = random.Random(seed)
        self.autopilot: tuple[str, int] | None = None
        self.queue: list[tuple[float, int, str, bytes]] = []
        self.seq = 0
        self.cut_until = -1.0
        self.cuts = 0
        self.stop = False
        self.counts = {"up": [0, 0], "down": [0, 0]}  # [sent, dropped]; up = autopilot -> ground

    def start_cut(self) -> None:
        self.cut_until = time.monotonic() + self.cut_s
        self.cuts += 1

    def _take(self, way: str, data: bytes, now: float) -> None:
        if now < self.cut_until or self.rng.random() < self.loss:
            self.counts[way][1] += 1
            return
        due = now + self.rng.uniform(*self.delay_s)
        self.seq += 1
        heapq.heappush(self.queue, (due, self.seq, way, data))

    def run(self) -> None:
        while not self.stop:
            now = time.monotonic()
            timeout = 0.05 if not self.queue else max(0.0, min(0.05, self.queue[0][0] - now))
            try:
                ready, _, _ = select.select([self.side_a, self.side_b], [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:  # ICMP port unreachable from a peer not yet listening
                    continue
                if sock is self.side_a:
                    self.autopilot = addr
                    self._take("up", data, now)
                else:
                    self._take("down", data, now)
            while self.queue and self.queue[0][0] <= now:
                _, _, way, data = heapq.heappop(self.queue)
                try:
                    if way == "up":
                        for dest in (self.to, *self.also):
                            self.side_b.sendto(data, dest)
                    elif self.autopilot is not None:
                        self.side_a.sendto(data, self.autopilot)
                    self.counts[way][0] += 1
                except OSError:
                    self.counts[way][1] += 1

    def summary(self) -> str:
        (us, ud), (ds, dd) = self.counts["up"], self.counts["down"]
        return (f"relay: up {us} sent {ud} dropped; down {ds} sent {dd} dropped; "
                f"cuts {self.cuts} of {self.cut_s:g} s")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", type=_addr, required=True, metavar="HOST:PORT",
                   help="where the autopilot sends")
    p.add_argument("--to", type=_addr, required=True, metavar="HOST:PORT",
                   help="where the ground program listens")
    p.add_argument("--also", type=_addr, action="append", default=[], metavar="HOST:PORT",
                   help="deliver the autopilot's datagrams here too (repeatable)")
    p.add_argument("--loss", type=_probability, default=0.0, help="drop probability each way")
    p.add_argument("--delay-ms", type=ms_range, default=(0.0, 0.0), metavar="LO-HI",
                   help="one-way delay, uniform in [LO, HI] ms (default 0)")
    p.add_argument("--cut-for", type=float, default=1.5, metavar="S",
                   help="length of the cut SIGUSR1 starts (default 1.5 s)")
    p.add_argument("--seed", type=int, default=None)
    a = p.parse_args(argv)
    try:
        relay = Relay(a.listen, a.to, loss=a.loss, delay_s=a.delay_ms, cut_s=a.cut_for,
                      seed=a.seed, also=a.also)
    except OSError as e:
        print(f"error: --listen {a.listen[0]}:{a.listen[1]}: {e.strerror}", file=sys.stderr)
        return 2

    def _stop(_sig: int, _frame: FrameType | None) -> None:
        relay.stop = True

    def _cut(_sig: int, _frame: FrameType | None) -> None:
        relay.start_cut()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGUSR1, _cut)
    print(f"relay: {a.listen[0]}:{a.listen[1]} <-> {a.to[0]}:{a.to[1]}, loss {a.loss:g}, "
          f"delay {a.delay_ms[0] * 1e3:g}-{a.delay_ms[1] * 1e3:g} ms", flush=True)
    relay.run()
    print(relay.summary(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
