"""The following controller: keep the teammate 1.5-3 m ahead and face them.

A unicycle (forward speed v, turn rate w) with a Jackal's limits. Per step, from the
tracker's estimate of the person's position (and the velocity it keeps):

- turn: w = k_w * bearing, the bearing of the estimate from the robot's heading, so the
  camera (fixed to the body) faces the person;
- drive: v = the person's speed along the robot's heading (feed-forward, so a steadily
  walking person is followed without a lag error) + k_v * (range - target), with the
  target the middle of the band, scaled by cos(bearing) so the robot turns before it
  drives, never backward (the robot keeps to where it has been);
- both clipped to the limits, and changed by at most the acceleration limits per step;
- with the track lost the robot stops and turns toward where the person was last seen,
  at ``search_w``, until a detection re-acquires them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.follow.tracker import LOST


@dataclass(frozen=True)
class ControllerParams:
    near_m: float = 1.5  # the following band
    far_m: float = 3.0
    k_v: float = 1.0  # 1/s
    k_w: float = 2.5  # 1/s
    v_max: float = 2.0  # m/s, a Jackal's top speed
    w_max: float = 4.0  # rad/s, a Jackal's top turn rate
    a_max: float = 5.0  # m/s^2: from full speed to a stop in 0.4 s
    alpha_max: float = 10.0  # rad/s^2
    search_w: float = 1.0  # rad/s, turning on the spot while the person is lost

    @property
    def target_m(self) -> float:
        return 0.5 * (self.near_m + self.far_m)


class Controller:
    def __init__(self, dt: float, params: ControllerParams | None = None):
        self.dt, self.p = float(dt), params or ControllerParams()
        self.v = self.w = 0.0
        self.search_side = 1.0

    def command(self, robot, estimate, velocity: np.ndarray) -> tuple[float, float]:
        """(v, w) for this step, from the robot pose, the tracker's estimate and its velocity."""
        p = self.p
        if estimate is None or estimate.status == LOST:
            v, w = 0.0, self.search_side * p.search_w
        else:
            dx, dz = estimate.x - robot.x, estimate.z - robot.z
            bearing = _wrap(np.arctan2(dx, dz) - robot.yaw)
            if abs(bearing) > 1e-3:
                self.search_side = float(np.sign(bearing))
            rng = float(np.hypot(dx, dz))
            heading = np.array([np.sin(robot.yaw), np.cos(robot.yaw)])
            feed = float(np.asarray(velocity) @ heading)
            v = (feed + p.k_v * (rng - p.target_m)) * max(np.cos(bearing), 0.0)
            w = p.k_w * bearing
        v = float(np.clip(v, 0.0, p.v_max))
        w = float(np.clip(w, -p.w_max, p.w_max))
        self.v += float(np.clip(v - self.v, -p.a_max * self.dt, p.a_max * self.dt))
        self.w += float(np.clip(w - self.w, -p.alpha_max * self.dt, p.alpha_max * self.dt))
        return self.v, self.w

    def stopped(self) -> None:
        """A solid stopped the robot: its forward speed is gone."""
        self.v = 0.0


def _wrap(a: float) -> float:
    return float((a + np.pi) % (2 * np.pi) - np.pi)
