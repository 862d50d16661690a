"""The fault matrix: ``lpmav fly`` against the mock under one link, sensor or vehicle fault per row.

The rows (``SCENARIOS``), how each flight is measured and judged (free space from the truth, no
setpoint on stale fixes from the log and the wire, the documented end) live in
``sitl_mock.harness``, which ``tools/fault_matrix.py`` (writing ``docs/faults.md``) runs too.

The rows fly concurrently (``LPMAV_E2E_PARALLEL`` flights at a time, default 4): each flight is
judged from its own truth and log, and lpmav's wall-clock timeouts (fix age 0.3 s, heartbeat 3 s)
are far above the scheduling delays of a loaded 2-core machine. Scenarios whose point is one of
lpmav's wall-clock timeouts, or the vehicle's (ArduPilot's 3 s ``GUID_TIMEOUT`` in vehicle time),
fly at ``SLOW`` speedup and are sized in wall seconds.

The faults already in ``test_fly.py`` (20 % loss, 100 ms latency, 2 s fix blackout, 5 s link cut,
pilot mode change, arming denied, SIGTERM) are not repeated here.
"""
from __future__ import annotations

import concurrent.futures
from collections.abc import Iterator
from pathlib import Path

import pytest

from sitl_mock.harness import (PARALLEL, SCENARIOS, Flight, Scenario, fly_scenario, judge,
                               judge_reboot, measure)


# --- the tests --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def matrix(request: pytest.FixtureRequest, tables: dict[str, Path],
           tmp_path_factory: pytest.TempPathFactory
           ) -> Iterator[dict[str, concurrent.futures.Future[Flight]]]:
    """Every selected row, started at once on a pool of PARALLEL flights: name -> Future.
    Each test measures its own flight (parsing the log takes CPU the flights should have)."""
    chosen = {item.callspec.params["scenario"].name for item in request.session.items
              if getattr(item, "module", None) is request.module and hasattr(item, "callspec")
              and "scenario" in item.callspec.params}
    root = tmp_path_factory.mktemp("faults")
    with concurrent.futures.ThreadPoolExecutor(max_workers=PARALLEL) as pool:
        futures = {s.name: pool.submit(fly_scenario, s, tables[s.mission], root / s.name)
                   for s in SCENARIOS if s.name in chosen}
        try:
            yield futures
        finally:
            for fut in futures.values():
                fut.cancel()


@pytest.mark.e2e
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_fault(matrix: dict[str, concurrent.futures.Future[Flight]],
               scenario: Scenario) -> None:
    """The row ends as documented, inside the free space, with no setpoint on stale data."""
    flight = matrix[scenario.name].result(timeout=scenario.timeout_s * (1 + len(matrix) / PARALLEL))
    m = measure(scenario, flight)
    print(f"{scenario.name}: {m.outcome()}; min clearance {m.clearance_m:.3f} m; "
          f"{m.setpoints} setpoints ({m.hovers} hover); oldest fix {m.max_age_s * 1e3:.0f} ms "
          f"(wire {m.max_wire_age_s * 1e3:.0f} ms); rejected {m.rejected}")
    judge(m)
    if scenario.name == "reboot":
        judge_reboot(m)
