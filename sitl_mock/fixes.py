"""Landmark fixes: what the mock's downward camera measures, as ``LANDING_TARGET`` messages.

A fix is the offset from the vehicle to a landmark on the floor, measured from the mock's own
(possibly deformed) world at the vehicle's true state, plus seeded Gaussian noise; a fix may be
dropped, and may be delivered after a camera latency. Frames (interfaces.md, MAVLink conventions):
``MAV_FRAME_LOCAL_NED`` gives x, y, z = north, east, down offsets; ``MAV_FRAME_BODY_FRD`` gives
forward, right, down offsets rotated by the vehicle's yaw (the vehicle is taken as level). Landmarks
lie on the floor, so the down offset is the altitude.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from .vehicle import State
from .world import World, visible_landmarks

FixFrame = Literal["local", "body"]

#: LANDING_TARGET.target_num is a uint8: landmark ids above this cannot be sent.
MAX_TARGET_NUM = 255


@dataclass(frozen=True, slots=True)
class FixConfig:
    """How the camera behaves. Times are vehicle time.

    ``noise_m``: standard deviation of the Gaussian noise added to each axis of each fix;
    ``dropout``: probability that a fix is not sent; ``rate_hz``: fixes per landmark per second;
    ``range_m``: report every landmark within this horizontal range instead of the current cell's
    and its neighbours'; ``min_alt_m``: no fixes below this altitude (None: always);
    ``latency_s``: delay between measurement and sending (the message carries the measurement time).
    """

    noise_m: float = 0.0
    dropout: float = 0.0
    rate_hz: float = 20.0
    frame: FixFrame = "local"
    range_m: float | None = None
    min_alt_m: float | None = 0.3
    latency_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Fix:
    """One measurement of landmark ``landmark`` at vehicle time ``t`` (s).

    ``x, y, z`` are metres in ``frame``: local = (north, east, down), body = (forward, right, down);
    ``yaw_rad`` is the vehicle's heading (NED) at the measurement.
    """

    t: float
    landmark: int
    frame: FixFrame
    x: float
    y: float
    z: float
    yaw_rad: float


def offset_local(world: World, landmark: int, state: State) -> tuple[float, float, float]:
    """True (north, east, down) offset in metres from the vehicle to a landmark on the floor."""
    east, north = world.landmarks[landmark]
    return (north - state.north, east - state.east, state.up)


def to_body(north: float, east: float, down: float, yaw_rad: float) -> tuple[float, float, float]:
    """Rotate a local NED offset into the body FRD frame of a level vehicle with heading ``yaw_rad``.

    >>> [round(v, 9) for v in to_body(1.0, 0.0, 2.0, math.pi / 2)]
    [0.0, -1.0, 2.0]
    """
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return (c * north + s * east, -s * north + c * east, down)


def measure(world: World, state: State, config: FixConfig, rng: random.Random) -> tuple[Fix, ...]:
    """Fixes of every landmark visible from ``state``, noisy and thinned by dropout.

    The random draws happen in a fixed order (per visible landmark: three noise values, then the
    dropout draw), so a run with the same seed and the same trajectory gives the same fixes.
    """
    if config.min_alt_m is not None and state.up < config.min_alt_m:
        return ()
    ids = visible_landmarks(world, (state.east, state.north), range_m=config.range_m)
    fixes = []
    for landmark in ids:
        if landmark > MAX_TARGET_NUM:
            continue
        north, east, down = offset_local(world, landmark, state)
        if config.frame == "body":
            north, east, down = to_body(north, east, down, state.yaw_rad)
        noise = [rng.gauss(0.0, config.noise_m) if config.noise_m > 0 else 0.0 for _ in range(3)]
        dropped = config.dropout > 0 and rng.random() < config.dropout
        if not dropped:
            fixes.append(Fix(state.t, landmark, config.frame, north + noise[0], east + noise[1],
                             down + noise[2], state.yaw_rad))
    return tuple(fixes)


def landing_target(fix: Fix, *, boot_t: float = 0.0) -> Any:
    """The ``LANDING_TARGET`` message of a fix; angles and distance agree with the offset.

    ``time_usec`` is the measurement time since the autopilot booted at ``boot_t``.

    ``angle_x``/``angle_y`` follow ArduPilot's convention for a downward camera (AC_PrecLand:
    forward = -tan(angle_y) * down, right = tan(angle_x) * down), computed in the body frame.
    """
    if fix.frame == "body":
        forward, right, down = fix.x, fix.y, fix.z
        frame = mavlink.MAV_FRAME_BODY_FRD
    else:
        forward, right, down = to_body(fix.x, fix.y, fix.z, fix.yaw_rad)
        frame = mavlink.MAV_FRAME_LOCAL_NED
    distance = math.sqrt(fix.x * fix.x + fix.y * fix.y + fix.z * fix.z)
    depth = max(down, 1e-3)
    return mavlink.MAVLink_landing_target_message(
        time_usec=max(0, round((fix.t - boot_t) * 1e6)), target_num=fix.landmark, frame=frame,
        angle_x=math.atan2(right, depth), angle_y=math.atan2(-forward, depth), distance=distance,
        size_x=0.0, size_y=0.0, x=fix.x, y=fix.y, z=fix.z, q=(1.0, 0.0, 0.0, 0.0),
        type=mavlink.LANDING_TARGET_TYPE_VISION_FIDUCIAL, position_valid=1)


class Camera:
    """Schedules fixes at ``rate_hz`` (vehicle time) and holds them for the camera latency."""

    def __init__(self, world: World, config: FixConfig, *, seed: int | None) -> None:
        self.world, self.config = world, config
        self._rng = random.Random(seed)
        self._next_t: float | None = None
        self._pending: list[Fix] = []

    def update(self, state: State) -> tuple[Fix, ...]:
        """Measure if a frame is due at ``state.t``; return the fixes whose latency has elapsed."""
        if self.config.rate_hz > 0 and (self._next_t is None or state.t + 1e-9 >= self._next_t):
            # frames every period from the first step; after a stall, restart from now
            period = 1.0 / self.config.rate_hz
            base = state.t if self._next_t is None else self._next_t
            self._next_t = base + period if base + period > state.t else state.t + period
            self._pending.extend(measure(self.world, state, self.config, self._rng))
        due = tuple(f for f in self._pending if f.t + self.config.latency_s <= state.t + 1e-9)
        if due:
            self._pending = [f for f in self._pending if f.t + self.config.latency_s > state.t + 1e-9]
        return due
