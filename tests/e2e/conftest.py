"""End-to-end helpers: the mock autopilot in a subprocess, a plain pymavlink client, bounded waits.

``sitl(world, *args)`` starts ``python -m sitl_mock`` on a free loopback port and returns a
``MockRun`` holding the process and a connected ``mavutil`` client; every process is terminated by
the fixture's finalizer. Every wait takes a timeout (wall seconds) and fails the test when it ends.
"""
from __future__ import annotations

import csv
import os
import select
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # after MAVLINK20, so the client speaks MAVLink 2

from lpmav import cli
from sitl_mock.harness import Launcher

REPO = Path(__file__).resolve().parents[2]


def free_tcp_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class MockRun:
    """A running mock and the client connected to it."""

    proc: subprocess.Popen[bytes]
    conn: Any
    truth: Path | None
    log: list[Any] = field(default_factory=list)

    def wait(self, kind: str, pred: Callable[[Any], bool] = lambda m: True, *,
             timeout: float, each: Callable[[], None] | None = None) -> Any:
        """The first ``kind`` message satisfying ``pred`` within ``timeout`` wall seconds.

        ``each`` is called between reads (e.g. to keep a setpoint stream going).
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if each is not None:
                each()
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is None:
                continue
            self.log.append(msg)
            if msg.get_type() == kind and pred(msg):
                return msg
        assert self.proc.poll() is None, f"mock exited with {self.proc.returncode}"
        raise AssertionError(f"no {kind} within {timeout} s")

    def drain(self) -> list[Any]:
        """Every message already received, without waiting."""
        out = []
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            out.append(msg)
        self.log.extend(out)
        return out

    def command(self, command: int, *params: float, timeout: float = 3.0,
                each: Callable[[], None] | None = None) -> Any:
        """Send COMMAND_LONG (params 1..7, missing ones 0) and return its COMMAND_ACK."""
        p = [*params, *[0.0] * (7 - len(params))]
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout=timeout,
                         each=each)

    def truth_rows(self) -> list[dict[str, str]]:
        """Complete rows of the truth CSV written so far."""
        assert self.truth is not None
        text = self.truth.read_text(encoding="utf-8")
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]
        return list(csv.DictReader(lines))

    def stop(self) -> int:
        """SIGTERM the mock and return its exit status."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.conn.close()
        return int(self.proc.returncode)


def _wait_for_banner(proc: subprocess.Popen[bytes], timeout: float) -> None:
    """Block until the mock printed its start line (its link is open), or fail."""
    assert proc.stderr is not None
    deadline = time.monotonic() + timeout
    line = b""
    while time.monotonic() < deadline and not line.endswith(b"\n"):
        ready, _, _ = select.select([proc.stderr], [], [], 0.05)
        if ready:
            chunk = os.read(proc.stderr.fileno(), 1)
            if not chunk:
                break
            line += chunk
    assert line.startswith(b"sitl_mock:"), f"mock did not start: {line!r}"


@pytest.fixture
def sitl(tmp_path: Path) -> Iterator[Callable[..., MockRun]]:
    """``sitl(world, *args, tcp=False, truth=True)`` -> MockRun; all runs stopped afterwards."""
    runs: list[MockRun] = []

    def start(world: Path, *args: str, tcp: bool = False, truth: bool = True) -> MockRun:
        truth_path = tmp_path / f"truth{len(runs)}.csv" if truth else None
        extra = ["--truth", str(truth_path)] if truth_path else []
        if tcp:
            port = free_tcp_port()
            link, conn = f"tcpin:127.0.0.1:{port}", None
        else:
            conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
            link = f"udpout:127.0.0.1:{conn.port.getsockname()[1]}"
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_mock", str(world), "--link", link, "--seed", "1",
             "--duration", "60", *extra, *args],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        if conn is None:
            _wait_for_banner(proc, timeout=15)
            conn = mavutil.mavlink_connection(link.replace("tcpin:", "tcp:"), source_system=255)
        run = MockRun(proc, conn, truth_path)
        runs.append(run)
        return run

    yield start
    for run in runs:
        run.stop()
        if run.proc.stderr is not None:
            run.proc.stderr.close()


@pytest.fixture(scope="session")
def tables(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The shipped building and patrol missions, planned once: name -> gains file (the fault
    matrix and test_fly share them)."""
    out = tmp_path_factory.mktemp("gains")
    paths = {}
    for name in ("building", "patrol"):
        paths[name] = out / f"{name}.gains.json"
        assert cli.main(["plan", str(REPO / "missions" / f"{name}.yaml"), "-o",
                         str(paths[name]), "-q"]) == 0
    return paths


@pytest.fixture
def launch(tmp_path: Path) -> Iterator[Launcher]:
    """``launch(world, gains, *, flavor, at, speedup, mock=(), fly=(), log=False)`` -> Running
    (``sitl_mock.harness.Launcher``); every process is stopped afterwards."""
    launcher = Launcher(tmp_path)
    try:
        yield launcher
    finally:
        launcher.close()
