"""The pinhole camera the color and depth sensors share (depth is registered to color)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from peac.dataset import Camera

# The Xtion's native color focal length at 640x480; scaled with the resolution.
NATIVE_WIDTH = 640
NATIVE_FX = 570.3


def intrinsics(width: int, height: int) -> Camera:
    s = width / NATIVE_WIDTH
    return Camera(width=width, height=height, fx=NATIVE_FX * s, fy=NATIVE_FX * s, cx=width / 2 - 0.5, cy=height / 2 - 0.5)


@dataclass
class PoseCamera:
    """Intrinsics plus a pose: centre ``origin`` and rotation (yaw about y, pitch about x)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    origin: np.ndarray
    rot: np.ndarray  # camera -> world (columns: right, up, forward)

    @classmethod
    def at(cls, cam: Camera, origin, yaw: float, pitch: float) -> "PoseCamera":
        cy_, sy = np.cos(yaw), np.sin(yaw)
        cp, sp = np.cos(pitch), np.sin(pitch)
        yaw_m = np.array([[cy_, 0, sy], [0, 1, 0], [-sy, 0, cy_]])
        pitch_m = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])
        return cls(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, np.asarray(origin, float), yaw_m @ pitch_m)

    def base_rays(self) -> np.ndarray:
        """Per-pixel ray directions in the camera frame (x right, y up, z forward), unnormalized."""
        u = (np.arange(self.width) - self.cx) / self.fx
        v = (np.arange(self.height) - self.cy) / self.fy
        d = np.empty((self.height, self.width, 3))
        d[..., 0] = u[None, :]
        d[..., 1] = -v[:, None]
        d[..., 2] = 1.0
        return d

    def rays(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit world-frame rays (H, W, 3) and the optical-axis component of each (for depth = z)."""
        d = self.base_rays()
        norm = np.linalg.norm(d, axis=-1)
        d /= norm[..., None]
        return d @ self.rot.T, 1.0 / norm

    def world_to_cam(self, p: np.ndarray) -> np.ndarray:
        """World point -> camera frame with x right, y DOWN, z forward (image convention)."""
        q = (np.asarray(p, float) - self.origin) @ self.rot
        return np.array([q[0], -q[1], q[2]])

    def project(self, p: np.ndarray) -> tuple[float, float, float]:
        """Pixel (u, v) and depth z of a world point."""
        q = self.world_to_cam(p)
        return self.cx + self.fx * q[0] / q[2], self.cy + self.fy * q[1] / q[2], q[2]
