"""Test hooks: faults a test schedules on the mock's vehicle clock. All are off by default.

The mock stays a faithful vehicle; these only add what the world does to one (a camera that
goes blind, a radio link that drops, a pilot on the RC mode switch, a pre-arm check that fails).
Times are seconds of vehicle time **since takeoff**: the first physics step at which the armed
vehicle is off the floor. A scheduled fault never fires if the vehicle never takes off, so a test
can place it "mid-flight" without knowing how long the companion computer takes to connect.

- ``fix_blackout`` (``--fix-blackout T,DUR``): no ``LANDING_TARGET`` during ``[T, T+DUR)``; the
  camera keeps measuring (and drawing its seeded noise), its fixes are just not sent.
- ``link_cut`` (``--link-cut T,DUR``): every packet is dropped, both ways, during ``[T, T+DUR)``.
- ``pilot_mode`` (``--pilot-mode T,MODE``): at ``T`` the pilot flips the RC mode switch to
  ``MODE``: the mode changes as a received request would, with the flavor's STATUSTEXT and the
  new heartbeat ``custom_mode``, but no ``COMMAND_ACK`` (nobody sent a command).
- ``deny_arm`` (``--deny-arm``): every arming request is refused the way the flavor refuses a
  failed pre-arm check (ArduPilot: FAILED, "PreArm: Hardware safety switch"; PX4: TEMPORARILY
  REJECTED, "Preflight Fail: Press safety button first"), forced ones too.
- ``reboot`` (``--reboot T[,BOOT_S]``): at ``T`` the flight controller resets, as a brown-out or
  a watchdog does: the motors stop at once (the vehicle falls), nothing is sent or heard for
  ``BOOT_S`` (default 2 s), then a fresh autopilot talks: heartbeat sequence and time since boot
  from 0, disarmed, in the flavor's initial mode, default stream rates, estimator not ready for
  ``--ready-after`` seconds. The local frame is kept (an indoor positioning system's).
- ``hide`` (``--hide-landmarks IDS[@T,DUR]``): those landmarks send no fixes (always, or during
  ``[T, T+DUR)``), as markers covered or out of the camera's view: a cell with only some of its
  landmarks' fixes.
- ``outlier`` (``--outlier ID,JUMP_M[,P]``): each fix of landmark ``ID`` is, with probability
  ``P`` (default 0.3), displaced by ``JUMP_M`` metres in a random direction (a misdetection or a
  reflection); seeded, drawn apart from the noise so the other fixes are unchanged.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class Window:
    """``[start_s, start_s + duration_s)`` in vehicle seconds since takeoff.

    >>> Window(2.0, 1.5).contains(3.4), Window(2.0, 1.5).contains(3.5)
    (True, False)
    """

    start_s: float
    duration_s: float

    def contains(self, t_s: float) -> bool:
        """Whether ``t_s`` (seconds since takeoff) lies in the window."""
        return self.start_s <= t_s < self.start_s + self.duration_s


@dataclass(frozen=True, slots=True)
class PilotSwitch:
    """The pilot selects flight mode ``mode`` (the flavor's name) at ``at_s`` since takeoff."""

    at_s: float
    mode: str


@dataclass(frozen=True, slots=True)
class Reboot:
    """The autopilot resets at ``at_s`` since takeoff and is silent for ``boot_s`` (vehicle s)."""

    at_s: float
    boot_s: float = 2.0


@dataclass(frozen=True, slots=True)
class Hide:
    """Landmarks whose fixes are withheld, during ``window`` (None: the whole run)."""

    landmarks: frozenset[int]
    window: Window | None = None


@dataclass(frozen=True, slots=True)
class Outlier:
    """Fixes of ``landmark`` jump by ``jump_m`` metres with probability ``probability``."""

    landmark: int
    jump_m: float
    probability: float = 0.3


@dataclass(frozen=True, slots=True)
class Faults:
    """The faults of one run (None / False: off)."""

    fix_blackout: Window | None = None
    link_cut: Window | None = None
    pilot_mode: PilotSwitch | None = None
    deny_arm: bool = False
    reboot: Reboot | None = None
    hide: Hide | None = None
    outlier: Outlier | None = None


class FaultClock:
    """Tracks the takeoff time and tells, at each physics step, which faults act.

    >>> clock = FaultClock(Faults(pilot_mode=PilotSwitch(1.0, "LOITER")))
    >>> clock.update(5.0, airborne=False); clock.pilot_switch(5.0) is None
    True
    >>> clock.update(6.0, airborne=True); clock.pilot_switch(6.5) is None
    True
    >>> clock.pilot_switch(7.0), clock.pilot_switch(7.1)
    ('LOITER', None)
    """

    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        self.takeoff_t: float | None = None
        self._switched = False
        self._rebooted = False

    def update(self, t: float, *, airborne: bool) -> None:
        """Note vehicle time ``t`` (s since start); the first airborne ``t`` is the takeoff."""
        if self.takeoff_t is None and airborne:
            self.takeoff_t = t

    def since_takeoff(self, t: float) -> float | None:
        """Seconds since takeoff at vehicle time ``t``, None before it."""
        return None if self.takeoff_t is None else t - self.takeoff_t

    def blackout(self, t: float) -> bool:
        """Whether the camera's fixes are withheld at ``t``."""
        return _inside(self.faults.fix_blackout, self.since_takeoff(t))

    def link_cut(self, t: float) -> bool:
        """Whether the link drops everything at ``t``."""
        return _inside(self.faults.link_cut, self.since_takeoff(t))

    def pilot_switch(self, t: float) -> str | None:
        """The mode the pilot selects at ``t``, once; None otherwise."""
        switch, since = self.faults.pilot_mode, self.since_takeoff(t)
        if switch is None or since is None or self._switched or since < switch.at_s:
            return None
        self._switched = True
        return switch.mode

    def reboot(self, t: float) -> float | None:
        """The boot duration (s) once, at the step where the reboot falls due; None otherwise."""
        reboot, since = self.faults.reboot, self.since_takeoff(t)
        if reboot is None or since is None or self._rebooted or since < reboot.at_s:
            return None
        self._rebooted = True
        return reboot.boot_s

    def hidden(self, t: float, landmark: int) -> bool:
        """Whether the fixes of ``landmark`` are withheld at ``t``.

        >>> clock = FaultClock(Faults(hide=Hide(frozenset({3}), Window(1.0, 2.0))))
        >>> clock.update(0.0, airborne=True)
        >>> clock.hidden(0.5, 3), clock.hidden(1.5, 3), clock.hidden(1.5, 4)
        (False, True, False)
        """
        hide = self.faults.hide
        if hide is None or landmark not in hide.landmarks:
            return False
        return hide.window is None or _inside(hide.window, self.since_takeoff(t))


def _inside(window: Window | None, since_takeoff: float | None) -> bool:
    return window is not None and since_takeoff is not None and window.contains(since_takeoff)
