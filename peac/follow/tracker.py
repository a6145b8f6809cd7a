"""The target tracker: which proposal is the teammate, and where they stand.

Each step the method has scored the frame's proposals (> 0: a person). The tracker keeps
one estimate of the teammate's position on the ground (world frame, from the robot's
odometry) and its velocity:

- candidates are the proposals scored above 0; each is placed on the ground by its range
  and bearing: the range is the median depth reading of the box's torso (its central
  columns, upper-middle rows) when there are enough readings, else the distance at which
  the box's bottom row meets the ground plane (the camera's mounting height and pitch),
  else (the feet cut off by the image border) the distance at which a person of
  ``person_height_m`` is as tall as the box; the bearing is that of the box's centre column;
- while the track is held, only candidates within the gate around the predicted position
  count (a radius growing with the time since the person was last seen), and the
  best-scoring one updates the track;
- with no candidate in the gate the estimate is held, coasting on its velocity, for
  ``hold_s``; after that the track is lost, and the best-scoring candidate anywhere in the
  image re-acquires it (the robot has no other way of telling who its teammate is).

The robot is told where its teammate stands at the start (the run's first frame), as an
operator designates whom to follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TRACKING, HELD, LOST = "tracking", "held", "lost"


@dataclass(frozen=True)
class TrackerParams:
    gate_m: float = 1.0  # gate radius around the predicted position just after a sighting
    gate_growth_m_s: float = 1.5  # and how fast it widens while the person is not seen
    hold_s: float = 1.0  # the estimate is kept this long without a sighting
    velocity_smoothing: float = 0.5  # weight of the newest velocity measurement
    max_speed_m_s: float = 2.5  # a velocity estimate is clipped to a person's pace
    person_height_m: float = 1.75  # for the range from the box height (proposals assume the same)
    min_depth_readings: int = 12  # torso readings needed to trust the depth range
    min_range_m: float = 0.5
    max_range_m: float = 12.0


@dataclass(frozen=True)
class Mount:
    """The camera as the robot knows it: intrinsics, height above the ground, pitch (upward, as ``PoseCamera``)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    camera_height_m: float
    pitch_rad: float


@dataclass
class Estimate:
    x: float
    z: float
    status: str


class Tracker:
    def __init__(self, mount: Mount, params: TrackerParams | None = None):
        self.mount, self.p = mount, params or TrackerParams()
        self.pos: np.ndarray | None = None
        self.vel = np.zeros(2)
        self.t_seen = 0.0
        self.status = LOST

    def designate(self, x: float, z: float, t: float = 0.0) -> None:
        """The operator points out the teammate at (x, z) at time ``t``."""
        self.pos, self.vel, self.t_seen, self.status = np.array([x, z], float), np.zeros(2), float(t), TRACKING

    def predicted(self, t: float) -> np.ndarray | None:
        if self.pos is None:
            return None
        return self.pos + self.vel * min(t - self.t_seen, self.p.hold_s)

    def ranges(self, boxes: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """Range (m, on the ground) of each box: depth of the torso, else the ground plane, else the box height
        (the camera's few degrees of pitch make the optical-axis depth and the ground range agree within 1 %)."""
        m, p = self.mount, self.p
        out = np.empty(len(boxes))
        for j, (x, y, w, h) in enumerate(boxes):
            x0, x1 = int(np.floor(x + 0.3 * w)), int(np.ceil(x + 0.7 * w))
            y0, y1 = int(np.floor(y + 0.15 * h)), int(np.ceil(y + 0.6 * h))
            core = depth_m[max(y0, 0):max(y1, y0 + 1), max(x0, 0):max(x1, x0 + 1)]
            valid = core[(core > p.min_range_m) & (core < p.max_range_m)]
            if valid.size >= p.min_depth_readings and valid.size >= 0.1 * core.size:
                out[j] = float(np.median(valid))
                continue
            feet = y + h
            below = np.arctan((feet - m.cy) / m.fy) - m.pitch_rad  # the feet's angle below the horizon (the camera looks up by pitch)
            if feet < m.height - 2 and below > 0.02:
                out[j] = m.camera_height_m / np.tan(below)
            else:
                out[j] = m.fy * p.person_height_m / max(h, 1.0)
        return np.clip(out, p.min_range_m, p.max_range_m)

    def place(self, boxes: np.ndarray, depth_m: np.ndarray, robot) -> np.ndarray:
        """World (x, z) of each box from the robot pose, its range and its bearing."""
        m = self.mount
        rng = self.ranges(boxes, depth_m)
        lateral = rng * ((boxes[:, 0] + boxes[:, 2] / 2) - m.cx) / m.fx
        s, c = np.sin(robot.yaw), np.cos(robot.yaw)
        return np.stack([robot.x + rng * s + lateral * c, robot.z + rng * c - lateral * s], axis=1)

    def update(self, t: float, boxes: np.ndarray, scores: np.ndarray, depth_m: np.ndarray, robot) -> tuple[int | None, Estimate | None]:
        """One step: the chosen proposal (its index, or None) and the estimate the controller follows."""
        p = self.p
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        pos_idx = np.flatnonzero(np.asarray(scores) > 0)
        chosen = None
        if len(pos_idx):
            where = self.place(boxes[pos_idx], depth_m, robot)
            keep = np.ones(len(pos_idx), bool)
            if self.status != LOST and self.pos is not None:
                gap = t - self.t_seen
                radius = p.gate_m + p.gate_growth_m_s * gap
                keep = np.hypot(*(where - self.predicted(t)).T) <= radius
            if keep.any():
                cand = np.flatnonzero(keep)
                best = cand[np.argmax(np.asarray(scores)[pos_idx[cand]])]  # first of equal scores: the lower index
                chosen = int(pos_idx[best])
                self._observe(t, where[best])
        if chosen is None and self.status != LOST and t - self.t_seen > p.hold_s:
            self.status = LOST
        elif chosen is None and self.status == TRACKING:
            self.status = HELD
        if self.pos is None:
            return chosen, None
        est = self.predicted(t)
        return chosen, Estimate(float(est[0]), float(est[1]), self.status)

    def _observe(self, t: float, where: np.ndarray) -> None:
        p = self.p
        if self.pos is not None and self.status != LOST and t > self.t_seen:
            v = (where - self.pos) / (t - self.t_seen)
            speed = float(np.hypot(*v))
            if speed > p.max_speed_m_s:
                v *= p.max_speed_m_s / speed
            self.vel = (1 - p.velocity_smoothing) * self.vel + p.velocity_smoothing * v
        else:
            self.vel = np.zeros(2)
        self.pos, self.t_seen, self.status = np.asarray(where, float), float(t), TRACKING
