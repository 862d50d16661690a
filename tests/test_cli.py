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


@pytest.mark.parametrize("module", ["lpmav.control", "lpmav.frames", "lpmav.gains",
                                    "lpmav.link", "lpmav.fly", "lpmav.log"])
def test_onboard_path_does_not_import_scipy_or_shapely(module):
    """STYLE: the code that flies stays small; the planner's libraries stay on the ground."""
    code = (f"import sys, {module}; heavy = [m for m in ('scipy', 'shapely', 'matplotlib') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "", f"{module} imports {out.stdout.strip()}"
