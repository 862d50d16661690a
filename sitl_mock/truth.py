"""The ``--truth`` CSV: the true state at every physics step (interfaces.md, Mock autopilot).

Columns: ``t,east,north,up,v_east,v_north,v_up,armed,mode`` (vehicle time in s; mission frame,
m and m/s; armed 0/1; the flavor's mode name as pymavlink prints it), then ``yaw_deg`` (NED heading,
degrees) and ``cell`` (index of the world cell holding the true position, -1 outside every cell,
i.e. in a wall or obstacle). Flushed at least once a second of wall time and on close.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from .vehicle import State

COLUMNS = ("t", "east", "north", "up", "v_east", "v_north", "v_up", "armed", "mode", "yaw_deg",
           "cell")
#: Wall seconds between flushes.
FLUSH_S = 0.5


def row(state: State, *, armed: bool, mode: str, cell: int | None) -> str:
    """One CSV line (no newline).

    >>> row(State(t=0.01, east=1.0, north=2.0), armed=True, mode="GUIDED", cell=0)
    '0.010,1.0000,2.0000,0.0000,0.0000,0.0000,0.0000,1,GUIDED,0.00,0'
    """
    values = (state.east, state.north, state.up, state.v_east, state.v_north, state.v_up)
    return ",".join((f"{state.t:.3f}", *(f"{v:.4f}" for v in values), str(int(armed)), mode,
                     f"{math.degrees(state.yaw_rad):.2f}", str(-1 if cell is None else cell)))


class TruthWriter:
    """Appends rows to the truth file and flushes them on a wall-clock schedule."""

    def __init__(self, path: Path, *, clock: Callable[[], float]) -> None:
        self._file: TextIO = path.open("w", encoding="utf-8", newline="")
        self._clock = clock
        self._file.write(",".join(COLUMNS) + "\n")
        self._file.flush()
        self._last_flush = clock()

    def write(self, line: str) -> None:
        """Add one row; flush if the last flush is FLUSH_S old."""
        self._file.write(line + "\n")
        now = self._clock()
        if now - self._last_flush >= FLUSH_S:
            self._file.flush()
            self._last_flush = now

    def close(self) -> None:
        """Flush and close; safe to call twice."""
        if not self._file.closed:
            self._file.flush()
            self._file.close()
