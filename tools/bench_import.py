"""Time ``lpmav import`` on the generated office grid (680 x 460 px at 0.05 m), in process.

    python tools/bench_import.py            # median and max of 7 runs, read + clean + check

The issue's target: the office grid imports in at most 2 s (the command adds the interpreter's
start and the imports of numpy/shapely/contourpy, printed separately).
"""
from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gen_office_grid

from lpmav import mapimport


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        o = gen_office_grid.office()
        gen_office_grid.write_pgm(Path(d) / "office.pgm", o.image)
        path = Path(d) / "office.yaml"
        path.write_text(gen_office_grid.map_yaml("office.pgm"), encoding="utf-8")
        options = mapimport.ImportOptions(goal=o.goal)
        times = []
        for _ in range(7):
            t0 = time.perf_counter()
            imported = mapimport.import_map(mapimport.read(path, options), options)
            mapimport.check(imported, "office.mission.yaml")
            times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "lpmav", "import", str(path), "-o",
                        str(Path(d) / "m.yaml"), "--goal", f"{o.goal[0]},{o.goal[1]}"],
                       check=True, capture_output=True)
        command = time.perf_counter() - t0
    print(f"office grid {o.image.shape[1]} x {o.image.shape[0]} px: import median "
          f"{statistics.median(times):.3f} s, max {max(times):.3f} s (7 runs); the whole command "
          f"{command:.2f} s; {imported.cleaned.vertices_before} -> "
          f"{imported.cleaned.vertices_after} vertices")


if __name__ == "__main__":
    main()
