"""Depth (uint16, camera units, 0 = no reading) -> an 8-bit image the descriptors can read.

- A fixed metric range ``[near_m, far_m]`` maps linearly onto intensities 254 (near) down
  to 1 (far); readings outside the range are clipped to its ends. No frame statistics are
  used, so one intensity means one distance in every frame.
- A missing reading (0) is not a distance. It takes the *farthest* valid reading within
  ``fill_radius`` pixels (a square window): the holes of a structured-light camera are
  mostly the shadow an object casts on what lies behind it, so the background is the
  better guess, and the fill invents no new edge at the occluding contour.
- A missing reading with no valid one that close becomes 0, one step beyond the far end.
  An all-zero (failed) depth frame is therefore an all-zero image, whose descriptors are
  the zero vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

NEAR_VALUE, FAR_VALUE, UNFILLED_VALUE = 254, 1, 0
_HOLE = 255  # a sentinel above every valid intensity, so a min-filter passes over holes


@dataclass(frozen=True)
class DepthParams:
    near_m: float = 0.5
    far_m: float = 8.0
    fill_radius: int = 7

    def problems(self) -> list[str]:
        out = []
        if not 0 <= self.near_m < self.far_m:
            out.append("depth.near_m and depth.far_m must satisfy 0 <= near_m < far_m")
        if self.fill_radius < 0:
            out.append("depth.fill_radius must be 0 or more")
        return out


def depth_intensity(depth_m: np.ndarray, params: DepthParams) -> np.ndarray:
    """Metres (valid readings) -> intensities ``FAR_VALUE..NEAR_VALUE`` as uint8 (rounded half up)."""
    t = (params.far_m - np.clip(depth_m, params.near_m, params.far_m)) / (params.far_m - params.near_m)
    return np.floor(FAR_VALUE + t * (NEAR_VALUE - FAR_VALUE) + 0.5).astype(np.uint8)


@lru_cache(maxsize=8)
def _lookup(unit_m: float, params: DepthParams) -> np.ndarray:
    lut = depth_intensity(np.arange(65536, dtype=np.float64) * unit_m, params)
    lut[0] = _HOLE
    return lut


def depth_to_image(depth: np.ndarray, unit_m: float, params: DepthParams) -> np.ndarray:
    """``(H, W)`` uint16 depth in units of ``unit_m`` metres -> ``(H, W)`` uint8 image."""
    image = np.take(_lookup(float(unit_m), params), depth)
    holes = image == _HOLE
    if not holes.any():
        return image
    if params.fill_radius > 0:
        side = 2 * params.fill_radius + 1
        # erode = minimum over the window = the farthest valid reading; outside the frame counts as a hole
        farthest = cv2.erode(image, np.ones((side, side), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=_HOLE)
        np.copyto(image, farthest, where=holes)
    image[image == _HOLE] = UNFILLED_VALUE
    return image
