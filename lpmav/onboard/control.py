"""The onboard law: landmark fixes -> current cell (with hysteresis) -> ``u = K1 y + K2 v``.

This is the one implementation that flies, that ``lpmav sim`` simulates and that ``lpmav replay
--check`` re-runs. Plain Python floats on the hot path (a numpy call costs more than the whole
step for a 4-landmark cell); no scipy or shapely.

Cell membership is decided from the fixes alone: the vehicle is in a cell when the origin lies
inside the polygon of the relative vectors to the cell's vertex landmarks. Switching forward
through the exit face is immediate (the next cell's law is valid there, and it does not apply a
law beyond its exit face); leaving through any other face needs the origin to be more than
``hysteresis_m`` outside, so that fix noise at a face does not flip between two laws.

Order 1 on a vehicle that lags (``response_time_s`` = tau > 0): the certificate assumes the
commanded velocity is flown at once, but a real autopilot's velocity follows its setpoint like a
first-order lag, ``dv/dt = (u_cmd - v) / tau``. Within a cell the field is affine,
``u(p) = a - G p`` with ``G = sum_j K1_j`` (the 2x2 blocks of ``K1``), so along the flight
``du/dt = -G v``. Commanding ``u_cmd = u(p) + tau du/dt = u(p) - tau G v`` (``v`` the vehicle's
velocity estimate) makes the tracking error ``e = v - u(p)`` obey ``de/dt = -e / tau``: the lag
error that the field's own variation would keep up (about ``tau |G v|``) is gone, and what is left
decays from the jumps of ``u`` at cell switches and from link cuts. With ``tau = 0`` (the default)
or no velocity, the law is the certified one exactly.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Literal

from ..gains import FaceExit, GainTable, GoalObjective

Fix = tuple[float, float]
Status = Literal["ok", "goal", "lost", "stale"]

#: Default hysteresis at faces (m): about three standard deviations of a good indoor fix.
HYSTERESIS_M = 0.1
#: Default distance to the goal (m) under which the status is "goal".
GOAL_TOLERANCE_M = 0.1


@dataclass(frozen=True, slots=True)
class Command:
    """One step's output. ENU, m/s and m/s^2.

    ``velocity`` is what to command (order 2: the current velocity plus ``accel * period_s``);
    ``u`` is the law's raw output before the limits; ``exit_distance_m`` the distance to the exit
    face (or to the goal in a goal cell), None when lost.
    """

    velocity: tuple[float, float]
    accel: tuple[float, float] | None
    cell: int | None
    status: Status
    u: tuple[float, float]
    exit_distance_m: float | None


@dataclass(frozen=True, slots=True)
class _Cell:
    """A cell prepared for the hot path: flat tuples, no lookups beyond the fixes."""

    id: int
    polygon: tuple[int, ...]  # landmark id at each vertex, counter-clockwise
    landmarks: tuple[int, ...]  # K1 column order
    k1_east: tuple[float, ...]
    k1_north: tuple[float, ...]
    k2: tuple[float, float, float, float]
    exit_face: int  # -1 in a goal cell
    next: int  # -1 in a goal cell
    goal: int  # goal landmark id, -1 elsewhere
    neighbors: tuple[int, ...]
    g: tuple[float, float, float, float]  # G = sum_j K1_j (row-major): u(p) = a - G p


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """The controller's settings, one owner for each: ``fly``, ``sim`` and the recorder read them
    from ``Controller.config``, and ``lpmav replay --check`` rebuilds them from a log's metadata.

    period_s : control period (s); order 2 commands ``velocity + u * period_s``.
    hysteresis_m : how far outside a cell (across a non-exit face) the vehicle may be before the
        controller looks for another cell.
    goal_tolerance_m : distance to the goal under which the status is "goal" (``fly`` and ``sim``
        judge "goal reached" against it too).
    response_time_s : order 1: the vehicle's velocity time constant tau (s); the command gets the
        lag compensation ``-tau G v`` when ``step`` is given the velocity (module docstring).
        0 (the default): the certified law as it is.

    >>> c = ControllerConfig(period_s=0.1, response_time_s=0.7)
    >>> ControllerConfig.from_metadata(c.metadata().get) == c
    True
    >>> ControllerConfig.from_metadata({"period_s": "0.02"}.get)  # a log from before a setting
    ControllerConfig(period_s=0.02, hysteresis_m=0.1, goal_tolerance_m=0.1, response_time_s=0.0)
    """

    period_s: float = 0.05
    hysteresis_m: float = HYSTERESIS_M
    goal_tolerance_m: float = GOAL_TOLERANCE_M
    response_time_s: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, float(getattr(self, f.name)))
        if not self.period_s > 0:
            raise ValueError("period_s must be > 0")
        if not self.response_time_s >= 0:
            raise ValueError("response_time_s must be >= 0")
        if not self.hysteresis_m >= 0:
            raise ValueError("hysteresis_m must be >= 0")
        if not self.goal_tolerance_m >= 0:
            raise ValueError("goal_tolerance_m must be >= 0")

    def uses_velocity(self, order: int) -> bool:
        """Whether ``step`` takes the velocity: order 2, or order 1 with lag compensation."""
        return order == 2 or self.response_time_s > 0

    def metadata(self) -> dict[str, str]:
        """Every setting as a string that reads back exactly (a log's ``lpmav`` metadata)."""
        return {f.name: repr(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_metadata(cls, get: Callable[[str], str | None]) -> ControllerConfig:
        """The settings a log recorded (``get(name)``: its metadata value, None when missing);
        a setting a log does not have (recorded before it existed) takes its default."""
        return cls(**{f.name: float(v) for f in fields(cls) if (v := get(f.name))})


class Controller:
    """The per-cell output-feedback law of a gain table (interfaces.md).

    ``Controller(table, period_s=0.05)``: the settings from keywords (``ControllerConfig``'s
    names and defaults), or all at once as ``config=``; they are ``controller.config`` after.
    """

    def __init__(self, table: GainTable, period_s: float | None = None, *,
                 hysteresis_m: float | None = None, goal_tolerance_m: float | None = None,
                 response_time_s: float | None = None,
                 config: ControllerConfig | None = None) -> None:
        given = {k: v for k, v in (("period_s", period_s), ("hysteresis_m", hysteresis_m),
                                   ("goal_tolerance_m", goal_tolerance_m),
                                   ("response_time_s", response_time_s)) if v is not None}
        if config is not None and given:
            raise TypeError(f"Controller: give config= or {', '.join(given)}, not both")
        self.config = config if config is not None else ControllerConfig(**given)
        self.table = table
        # the hot path's copies of the config (read-only)
        cfg = self.config
        self.period_s, self.hysteresis_m = cfg.period_s, cfg.hysteresis_m
        self.goal_tolerance_m, self.response_time_s = cfg.goal_tolerance_m, cfg.response_time_s
        #: whether ``step`` takes the velocity (``ControllerConfig.uses_velocity``)
        self.uses_velocity = cfg.uses_velocity(table.order)
        self.order = table.order
        self.u_max = table.params.u_max
        self.v_max = table.params.v_max if table.params.v_max is not None else math.inf
        self._cells = tuple(_prepare(table))
        self._by_landmark: dict[int, tuple[int, ...]] = {}
        for c in self._cells:
            for lid in c.polygon:
                self._by_landmark[lid] = self._by_landmark.get(lid, ()) + (c.id,)
        self.cell: int | None = None

    def reset(self) -> None:
        """Forget the current cell (the next step searches all cells)."""
        self.cell = None

    def step(self, fixes: Mapping[int, Fix], velocity: Fix | None = None) -> Command:
        """One control step from fresh fixes ``{landmark id: (d_east, d_north)}`` (landmark - vehicle).

        ``velocity`` (m/s, ENU) is required for order 2; for order 1 it is used only with
        ``response_time_s > 0`` (None: no lag compensation this step). Pure apart from the
        current cell.
        """
        if self.order == 2 and velocity is None:
            raise ValueError("order 2: velocity is required")
        cell, distance, status = self._locate(fixes)
        if cell is None:
            return self._hover(velocity, status)
        c = self._cells[cell]
        ue = un = 0.0
        ke, kn = c.k1_east, c.k1_north
        for j, lid in enumerate(c.landmarks):
            dx, dy = fixes[lid]
            ue += ke[2 * j] * dx + ke[2 * j + 1] * dy
            un += kn[2 * j] * dx + kn[2 * j + 1] * dy
        if c.goal >= 0:
            gx, gy = fixes[c.goal]
            distance = math.hypot(gx, gy)
            if distance <= self.goal_tolerance_m:
                status = "goal"
        lim = self.u_max
        if self.order == 1:
            tau = self.response_time_s
            if tau > 0 and velocity is not None:  # u + tau du/dt, du/dt = -G v (module docstring)
                g, (vx, vy) = c.g, velocity
                ue -= tau * (g[0] * vx + g[1] * vy)
                un -= tau * (g[2] * vx + g[3] * vy)
            v = (min(lim, max(-lim, ue)), min(lim, max(-lim, un)))
            return Command(v, None, cell, status, (ue, un), distance)
        assert velocity is not None
        k2 = c.k2
        ue += k2[0] * velocity[0] + k2[1] * velocity[1]
        un += k2[2] * velocity[0] + k2[3] * velocity[1]
        a = (min(lim, max(-lim, ue)), min(lim, max(-lim, un)))
        vm, dt = self.v_max, self.period_s
        v = (min(vm, max(-vm, velocity[0] + a[0] * dt)), min(vm, max(-vm, velocity[1] + a[1] * dt)))
        return Command(v, a, cell, status, (ue, un), distance)

    def _hover(self, velocity: Fix | None, status: Status) -> Command:
        if self.order == 1:
            return Command((0.0, 0.0), None, self.cell if status == "stale" else None, status,
                           (0.0, 0.0), None)
        # order 2: brake toward zero velocity as hard as the limits allow
        assert velocity is not None
        dv = self.u_max * self.period_s
        v = tuple(math.copysign(max(0.0, abs(x) - dv), x) for x in velocity)
        a = tuple(-math.copysign(min(self.u_max, abs(x) / self.period_s), x) for x in velocity)
        return Command((v[0], v[1]), (a[0], a[1]), self.cell if status == "stale" else None,
                       status, (0.0, 0.0), None)

    # --- cell membership ----------------------------------------------------------------------

    def _locate(self, fixes: Mapping[int, Fix]) -> tuple[int | None, float | None, Status]:
        """Current cell after this step's fixes, the distance to its exit face (m), and status."""
        c = self._cells[self.cell] if self.cell is not None else None
        out = _outside(c, fixes) if c is not None else None
        if c is not None and out is not None:
            worst, exit_out = out
            if exit_out <= 0 and worst <= self.hysteresis_m:
                return c.id, _exit_distance(c, out), "ok"
            if exit_out > 0 and c.next >= 0:
                nxt = self._cells[c.next]
                nxt_out = _outside(nxt, fixes)
                if nxt_out is not None and max(nxt_out) <= 0:
                    self.cell = nxt.id
                    return nxt.id, _exit_distance(nxt, nxt_out), "ok"
        found = self._search(fixes)
        if found is not None:
            self.cell = found
            f = self._cells[found]
            f_out = _outside(f, fixes)
            assert f_out is not None
            return found, _exit_distance(f, f_out), "ok"
        if c is not None and out is not None and max(out) <= self.hysteresis_m:
            return c.id, _exit_distance(c, out), "ok"  # just past the exit, next cell unseen
        if (c is not None and out is None) or not fixes:
            return None, None, "stale"  # the current cell's fixes are missing: hold the cell
        self.cell = None
        return None, None, "lost"

    def _search(self, fixes: Mapping[int, Fix]) -> int | None:
        """The cell that contains the origin most deeply, among cells whose fixes are all here."""
        candidates: set[int] = set()
        for lid in fixes:
            candidates.update(self._by_landmark.get(lid, ()))
        best, best_depth = None, -math.inf
        for i in sorted(candidates):
            out = _outside(self._cells[i], fixes)
            if out is not None and (depth := -max(out)) >= 0 and depth > best_depth:
                best, best_depth = i, depth
        return best


def _exit_distance(c: _Cell, out: tuple[float, float]) -> float | None:
    return -out[1] if c.exit_face >= 0 else None


def _outside(c: _Cell, fixes: Mapping[int, Fix]) -> tuple[float, float] | None:
    """(largest distance outside a non-exit face, signed distance outside the exit face), m.

    Negative values are inside; the second is -inf in a goal cell. None when a fix is missing.
    """
    try:
        pts = [fixes[lid] for lid in c.polygon]
        for lid in c.landmarks:
            fixes[lid]
    except KeyError:
        return None
    n = len(pts)
    worst = exit_out = -math.inf
    x0, y0 = pts[-1]
    for k in range(n):
        x1, y1 = pts[k]
        length = math.hypot(x1 - x0, y1 - y0)
        # face k-1 runs from r0 to r1 (ccw); the origin is outside it by cross(r1, r0) / |r1 - r0|
        out = (x1 * y0 - x0 * y1) / length if length > 0 else 0.0
        if k - 1 == c.exit_face or (k == 0 and c.exit_face == n - 1):
            exit_out = out
        elif out > worst:
            worst = out
        x0, y0 = x1, y1
    return worst, exit_out


def _prepare(table: GainTable) -> list[_Cell]:
    by_position = {p: i for i, p in enumerate(table.landmarks)}
    goal = table.objective.point if isinstance(table.objective, GoalObjective) else None
    out = []
    for c in table.cells:
        polygon = []
        for k, v in enumerate(c.vertices):
            if v not in by_position:
                raise ValueError(f"cell {c.id}: vertex {k} {list(v)} is not a landmark; the "
                                 "controller locates cells by their vertex landmarks")
            polygon.append(by_position[v])
        k2 = tuple(x for row in c.K2 for x in row) if c.K2 else (0.0, 0.0, 0.0, 0.0)
        exit_face = c.exit.face if isinstance(c.exit, FaceExit) else -1
        nxt = c.exit.next if isinstance(c.exit, FaceExit) else -1
        goal_id = by_position.get(c.exit.goal, -1) if not isinstance(c.exit, FaceExit) else -1
        if exit_face < 0 and goal_id < 0 and goal is not None:
            goal_id = by_position.get(goal, -1)
        m = len(c.landmark_ids)
        ke, kn = c.K1[0], c.K1[1]
        g = (sum(ke[2 * j] for j in range(m)), sum(ke[2 * j + 1] for j in range(m)),
             sum(kn[2 * j] for j in range(m)), sum(kn[2 * j + 1] for j in range(m)))
        out.append(_Cell(id=c.id, polygon=tuple(polygon), landmarks=c.landmark_ids,
                         k1_east=c.K1[0], k1_north=c.K1[1],
                         k2=(k2[0], k2[1], k2[2], k2[3]), exit_face=exit_face, next=nxt,
                         goal=goal_id, neighbors=tuple(n for _, n in c.neighbors), g=g))
    return out
