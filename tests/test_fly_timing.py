"""The onboard loop's phase lock (``lpmav.onboard.fly._phase_step``): ticks settle just after the fixes.

A pure model of the loop's schedule: fixes arrive in bursts every period with a fixed offset and
some jitter; each tick is due a period after the last, moved by ``_phase_step``. The loop's own
flights are measured in ``tools/bench_fly.py``.
"""
from __future__ import annotations

import random

import pytest

from lpmav.onboard.fly import FIX_WAIT_S, PHASE_LAG_S, PHASE_STEP_S, _phase_step

PERIOD = 0.02


def _run(offset_s: float, jitter_s: float, ticks: int = 400) -> tuple[list[float], list[float]]:
    """(lag of each tick after its newest fix, each tick's period), as the loop schedules them."""
    rng = random.Random(1)
    bursts = [k * PERIOD + offset_s + rng.uniform(0.0, jitter_s) for k in range(ticks + 2)]
    due, locked, lags, periods = 0.0, False, [], []
    for _ in range(ticks):
        newest = max((b for b in bursts if b <= due), default=None)
        if newest is None or due - newest >= PERIOD:  # late this period: wait a little for it
            late = [b for b in bursts if due < b <= due + FIX_WAIT_S]
            newest = late[0] if late else newest
        lag = due - newest if newest is not None else float("inf")
        lags.append(max(0.0, lag))
        step = _phase_step(lag, PERIOD, locked)
        locked = step is not None
        periods.append(PERIOD + (step or 0.0))
        due += periods[-1]
    return lags, periods


@pytest.mark.parametrize("offset_ms", [0.1, 5.0, 10.0, 15.0, 19.9])
def test_ticks_settle_just_after_the_fixes(offset_ms: float) -> None:
    lags, periods = _run(offset_ms / 1000, jitter_s=0.0005)
    settled = lags[50:]
    assert max(settled) <= 2e-3, f"lag after settling up to {1e3 * max(settled):.2f} ms"
    assert abs(sum(settled) / len(settled) - PHASE_LAG_S) < 1e-3
    # after the one acquisition jump, the period moves by no more than PHASE_STEP_S a tick
    assert all(abs(p - PERIOD) <= PHASE_STEP_S + 1e-12 for p in periods[2:])


def test_no_fixes_leave_the_schedule_alone() -> None:
    assert _phase_step(float("inf"), PERIOD, locked=True) is None
    assert _phase_step(PERIOD, PERIOD, locked=True) is None  # the newest is a period old


def test_locked_steps_are_bounded_and_point_the_short_way() -> None:
    assert _phase_step(0.010, PERIOD, locked=True) == pytest.approx(-PHASE_STEP_S)  # earlier
    assert _phase_step(0.019, PERIOD, locked=True) == pytest.approx(PHASE_STEP_S)   # later
    assert _phase_step(PHASE_LAG_S, PERIOD, locked=True) == pytest.approx(0.0)
