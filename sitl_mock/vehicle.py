"""Vehicle dynamics of the mock: pure functions of a state, a target and a time step.

Frames: positions and velocities are in the mission frame (east, north, up; metres, m/s), which is
the mock's local frame. ``yaw_rad`` is the heading as MAVLink reports it in ``ATTITUDE``: from north,
clockwise (NED), in (-pi, pi]. Nothing here knows MAVLink or the autopilot flavors; the flavor turns
modes and setpoints into a ``Target``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: Gravity (m/s^2), for a vehicle disarmed in the air and for the tilt reported in ATTITUDE.
G = 9.80665
#: Altitude (m) at or below which the vehicle touches the floor.
GROUND_M = 1e-3


@dataclass(frozen=True, slots=True)
class Limits:
    """Performance of the simulated airframe and its velocity controller.

    ``tau_s`` is the time constant of horizontal velocity tracking, ``max_accel`` (m/s^2) bounds
    the horizontal acceleration (the world's ``vehicle.max_accel`` when given), ``order`` is the
    world's vehicle order: 2 adds the setpoint's acceleration feed-forward.
    """

    order: int = 1
    tau_s: float = 0.2
    max_accel: float = 2.5
    max_speed: float = 5.0
    tau_z_s: float = 0.15
    max_accel_z: float = 3.0
    max_climb: float = 2.5
    max_descent: float = 1.5
    kp_pos: float = 1.0
    kp_alt: float = 2.0
    max_yaw_rate: float = math.radians(90.0)


@dataclass(frozen=True, slots=True)
class State:
    """True state at vehicle time ``t`` (s). Mission frame, metres and m/s; yaw NED radians.

    ``a_east``/``a_north`` are the last horizontal acceleration (m/s^2), used for the attitude.
    """

    t: float = 0.0
    east: float = 0.0
    north: float = 0.0
    up: float = 0.0
    v_east: float = 0.0
    v_north: float = 0.0
    v_up: float = 0.0
    yaw_rad: float = 0.0
    yaw_rate: float = 0.0
    a_east: float = 0.0
    a_north: float = 0.0

    @property
    def on_ground(self) -> bool:
        """Whether the vehicle rests on the floor."""
        return self.up <= GROUND_M and self.v_up <= 0.0


@dataclass(frozen=True, slots=True)
class Target:
    """What the flight controller asks for during one step.

    Horizontal: ``velocity`` (east, north m/s) plus ``accel`` feed-forward (m/s^2, order 2 only),
    or, when ``position`` (east, north m) is given, a velocity towards it (``velocity`` is then a
    feed-forward). Vertical: ``up`` (altitude target, m) if given, else ``v_up`` (m/s), climbing at
    most ``climb`` m/s when given (takeoff). Yaw: ``yaw_rad`` (NED) or ``yaw_rate`` (rad/s), else
    held. ``motors`` False: disarmed, no thrust at all.
    """

    velocity: tuple[float, float] = (0.0, 0.0)
    accel: tuple[float, float] | None = None
    position: tuple[float, float] | None = None
    v_up: float = 0.0
    up: float | None = None
    climb: float | None = None
    yaw_rad: float | None = None
    yaw_rate: float | None = None
    motors: bool = True
    max_speed: float | None = None


HOVER = Target()
IDLE = Target(motors=False)


def step(state: State, target: Target, limits: Limits, dt: float) -> State:
    """Advance ``state`` by ``dt`` seconds of vehicle time under ``target``.

    The floor is at altitude 0: the vehicle cannot go below it, and a vehicle on the floor does
    not move horizontally until it climbs.
    """
    if not target.motors:
        return _unpowered(state, dt)
    v_up, up = _vertical(state, target, limits, dt)
    if up <= GROUND_M and v_up <= 0.0:
        v_up, up = 0.0, 0.0
    grounded = state.on_ground and up <= GROUND_M
    if grounded:
        ve = vn = ae = an = 0.0
    else:
        ae, an = _horizontal_accel(state, target, limits)
        ve, vn = state.v_east + ae * dt, state.v_north + an * dt
    yaw, yaw_rate = _yaw(state, target, limits, dt)
    return State(t=state.t + dt, east=state.east + 0.5 * (state.v_east + ve) * dt,
                 north=state.north + 0.5 * (state.v_north + vn) * dt, up=up, v_east=ve,
                 v_north=vn, v_up=v_up, yaw_rad=yaw, yaw_rate=yaw_rate, a_east=ae, a_north=an)


def attitude(state: State) -> tuple[float, float]:
    """(roll, pitch) in radians that a multirotor needs for its horizontal acceleration.

    Pitch is nose up positive, so accelerating forwards pitches down.
    """
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    forward = c * state.a_north + s * state.a_east
    right = -s * state.a_north + c * state.a_east
    return (math.atan2(right, G), -math.atan2(forward, G))


def wrap_pi(angle: float) -> float:
    """Angle wrapped to (-pi, pi].

    >>> round(wrap_pi(3 * math.pi / 2), 6)
    -1.570796
    """
    wrapped = math.fmod(angle + math.pi, 2.0 * math.pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * math.pi
    return wrapped - math.pi


def _unpowered(state: State, dt: float) -> State:
    # Disarmed: on the floor it sits; in the air it falls (only a forced disarm gets it there).
    if state.on_ground:
        return replace(state, t=state.t + dt, up=0.0, v_east=0.0, v_north=0.0, v_up=0.0,
                       yaw_rate=0.0, a_east=0.0, a_north=0.0)
    v_up = state.v_up - G * dt
    up = state.up + 0.5 * (state.v_up + v_up) * dt
    if up <= 0.0:
        return replace(state, t=state.t + dt, up=0.0, v_east=0.0, v_north=0.0, v_up=0.0,
                       yaw_rate=0.0, a_east=0.0, a_north=0.0)
    return replace(state, t=state.t + dt, east=state.east + state.v_east * dt,
                   north=state.north + state.v_north * dt, up=up, v_up=v_up, a_east=0.0,
                   a_north=0.0)


def _vertical(state: State, target: Target, limits: Limits, dt: float) -> tuple[float, float]:
    climb = limits.max_climb if target.climb is None else min(target.climb, limits.max_climb)
    if target.up is not None:
        wanted = limits.kp_alt * (target.up - state.up)
    else:
        wanted = target.v_up
    wanted = _clip(wanted, -limits.max_descent, climb)
    accel = _clip((wanted - state.v_up) / limits.tau_z_s, -limits.max_accel_z, limits.max_accel_z)
    v_up = state.v_up + accel * dt
    return v_up, state.up + 0.5 * (state.v_up + v_up) * dt


def _horizontal_accel(state: State, target: Target, limits: Limits) -> tuple[float, float]:
    ve, vn = target.velocity
    if target.position is not None:
        ve += limits.kp_pos * (target.position[0] - state.east)
        vn += limits.kp_pos * (target.position[1] - state.north)
    cap = limits.max_speed if target.max_speed is None else min(limits.max_speed, target.max_speed)
    ve, vn = _clip_norm((ve, vn), cap)
    ae = (ve - state.v_east) / limits.tau_s
    an = (vn - state.v_north) / limits.tau_s
    if limits.order == 2 and target.accel is not None:
        # Order-2 vehicle: the acceleration setpoint is flown as feed-forward on top of tracking.
        ae += target.accel[0]
        an += target.accel[1]
    return _clip_norm((ae, an), limits.max_accel)


def _yaw(state: State, target: Target, limits: Limits, dt: float) -> tuple[float, float]:
    if target.yaw_rad is not None:
        error = wrap_pi(target.yaw_rad - state.yaw_rad)
        rate = _clip(error / max(dt, 0.1), -limits.max_yaw_rate, limits.max_yaw_rate)
    elif target.yaw_rate is not None:
        rate = _clip(target.yaw_rate, -limits.max_yaw_rate, limits.max_yaw_rate)
    else:
        rate = 0.0
    return wrap_pi(state.yaw_rad + rate * dt), rate


def _clip(x: float, low: float, high: float) -> float:
    return max(low, min(high, x))


def _clip_norm(v: tuple[float, float], cap: float) -> tuple[float, float]:
    norm = math.hypot(v[0], v[1])
    if norm <= cap or norm == 0.0:
        return v
    return (v[0] * cap / norm, v[1] * cap / norm)
