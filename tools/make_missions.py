"""Write the explicit-cell shipped missions and their deformed worlds (missions/*.yaml).

    python tools/make_missions.py            # rewrite them; review the diff

The building (paper, Section V-A) and the patrol room (Section V-B) are grids of rectangular cells
around a central block, so that every shared vertex is a corner of all its cells. A world is the
same cells with vertices moved (mission.md): walls moved, the obstacle enlarged, the obstacle
rotated. Each deformation is a map of vertices, applied to every cell and to the polygons.
"""
from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from pathlib import Path

import yaml

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
Point = tuple[float, float]
Deform = Callable[[Point], Point]


def grid_cells(xs: list[float], ys: list[float], hole: tuple[float, float, float, float],
               extra_y: dict[int, list[float]] | None = None) -> list[list[Point]]:
    """Rectangles of the grid xs x ys minus the hole; column i may be cut again at extra_y[i]."""
    hx0, hy0, hx1, hy1 = hole
    cells = []
    for j in range(len(ys) - 1):
        for i in range(len(xs) - 1):
            x0, x1 = xs[i], xs[i + 1]
            levels = [ys[j]] + [y for y in (extra_y or {}).get(i, []) if ys[j] < y < ys[j + 1]] + [ys[j + 1]]
            for y0, y1 in itertools.pairwise(levels):
                if hx0 <= x0 and x1 <= hx1 and hy0 <= y0 and y1 <= hy1:
                    continue
                cells.append([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    return fix_t_junctions(cells)


def fix_t_junctions(cells: list[list[Point]]) -> list[list[Point]]:
    """Insert into each cell's edges the other cells' vertices lying on them (whole shared edges)."""
    verts = {v for c in cells for v in c}
    out = []
    for c in cells:
        new = []
        for a, b in zip(c, c[1:] + c[:1]):
            new.append(a)
            on = [v for v in verts if v not in (a, b) and _on(v, a, b)]
            on.sort(key=lambda v: math.dist(a, v))
            new.extend(on)
        out.append(new)
    return out


def _on(v: Point, a: Point, b: Point) -> bool:
    cross = (b[0] - a[0]) * (v[1] - a[1]) - (b[1] - a[1]) * (v[0] - a[0])
    dot = (v[0] - a[0]) * (b[0] - a[0]) + (v[1] - a[1]) * (b[1] - a[1])
    return abs(cross) < 1e-12 and 0 < dot < math.dist(a, b) ** 2


def obstacle_ring(cells: list[list[Point]], hole: tuple[float, float, float, float]) -> list[Point]:
    """The hole's boundary with every cell vertex on it, counter-clockwise from its SW corner."""
    hx0, hy0, hx1, hy1 = hole
    on = {v for c in cells for v in c
          if (v[0] in (hx0, hx1) and hy0 <= v[1] <= hy1) or (v[1] in (hy0, hy1) and hx0 <= v[0] <= hx1)}
    cx, cy = (hx0 + hx1) / 2, (hy0 + hy1) / 2
    return sorted(on, key=lambda v: (math.atan2(v[1] - cy, v[0] - cx) - math.atan2(hy0 - cy, hx0 - cx))
                  % (2 * math.pi))


def boundary_ring(cells: list[list[Point]], box: tuple[float, float, float, float]) -> list[Point]:
    """The outer wall with every cell vertex on it (so that neighbours share whole edges)."""
    x0, y0, x1, y1 = box
    on = {v for c in cells for v in c if v[0] in (x0, x1) or v[1] in (y0, y1)}
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return sorted(on, key=lambda v: (math.atan2(v[1] - cy, v[0] - cx) - math.atan2(y0 - cy, x0 - cx))
                  % (2 * math.pi))


def mission(name: str, comment: str, boundary: list[Point], obstacle: list[Point],
            cells: list[list[Point]], objective: dict, vehicle: dict, controller: dict) -> str:
    data = {
        "lpmav": 1, "name": name, "frame": "enu",
        "map": {"boundary": [list(p) for p in boundary], "obstacles": [[list(p) for p in obstacle]],
                "cells": [[list(p) for p in c] for c in cells]},
        "objective": objective, "vehicle": vehicle, "controller": controller,
    }
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    return "".join(f"# {line}\n" if line else "#\n" for line in comment.strip().splitlines()) + text


def deform_all(points: list[Point], cells: list[list[Point]], f: Deform) -> tuple[list[Point], list[list[Point]]]:
    return [_round(f(p)) for p in points], [[_round(f(p)) for p in c] for c in cells]


def _round(p: Point) -> Point:
    return (round(p[0], 6) + 0.0, round(p[1], 6) + 0.0)


def rotate_about(c: Point, deg: float, inside: Callable[[Point], bool]) -> Deform:
    t = math.radians(deg)

    def f(p: Point) -> Point:
        if not inside(p):
            return p
        dx, dy = p[0] - c[0], p[1] - c[1]
        return (c[0] + dx * math.cos(t) - dy * math.sin(t), c[1] + dx * math.sin(t) + dy * math.cos(t))
    return f


def scale_about(c: Point, k: float, inside: Callable[[Point], bool]) -> Deform:
    def f(p: Point) -> Point:
        return (c[0] + k * (p[0] - c[0]), c[1] + k * (p[1] - c[1])) if inside(p) else p
    return f


def on_rect(rect: tuple[float, float, float, float]) -> Callable[[Point], bool]:
    x0, y0, x1, y1 = rect
    return lambda p: x0 <= p[0] <= x1 and y0 <= p[1] <= y1


# --- the building: three entrances, one exit (paper, Section V-A) ---------------------------------

BUILDING_BOX = (0.0, 0.0, 24.0, 16.0)
BUILDING_BLOCK = (8.0, 5.0, 16.0, 11.0)  # offices in the middle: the obstacle


def building() -> dict[str, str]:
    cells = grid_cells([0, 4, 8, 12, 16, 20, 24], [0, 5, 11, 16], BUILDING_BLOCK,
                       extra_y={4: [8.0], 5: [8.0]})
    boundary = boundary_ring(cells, BUILDING_BOX)
    block = obstacle_ring(cells, BUILDING_BLOCK)
    objective = {"goal": [20.0, 8.0]}
    vehicle = {"order": 1, "max_speed": 1.0, "altitude": 1.5, "clearance": 0.3}
    controller = {"c_b": 0.5, "c_v": 0.1, "w_b": 1.0, "w_l": 5.0}
    head = """
Paper, Section V-A: a building with an office block in the middle, 18 explicit cells, and
three entrances (south-west [1.5, 1.5], north-west [1.5, 14.5], south [12, 1.5]) from which the
vehicle flies to the exit meeting point [20, 8] in front of the east door. Order 1 (velocity
commands), an indoor drone at 1 m/s keeping 0.3 m from walls. Worlds: building.*.yaml.
"""
    out = {"building.yaml": mission("building", head, boundary, block, cells, objective, vehicle,
                                    controller)}
    worlds = {
        "walls-moved": (("outer walls moved: east wall 2 m out, north wall 1.5 m out, west wall "
                         "1 m in"), lambda p: (p[0] - 1.0 * (p[0] == 0) + 2.0 * (p[0] == 24),
                                             p[1] + 1.5 * (p[1] == 16))),
        "obstacle-enlarged": ("office block enlarged by 12 % about its centre",
                              scale_about((12.0, 8.0), 1.12, on_rect(BUILDING_BLOCK))),
        "obstacle-rotated": ("office block rotated 10 degrees counter-clockwise about its centre",
                             rotate_about((12.0, 8.0), 10.0, on_rect(BUILDING_BLOCK))),
        "far": ("office block enlarged by 60 %: too far, the original gains no longer work",
                scale_about((12.0, 8.0), 1.6, on_rect(BUILDING_BLOCK))),
    }
    for key, (what, f) in worlds.items():
        pts, wcells = deform_all(boundary + block, cells, f)
        wb, wo = pts[:len(boundary)], pts[len(boundary):]
        goal = _round(f((20.0, 8.0)))
        text = f"""
A deformed world for building.yaml ({what}): the same cells, vertices moved (mission.md).
lpmav sim building.gains.json --world missions/building.{key}.yaml
"""
        out[f"building.{key}.yaml"] = mission(f"building-{key}", text, wb, wo, wcells,
                                              {"goal": list(goal)}, vehicle, controller)
    return out


# --- the patrol room: an order-2 vehicle circling a central obstacle (paper, Section V-B) ------

ROOM_BOX = (0.0, 0.0, 12.0, 12.0)
ROOM_BLOCK = (4.0, 4.0, 8.0, 8.0)


def patrol() -> dict[str, str]:
    cells = grid_cells([0, 4, 8, 12], [0, 4, 8, 12], ROOM_BLOCK)
    boundary = boundary_ring(cells, ROOM_BOX)
    block = obstacle_ring(cells, ROOM_BLOCK)
    # the ring counter-clockwise: south-west, south, south-east, east, north-east, north, ...
    order = [(0, 0), (4, 0), (8, 0), (8, 4), (8, 8), (4, 8), (0, 8), (0, 4)]
    index = {tuple(c[0]): i for i, c in enumerate(cells)}
    cycle = [index[(float(x), float(y))] for x, y in order]
    objective = {"patrol_cells": cycle}
    vehicle = {"order": 2, "max_speed": 1.0, "max_accel": 2.0, "altitude": 1.5, "clearance": 0.3}
    controller = {"c_b": [0.5, 1.0], "c_v": [0.05, 1.0], "c_dyn": 1.0, "w_b": 1.0, "w_l": 5.0}
    head = """
Paper, Section V-B: a room with a central obstacle, patrolled counter-clockwise by an order-2
(acceleration-commanded) vehicle: 1 m/s, 2 m/s^2, 0.3 m from walls. Worlds: patrol.*.yaml.
"""
    out = {"patrol.yaml": mission("patrol", head, boundary, block, cells, objective, vehicle,
                                  controller)}
    worlds = {
        "walls-moved": ("outer walls moved: east wall 1.5 m out, south wall 1 m out",
                        lambda p: (p[0] + 1.5 * (p[0] == 12), p[1] - 1.0 * (p[1] == 0))),
        "obstacle-enlarged": ("obstacle enlarged by 20 % about its centre",
                              scale_about((6.0, 6.0), 1.2, on_rect(ROOM_BLOCK))),
        "obstacle-rotated": ("obstacle rotated 45 degrees counter-clockwise (the paper's pi/4)",
                             rotate_about((6.0, 6.0), 45.0, on_rect(ROOM_BLOCK))),
    }
    for key, (what, f) in worlds.items():
        pts, wcells = deform_all(boundary + block, cells, f)
        wb, wo = pts[:len(boundary)], pts[len(boundary):]
        text = f"""
A deformed world for patrol.yaml ({what}): the same cells, vertices moved (mission.md).
lpmav sim patrol.gains.json --world missions/patrol.{key}.yaml
"""
        out[f"patrol.{key}.yaml"] = mission(f"patrol-{key}", text, wb, wo, wcells, objective,
                                            vehicle, controller)
    return out


def main() -> None:
    for name, text in {**building(), **patrol()}.items():
        (MISSIONS / name).write_text(text, encoding="utf-8")
        print(f"wrote missions/{name}")


if __name__ == "__main__":
    main()
