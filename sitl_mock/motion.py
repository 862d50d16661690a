"""How far the mock's vehicle and estimator are from ideal: presets calibrated on real SITLs.

A ``Motion`` gives the time constant of horizontal velocity tracking, a tracking error (a constant
bias in a seeded random direction plus Ornstein-Uhlenbeck noise, both added to the commanded
velocity while the vehicle flies) and an error of the position *estimate* (Ornstein-Uhlenbeck per
axis, long correlation time): what the autopilot believes, reports in ``LOCAL_POSITION_NED`` and
controls its position targets on, while the truth (the truth CSV, the camera's fixes) is the true
state. ``Disturbance`` is the seeded random state; everything here is pure but for its generator.

The presets, calibrated with ``python tools/motion_figures.py`` (which measures the mock's logs
as it measures a real autopilot's; README, "Flying a real autopilot"):

- ``ideal``: the historical mock, τ 0.2 s, no error at all (the default);
- ``ardupilot``: like ArduCopter SITL 4.7 (measured: τ 0.73 s, velocity estimate vs command
  median 0.03 m/s, position estimate vs integrated velocity 0.22 m per 10 s);
- ``px4sih``: like PX4 1.15 SIH (measured: τ 1.1-1.5 s, median 0.12 m/s, 1-1.5 m per 10 s).
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, replace

from .vehicle import State, Target


@dataclass(frozen=True, slots=True)
class Motion:
    """Vehicle and estimator imperfections. Speeds m/s, lengths m, times vehicle seconds."""

    name: str = "ideal"
    tau_s: float = 0.2
    bias_m_s: float = 0.0
    noise_m_s: float = 0.0
    noise_tau_s: float = 1.0
    drift_m: float = 0.0
    drift_tau_s: float = 30.0

    @property
    def ideal(self) -> bool:
        return self.bias_m_s == 0 and self.noise_m_s == 0 and self.drift_m == 0


PRESETS: dict[str, Motion] = {
    "ideal": Motion(),
    "ardupilot": Motion("ardupilot", tau_s=0.7, bias_m_s=0.01, noise_m_s=0.01, noise_tau_s=1.0,
                        drift_m=0.3, drift_tau_s=30.0),
    "px4sih": Motion("px4sih", tau_s=1.3, bias_m_s=0.03, noise_m_s=0.04, noise_tau_s=1.5,
                     drift_m=1.3, drift_tau_s=30.0),
}


def _ou_step(x: float, sigma: float, tau: float, dt: float, rng: random.Random) -> float:
    """One exact step of an Ornstein-Uhlenbeck process with stationary deviation ``sigma``."""
    a = math.exp(-dt / tau)
    return a * x + sigma * math.sqrt(1.0 - a * a) * rng.gauss(0.0, 1.0)


class Disturbance:
    """The seeded random state of a ``Motion``: tracking error and estimate error, east/north."""

    def __init__(self, motion: Motion, seed: int | None) -> None:
        self.motion = motion
        self.rng = random.Random(None if seed is None else seed + 7919)
        angle = self.rng.uniform(0.0, 2.0 * math.pi)
        self.bias = (motion.bias_m_s * math.cos(angle), motion.bias_m_s * math.sin(angle))
        self.noise = [self.rng.gauss(0.0, motion.noise_m_s) for _ in range(2)]
        self.drift = [0.0, 0.0]  # the estimator starts at the truth (its origin is home)

    def advance(self, dt: float) -> None:
        m = self.motion
        if m.noise_m_s > 0:
            self.noise = [_ou_step(x, m.noise_m_s, m.noise_tau_s, dt, self.rng) for x in self.noise]
        if m.drift_m > 0:
            self.drift = [_ou_step(x, m.drift_m, m.drift_tau_s, dt, self.rng) for x in self.drift]

    def estimate(self, truth: State) -> State:
        """What the autopilot believes: the truth moved by the estimate error."""
        if self.motion.drift_m == 0:
            return truth
        return replace(truth, east=truth.east + self.drift[0], north=truth.north + self.drift[1])

    def to_truth(self, target: Target, truth: State) -> Target:
        """The autopilot's target (computed on its estimate) as the true vehicle flies it: a
        position target moves by the estimate error, and a flying vehicle tracks the commanded
        velocity with the tracking error added."""
        if not target.motors:
            return target
        position = target.position
        if position is not None and self.motion.drift_m > 0:
            position = (position[0] - self.drift[0], position[1] - self.drift[1])
        velocity = target.velocity
        if not truth.on_ground and (self.motion.bias_m_s > 0 or self.motion.noise_m_s > 0):
            velocity = (velocity[0] + self.bias[0] + self.noise[0],
                        velocity[1] + self.bias[1] + self.noise[1])
        if position is target.position and velocity is target.velocity:
            return target
        return replace(target, position=position, velocity=velocity)
