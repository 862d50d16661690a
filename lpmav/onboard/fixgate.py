"""The fix gate: which received landmark fixes the onboard loop may use. Pure; the clock is passed in.

A landmark fix (landmark - vehicle, mission frame, m) is refused when it is

- **out of order or repeated**: its measurement time (the sender's clock, ``LANDING_TARGET.
  time_usec``) is not newer than that of the fix already held, so a duplicated or overtaken packet
  never replaces newer data (a measurement time more than ``restart_s`` back is a restarted
  sender clock, and starts the landmark afresh);
- **a jump**: it is farther than ``jump_m + speed_m_s * dt`` from where the landmark's last
  accepted fix, moved by the vehicle's velocity over ``dt`` (measurement time), says it must
  be. A misdetection or reflection makes such jumps; the vehicle cannot. When ``relock`` refused
  fixes in a row agree with each other (the landmark really moved, or was re-identified), the
  newest of them becomes the landmark's fix.

A landmark not seen for ``reset_after_s`` starts afresh. A fresh track (a landmark first seen,
seen again after that, or after its sender restarted) has nothing to judge its first fix
against, so it is *held* (handed to the controller) only once ``confirm`` fixes in a row agree
with each other; until then a disagreeing fix starts it again. Without this a misdetection that
happened to come first was taken as it came, and the landmark's true fixes after it refused as
jumps (found by the fault matrix, ``tests/e2e/test_faults.py``, with ``--outlier 9,1.5,0.9``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

Fix = tuple[float, float]

OUT_OF_ORDER = "fix out of order or repeated"
JUMP = "fix jump (outlier)"


@dataclass(frozen=True, slots=True)
class GateOptions:
    """Gate sizes: metres, m/s, seconds of the sender's clock; ``jump_m`` 0 turns jumps off;
    ``confirm``: agreeing fixes a fresh track needs before it is held (1: its first)."""

    jump_m: float = 0.5
    speed_m_s: float = 2.0
    relock: int = 5
    confirm: int = 3
    restart_s: float = 1.0
    reset_after_s: float = 1.0


@dataclass(slots=True)
class _Track:
    fix: Fix
    t: float           # measurement time of ``fix``
    received: float    # our clock when it arrived
    candidate: Fix | None = None
    candidate_t: float = -math.inf
    agreeing: int = 0
    pending: int = 0   # agreeing fixes still needed before the track is held


class FixGate:
    """Per-landmark fixes that passed the gate. ``offer`` judges one, ``held`` gives them all.

    A misdetection first, then the true fixes: the track restarts on them and is held once
    three agree (``confirm``).

    >>> gate = FixGate()
    >>> [gate.offer(0, fix, received=t, measured=t) for t, fix in
    ...  ((0.0, (3.0, 0.0)), (0.05, (1.0, 0.0)), (0.1, (1.0, 0.0)))], gate.held()
    ([None, 'fix jump (outlier)', None], {})
    >>> gate.offer(0, (1.0, 0.0), received=0.15, measured=0.15), gate.held()
    (None, {0: ((1.0, 0.0), 0.15)})
    """

    def __init__(self, options: GateOptions = GateOptions()) -> None:
        self.o = options
        self._tracks: dict[int, _Track] = {}

    def offer(self, landmark: int, fix: Fix, *, received: float, measured: float | None,
              velocity: Fix | None = None) -> str | None:
        """Judge a fix: None when it is accepted, else why it is refused.

        ``received``: our clock; ``measured``: the sender's measurement time in seconds, None when
        it does not say (then ``received`` stands in and ordering is not judged); ``velocity``:
        the vehicle's (east, north) m/s, None when unknown (taken as still).
        """
        t = received if measured is None else measured
        track = self._tracks.get(landmark)
        if track is None or t - track.t > self.o.reset_after_s or t < track.t - self.o.restart_s:
            self._tracks[landmark] = _Track(fix, t, received, pending=self.o.confirm - 1)
            return None
        if measured is not None and t <= track.t:
            return OUT_OF_ORDER
        if track.pending > 0:
            agrees = self.o.jump_m <= 0 or self._agrees(fix, track.fix, t - track.t, velocity)
            left = track.pending - 1 if agrees else self.o.confirm - 1
            self._tracks[landmark] = _Track(fix, t, received, pending=left)
            return None if agrees else JUMP
        if self.o.jump_m <= 0 or self._agrees(fix, track.fix, t - track.t, velocity):
            self._tracks[landmark] = _Track(fix, t, received)
            return None
        return self._disagreeing(landmark, track, fix, t, received, velocity)

    def _disagreeing(self, landmark: int, track: _Track, fix: Fix, t: float, received: float,
                     velocity: Fix | None) -> str | None:
        if track.candidate is not None and t <= track.candidate_t:
            return OUT_OF_ORDER
        if track.candidate is not None and self._agrees(fix, track.candidate,
                                                        t - track.candidate_t, velocity):
            track.agreeing += 1
        else:
            track.agreeing = 1
        track.candidate, track.candidate_t = fix, t
        if track.agreeing >= self.o.relock:
            self._tracks[landmark] = _Track(fix, t, received)
            return None
        return JUMP

    def _agrees(self, fix: Fix, before: Fix, dt: float, velocity: Fix | None) -> bool:
        # the fix is landmark - vehicle: it moves by -velocity * dt
        ve, vn = velocity if velocity is not None else (0.0, 0.0)
        de = fix[0] - (before[0] - ve * dt)
        dn = fix[1] - (before[1] - vn * dt)
        return math.hypot(de, dn) <= self.o.jump_m + self.o.speed_m_s * max(dt, 0.0)

    def held(self) -> dict[int, tuple[Fix, float]]:
        """Every landmark's accepted fix and when it arrived (our clock); tracks not yet
        confirmed are left out."""
        return {lid: (tr.fix, tr.received) for lid, tr in self._tracks.items() if tr.pending <= 0}

    def clear(self) -> None:
        """Forget every landmark (after the fix source restarted)."""
        self._tracks.clear()
