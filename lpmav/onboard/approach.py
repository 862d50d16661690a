"""The final approach: in the goal cells, near the goal, hand the autopilot a position target.

The goal cells' certified field is ``u = K1 y``, which near the goal behaves like
``u = -k (p - g)`` with ``k`` no larger than ``c_b`` (0.1-0.2 s^-1 in a typical room). A real
autopilot tracks a velocity setpoint with an error of 0.1-0.2 m/s (bias of its velocity estimate,
a first-order lag of 1.5 s on PX4), and against ``k = 0.15`` that error holds the vehicle about
``error / k`` = 1 m off the goal. The autopilot's own position loop closes on its position
estimate with integral action in its velocity loop, so it holds a position target to a few
centimetres. Within ``radius_m`` of the goal the loop therefore sends a *position target with a
velocity feed-forward* instead of a velocity alone:

- a reference point starts where the vehicle is and moves straight to the goal, at
  ``min(SPEED_M_S, RATE_PER_S * distance)`` (so no faster than ``u_max``); it waits while the
  vehicle is more than ``LAG_M`` farther from the goal than it, and jumps ahead to the vehicle's
  distance when the vehicle is nearer the goal than it (a vehicle arriving fast overshoots);
- every tick the target is the reference *relative to the goal landmark's fix*: the vehicle's
  position plus ``fix_goal + offset`` (``offset`` = reference - goal), so the target follows the
  landmark, not the autopilot's drifting frame; the feed-forward is the reference's velocity;
- once the reference is at the goal, a slow integral trim (``TRIM_GAIN_PER_S``, at most
  ``TRIM_MAX_M``) moves the target against the vehicle's remaining offset, since the
  autopilot's own position loop is proportional (PX4 SIH drifts 0.2-0.5 m off a fixed target).

Why the certificate's promises hold: ``radius_m`` is at most half the distance from the goal to
the nearest wall less the clearance, so the disc of radius ``2 radius_m`` around the goal lies in
the clearance-eroded free space; the reference moves on a segment inside the first disc (a disc
is convex), and the vehicle is kept near it. If the vehicle
nevertheless leaves the disc by more than ``EXIT_FACTOR`` (or the goal cells, or the fixes go
stale), the approach ends and the certified field takes over again from wherever the vehicle is,
with its own guarantee. Pure: numbers in, numbers out, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..gains import GainTable, GoalExit, GoalObjective

Vec2 = tuple[float, float]

#: The approach starts this close to the goal (m), if the walls allow (see ``approach_radius``).
RADIUS_M = 1.5
#: The reference's speed toward the goal (m/s) is min(this, u_max, RATE * distance).
SPEED_M_S = 0.5
RATE_PER_S = 0.6
#: The reference waits while the vehicle is farther than this from it (m).
LAG_M = 0.3
#: The reference is at the goal once this close (m), also while it waits for the vehicle: its
#: exponential tail, with a PX4 SIH wandering 0.4 m off it, crept at 0.1 m for 15 s before the
#: trim (which starts at the goal) could begin; a step this small stays well inside the disc.
ARRIVED_M = 0.15
#: The approach ends when the vehicle is farther than EXIT_FACTOR * radius from the goal.
EXIT_FACTOR = 1.3
#: Once the reference is at the goal, the target is trimmed by this integral gain (1/s) on the
#: vehicle's offset from the goal, up to TRIM_MAX_M: the autopilot's position loop is
#: proportional, and PX4 SIH's estimator drift holds it 0.2-0.5 m off a fixed target.
TRIM_GAIN_PER_S = 0.1
TRIM_MAX_M = 0.3


def wall_distance(table: GainTable, point: Vec2) -> float:
    """Distance (m) from ``point`` to the nearest wall: a cell face without a neighbour."""
    best = math.inf
    for c in table.cells:
        shared = {face for face, _ in c.neighbors}
        n = len(c.vertices)
        for j in range(n):
            if j in shared:
                continue
            best = min(best, _segment_distance(point, c.vertices[j], c.vertices[(j + 1) % n]))
    return best


def approach_radius(table: GainTable, radius_m: float = RADIUS_M) -> float:
    """The approach radius for a table: ``radius_m``, or less near walls (half the distance
    from the goal to the clearance band); 0 for a patrol or a goal that is not a landmark."""
    obj = table.objective
    if not isinstance(obj, GoalObjective) or obj.point not in table.landmarks:
        return 0.0
    free = wall_distance(table, obj.point) - table.params.clearance
    return max(0.0, min(radius_m, free / 2))


@dataclass(frozen=True, slots=True)
class ApproachSetpoint:
    """What to send: the target relative to the vehicle, and the feed-forward (mission frame)."""

    target_rel: Vec2  # target - vehicle, m
    velocity: Vec2  # m/s
    reference_m: float  # distance from the reference to the goal


class FinalApproach:
    """The approach state: whether it is on, and the reference (as an offset from the goal)."""

    def __init__(self, table: GainTable, *, radius_m: float = RADIUS_M) -> None:
        self.radius_m = approach_radius(table, radius_m)
        self.speed_m_s = min(SPEED_M_S, table.params.u_max)
        self.goal_cells = frozenset(c.id for c in table.cells if isinstance(c.exit, GoalExit))
        self.offset: Vec2 | None = None  # reference - goal, m; None: the approach is off
        self.trim: Vec2 = (0.0, 0.0)  # target - reference once the reference is at the goal

    @property
    def active(self) -> bool:
        return self.offset is not None

    @property
    def holding(self) -> bool:
        """The reference is at the goal: the autopilot is holding a position target there."""
        return self.offset == (0.0, 0.0)

    def step(self, cell: int | None, goal_fix: Vec2 | None, dt: float) -> ApproachSetpoint | None:
        """One tick: the current cell and the goal landmark's fresh fix (goal - vehicle), or None.

        Returns the setpoint, or None when the certified field is to fly this tick.
        """
        if self.radius_m <= 0 or goal_fix is None or cell not in self.goal_cells:
            self.offset = None
            return None
        distance = math.hypot(*goal_fix)
        limit = self.radius_m * (EXIT_FACTOR if self.offset is not None else 1.0)
        if distance > limit:
            self.offset = None
            return None
        if self.offset is None:
            self.offset = (-goal_fix[0], -goal_fix[1])  # the reference starts at the vehicle
            self.trim = (0.0, 0.0)
        ox, oy = self.offset
        r = math.hypot(ox, oy)
        # the reference never stays behind a vehicle nearer the goal than it is (a vehicle
        # arriving fast overshoots it), and waits for one more than LAG_M behind it
        catch_up = max(0.0, r - distance)
        speed = 0.0 if distance > r + LAG_M or r == 0 else min(self.speed_m_s, RATE_PER_S * r)
        step = min(r, max(catch_up, speed * dt))
        if r - step < ARRIVED_M:  # the exponential tail: the reference is there
            step = r
        # the feed-forward is the reference's own motion (at most speed_m_s), never the jump
        # that catches it up with a vehicle ahead of it: that would feed the vehicle's speed back
        v = _direction(ox, oy, speed)
        if r > 0:
            ox, oy = ox - ox / r * step, oy - oy / r * step
        self.offset = (ox, oy)
        if ox == 0 and oy == 0:  # at the goal: no feed-forward; trim the autopilot's hold
            v = (0.0, 0.0)
            tx = self.trim[0] + TRIM_GAIN_PER_S * goal_fix[0] * dt
            ty = self.trim[1] + TRIM_GAIN_PER_S * goal_fix[1] * dt
            size = math.hypot(tx, ty)
            most = min(TRIM_MAX_M, self.radius_m / 2)  # the target stays well inside the disc
            if size > most:
                tx, ty = tx * most / size, ty * most / size
            self.trim = (tx, ty)
        tx, ty = self.trim
        return ApproachSetpoint((goal_fix[0] + ox + tx, goal_fix[1] + oy + ty), v,
                                math.hypot(ox, oy))


def _direction(ox: float, oy: float, speed: float) -> Vec2:
    """``speed`` m/s toward the goal from a reference at offset (ox, oy) from it."""
    r = math.hypot(ox, oy)
    if r == 0 or speed <= 0:
        return (0.0, 0.0)
    return (-ox / r * speed, -oy / r * speed)


def _segment_distance(p: Vec2, a: Vec2, b: Vec2) -> float:
    ax, ay = b[0] - a[0], b[1] - a[1]
    length2 = ax * ax + ay * ay
    t = 0.0 if length2 == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * ax + (p[1] - a[1]) * ay)
                                             / length2))
    return math.hypot(p[0] - a[0] - t * ax, p[1] - a[1] - t * ay)
