"""Where the person walks and how the robot follows, frame by frame.

The person walks along the path (+z) at a varying pace with lateral drift and, now and
then, a quick side-step; the robot keeps a varying following distance (1.5-6 m) and
steers its camera toward the person with a lag, so a fast side-step can take the person
out of view until the robot turns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.synth.person import gait_frequency


def _smooth_noise(rng: np.random.Generator, t: np.ndarray, periods: tuple[float, float], n: int = 3) -> np.ndarray:
    """A smooth random signal of unit-ish amplitude: a few sinusoids with random periods and phases."""
    out = np.zeros_like(t)
    for _ in range(n):
        period = rng.uniform(*periods)
        out += np.sin(2 * np.pi * t / period + rng.uniform(0, 2 * np.pi))
    return out / np.sqrt(n / 2)


def _lag(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """First-order low-pass: the robot's reaction to what it sees."""
    a = dt / (tau + dt)
    y = np.empty_like(x)
    y[0] = x[0]
    for i in range(1, len(x)):
        y[i] = y[i - 1] + a * (x[i] - y[i - 1])
    return y


@dataclass
class Trajectory:
    t: np.ndarray
    robot_x: np.ndarray
    robot_z: np.ndarray
    yaw: np.ndarray
    person_x: np.ndarray
    person_z: np.ndarray
    heading: np.ndarray
    phase: np.ndarray
    speed: np.ndarray

    @property
    def distance(self) -> np.ndarray:
        return np.hypot(self.person_x - self.robot_x, self.person_z - self.robot_z)


def follow(rng: np.random.Generator, n_frames: int, fps: float, half_width: float = 6.0) -> Trajectory:
    """A following run of ``n_frames``; ``half_width`` bounds lateral motion (a drift or corridor)."""
    dt = 1.0 / fps
    t = np.arange(n_frames) * dt
    speed = np.clip(rng.uniform(1.0, 1.4) + 0.2 * _smooth_noise(rng, t, (6, 20)), 0.5, 1.9)
    person_z = np.concatenate([[0.0], np.cumsum(speed[1:] * dt)])
    distance = np.clip(rng.uniform(2.6, 3.8) + 1.1 * _smooth_noise(rng, t, (10, 35)), 1.5, 6.0)
    lateral = 0.35 * half_width * _smooth_noise(rng, t, (8, 25)) / 2
    # side-steps: the person moves quickly 1.5-3 m sideways and back within a few seconds
    n_steps = rng.poisson(max(t[-1], dt) / 10.0)
    for _ in range(n_steps):
        centre, width = rng.uniform(0, t[-1] + dt), rng.uniform(1.0, 2.5)
        lateral = lateral + rng.choice([-1, 1]) * rng.uniform(2.0, 4.0) * np.exp(-0.5 * ((t - centre) / width) ** 2)
    limit = max(half_width - 0.45, 0.2)
    person_x = limit * np.tanh(lateral / limit)
    robot_z = person_z - distance
    robot_x = np.clip(_lag(person_x, dt, 4.0) * 0.5, -max(half_width - 0.5, 0), max(half_width - 0.5, 0))
    bearing = np.arctan2(person_x - robot_x, person_z - robot_z)
    yaw = _lag(bearing, dt, 3.0)
    vx = np.gradient(person_x, dt) if n_frames > 1 else np.zeros(1)
    heading = np.arctan2(vx, speed)
    phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.concatenate([[0.0], np.cumsum(gait_frequency(speed[1:]) * dt)])
    return Trajectory(t, robot_x, robot_z, yaw, person_x, person_z, heading, phase, speed)
