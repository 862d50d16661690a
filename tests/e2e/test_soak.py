"""The soak in its short form (CI): ``tools/soak.py`` for a few laps of the patrol.

The full form (an hour of simulated time) is ``python tools/soak.py --laps 100`` (docs/faults.md).
The short one checks the same things with the same bounds (no RSS growth after the first lap, no
loop-time growth, missed deadlines, no setpoint on stale fixes, the truth inside the free space,
``lpmav replay --check``), over about 30 s of wall time.
"""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _soak_tool():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("soak", REPO / "tools" / "soak.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("soak", module)  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


@pytest.mark.e2e
def test_short_soak(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Three laps at --speedup 4 pass every soak check."""
    soak = _soak_tool()
    status = soak.main(["--laps", "3", "--out", str(tmp_path / "soak"), "--json",
                        str(tmp_path / "soak.json")])
    out = capsys.readouterr().out
    result = json.loads((tmp_path / "soak.json").read_text(encoding="utf-8"))
    with capsys.disabled():
        print("\n" + out)
    assert status == 0, out
    assert result["truth_laps"] >= 3 and result["transitions"] >= 24, out
    assert result["replay_ok"] and result["stale_moves"] == 0, out
