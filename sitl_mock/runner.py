"""The mock's main loop: wall clock -> vehicle time, physics steps, messages in and out.

Vehicle time runs ``speedup`` times faster than the wall clock and advances in fixed physics steps
(``PHYSICS_HZ``, vehicle time). Each step: the autopilot ticks (timeouts, failsafes, due telemetry),
the vehicle moves, the camera may measure, and a truth row is written. Received messages are handled
between steps, against the latest state. Rates and timeouts of the vehicle are in vehicle time;
link latency is in wall time (``link.py``). Test faults (``faults.py``) are timed on vehicle time
since takeoff and applied here: the link cut around every receive and send, the fix blackout,
hidden landmarks and outliers between the camera and the link, the pilot's mode switch before
the autopilot's tick, and the reboot (motors off, silence, then a fresh ``Autopilot``).
"""
from __future__ import annotations

import math
import random
import select
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from . import fixes as fx
from .autopilot import Autopilot
from .faults import FaultClock, Faults
from .flavor import FLAVORS
from .link import Link, LinkFaults
from .motion import PRESETS, Disturbance, Motion
from .truth import TruthWriter, row
from .vehicle import IDLE, Limits, State, step
from .world import World, cell_of, centroid, contains

#: Physics steps per second of vehicle time.
PHYSICS_HZ = 100.0
#: At most this many physics steps between two looks at the link, when the loop falls behind.
_MAX_CATCH_UP = 20
#: Longest wall-clock sleep (s) between loop turns.
_MAX_SLEEP_S = 0.01


@dataclass(frozen=True, slots=True)
class Config:
    """Everything the command line sets. Times: ``*_wall_s`` wall clock, others vehicle time."""

    link: str
    flavor: str = "ardupilot"
    start: tuple[float, float] | None = None      # None: centroid of the first cell
    yaw_deg: float = 0.0
    speedup: float = 1.0
    fix: fx.FixConfig = field(default_factory=fx.FixConfig)
    faults: LinkFaults = field(default_factory=LinkFaults)
    hooks: Faults = field(default_factory=Faults)
    truth: Path | None = None
    seed: int | None = None
    sysid: int = 1
    compid: int = 1
    ready_after_s: float = 4.0
    duration_wall_s: float | None = None
    fix_compid: int | None = None  # LANDING_TARGET from this component (None: the autopilot)
    motion: Motion = PRESETS["ideal"]  # tracking time constant and errors, estimate drift


def limits_for(world: World, motion: Motion = PRESETS["ideal"]) -> Limits:
    """Airframe limits: the world's max_accel (else 2.5 m/s^2) and order; top speed at least
    5 m/s, so the vehicle flies what it is told rather than what the mission promises; the
    velocity time constant of ``motion``."""
    return Limits(order=world.order, max_accel=world.max_accel or 2.5,
                  max_speed=max(5.0, 2.0 * world.max_speed), tau_s=motion.tau_s)


class Mock:
    """One simulated vehicle on one link."""

    def __init__(self, world: World, config: Config, link: Link, *,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.world, self.config, self.link, self.clock = world, config, link, clock
        start = config.start if config.start is not None else centroid(world.cells[0])
        self.autopilot: Autopilot = self._boot(start, 0.0)
        self.booting_until: float | None = None  # a reboot in progress: silent until then
        self.fault_clock = FaultClock(config.hooks)
        self._outlier_rng = random.Random(None if config.seed is None else config.seed + 2203)
        self.limits = limits_for(world, config.motion)
        self.disturbance = Disturbance(config.motion, config.seed)
        self.camera = fx.Camera(world, config.fix, seed=config.seed)
        self.state = State(east=start[0], north=start[1], yaw_rad=math.radians(config.yaw_deg))
        self.truth = TruthWriter(config.truth, clock=clock) if config.truth else None
        self.dt = 1.0 / PHYSICS_HZ
        self._cell: int | None = cell_of(world, start)

    def _boot(self, home: tuple[float, float], t: float) -> Autopilot:
        return FLAVORS[self.config.flavor](
            self.world, home=home, sysid=self.config.sysid, compid=self.config.compid,
            ready_after_s=self.config.ready_after_s, deny_arm=self.config.hooks.deny_arm,
            boot_t=t)

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Loop until ``should_stop()`` or the configured duration; always closes the truth file."""
        t0 = self.clock()
        try:
            while not should_stop():
                now = self.clock()
                if self.config.duration_wall_s is not None and now - t0 >= \
                        self.config.duration_wall_s:
                    break
                self._turn(now, (now - t0) * self.config.speedup)
                self._wait(t0)
        finally:
            self.close()

    def close(self) -> None:
        """Flush and close the truth file and the link."""
        if self.truth is not None:
            self.truth.close()
        self.link.close()

    def _turn(self, now: float, vehicle_t: float) -> None:
        self.link.cut = self.fault_clock.link_cut(self.state.t)
        for msg in self.link.receive(now):
            if self.booting_until is None:  # a booting autopilot hears nothing
                self._send_all(self.autopilot.handle(msg, self._estimate()), now)
        steps = 0
        while self.state.t + self.dt <= vehicle_t + 1e-9 and steps < _MAX_CATCH_UP:
            self._physics_step(now)
            steps += 1
        self.link.flush(now)

    def _physics_step(self, now: float) -> None:
        self.link.cut = self.fault_clock.link_cut(self.state.t)
        if self._rebooting(now):
            self.state = step(self.state, IDLE, self.limits, self.dt)  # no motors: it falls
            self.camera.update(self.state)
        else:
            self._send_all(self._pilot(), now)
            target, out = self.autopilot.tick(self._estimate())
            self._send_all(out, now)
            target = self.disturbance.to_truth(target, self.state)
            self.state = step(self.state, target, self.limits, self.dt)
            self.disturbance.advance(self.dt)
            self.fault_clock.update(self.state.t,
                                    airborne=self.autopilot.armed and not self.state.on_ground)
            fixes = self.camera.update(self.state)  # measured even in a blackout: same draws
            if not self.fault_clock.blackout(self.state.t):
                self._send_fixes(fixes, now)
        if self.truth is not None:
            booting = self.booting_until is not None
            self.truth.write(row(self.state, armed=self.autopilot.armed and not booting,
                                 mode="BOOTING" if booting else self.autopilot.mode.name,
                                 cell=self._locate()))

    def _rebooting(self, now: float) -> bool:
        """Start a due reboot; True while the autopilot is booting (then a fresh one talks)."""
        boot_s = self.fault_clock.reboot(self.state.t)
        if boot_s is not None:
            self.booting_until = self.state.t + boot_s
            self.link.restart()
        if self.booting_until is None:
            return False
        if self.state.t + 1e-9 < self.booting_until:
            return True
        est = self._estimate()
        self.autopilot = self._boot((est.east, est.north), self.state.t)
        self.booting_until = None
        return False

    def _send_fixes(self, fixes: tuple[fx.Fix, ...], now: float) -> None:
        outlier, boot_t = self.config.hooks.outlier, self.autopilot.boot_t
        for f in fixes:
            if self.fault_clock.hidden(self.state.t, f.landmark):
                continue
            if outlier is not None and f.landmark == outlier.landmark and \
                    self._outlier_rng.random() < outlier.probability:
                angle = self._outlier_rng.uniform(0.0, 2.0 * math.pi)
                f = replace(f, x=f.x + outlier.jump_m * math.cos(angle),
                            y=f.y + outlier.jump_m * math.sin(angle))
            self.link.send(fx.landing_target(f, boot_t=boot_t), now,
                           component=self.config.fix_compid)

    def _estimate(self) -> State:
        """The state as the autopilot believes it (the truth plus its estimate error)."""
        return self.disturbance.estimate(self.state)

    def _pilot(self) -> list[Any]:
        name = self.fault_clock.pilot_switch(self.state.t)
        mode = self.autopilot.find_mode(name) if name is not None else None
        return [] if mode is None else self.autopilot.pilot_switch(mode, self._estimate())

    def _locate(self) -> int | None:
        point = (self.state.east, self.state.north)
        if self._cell is not None and contains(self.world.cells[self._cell], point):
            return self._cell
        self._cell = cell_of(self.world, point)
        return self._cell

    def _send_all(self, messages: list[Any], now: float) -> None:
        for msg in messages:
            self.link.send(msg, now)

    def _wait(self, t0: float) -> None:
        now = self.clock()
        wake = t0 + (self.state.t + self.dt) / self.config.speedup
        due = self.link.next_due()
        if due is not None:
            wake = min(wake, due)
        timeout = min(max(wake - now, 0.0), _MAX_SLEEP_S)
        if timeout <= 0:
            return
        fd = self.link.fileno()
        if fd is None:
            time.sleep(timeout)
            return
        try:
            select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)
