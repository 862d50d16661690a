"""Generate ragged office floors, as traced from an occupancy grid, for the auto-cell tests.

    python tools/gen_ragged.py --seed 1 -o /tmp/ragged1.yaml
    python tools/gen_ragged.py --seed 2 --step 0.25 -o /tmp/ragged2.yaml   # more vertices

A 30 m x 18 m floor (``--width``, ``--height``): a corridor across the middle, rooms north and
south of it behind 0.15 m walls (the outer wall's notches), each room with a door about 0.85 m
wide (its jambs are 0.15 m edges), a pillar or two in the corridor, a cabinet standing 0.15 m off
a room wall (a thin gap below a 0.3 m clearance) and a crack 0.1 m wide into one wall. Every wall
is then traced as a scanner would: cut into runs of about ``--step`` metres whose ends move
across the wall by -1, 0 or +1 pixel of 0.05 m (snapped to the pixel grid), so that long walls
become many short, nearly collinear edges. The same seed gives the same floor.
"""
from __future__ import annotations

import argparse
import itertools
import math
import random
from pathlib import Path

import shapely
import yaml
from shapely.geometry import Polygon, box
from shapely.geometry.polygon import orient

PIXEL_M = 0.05
WALL_M = 0.15
DOOR_M = 0.85


def floor_polygon(rng: random.Random, width: float, height: float, gaps: bool = True) -> Polygon:
    """The free space before tracing: exact walls, doors, pillars, a cabinet and a crack."""
    corridor = (height / 2 - 1.25, height / 2 + 1.25)
    walls, doors = [], []
    # room walls along both sides of the corridor, with a door in every room
    xs = [0.0]
    while xs[-1] < width - 9.0:
        xs.append(xs[-1] + rng.choice([7.0, 8.0, 9.0]))
    xs.append(width)
    for y0, y1, wall_y in ((0.0, corridor[0], corridor[0] - WALL_M),
                           (corridor[1], height, corridor[1])):
        walls.append(box(0, wall_y, width, wall_y + WALL_M))
        for x in xs[1:-1]:  # partitions between rooms, touching the outer wall: notches
            walls.append(box(x, min(y0, wall_y), x + WALL_M, max(y1, wall_y)))
        for a, b in itertools.pairwise(xs):
            door = round(rng.uniform(a + 1.0, b - 1.0 - DOOR_M) / PIXEL_M) * PIXEL_M
            doors.append(box(door, wall_y - 0.01, door + DOOR_M, wall_y + WALL_M + 0.01))
    free = box(0, 0, width, height)
    free = free.difference(shapely.union_all(walls).difference(shapely.union_all(doors)))
    # pillars in the corridor, a cabinet 0.15 m off the first south room's west wall, a crack
    holes = []
    for k in range(rng.choice([1, 2])):
        px = round((width * (k + 1) / 3 + rng.uniform(-1, 1)) / PIXEL_M) * PIXEL_M
        holes.append(box(px, corridor[0] + 0.9, px + 0.4, corridor[0] + 1.3))
    cy = round(rng.uniform(1.5, corridor[0] - 3.0) / PIXEL_M) * PIXEL_M
    crack_x = round(rng.uniform(xs[1] + 1.0, xs[2] - 1.5) / PIXEL_M) * PIXEL_M
    if gaps:
        holes.append(box(WALL_M, cy, WALL_M + 0.5, cy + 1.2))  # 0.15 m off the west wall
        free = free.union(box(crack_x, height - 0.01, crack_x + 0.1, height + 0.6))
    free = free.difference(shapely.union_all(holes))
    largest = max(getattr(free, "geoms", [free]), key=lambda g: g.area)
    return orient(largest)


def trace(ring: list[tuple[float, float]], rng: random.Random, step: float) -> list[list[float]]:
    """A closed ring as an occupancy-grid tracer sees it: runs of about ``step`` along each
    edge, their ends moved across the edge by -1, 0 or +1 pixel, on the pixel grid."""
    out: list[tuple[float, float]] = []
    n = len(ring)
    for k in range(n):
        (x0, y0), (x1, y1) = ring[k], ring[(k + 1) % n]
        length = math.hypot(x1 - x0, y1 - y0)
        nx, ny = (y1 - y0) / length, -(x1 - x0) / length
        pieces = max(1, round(length / (step * rng.uniform(0.7, 1.3))))
        for j in range(pieces):
            t = j / pieces
            jitter = rng.choice([-1, 0, 1]) * PIXEL_M if j else 0.0  # corners stay put
            x, y = x0 + t * (x1 - x0) + jitter * nx, y0 + t * (y1 - y0) + jitter * ny
            p = (round(x / PIXEL_M) * PIXEL_M, round(y / PIXEL_M) * PIXEL_M)
            if not out or p != out[-1]:
                out.append(p)
    if out[0] == out[-1]:
        out.pop()
    return [[round(x, 4), round(y, 4)] for x, y in out]


def ragged_floor(seed: int, *, width: float = 30.0, height: float = 18.0, step: float = 1.0,
                 clearance: float = 0.3, gaps: bool = True) -> dict:
    """A mission dict of a ragged floor (``cells: auto``, goal in the last north room)."""
    rng = random.Random(seed)
    exact = floor_polygon(rng, width, height, gaps)
    for _ in range(100):
        rings = [trace(list(exact.exterior.coords)[:-1], rng, step)]
        rings += [trace(list(r.coords)[:-1], rng, step) for r in exact.interiors]
        poly = Polygon(rings[0], rings[1:])
        if poly.is_valid and all(Polygon(r).is_valid for r in rings):
            break
    else:
        raise RuntimeError("could not trace a valid floor; try another seed")
    goal = [round(width - 2.5, 2), round(height - 2.0, 2)]
    return {
        "lpmav": 1, "name": f"ragged{seed}", "frame": "enu",
        "map": {"boundary": rings[0], "obstacles": rings[1:], "cells": "auto"},
        "objective": {"goal": goal},
        "vehicle": {"order": 1, "max_speed": 1.0, "clearance": clearance},
    }


def vertex_count(mission: dict) -> int:
    return len(mission["map"]["boundary"]) + sum(len(o) for o in mission["map"]["obstacles"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--width", type=float, default=30.0)
    ap.add_argument("--height", type=float, default=18.0)
    ap.add_argument("--step", type=float, default=1.0,
                    help="length of a traced run (m); smaller gives more vertices")
    ap.add_argument("--clearance", type=float, default=0.3)
    ap.add_argument("--no-gaps", action="store_true",
                    help="leave out the cabinet's thin gap and the crack")
    ap.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args()
    mission = ragged_floor(args.seed, width=args.width, height=args.height, step=args.step,
                           clearance=args.clearance, gaps=not args.no_gaps)
    args.output.write_text(yaml.safe_dump(mission, default_flow_style=None, sort_keys=False))
    print(f"{args.output}: {vertex_count(mission)} boundary vertices")


if __name__ == "__main__":
    main()
