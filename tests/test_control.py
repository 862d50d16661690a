"""lpmav.Controller: the law that flies — cell from fixes, hysteresis at faces, statuses, limits."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lpmav
from lpmav import mission
from lpmav.plan import planner as plan
from lpmav.gains import FaceExit, GoalExit


def _table(order: int = 1):
    cells = [[[0, 0], [4, 0], [4, 4], [0, 4]], [[4, 0], [8, 0], [8, 4], [4, 4]],
             [[8, 0], [12, 0], [12, 4], [8, 4]]]
    vehicle = {"order": order, "max_speed": 1.0, "clearance": 0.2}
    if order == 2:
        vehicle["max_accel"] = 2.0
    data = {"lpmav": 1, "name": "strip",
            "map": {"boundary": [[0, 0], [4, 0], [8, 0], [12, 0], [12, 4], [8, 4], [4, 4],
                                 [0, 4]], "cells": cells},
            "objective": {"goal": [10, 2]}, "vehicle": vehicle, "controller": {"w_l": 5.0}}
    return plan.plan(mission.parse(data, source="strip.yaml")).table


TABLE = _table()


def fixes_at(table, p, ids=None):
    """Perfect fixes (landmark - vehicle) from position p, for all or some landmarks."""
    ids = range(len(table.landmarks)) if ids is None else ids
    return {i: (table.landmarks[i][0] - p[0], table.landmarks[i][1] - p[1]) for i in ids}


def test_cell_is_decided_from_the_fixes():
    ctl = lpmav.Controller(TABLE)
    for p, cell in [((1.0, 2.0), 0), ((6.0, 2.0), 1), ((10.0, 1.0), 2)]:
        ctl.reset()
        assert ctl.step(fixes_at(TABLE, p)).cell == cell


def test_command_is_the_law_of_the_table():
    """u = K1 y, with y ordered as the cell's landmark_ids (gains.md)."""
    ctl = lpmav.Controller(TABLE)
    p = (1.3, 2.7)
    cmd = ctl.step(fixes_at(TABLE, p))
    cell = TABLE.cells[cmd.cell]
    y = np.concatenate([np.subtract(TABLE.landmarks[i], p) for i in cell.landmark_ids])
    assert cmd.u == pytest.approx(tuple(np.asarray(cell.K1) @ y), abs=1e-12)
    assert cmd.status == "ok" and cmd.accel is None


@settings(max_examples=60, deadline=None)
@given(x=st.floats(0.05, 11.95), y=st.floats(0.05, 3.95))
def test_step_is_deterministic_and_within_limits(x, y):
    a, b = lpmav.Controller(TABLE), lpmav.Controller(TABLE)
    fixes = fixes_at(TABLE, (x, y))
    ca, cb = a.step(fixes), b.step(dict(fixes))
    assert ca == cb
    assert all(abs(v) <= TABLE.params.u_max for v in ca.velocity)


def test_forward_through_the_exit_switches_at_once_backward_needs_hysteresis():
    ctl = lpmav.Controller(TABLE, hysteresis_m=0.1)
    assert ctl.step(fixes_at(TABLE, (3.9, 2.0))).cell == 0
    assert isinstance(TABLE.cells[0].exit, FaceExit) and TABLE.cells[0].exit.next == 1
    assert ctl.step(fixes_at(TABLE, (4.01, 2.0))).cell == 1  # through cell 0's exit: at once
    assert ctl.step(fixes_at(TABLE, (3.95, 2.0))).cell == 1  # back by 5 cm: stays (hysteresis)
    assert ctl.step(fixes_at(TABLE, (3.8, 2.0))).cell == 0   # back by 20 cm: cell 0 again


def test_missing_fixes_hover_as_stale_and_keep_the_cell():
    ctl = lpmav.Controller(TABLE)
    assert ctl.step(fixes_at(TABLE, (1.0, 1.0))).cell == 0
    some = fixes_at(TABLE, (1.0, 1.0), ids=TABLE.cells[0].landmark_ids[:2])
    cmd = ctl.step(some)
    assert cmd.status == "stale" and cmd.velocity == (0.0, 0.0) and cmd.cell == 0
    assert ctl.step({}).status == "stale"
    assert ctl.step(fixes_at(TABLE, (1.0, 1.0))).status == "ok"


def test_outside_every_cell_is_lost():
    ctl = lpmav.Controller(TABLE)
    cmd = ctl.step(fixes_at(TABLE, (6.0, 9.0)))
    assert cmd.status == "lost" and cmd.cell is None and cmd.velocity == (0.0, 0.0)


def test_goal_status_near_the_goal():
    ctl = lpmav.Controller(TABLE, goal_tolerance_m=0.1)
    goal_cell = next(c for c in TABLE.cells if isinstance(c.exit, GoalExit))
    gx, gy = goal_cell.exit.goal
    assert ctl.step(fixes_at(TABLE, (gx - 0.05, gy - 0.05))).status == "goal"
    assert ctl.step(fixes_at(TABLE, (gx - 1.0, gy - 1.0))).status == "ok"


def test_order2_commands_velocity_plus_accel_times_period():
    table = _table(order=2)
    ctl = lpmav.Controller(table, period_s=0.05)
    with pytest.raises(ValueError):
        ctl.step(fixes_at(table, (2.0, 2.0)))
    v = (0.3, -0.1)
    cmd = ctl.step(fixes_at(table, (2.0, 2.0)), v)
    assert cmd.accel is not None
    assert all(abs(a) <= table.params.u_max for a in cmd.accel)
    expected = [max(-1.0, min(1.0, v[i] + cmd.accel[i] * 0.05)) for i in (0, 1)]
    assert cmd.velocity == pytest.approx(expected, abs=1e-12)


def test_order2_hover_brakes_toward_zero():
    table = _table(order=2)
    ctl = lpmav.Controller(table, period_s=0.05)
    cmd = ctl.step({}, (0.5, -0.05))
    assert cmd.status == "stale"
    assert abs(cmd.velocity[0]) < 0.5 and cmd.velocity[1] == 0.0
    assert cmd.accel is not None and cmd.accel[0] < 0 < cmd.accel[1]


def test_public_api_of_interfaces_md(tmp_path):
    """import lpmav; lpmav.load_gains -> GainTable (GainsError on a bad file); Controller."""
    from lpmav import gains
    path = tmp_path / "strip.gains.json"
    gains.save(TABLE, path)
    table = lpmav.load_gains(path)
    assert isinstance(table, lpmav.GainTable) and table == TABLE
    (tmp_path / "bad.json").write_text('{"lpmav_gains": 99}', encoding="utf-8")
    with pytest.raises(lpmav.GainsError, match="format 99 is not supported"):
        lpmav.load_gains(tmp_path / "bad.json")
    cmd = lpmav.Controller(table, period_s=0.05).step(fixes_at(table, (1.0, 1.0)), velocity=None)
    assert isinstance(cmd, lpmav.Command) and cmd.cell == 0


def test_response_time_zero_or_no_velocity_is_the_certified_law():
    plain = lpmav.Controller(TABLE)
    off = lpmav.Controller(TABLE, response_time_s=0.0)
    no_v = lpmav.Controller(TABLE, response_time_s=1.3)
    for p in [(1.3, 2.7), (6.0, 0.9), (10.4, 3.1)]:
        f = fixes_at(TABLE, p)
        assert off.step(f, (0.4, -0.2)) == plain.step(f) == no_v.step(f)


@pytest.mark.parametrize("p, v", [((1.3, 2.7), (0.5, -0.3)), ((6.0, 1.5), (0.8, 0.1)),
                                  ((9.5, 2.5), (0.2, -0.2))])
def test_lag_compensation_is_the_field_a_response_time_ahead(p, v):
    """u(p) - tau G v equals u(p + tau v) within the cell (the field is affine there): checked by
    flying the plain law from fixes taken tau v further on."""
    tau = 0.7
    comp = lpmav.Controller(TABLE, response_time_s=tau).step(fixes_at(TABLE, p), v)
    ahead = (p[0] + tau * v[0], p[1] + tau * v[1])
    plain = lpmav.Controller(TABLE)
    plain.step(fixes_at(TABLE, p))  # the same cell as the compensated one
    want = plain.step({i: fixes_at(TABLE, ahead)[i] for i in fixes_at(TABLE, p)})
    assert comp.cell == want.cell
    assert comp.u == pytest.approx(want.u, abs=1e-12)
    assert comp.u != pytest.approx(lpmav.Controller(TABLE).step(fixes_at(TABLE, p)).u, abs=1e-3)


def test_response_time_must_not_be_negative():
    with pytest.raises(ValueError, match="response_time_s"):
        lpmav.Controller(TABLE, response_time_s=-0.1)


def test_settings_come_from_keywords_or_one_config():
    """interfaces.md's ``Controller(table, period_s=0.05)`` and ``config=`` give the same
    controller; its settings are ``config``; both at once is a mistake."""
    config = lpmav.ControllerConfig(period_s=0.02, hysteresis_m=0.05, goal_tolerance_m=0.2,
                                    response_time_s=0.7)
    by_keywords = lpmav.Controller(TABLE, 0.02, hysteresis_m=0.05, goal_tolerance_m=0.2,
                                   response_time_s=0.7)
    assert by_keywords.config == config
    assert lpmav.Controller(TABLE, config=config).config is config
    assert lpmav.Controller(TABLE, period_s=0.05).config == lpmav.ControllerConfig()
    fixes, v = fixes_at(TABLE, (3.5, 1.0)), (0.3, -0.2)
    assert lpmav.Controller(TABLE, config=config).step(fixes, v) == by_keywords.step(fixes, v)
    with pytest.raises(TypeError, match="not both"):
        lpmav.Controller(TABLE, period_s=0.05, config=config)
    with pytest.raises(ValueError, match="period_s"):
        lpmav.ControllerConfig(period_s=0.0)
