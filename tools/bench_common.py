"""Helpers shared by the benchmarks: the machine they ran on, and gain tables of shipped missions.

The gain tables (``missions/NAME.gains.json``) are not in the repository: ``gains_for`` plans the
mission next to it (``missions/NAME.yaml``) into ``$TMPDIR/lpmav-bench/`` when the table is
missing (again whenever the mission or lpmav's code is newer than the cached table).
"""
from __future__ import annotations

import os
import platform
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = Path(tempfile.gettempdir()) / "lpmav-bench"


def gains_for(path: Path) -> Path:
    """``path`` if it exists, else the plan of its mission (``X.gains.json`` -> ``X.yaml``)."""
    if path.exists():
        return path
    name = path.name.removesuffix(".gains.json")
    source = path.with_name(name + ".yaml")
    if not source.exists():
        raise SystemExit(f"{path}: no such gain table, and no mission {source} to plan it from")
    from lpmav import gains, mission
    from lpmav.plan import planner as plan

    CACHE.mkdir(exist_ok=True)
    out = CACHE / path.name
    # planned again when the mission or any lpmav module is newer than the cached table
    newest = max(f.stat().st_mtime for f in [source, *(ROOT / "lpmav").rglob("*.py")])
    if not out.exists() or out.stat().st_mtime < newest:
        gains.save(plan.plan(mission.load(source)).table, out)
    return out


def machine() -> dict[str, str]:
    """CPU model, cores, load, Python and library versions."""
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {"cpu": cpu, "cores": str(os.cpu_count()), "python": platform.python_version(),
            "load": " ".join(f"{x:.2f}" for x in os.getloadavg())}
    for name in ("numpy", "scipy", "highspy", "shapely", "cvxpy", "pymavlink", "mcap"):
        try:
            info[name] = version(name)
        except PackageNotFoundError:
            pass
    return info


def machine_line() -> str:
    """``machine`` on one line."""
    return "machine: " + ", ".join(f"{k} {v}" for k, v in machine().items())
