"""Figures people read without the code: legends, only the flight's own events, legible numbers."""
from __future__ import annotations

from pathlib import Path

import pytest

from lpmav import mission, plot
from lpmav.plan import planner as plan
from lpmav.log.replay import EventRecord

ROOT = Path(__file__).resolve().parent.parent


def _event(kind: str, level: str, text: str) -> EventRecord:
    return EventRecord(t_ns=0, run=0, kind=kind, level=level, text=text)


@pytest.mark.parametrize("event, drawn", [
    (_event("link-cut", "warning", "GUID_TIMEOUT is 3 s: on a link cut ..."), None),
    (_event("connected", "info", "ArduPilot (system 1)"), None),
    (_event("cell", "info", "cell 3 (from 2)"), None),
    (_event("failsafe", "warning", "fixes stale: hovering"), "failsafe: hover (fixes stale or lost)"),
    (_event("failsafe", "info", "fixes back after 1.2 s: resuming"), "fixes back: resumed"),
    (_event("failsafe", "error", "heartbeat lost for 3.1 s: abort"), "failsafe: abort"),
    (_event("landed", "info", "landed"), "landed"),
])
def test_only_events_of_the_flight_are_drawn(event, drawn):
    """The link-cut advice at connect is not a flight event: it drew a red cross at the start."""
    mark = plot._mark(event)
    assert (mark.label if mark else None) == drawn


def test_connect_warnings_are_named_under_the_figure_not_drawn():
    from lpmav.log.replay import FlightLog
    events = (_event("link-cut", "warning", "GUID_TIMEOUT is 3 s"),
              _event("failsafe", "warning", "fixes stale: hovering"))
    flight = FlightLog("f.mcap", (), (), None, None, None, None, None, (), (), (), events, (), (),
                    False, None, 0)
    assert plot._unmarked_warnings(flight) == ["note (link-cut, not drawn): GUID_TIMEOUT is 3 s"]


def test_dense_plan_gets_a_second_map_with_every_number(tmp_path):
    """office has 127 cells, some too small for a legible number at README size."""
    table = plan.plan(mission.load(ROOT / "missions" / "office.yaml")).table
    written = plot.plan_figure(table, tmp_path / "office.png")
    assert written == [tmp_path / "office.png", tmp_path / "office.numbers.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)


def test_numbers_fit_their_cells():
    """A label's size is what fits the circle inside its cell: four times the cell, twice the
    size; a longer number is smaller."""
    square = [[(0, 0), (1, 0), (1, 1), (0, 1)]]
    big = [[(0, 0), (4, 0), (4, 4), (0, 4)]]
    one, four = plot._labels(square, 72.0)[0], plot._labels(big, 72.0)[0]
    assert four.fit_pt == pytest.approx(4 * one.fit_pt, rel=0.05)
    assert (one.x, one.y) == pytest.approx((0.5, 0.5), abs=0.05)
    many = plot._labels(square * 11, 72.0)
    assert many[10].fit_pt < many[0].fit_pt


def test_sparse_plan_is_one_file(tmp_path):
    table = plan.plan(mission.load(ROOT / "missions" / "building.yaml")).table
    assert plot.plan_figure(table, tmp_path / "b.png") == [tmp_path / "b.png"]
