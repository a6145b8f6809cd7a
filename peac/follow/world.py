"""The closed-loop world: a synthetic scene, the person walking its path, and a robot that
drives through it and bumps into its solids.

The person walks exactly the path ``peac synth`` gives them (``Scene.traj``); the robot is
no longer on the recorded path but wherever its controller drove it. The robot is a disk
on the ground plane (a Jackal's footprint) and the scene's solids are cut at the robot's
height into a floor plan: wall segments (with their door and portal openings), box
footprints and circles (posts, trunks, rocks). A move that would push the disk into a solid
is refused: the robot keeps only the part of the move along the solid (it slides along a
wall instead of sticking to it; turning on the spot is always possible), the controller's
speed drops to zero, and the step counts as a collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.synth.geometry import Prim
from peac.synth.scenes import Scene
from peac.synth.trajectory import PersonPose, RobotPose

ROBOT_RADIUS_M = 0.3  # a Jackal (0.51 x 0.43 m) as the disk around its centre
ROBOT_TOP_M = 0.5  # solids wholly above this height pass over the robot (beams, lamps, crowns)
GROUND_M = 0.02  # floors and solids lying flat below this height do not block it
MAX_SUBSTEP_M = 0.1  # a move is checked every this many metres, so a thin wall cannot be skipped


@dataclass
class FloorPlan:
    """The solids at the robot's height: segments (n, 4) x0 z0 x1 z1, axis-aligned
    rectangles (m, 4) x0 z0 x1 z1, circles (p, 3) x z r."""

    segments: np.ndarray
    rects: np.ndarray
    circles: np.ndarray

    @classmethod
    def of(cls, prims: list[Prim], top: float = ROBOT_TOP_M) -> "FloorPlan":
        segs, rects, circles = [], [], []
        for prim in prims:
            p = prim.params
            if prim.kind == "plane":
                segs += _wall_segments(p, top)
            elif prim.kind == "box":
                lo, hi = p["lo"], p["hi"]
                if lo[1] < top and hi[1] > GROUND_M:
                    rects.append((lo[0], lo[2], hi[0], hi[2]))
            elif prim.kind == "cylinder":
                if p["y0"] < top and p["y1"] > GROUND_M:
                    circles.append((p["x"], p["z"], p["r"]))
            elif prim.kind == "ellipsoid":
                c, r = p["c"], p["radii"]
                if np.allclose(p["R"], np.eye(3)):
                    lo, hi = c[1] - r[1], c[1] + r[1]
                    if lo < top and hi > GROUND_M:
                        y = np.clip(c[1], GROUND_M, top)  # the widest cut within the robot's height
                        scale = np.sqrt(max(0.0, 1.0 - ((y - c[1]) / r[1]) ** 2))
                        circles.append((c[0], c[2], max(r[0], r[2]) * scale))
                else:  # a limb-like segment: its bounding sphere
                    centre, radius = prim.bounding_sphere()
                    if centre[1] - radius < top and centre[1] + radius > GROUND_M:
                        circles.append((centre[0], centre[2], radius))
        arr = lambda rows, n: np.array(rows, float).reshape(-1, n)  # noqa: E731
        return cls(arr(segs, 4), arr(rects, 4), arr(circles, 3))

    def clearance(self, x: float, z: float) -> float:
        """Distance from (x, z) to the nearest solid (0 inside a rectangle or circle)."""
        best = np.inf
        if len(self.segments):
            s = self.segments
            a = s[:, :2]
            ab = s[:, 2:] - a
            t = np.clip(((x - a[:, 0]) * ab[:, 0] + (z - a[:, 1]) * ab[:, 1]) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
            best = min(best, float(np.hypot(a[:, 0] + t * ab[:, 0] - x, a[:, 1] + t * ab[:, 1] - z).min()))
        if len(self.rects):
            r = self.rects
            dx = np.maximum(np.maximum(r[:, 0] - x, x - r[:, 2]), 0)
            dz = np.maximum(np.maximum(r[:, 1] - z, z - r[:, 3]), 0)
            best = min(best, float(np.hypot(dx, dz).min()))
        if len(self.circles):
            c = self.circles
            best = min(best, float(np.maximum(np.hypot(c[:, 0] - x, c[:, 1] - z) - c[:, 2], 0).min()))
        return best


def _wall_segments(p: dict, top: float) -> list[tuple[float, float, float, float]]:
    """A vertical plane (axis 0: x = value, axis 2: z = value) as segments, minus the part of
    an opening the robot fits through (an opening reaching the ground and above the robot)."""
    ax = p["axis"]
    if ax == 1 or not (p["lo"][1] < top and p["hi"][1] > GROUND_M):
        return []
    along = 2 if ax == 0 else 0  # the in-plane horizontal coordinate
    lo, hi = float(p["lo"][along]), float(p["hi"][along])
    spans = [(lo, hi)]
    if "hole_lo" in p and p["hole_lo"][1] <= GROUND_M and p["hole_hi"][1] >= top:
        a, b = float(p["hole_lo"][along]), float(p["hole_hi"][along])
        spans = [(s0, s1) for s0, s1 in ((lo, min(a, hi)), (max(b, lo), hi)) if s1 > s0]
    v = float(p["value"])
    if ax == 0:
        return [(v, s0, v, s1) for s0, s1 in spans]
    return [(s0, v, s1, v) for s0, s1 in spans]


class World:
    """One closed-loop run: the scene, the person's path, the robot's pose, time step ``dt``."""

    def __init__(self, scene: Scene, fps: float, radius: float = ROBOT_RADIUS_M):
        self.scene, self.dt, self.radius = scene, 1.0 / float(fps), float(radius)
        self.plan = FloorPlan.of(scene.prims)
        self.steps = len(scene.traj.t)
        self.robot = scene.traj.robot_pose(0)  # it starts where the recorded run starts: behind the person

    def person(self, k: int) -> PersonPose:
        return self.scene.traj.person_pose(k)

    def drive(self, v: float, w: float) -> bool:
        """Move the robot by the unicycle command (v m/s forward, w rad/s turning toward +x)
        for one step; returns whether a solid blocked it."""
        r = self.robot
        n = max(1, int(np.ceil(abs(v) * self.dt / MAX_SUBSTEP_M)))
        h = self.dt / n
        x, z, yaw = r.x, r.z, r.yaw
        blocked = False
        for _ in range(n):
            mid = yaw + 0.5 * w * h
            nx, nz = x + v * h * np.sin(mid), z + v * h * np.cos(mid)
            yaw = yaw + w * h
            if self._free(x, z, nx, nz):
                x, z = nx, nz
                continue
            blocked = True
            # slide along the solid: keep the part of the move that stays free (a bumper
            # contact, not glue; otherwise a corner would hold the robot for good)
            if self._free(x, z, nx, z):
                x = nx
            elif self._free(x, z, x, nz):
                z = nz
        self.robot = RobotPose(float(x), float(z), float(_wrap(yaw)))
        return blocked

    def _free(self, x0: float, z0: float, x1: float, z1: float) -> bool:
        """Whether the disk may move from (x0, z0) to (x1, z1): into free space, or (when it
        already touches a solid, e.g. at the start) at least not deeper into it."""
        after = self.plan.clearance(x1, z1)
        if after >= self.radius:
            return True
        return after > self.plan.clearance(x0, z0)


def _wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi
