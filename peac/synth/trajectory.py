"""Where the person walks and how the robot follows, frame by frame.

The person walks along the path (+z) at a varying pace with lateral drift and, now and
then, a quick side-step; the robot keeps a varying following distance (1.5-6 m) and
steers its camera toward the person with a lag, so a fast side-step can take the person
out of view until the robot turns. At least once a run the person turns off the path: stops,
walks sideways through a side opening or behind an object beside the path (the scene
builds what is there, ``Turn``), waits a moment and comes back, while the robot, which
stays on the path, waits behind. Whether the robot then still sees the person is up to the
geometry: the wall or the object hides them unless the robot looks straight in.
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


TURN_SPEED = 1.2  # m/s, walking off the path sideways and back


@dataclass(frozen=True)
class Turn:
    """The person off the path: leaves it at ``z`` toward ``side`` (-1 left, +1 right) and
    stands ``aside`` metres from the path's centre line between frames ``k0`` and ``k1``."""

    k0: int
    k1: int
    z: float
    side: int
    aside: float


@dataclass(frozen=True)
class RobotPose:
    """The robot on the ground: position (x, z) in metres and yaw (radians from +z, toward +x)."""

    x: float
    z: float
    yaw: float


@dataclass(frozen=True)
class PersonPose:
    """The person on the ground: position (x, z), walking ``heading`` (radians from +z), gait ``phase``."""

    x: float
    z: float
    heading: float
    phase: float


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
    turns: tuple = ()

    @property
    def distance(self) -> np.ndarray:
        return np.hypot(self.person_x - self.robot_x, self.person_z - self.robot_z)

    def robot_pose(self, k: int) -> RobotPose:
        return RobotPose(float(self.robot_x[k]), float(self.robot_z[k]), float(self.yaw[k]))

    def person_pose(self, k: int) -> PersonPose:
        return PersonPose(float(self.person_x[k]), float(self.person_z[k]), float(self.heading[k]), float(self.phase[k]))


def _turn_weights(rng: np.random.Generator, t: np.ndarray, aside: tuple[float, float]):
    """When the person is off the path: per turn a weight over time (0 on the path, 1 aside:
    walking out and back at ``TURN_SPEED``, standing 0.5-3 s between), its side and offset."""
    duration = t[-1] + (t[1] - t[0] if len(t) > 1 else 1.0)
    n = max(1, int(rng.poisson(duration / 60.0)))  # at least once a run, about once a minute
    out, busy = [], []
    for _ in range(n):
        offset = float(rng.uniform(*aside))
        ramp = offset / TURN_SPEED
        hold = float(rng.uniform(0.5, 3.0))
        span = 2 * ramp + hold
        start = float(rng.uniform(0.1, 0.9) * max(duration - span, 0.0))
        if any(start < b + 2.0 and start + span > a - 2.0 for a, b in busy):
            continue  # one turn at a time, with a few seconds on the path between
        busy.append((start, start + span))
        w = np.clip(np.minimum(t - start, start + span - t) / ramp, 0.0, 1.0)
        w = w * w * (3 - 2 * w)  # smooth start and stop
        out.append((w, int(rng.choice([-1, 1])), offset))
    return out


def follow(
    rng: np.random.Generator, n_frames: int, fps: float, half_width: float = 6.0, aside: tuple[float, float] | None = None
) -> Trajectory:
    """A following run of ``n_frames``; ``half_width`` bounds lateral motion (a drift or corridor);
    ``aside`` is the range of the offset where the person stands when off the path (by default
    1.0-1.6 m beyond ``half_width``)."""
    dt = 1.0 / fps
    t = np.arange(n_frames) * dt
    speed = np.clip(rng.uniform(1.0, 1.4) + 0.2 * _smooth_noise(rng, t, (6, 20)), 0.5, 1.9)
    turns = _turn_weights(rng, t, aside or (half_width + 1.0, half_width + 1.6))
    off = np.zeros_like(t)
    for w, _, _ in turns:
        off = np.maximum(off, w)
    speed = speed * (1.0 - off)  # the person stops to step aside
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
    events = []
    for w, side, offset in turns:
        person_x = person_x * (1.0 - w) + side * offset * w
        on = np.flatnonzero(w > 0)
        k_mid = int(on[np.argmax(w[on])]) if len(on) else 0
        events.append(Turn(int(on[0]) if len(on) else 0, int(on[-1]) if len(on) else 0, float(person_z[k_mid]), side, offset))
    # the robot closes in while the person stands aside, but never backs up
    robot_z = np.maximum.accumulate(person_z - distance)
    on_path = person_x * (1.0 - off) + np.clip(person_x, -limit, limit) * off  # the robot keeps to the path
    robot_x = np.clip(_lag(on_path, dt, 4.0) * 0.5, -max(half_width - 0.5, 0), max(half_width - 0.5, 0))
    bearing = np.arctan2(person_x - robot_x, person_z - robot_z)
    yaw = _lag(bearing, dt, 3.0)
    vx = np.gradient(person_x, dt) if n_frames > 1 else np.zeros(1)
    heading = np.arctan2(vx, np.maximum(speed, 0.05))
    pace = np.hypot(speed, vx)  # walking forward or sideways
    phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.concatenate([[0.0], np.cumsum(gait_frequency(pace[1:]) * dt)])
    return Trajectory(t, robot_x, robot_z, yaw, person_x, person_z, heading, phase, speed, tuple(events))
