"""Generate a SLAM-like occupancy grid of an office floor (ROS map_server format) and its truth.

    python tools/gen_office_grid.py -o missions/maps/office_slam      # office_slam.yaml + .pgm

A 32 m x 21 m floor at 0.05 m/pixel (680 x 460 px with the unknown margin around it), saved the
way slam_toolbox / nav2 map_saver save trinary maps (free 254, occupied 0, unknown 205; here with
``free_thresh: 0.196`` so that 205 stays unknown, as ROS 1's map_saver wrote it). Walls are 0.15 m,
doorways 0.85 m; four offices along the south wall, a corridor wall with a door to each, an open
area with pillars, shelves and a meeting room whose far end was never scanned (unknown). The
"sensor" adds salt-and-pepper specks in the free space, ragged wall faces, free specks inside walls,
a crack through one wall and a few thin gaps (a cabinet 0.30 m from a wall, a shelf 0.50 m from a
pillar, shelves 1.0 m apart).

``office(seed)`` returns the image and the truth (walls, unknown patches and every gap with its
width, in the map frame, metres) for the tests: what an importer should recover.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RES_M = 0.05
WALL_M = 0.15
DOOR_M = 0.85
MARGIN_M = 1.0          # unknown all around the building, as SLAM leaves it
SIZE_M = (32.0, 21.0)   # outer wall faces
ORIGIN = (-3.0, -2.0, 0.0)  # map frame of the lower-left pixel, as a SLAM session would put it

Rect = tuple[float, float, float, float]    # x0, y0, x1, y1 in building metres


@dataclass(frozen=True)
class Gap:
    """A passage of ``width_m`` between two walls; ``a``/``b`` are points on its two faces."""

    name: str
    width_m: float
    a: tuple[float, float]
    b: tuple[float, float]
    fill: Rect          # the free rectangle an importer closes when the gap is too narrow


@dataclass(frozen=True)
class Office:
    """The generated map: image rows top first (uint8) and the truth, in the map frame (m)."""

    image: np.ndarray
    walls: tuple[Rect, ...]
    unknown: tuple[Rect, ...]
    gaps: tuple[Gap, ...]
    interior: Rect
    goal: tuple[float, float]
    starts: tuple[tuple[float, float], ...]


def _layout() -> tuple[list[Rect], list[Rect], list[Gap]]:
    """Walls, unknown patches and gaps in building metres (outer wall's south-west corner = 0)."""
    w, h = SIZE_M
    t = WALL_M
    walls: list[Rect] = [(0, 0, w, t), (0, h - t, w, h), (0, 0, t, h), (w - t, 0, w, h)]
    # corridor wall at y = 8 with a door into each office; partitions at x = 8, 16, 24
    doors = [2.5, 11.0, 19.5, 27.0]
    xs = [t] + [d for x in doors for d in (x, x + DOOR_M)] + [w - t]
    walls += [(xs[i], 8.0, xs[i + 1], 8.0 + t) for i in range(0, len(xs), 2)]
    walls += [(x, t, x + t, 8.0) for x in (8.0, 16.0, 24.0)]
    # meeting room in the north-east corner: walls at x = 25 and y = 16, a door in the west wall
    walls += [(25.0, 16.0, w - t, 16.0 + t), (25.0, 16.0, 25.0 + t, 17.5),
              (25.0, 17.5 + DOOR_M, 25.0 + t, h - t)]
    # pillars 0.4 m
    walls += [(x, 13.0, x + 0.4, 13.4) for x in (6.0, 14.0, 22.0)]
    gaps: list[Gap] = []
    # a cabinet 0.30 m from the west wall in office 1 (too narrow for any vehicle)
    walls.append((t + 0.30, 2.0, t + 0.90, 5.0))
    gaps.append(Gap("cabinet slot", 0.30, (t, 3.5), (t + 0.30, 3.5), (t, 2.0, t + 0.30, 5.0)))
    # a shelf 0.50 m south of pillar 2
    walls.append((13.5, 11.5, 15.0, 12.5))
    gaps.append(Gap("shelf-pillar", 0.50, (14.2, 12.5), (14.2, 13.0), (14.0, 12.5, 14.4, 13.0)))
    # two shelves 1.0 m apart in the open area (wide enough: stays open)
    walls += [(3.0, 16.0, 6.0, 16.6), (3.0, 17.6, 6.0, 18.2)]
    gaps.append(Gap("shelf aisle", 1.0, (4.5, 16.6), (4.5, 17.6), (3.0, 16.6, 6.0, 17.6)))
    for i, x in enumerate(doors):
        gaps.append(Gap(f"door {i + 1}", DOOR_M, (x, 8.07), (x + DOOR_M, 8.07),
                        (x, 8.0, x + DOOR_M, 8.0 + t)))
    gaps.append(Gap("meeting door", DOOR_M, (25.07, 17.5), (25.07, 17.5 + DOOR_M),
                    (25.0, 17.5, 25.0 + t, 17.5 + DOOR_M)))
    # the far end of the meeting room was never scanned
    unknown: list[Rect] = [(28.5, 18.0, w - t, h - t)]
    return walls, unknown, gaps


def _to_map(r: Rect) -> Rect:
    dx, dy = MARGIN_M + ORIGIN[0], MARGIN_M + ORIGIN[1]
    return (r[0] + dx, r[1] + dy, r[2] + dx, r[3] + dy)


def _paint(img: np.ndarray, r: Rect, value: int) -> None:
    """Paint the pixels whose centres lie in building rectangle ``r`` (image rows top first)."""
    h = img.shape[0]
    c0, c1 = (round((v + MARGIN_M) / RES_M) for v in (r[0], r[2]))
    b0, b1 = (round((v + MARGIN_M) / RES_M) for v in (r[1], r[3]))
    img[h - b1:h - b0, c0:c1] = value


def office(seed: int = 13) -> Office:
    """The office floor: a trinary map_server image and its truth in the map frame."""
    rng = np.random.default_rng(seed)
    w, h = SIZE_M
    cols, rows = round((w + 2 * MARGIN_M) / RES_M), round((h + 2 * MARGIN_M) / RES_M)
    img = np.full((rows, cols), 205, np.uint8)
    _paint(img, (0, 0, w, h), 254)
    walls, unknown, gaps = _layout()
    for r in walls:
        _paint(img, r, 0)
    for r in unknown:
        _paint(img, r, 205)
    # salt-and-pepper: single occupied specks and a few 2x2 clumps in the open, 3 px or more from
    # any wall (next to a wall a false return is the wall's own raggedness, added below)
    inside = _away_from(img == 254, img != 254, 3)
    specks = inside & (rng.random(img.shape) < 0.002)
    img[specks] = 0
    for r0, c0 in zip(*np.nonzero(inside & (rng.random(img.shape) < 0.0002))):
        img[r0:r0 + 2, c0:c0 + 2] = 0
    # ragged wall faces: free pixels next to a wall turn occupied, wall pixels next to free space
    # turn free (one pixel deep: what a laser sees of a real wall)
    wall = img == 0
    near = np.zeros_like(wall)
    near[1:, :] |= wall[:-1, :]
    near[:-1, :] |= wall[1:, :]
    near[:, 1:] |= wall[:, :-1]
    near[:, :-1] |= wall[:, 1:]
    img[near & (img == 254) & (rng.random(img.shape) < 0.08)] = 0
    # free specks inside the walls and in the unknown margin (false returns)
    img[(img == 0) & (rng.random(img.shape) < 0.01)] = 254
    img[(img == 205) & (rng.random(img.shape) < 0.001)] = 254
    # a crack through the wall between offices 2 and 3 (a laser ray through a joint)
    _paint(img, (16.0, 4.0, 16.0 + WALL_M, 4.0 + RES_M), 254)
    gaps.append(Gap("crack", RES_M, (16.07, 4.0), (16.07, 4.0 + RES_M),
                    (16.0, 4.0, 16.0 + WALL_M, 4.0 + RES_M)))
    goal = (28.0, 4.0)  # office 4
    m = _to_map
    return Office(image=img, walls=tuple(m(r) for r in walls), unknown=tuple(m(r) for r in unknown),
                  gaps=tuple(Gap(g.name, g.width_m, _pt(g.a), _pt(g.b), m(g.fill)) for g in gaps),
                  interior=m((WALL_M, WALL_M, w - WALL_M, h - WALL_M)), goal=_pt(goal),
                  starts=tuple(_pt(p) for p in ((4.0, 4.0), (12.0, 4.0), (20.0, 4.0),
                                                (10.0, 14.0), (26.5, 17.0))))


def _away_from(where: np.ndarray, blocked: np.ndarray, px: int) -> np.ndarray:
    """``where``, less the pixels within ``px`` (Chebyshev) of a ``blocked`` one."""
    near = blocked.copy()
    for _ in range(px):
        grown = near.copy()
        grown[1:, :] |= near[:-1, :]
        grown[:-1, :] |= near[1:, :]
        grown[:, 1:] |= near[:, :-1]
        grown[:, :-1] |= near[:, 1:]
        near = grown
    return where & ~near


def _pt(p: tuple[float, float]) -> tuple[float, float]:
    return (p[0] + MARGIN_M + ORIGIN[0], p[1] + MARGIN_M + ORIGIN[1])


def write_pgm(path: Path, image: np.ndarray) -> None:
    """Binary PGM (P5), 8 bits, rows top first: what map_saver writes."""
    rows, cols = image.shape
    path.write_bytes(f"P5\n{cols} {rows}\n255\n".encode() + image.astype(np.uint8).tobytes())


def map_yaml(image_name: str, *, free_thresh: float = 0.196) -> str:
    """The map_server metadata beside the image."""
    return (f"image: {image_name}\nmode: trinary\nresolution: {RES_M}\n"
            f"origin: [{ORIGIN[0]}, {ORIGIN[1]}, {ORIGIN[2]}]\nnegate: 0\n"
            f"occupied_thresh: 0.65\nfree_thresh: {free_thresh}\n")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", type=Path, default=Path("missions/maps/office_slam"),
                   help="path without suffix: writes PATH.yaml and PATH.pgm")
    p.add_argument("--seed", type=int, default=13)
    args = p.parse_args()
    o = office(args.seed)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    pgm = args.output.with_suffix(".pgm")
    write_pgm(pgm, o.image)
    args.output.with_suffix(".yaml").write_text(map_yaml(pgm.name), encoding="utf-8")
    print(f"wrote {args.output.with_suffix('.yaml')} and {pgm} ({o.image.shape[1]} x "
          f"{o.image.shape[0]} px at {RES_M} m)")


if __name__ == "__main__":
    main()
