"""Generate warehouse floors of pillars for the planner benchmarks.

    python tools/gen_warehouse.py --cells 1000 -o /tmp/wh1000.yaml            # explicit cells
    python tools/gen_warehouse.py --cells 1000 --auto -o /tmp/wh1000a.yaml    # cells: auto

A P x P grid of 1 m pillars, 4 m apart, inside a rectangular hall. Explicit cells are the
rectangles of the grid through every pillar's edges (about 3 P^2 + 4 P + 1 cells, each shared
vertex a corner of all its cells); the goal is in the middle of the far corner cell.
"""
from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import yaml

PITCH_M = 4.0
PILLAR_M = 1.0


def pillars_for(cells: int) -> int:
    """Pillars per side that give about ``cells`` explicit cells."""
    return max(1, round((-4 + math.sqrt(16 - 12 * (1 - cells))) / 6))


def warehouse(p: int, *, auto: bool, order: int = 1) -> dict:
    """A mission dict: P x P pillars, explicit grid cells or ``cells: auto``."""
    margin = PITCH_M - PILLAR_M
    xs = [0.0]
    for i in range(p):
        x0 = margin + i * PITCH_M
        xs += [x0, x0 + PILLAR_M]
    side = xs[-1] + margin
    xs.append(side)
    pillars = [[[x, y], [x + PILLAR_M, y], [x + PILLAR_M, y + PILLAR_M], [x, y + PILLAR_M]]
               for x in xs[1:-1:2] for y in xs[1:-1:2]]
    pillar_set = {(x, y) for x in xs[1:-1:2] for y in xs[1:-1:2]}
    boundary = ([[x, 0.0] for x in xs] + [[side, y] for y in xs[1:]]
                + [[x, side] for x in reversed(xs[:-1])] + [[0.0, y] for y in reversed(xs[1:-1])])
    data: dict = {"lpmav": 1, "name": f"warehouse{p}", "frame": "enu",
                  "map": {"boundary": boundary, "obstacles": pillars}}
    if auto:
        data["map"]["cells"] = "auto"
        data["map"]["max_cell_size"] = 4.0
    else:
        data["map"]["cells"] = [[[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
                                for y0, y1 in itertools.pairwise(xs)
                                for x0, x1 in itertools.pairwise(xs)
                                if (x0, y0) not in pillar_set]
    # the goal in the middle of the far corner's aisle cell (the planner makes it a vertex)
    data["objective"] = {"goal": [side - margin / 2, side - margin / 2]}
    vehicle = {"order": order, "max_speed": 1.0, "clearance": 0.2}
    if order == 2:
        vehicle["max_accel"] = 2.0
    data["vehicle"] = vehicle
    data["controller"] = {"w_l": 5.0}
    return data


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, required=True, help="about this many explicit cells")
    ap.add_argument("--auto", action="store_true", help="cells: auto instead of explicit cells")
    ap.add_argument("--order", type=int, default=1, choices=(1, 2))
    ap.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args()
    data = warehouse(pillars_for(args.cells), auto=args.auto, order=args.order)
    args.output.write_text(yaml.safe_dump(data, default_flow_style=None, width=120),
                           encoding="utf-8")
    n = len(data["map"]["cells"]) if not args.auto else "auto"
    print(f"wrote {args.output}: {pillars_for(args.cells)}^2 pillars, cells {n}")


if __name__ == "__main__":
    main()
