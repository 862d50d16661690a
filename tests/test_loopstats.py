"""``onboard.loopstats``: windows close on time, lateness counts, quantiles within a bin."""
from __future__ import annotations

import pytest

from lpmav.onboard.loopstats import MAX_WINDOWS, Histogram, LoopStats


def test_a_window_closes_after_window_s_and_reports_its_ticks() -> None:
    s = LoopStats(0.05, window_s=1.0)
    lines = [s.tick(0.05 * k, 0.001, 0.002) for k in range(40)]  # 2 s of ticks
    closed = [line for line in lines if line is not None]
    assert closed == [("window 0: ticks=20 work_mean_ms=2.000 work_max_ms=2.000 late_max_ms=1.0 "
                       "missed=0")]
    assert s.missed == 0 and s.work.n == 40


def test_late_ticks_count_as_missed_only_beyond_a_period() -> None:
    s = LoopStats(0.05)
    for k, late in enumerate((0.01, 0.05, 0.051, 0.2)):
        s.tick(0.05 * k, late, 0.001)
    assert s.missed == 2 and s.windows[-1].missed == 2
    assert s.lateness.max == pytest.approx(0.2)
    assert "4 ticks at 20 Hz, 2 late by more than a period (max 200.0 ms late" in s.summary()


def test_first_and_last_window_work() -> None:
    s = LoopStats(0.1, window_s=1.0)
    for k in range(30):
        s.tick(0.1 * k, 0.0, 0.001 if k < 10 else 0.003)
    assert s.first_last_work_s() == pytest.approx((0.001, 0.003))


def test_windows_are_merged_pairwise_beyond_the_cap() -> None:
    """Memory stays bounded: old windows merge in pairs, no tick is lost."""
    s = LoopStats(0.5, window_s=1.0)
    n = 2 * (MAX_WINDOWS + 10)
    for k in range(n):
        s.tick(0.5 * k, 0.0, 0.001)
    assert len(s.windows) <= MAX_WINDOWS
    assert sum(w.n for w in s.windows) == n


@pytest.mark.parametrize("q", [0.01, 0.5, 0.9, 0.99, 1.0])
def test_histogram_quantile_is_within_a_bin_above(q: float) -> None:
    values = [1e-4 * 1.07 ** k for k in range(200)]
    h = Histogram()
    for x in values:
        h.add(x)
    exact = sorted(values)[max(0, int(q * len(values) + 0.999999) - 1)]
    assert exact <= h.quantile(q) <= exact * 1.26 * 1.001


def test_empty_histogram() -> None:
    assert Histogram().quantile(0.5) == 0.0
