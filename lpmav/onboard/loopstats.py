"""Timing of the onboard loop: how late each tick ran and how long its work took. Constant memory.

A tick is due every period; its *lateness* is how long after that it started, its *work* the
time from then to the setpoint sent and recorded. A tick later than one period has missed its
setpoint deadline (the loop then skips the missed ticks rather than bursting). Each quantity goes
into a fixed log-spaced histogram, and per ``window_s`` into a (count, sum, max) row, the rows
kept in a bounded list, so an hour-long flight can show whether anything grew; ``tick`` returns
each window's line as it closes, for the flight log (``lpmav fly`` records it as a ``loop``
event, which ``tools/soak.py`` reads).
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

#: Histogram bin edges, seconds: 1 us to 100 s, 10 bins a decade.
_EDGES: tuple[float, ...] = tuple(10.0 ** (k / 10.0) for k in range(-60, 21))
#: At most this many windows are kept (the oldest are merged in pairs beyond it).
MAX_WINDOWS = 512


@dataclass(slots=True)
class _Window:
    start: float
    n: int = 0
    work_sum: float = 0.0
    work_max: float = 0.0
    late_max: float = 0.0
    missed: int = 0


def window_line(index: int, w: _Window) -> str:
    """One window as a line of ``key=value`` (ms), as recorded in the log's ``loop`` events.

    >>> window_line(3, _Window(0.0, 2, 0.002, 0.0015, 0.004, 0))
    'window 3: ticks=2 work_mean_ms=1.000 work_max_ms=1.500 late_max_ms=4.0 missed=0'
    """
    mean = w.work_sum / w.n if w.n else 0.0
    return (f"window {index}: ticks={w.n} work_mean_ms={mean * 1e3:.3f} "
            f"work_max_ms={w.work_max * 1e3:.3f} late_max_ms={w.late_max * 1e3:.1f} "
            f"missed={w.missed}")


class Histogram:
    """Counts in log-spaced bins; quantiles to within a bin (26 %)."""

    def __init__(self) -> None:
        self.counts = [0] * (len(_EDGES) + 1)
        self.n = 0
        self.max = 0.0

    def add(self, x: float) -> None:
        self.counts[bisect.bisect_right(_EDGES, x)] += 1
        self.n += 1
        self.max = max(self.max, x)

    def quantile(self, q: float) -> float:
        """The upper edge of the bin holding quantile ``q`` (0 when empty).

        >>> h = Histogram()
        >>> for x in (1e-3,) * 99 + (1.0,):
        ...     h.add(x)
        >>> round(h.quantile(0.5), 4), round(h.quantile(1.0), 2)
        (0.0013, 1.26)
        """
        if not self.n:
            return 0.0
        rank, seen = q * self.n, 0
        for k, c in enumerate(self.counts):
            seen += c
            if seen >= rank and c:
                return float(_EDGES[k]) if k < len(_EDGES) else math.inf
        return _EDGES[-1]


class LoopStats:
    """Lateness and work of every tick of a loop with period ``period_s`` (seconds)."""

    def __init__(self, period_s: float, *, window_s: float = 60.0) -> None:
        self.period_s, self.window_s = period_s, window_s
        self.lateness, self.work = Histogram(), Histogram()
        self.missed = 0
        self.windows: list[_Window] = []

    def tick(self, t: float, lateness_s: float, work_s: float) -> str | None:
        """One tick that started ``lateness_s`` after it was due (at clock ``t``).

        Returns the line of the window this tick closed (``window_line``), None mostly.
        """
        self.lateness.add(max(0.0, lateness_s))
        self.work.add(max(0.0, work_s))
        late = lateness_s > self.period_s
        self.missed += late
        closed = None
        if not self.windows or t - self.windows[-1].start >= self.window_s:
            if self.windows:
                closed = window_line(len(self.windows) - 1, self.windows[-1])
            self.windows.append(_Window(t))
            if len(self.windows) > MAX_WINDOWS:
                self._merge()
        w = self.windows[-1]
        w.missed += late
        w.n += 1
        w.work_sum += work_s
        w.work_max = max(w.work_max, work_s)
        w.late_max = max(w.late_max, lateness_s)
        return closed

    def _merge(self) -> None:
        merged = []
        for a, b in zip(self.windows[0:-1:2], self.windows[1:-1:2]):
            merged.append(_Window(a.start, a.n + b.n, a.work_sum + b.work_sum,
                                  max(a.work_max, b.work_max), max(a.late_max, b.late_max),
                                  a.missed + b.missed))
        if len(self.windows) % 2 == 0:
            merged.append(self.windows[-2])
        self.windows = merged + [self.windows[-1]]

    def first_last_work_s(self) -> tuple[float, float]:
        """Mean work of the first and of the last complete window (0 when there are none)."""
        full = [w for w in self.windows[:-1] if w.n] or [w for w in self.windows if w.n]
        if not full:
            return 0.0, 0.0
        return full[0].work_sum / full[0].n, full[-1].work_sum / full[-1].n

    def summary(self) -> str:
        """One line: ticks, missed deadlines, lateness and work quantiles, first vs last window."""
        first, last = self.first_last_work_s()
        ms = 1000.0
        return (f"{self.work.n} ticks at {1 / self.period_s:g} Hz, {self.missed} late by more than "
                f"a period (max {self.lateness.max * ms:.1f} ms late, p99 "
                f"{min(self.lateness.quantile(0.99), self.lateness.max) * ms:.1f} ms); work p50 "
                f"{min(self.work.quantile(0.5), self.work.max) * ms:.2f} ms, p99 "
                f"{min(self.work.quantile(0.99), self.work.max) * ms:.2f} "
                f"ms, max {self.work.max * ms:.2f} ms; mean work first window {first * ms:.3f} "
                f"ms, last {last * ms:.3f} ms")
