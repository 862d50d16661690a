"""The command line as a whole: help that teaches, and an onboard path free of the planner's weight."""
from __future__ import annotations

import subprocess
import sys

import pytest

from lpmav import cli

COMMANDS = ["plan", "sim", "fly", "replay", "demo"]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_help_ends_with_an_example(command, capsys):
    with pytest.raises(SystemExit) as done:
        cli.main([command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert "example:" in text
    tail = text[text.rindex("example:"):]
    assert f"lpmav {command}" in tail or "python -m sitl_mock" in tail, tail


def test_top_level_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    for command in COMMANDS:
        assert command in text
    assert "example:" in text


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "usage:" in capsys.readouterr().out


def test_bad_argument_is_one_error_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as done:
        cli.main(["sim", "x.json", "--rate", "fast"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "--rate" in err and "expected a number" in err
    assert "Traceback" not in err


def test_missing_gain_table_is_one_error_line(tmp_path, capsys):
    assert cli.main(["sim", str(tmp_path / "none.gains.json")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: none.gains.json")


@pytest.mark.parametrize("module", ["lpmav.onboard.control", "lpmav.onboard.frames", "lpmav.gains",
                                    "lpmav.onboard.link", "lpmav.onboard.fly", "lpmav.log.recorder"])
def test_onboard_path_does_not_import_scipy_or_shapely(module):
    """STYLE: the code that flies stays small; the planner's libraries stay on the ground."""
    code = (f"import sys, {module}; heavy = [m for m in ('scipy', 'shapely', 'matplotlib') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"{module} imports {out.stdout.strip()}"


def test_version_names_the_formats_this_lpmav_reads(capsys):
    """``--version`` prints the file formats, and the one it gives for missions is the one the
    loader accepts (the next is refused)."""
    from lpmav import __version__, gains, mission
    from lpmav.log import recorder as log
    with pytest.raises(SystemExit) as done:
        cli.main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"lpmav {__version__}"
    assert f"gain table format {gains.FORMAT}" in out and f"log format {log.FORMAT}" in out
    n = int(out.split("mission format ")[1].split()[0])
    square = {"lpmav": n, "name": "v", "map": {"boundary": [[0, 0], [4, 0], [4, 4], [0, 4]]},
              "objective": {"goal": [2, 2]}, "vehicle": {"order": 1, "max_speed": 1.0}}
    mission.parse(square)
    with pytest.raises(mission.MissionError, match="format version"):
        mission.parse({**square, "lpmav": n + 1})


def _table(tmp_path):
    out = tmp_path / "building.gains.json"
    assert cli.main(["plan", "missions/building.yaml", "-o", str(out), "-q"]) == 0
    return out


def test_a_closed_pipe_ends_no_command_in_a_traceback(tmp_path):
    """``lpmav replay --check x | head -1``: the reader goes away after one line."""
    table = _table(tmp_path)
    logs = []
    for k in range(3):
        logs.append(tmp_path / f"sim{k}.mcap")
        assert cli.main(["sim", str(table), "--starts", "8", "-q", "--log", str(logs[-1])]) == 0
    for argv in (["replay", *map(str, logs), "--check"], ["plan", "--help"], ["--version"],
                 ["sim", str(table), "--starts", "40"]):
        p = subprocess.Popen([sys.executable, "-m", "lpmav", *argv], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE)
        assert p.stdout is not None and p.stdout.readline()
        p.stdout.close()  # as head does
        _, err = p.communicate(timeout=120)
        assert b"Traceback" not in err and b"BrokenPipe" not in err, (argv, err.decode())
        assert p.returncode == 0, (argv, err.decode())


def test_replay_takes_several_logs_and_refuses_one_plot_for_many(tmp_path, capsys):
    table = _table(tmp_path)
    logs = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    for path in logs:
        assert cli.main(["sim", str(table), "--starts", "4", "-q", "--log", str(path)]) == 0
    capsys.readouterr()
    assert cli.main(["replay", *map(str, logs), "--check"]) == 0
    out = capsys.readouterr().out
    assert out.count("every command identical") == 2 and "a.mcap:" in out and "b.mcap:" in out
    assert cli.main(["replay", *map(str, logs), "--plot", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: --plot writes one file for one log")
    assert cli.main(["replay", str(logs[0]), str(tmp_path / "none.mcap")]) == 2
    captured = capsys.readouterr()
    assert "a.mcap:" in captured.out and captured.err.startswith("error: none.mcap")


def test_plan_messages_are_what_demo_prints_too():
    """``plan`` and ``demo`` print the same notes and warnings (demo used to hide them)."""
    from lpmav import mission
    from lpmav.plan import planner as plan
    m = mission.parse({"lpmav": 1, "name": "w", "map": {"boundary": [[0, 0], [6, 0], [6, 4],
                                                                     [0, 4]]},
                       "objective": {"goal": [6, 4]},
                       "vehicle": {"order": 1, "max_speed": 1.0}}, source="w.yaml")
    lines = cli.plan_messages(plan.plan(m))
    assert any(line.startswith("warning: vehicle.clearance is 0") for line in lines)


def test_completion_is_offered_by_argcomplete(tmp_path):
    """With argcomplete's environment (what ``register-python-argcomplete lpmav`` sets up), the
    shell gets the commands and each command's options."""
    import os
    env = {**os.environ, "_ARGCOMPLETE": "1", "_ARGCOMPLETE_IFS": "\n", "COMP_LINE": "lpmav re",
           "COMP_POINT": "8", "_ARGCOMPLETE_COMP_WORDBREAKS": " "}
    out = tmp_path / "completions"
    env["_ARGCOMPLETE_STDOUT_FILENAME"] = str(out)
    subprocess.run([sys.executable, "-m", "lpmav"], env=env, timeout=60, capture_output=True,
                   check=False)
    assert out.read_text().split() == ["replay"]
    env.update(COMP_LINE="lpmav replay x.mcap --c", COMP_POINT="23")
    subprocess.run([sys.executable, "-m", "lpmav"], env=env, timeout=60, capture_output=True,
                   check=False)
    assert set(out.read_text().split()) == {"--check", "--csv"}
