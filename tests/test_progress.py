"""lp.md's progress objective and progress floor, as a user meets them: missions on the defaults
(no ``controller:`` block) leave every cell and reach the goal or complete a lap from every start;
a plan without certified progress fails (exit 3) with remedies that work; the report, the
refinement notes, the picture of a failed plan, and sim's starts and their band."""
from __future__ import annotations

import io
import re
import time
from pathlib import Path

import pytest
import yaml

from lpmav import cli, gains, mission
from lpmav.sim import closedloop as sim
from lpmav.gains import FaceExit
from lpmav.plan.geometry import decompose

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


def _plan(path: Path, out: Path, *extra: str) -> int:
    return cli.main(["plan", str(path), "-o", str(out), *extra])


@pytest.mark.parametrize("name, what", [("lroom", "reached the goal"),
                                        ("lroom_patrol", "completed a lap")])
def test_lroom_on_the_defaults_certifies_progress_and_flies_from_every_start(
        name, what, tmp_path, capsys):
    """The issue's L-room (12 x 12 m, one 1 m pillar, clearance 0.3, no controller block): every
    non-goal cell has S_l <= -0.01 u_max, and sim succeeds from every default start (the paper's
    weights reached the goal from 61 of 65 starts and completed 0 of 56 laps)."""
    assert "controller" not in yaml.safe_load((MISSIONS / f"{name}.yaml").read_text())
    out = tmp_path / f"{name}.gains.json"
    assert _plan(MISSIONS / f"{name}.yaml", out) == 0
    report = capsys.readouterr().out
    assert "objective: progress" in report and "smallest progress share S_l / S_l*: 0.50" in report
    assert "slowest certified exit:" in report
    table = gains.load(out)
    assert table.params.rates.objective == "progress" and table.params.rates.w_l is None
    floor = -0.01 * table.params.u_max
    for c in table.cells:
        if isinstance(c.exit, FaceExit):
            assert c.S_l <= floor, f"cell {c.id}"
            assert c.progress_best is not None and c.S_l <= 0.5 * c.progress_best + 1e-7
    assert cli.main(["sim", str(out)]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    n = int(re.search(r": (\d+) starts", line).group(1))  # type: ignore[union-attr]
    assert f"{n} starts, {n} {what}" in line and n >= len(table.cells)


def _explicit(tmp_path: Path, name: str, controller: dict[str, object]) -> Path:
    """The shipped mission's own cells as an explicit-cell mission with ``controller``."""
    cells = tmp_path / f"{name}.cells.yaml"
    assert cli.main(["plan", str(MISSIONS / f"{name}.yaml"), "-o", str(tmp_path / "x.json"),
                     "--export-cells", str(cells), "-q"]) == 0
    data = yaml.safe_load(cells.read_text())
    data["controller"] = controller
    path = tmp_path / f"{name}.w.yaml"
    path.write_text(yaml.safe_dump(data, default_flow_style=None), encoding="utf-8")
    return path


@pytest.mark.parametrize("name, wording", [
    ("lroom_patrol", r"cell (\d+) on the patrol loop cannot make progress to cell (\d+)"),
    # the L-room's own cells all make progress with these weights since its corners got
    # corner cells (issue 14); the office's do not
    ("office", r"cell (\d+) cannot make progress to its exit \(face \d+, to cell (\d+)\)"),
])
def test_weighted_without_progress_fails_with_a_w_l_that_works(name, wording, tmp_path, capsys):
    """The paper's weights (w_b = w_l = 1) leave some cells of the L-room without progress: the
    plan exits 3 naming each cell, its exit and the w_l that would give it progress, writes no
    table but draws the map; with the w_l it names, the plan passes the floor."""
    path = _explicit(tmp_path, name, {"w_l": 1.0})
    capsys.readouterr()
    out, png = tmp_path / "t.json", tmp_path / "fail.png"
    assert _plan(path, out, "--plot", str(png)) == 3
    err = capsys.readouterr().err
    assert not out.exists() and png.stat().st_size > 10_000
    assert err.startswith("error: ") and "without certified progress" in err
    assert re.search(wording, err), err
    assert "or set controller.objective: progress" in err
    need = float(re.search(r"pass with controller\.w_l >= ([\d.]+)", err).group(1))  # type: ignore[union-attr]
    for w in re.findall(r"raise controller\.w_l to ([\d.]+)", err):
        assert float(w) <= need
    path.write_text(path.read_text().replace("w_l: 1.0", f"w_l: {need}"))
    assert _plan(path, out, "-q") == 0
    table = gains.load(out)
    assert all(c.S_l <= -0.01 for c in table.cells if isinstance(c.exit, FaceExit))
    # and the other remedy named: the progress objective
    path.write_text(re.sub(r"controller:.*\n", "controller: {objective: progress}\n",
                           path.read_text()))
    assert _plan(path, out, "-q") == 0


def test_a_failed_refinement_names_final_cells_keeps_its_notes_and_draws_them(tmp_path, capsys):
    """c_v 2.0 on the L-room: every pass fails; the error says the ids are those of the final
    decomposition, keeps the refinement notes, gives one remedy for all, and --plot draws it."""
    data = yaml.safe_load((MISSIONS / "lroom.yaml").read_text())
    data["controller"] = {"c_v": 2.0}
    path = tmp_path / "fast.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    png = tmp_path / "fast.png"
    assert _plan(path, tmp_path / "t.json", "--plot", str(png)) == 3
    err = capsys.readouterr().err
    n = int(re.search(r"of the final (\d+)-cell decomposition", err).group(1))  # type: ignore[union-attr]
    ids = [int(i) for i in re.findall(r"^  cell (\d+)[: ]", err, re.MULTILINE)]
    assert ids and max(ids) < n
    assert err.count("note: re-planned with cells <= ") >= 2
    assert re.search(r"failing cells pass with c_v\[0\] <= 0\.\d+ \(it is 2\)", err)
    assert png.stat().st_size > 10_000 and str(png) in err


def test_refinement_notes_are_printed_on_success(tmp_path, capsys):
    """c_v 0.5 on the L-room: more cells than the map's own decomposition has, and the user
    reads why (the notes of every pass, not only the last)."""
    data = yaml.safe_load((MISSIONS / "lroom.yaml").read_text())
    own = len(decompose(mission.load(MISSIONS / "lroom.yaml")).cells)
    data["controller"] = {"c_v": 0.5}
    path = tmp_path / "c05.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert _plan(path, tmp_path / "t.json") == 0
    captured = capsys.readouterr()
    notes = re.findall(r"^note: re-planned with cells <= [\d.]+ m: \d+ of (\d+) cells",
                       captured.err, re.MULTILINE)
    assert notes and notes[0] == str(own)
    assert re.search(r"; \d passes, the earlier ones", captured.out)


def test_sim_starts_clear_of_the_band_or_says_so(tmp_path, capsys):
    """A cell entirely inside the clearance band gets one start, and the summary says it began
    in the band and is judged by lp.md's band rule; all other starts are clear of the band."""
    data = {"lpmav": 1, "name": "strip",
            "map": {"boundary": [[0, 0], [10, 0], [10, 4], [0, 4]],
                    "cells": [[[0, 0], [10, 0], [10, 0.15], [0, 0.15]],
                              [[0, 0.15], [10, 0.15], [10, 4], [0, 4]]]},
            "objective": {"goal": [9, 3]}, "vehicle": {"order": 1, "max_speed": 1.0,
                                                       "clearance": 0.2}}
    path = tmp_path / "strip.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "strip.gains.json"
    assert _plan(path, out, "-q") == 0
    table = gains.load(out)
    world = sim.nominal_world(table)
    starts = sim.default_starts(world, 0.2, 10)
    banded = sim.in_band(world, 0.2, starts)
    assert len(banded) == 1 and sim._true_cell(world.cells, starts[banded[0]], None, table) == 0
    assert cli.main(["sim", str(out), "--starts", "10"]) == 0
    captured = capsys.readouterr()
    assert captured.err.startswith(f"simulating {len(starts)} starts")
    assert "--starts 10 asked for fewer" not in captured.err
    summary, note = captured.out.splitlines()[:2]
    clear = float(re.search(r"min wall clearance ([\d.]+) m", summary).group(1))  # type: ignore[union-attr]
    assert clear >= 0.2
    assert "1 start(s) began inside the clearance band (cell 0 lies entirely within 0.2 m" in note


def test_sim_says_up_front_when_starts_become_one_per_cell(tmp_path, capsys):
    out = tmp_path / "lroom.gains.json"
    assert _plan(MISSIONS / "lroom.yaml", out, "-q") == 0
    assert cli.main(["sim", str(out), "--starts", "3", "-q"]) == 0
    err = capsys.readouterr().err
    assert re.match(r"simulating (\d+) starts in world nominal \(--starts 3 asked for fewer, "
                    r"but every one of the (\d+) cells gets at least one\)", err) is None
    assert cli.main(["sim", str(out), "--starts", "3"]) == 0
    err = capsys.readouterr().err
    m = re.match(r"simulating (\d+) starts in world nominal \(--starts 3 asked for fewer, but "
                 r"every one of the (\d+) cells gets at least one\)", err)
    assert m and int(m.group(1)) >= int(m.group(2)) == len(gains.load(out).cells)


def test_progress_share_is_kept_and_tables_round_trip(tmp_path):
    """A share of 1 keeps all of the best progress; the table reads back with its objective."""
    data = yaml.safe_load((MISSIONS / "lroom.yaml").read_text())
    data["controller"] = {"progress_share": 1.0}
    path = tmp_path / "s1.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "s1.gains.json"
    assert _plan(path, out, "-q") == 0
    table = gains.load(out)
    assert table.params.rates.progress_share == 1.0 and table.params.rates.objective == "progress"
    for c in table.cells:
        if isinstance(c.exit, FaceExit):
            assert c.S_l == pytest.approx(c.progress_best, rel=1e-6, abs=1e-9)
    assert gains.from_dict(gains.to_dict(table)) == table


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_shows_a_stage_without_counts_on_a_terminal():
    """plan's decomposition has no counts: on a terminal its line shows the seconds spent."""
    stream = _Terminal()
    progress = cli._Progress("planning x", stream, after_s=0.0)
    progress.stage("decomposing x")
    time.sleep(0.8)
    progress.stage("solving x")
    progress(5, 10)
    progress.close()
    text = stream.getvalue()
    assert "decomposing x ... 0 s" in text or "decomposing x ... 1 s" in text
    assert "solving x: 5/10 (50%)" in text and text.endswith("\r\x1b[2K")


def test_progress_off_a_terminal_prints_plain_lines_on_long_runs():
    stream = io.StringIO()
    progress = cli._Progress("simulating 3 starts", stream, after_s=0.0, log_every_s=0.0)
    for k in (1, 2, 3):
        progress(k, 3)
    progress.close()
    assert stream.getvalue().splitlines() == [f"simulating 3 starts: {k}/3 ({100 * k // 3}%)"
                                              for k in (1, 2, 3)]
