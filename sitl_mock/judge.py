"""The judge of a mock flight, shared by the e2e tests and tools/ (soak, fault matrix).

Reads the mock's ``--truth`` CSV and measures it against the world's free space (the union of its
cells, ``lpmav.freespace``, as ``lpmav sim`` and ``lpmav replay`` judge): numpy and shapely are
imported here only; the mock itself (``python -m sitl_mock``) never imports this module.
"""
from __future__ import annotations

import csv
import socket
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from lpmav.freespace import cells_union
from lpmav.mission import Mission


@dataclass(frozen=True)
class Truth:
    """The mock's true trajectory, one entry per 10 ms physics step (vehicle time)."""

    t: np.ndarray
    east: np.ndarray
    north: np.ndarray
    up: np.ndarray
    v_up: np.ndarray
    speed: np.ndarray          # horizontal, m/s
    armed: np.ndarray
    mode: tuple[str, ...]
    cell: np.ndarray

    @property
    def takeoff_t(self) -> float:
        """Vehicle time of the first armed step off the floor (as the mock's fault clock)."""
        air = np.flatnonzero(self.armed & ((self.up > 1e-3) | (self.v_up > 0)))
        assert air.size, "the vehicle never took off"
        return float(self.t[air[0]])

    def between(self, t0: float, t1: float) -> np.ndarray:
        """Mask of the steps in [t0, t1)."""
        return (self.t >= t0) & (self.t < t1)

    def modes_from(self, t0: float) -> set[str]:
        """Every mode the truth shows from vehicle time ``t0`` on."""
        return {m for m, t in zip(self.mode, self.t) if t >= t0}


def load_truth(path: Path) -> Truth:
    """Read a ``--truth`` CSV (complete lines only)."""
    with path.open(encoding="utf-8", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("cell") not in (None, "")]
    assert rows, f"{path}: no truth rows"

    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows])

    return Truth(t=col("t"), east=col("east"), north=col("north"), up=col("up"), v_up=col("v_up"),
                 speed=np.hypot(col("v_east"), col("v_north")),
                 armed=col("armed").astype(bool), mode=tuple(r["mode"] for r in rows),
                 cell=col("cell").astype(int))


def min_clearance(truth: Truth, world: Mission) -> float:
    """Assert every airborne truth point lies in the free space; return the least distance (m)
    from an airborne point to a wall or obstacle."""
    air = truth.up > 1e-3
    points = shapely.points(truth.east[air], truth.north[air])
    assert world.cells is not None
    free = cells_union(world.cells)
    inside = shapely.covers(free.buffer(1e-6), points)
    if not inside.all():
        k = int(np.flatnonzero(~inside)[0])
        where = (truth.t[air][k], truth.east[air][k], truth.north[air][k])
        raise AssertionError(f"{int((~inside).sum())} airborne points outside the free space, "
                             "first at t=%.2f s (%.3f, %.3f)" % where)
    return float(shapely.distance(free.boundary, points).min())


def laps(cells: Sequence[int], cycle: Sequence[int]) -> int:
    """Complete laps of ``cycle`` in a sequence of cells (backward steps undo forward ones).

    >>> laps([0, 0, 1, 2, 1, 2, 0, 1], [0, 1, 2])
    1
    """
    succ = {c: cycle[(k + 1) % len(cycle)] for k, c in enumerate(cycle)}
    steps, last = 0, None
    for c in cells:
        if last is not None and c != last:
            steps += 1 if succ.get(last) == c else -1 if succ.get(c) == last else 0
        last = c
    return max(steps, 0) // len(cycle)


def stop(proc: subprocess.Popen[Any]) -> int:
    """SIGTERM, then SIGKILL after 5 s; the exit status."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
    return int(proc.returncode)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 nobody is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
