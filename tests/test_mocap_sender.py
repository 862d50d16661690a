"""tools/mocap_sender.py's pure part and its bad input (the SITL tests fly it against PX4 SIH)."""
from __future__ import annotations

import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

TOOL = Path(__file__).resolve().parents[1] / "tools" / "mocap_sender.py"
spec = importlib.util.spec_from_file_location("mocap_sender", TOOL)
assert spec is not None and spec.loader is not None
mocap = importlib.util.module_from_spec(spec)
_env = dict(os.environ)
spec.loader.exec_module(mocap)  # it sets MAVLINK20 for itself: leave the others' environment
os.environ.clear()
os.environ.update(_env)


def test_ned_of_matches_the_great_circle_distance_over_a_building() -> None:
    """North, east, down about a reference: 30 m north-east of (45 N, 7 E) agrees with the
    haversine distance to 1 mm, and up is minus down."""
    ref = (45.0, 7.0, 100.0)
    lat, lon = 45.0 + 20.0 / 111194.9, 7.0 + 22.0 / (111194.9 * math.cos(math.radians(45.0)))
    n, e, d = mocap.ned_of(lat, lon, 98.0, ref)
    p1, p2 = math.radians(ref[0]), math.radians(lat)
    h = (math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2)
         * math.sin(math.radians(lon - ref[1]) / 2) ** 2)
    great = 2 * mocap.EARTH_RADIUS_M * math.asin(math.sqrt(h))
    assert math.hypot(n, e) == pytest.approx(great, abs=1e-3)
    assert (n, e, d) == pytest.approx((20.0, 22.0, 2.0), abs=1e-3)


@pytest.mark.parametrize("args,needle", [
    (["--rate", "0"], "--rate"),
    (["--noise", "-1"], "--noise"),
    (["--latency-ms", "20-10"], "--latency-ms"),
    (["--reference", "91,0,0"], "--reference"),
])
def test_bad_arguments_say_so_in_one_line_and_exit_2(args: list[str], needle: str) -> None:
    r = subprocess.run([sys.executable, str(TOOL), "--link", "udpin:127.0.0.1:0", *args],
                       capture_output=True, text=True, timeout=30, check=False)
    assert r.returncode == 2
    errors = [line for line in r.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and needle in errors[0], r.stderr
    assert "Traceback" not in r.stderr
