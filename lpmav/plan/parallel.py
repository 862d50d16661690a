"""Cells' LPs in several processes: ``lpmav.plan.lp.solve_cells`` on chunks of a large map.

The workers are plain ``python -c`` children talking pickles over their stdin and stdout, not a
``multiprocessing`` pool: they never re-import the caller's ``__main__`` (a script without an
``if __name__ == "__main__"`` guard works) and nothing is forked from a process whose numpy or
HiGHS may hold threads. Chunks go to the workers from the front of the list and to this process
from the back, until the two meet: a worker's start-up (importing numpy and HiGHS, about 0.2 s)
costs no wall time, and a worker that fails only hands its chunk back to this process.
"""
from __future__ import annotations

import collections
import os
import pickle
import struct
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from .lp import CellSpec, LpParams, Outcome, solve_cells

if TYPE_CHECKING:
    from typing_extensions import Self

#: Cells per chunk: large enough that pickling is a small part, small enough to balance.
CHUNK = 200
_HEADER = struct.Struct("<Q")
_SERVE = "from lpmav.plan.parallel import serve; serve()"


class Pool:
    """``jobs - 1`` worker processes, started on first use, stopped by ``close``."""

    def __init__(self, jobs: int) -> None:
        self.jobs = max(1, jobs)
        self.used = False  # set by the caller when it hands the pool a map
        self.workers: list[subprocess.Popen[bytes]] = []

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Tell every worker to stop and wait for it."""
        for w in self.workers:
            try:
                assert w.stdin is not None
                w.stdin.close()  # end of input: the worker returns
                w.wait(timeout=5)
            except (OSError, subprocess.TimeoutExpired):
                w.kill()
                w.wait()
            if w.stdout is not None:
                w.stdout.close()
        self.workers = []

    def _start(self) -> None:
        if self.workers:
            return
        env = dict(os.environ)
        # the children import this very lpmav, wherever it was imported from
        here = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (here, env.get("PYTHONPATH")) if p)
        self.workers = [subprocess.Popen([sys.executable, "-c", _SERVE], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, env=env)
                        for _ in range(self.jobs - 1)]

    def solve(self, cells: Sequence[CellSpec], params: LpParams, ids: Sequence[int], *,
              progress: Callable[[int], None] | None = None,
              timing: dict[str, float] | None = None) -> list[Outcome]:
        """``solve_cells`` of every cell, in order, in this process and the workers."""
        self._start()
        spans = [(a, min(a + CHUNK, len(cells))) for a in range(0, len(cells), CHUNK)]
        queue = collections.deque(range(len(spans)))
        parts: list[list[Outcome] | None] = [None] * len(spans)
        spent: list[dict[str, float]] = []
        lock = threading.Lock()
        done = [0]

        def take(front: bool) -> int | None:
            with lock:
                return (queue.popleft() if front else queue.pop()) if queue else None

        def finished(c: int, part: list[Outcome]) -> None:
            parts[c] = part
            with lock:
                done[0] += spans[c][1] - spans[c][0]

        def feed(worker: subprocess.Popen[bytes]) -> None:
            while (c := take(front=True)) is not None:
                a, b = spans[c]
                try:
                    packed, t = _call(worker, (params, list(cells[a:b]), list(ids[a:b])))
                except (OSError, EOFError, pickle.PickleError):
                    with lock:
                        queue.appendleft(c)  # this process will solve it
                    return
                spent.append(t)
                finished(c, packed)

        threads = [threading.Thread(target=feed, args=(w,), daemon=True) for w in self.workers]
        for t in threads:
            t.start()
        while (c := take(front=False)) is not None:
            a, b = spans[c]
            finished(c, solve_cells(cells[a:b], params, ids[a:b], timing=timing))
            if progress is not None:
                progress(done[0])
        for t in threads:
            t.join()
        while (c := take(front=False)) is not None:  # handed back by a failed worker
            a, b = spans[c]
            finished(c, solve_cells(cells[a:b], params, ids[a:b], timing=timing))
        if timing is not None:
            for t_worker in spent:
                for key, value in t_worker.items():
                    timing[key] = timing.get(key, 0.0) + value
        if progress is not None:
            progress(len(cells))
        return [o for part in parts for o in part]  # type: ignore[union-attr]


def _call(worker: subprocess.Popen[bytes], request: object) -> Any:
    assert worker.stdin is not None and worker.stdout is not None
    _send(worker.stdin, request)
    return _receive(worker.stdout)


def _send(stream: IO[bytes], value: object) -> None:
    data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _receive(stream: IO[bytes]) -> Any:
    head = stream.read(_HEADER.size)
    if len(head) < _HEADER.size:
        raise EOFError("worker closed its output")
    (n,) = _HEADER.unpack(head)
    data = stream.read(n)
    if len(data) < n:
        raise EOFError("worker closed its output")
    return pickle.loads(data)  # from our own child process


def serve() -> None:
    """A worker: solve each request ``(params, cells, ids)`` from stdin, answer on stdout."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)  # stray prints (HiGHS's banner) go nowhere
    source = sys.stdin.buffer
    while True:
        try:
            params, cells, ids = _receive(source)
        except EOFError:
            return
        timing: dict[str, float] = {}
        # outcomes pickle as they are, lpmav's errors included (errors.LpmavError.__reduce__)
        packed = solve_cells(cells, params, ids, timing=timing)
        _send(out, (packed, timing))
