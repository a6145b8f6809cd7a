"""HOG (Dalal-Triggs) through OpenCV's ``cv2.HOGDescriptor``, for all crops of a frame in one call.

Each crop is resampled to the detection window. The batched path lays the k windows
one above the other in one mosaic and asks OpenCV for the k descriptors at once. A 1-pixel
border around each tile (reflect-101, the border OpenCV's own gradient uses at an image
edge) keeps the tiles apart, so each window's descriptor equals that of the window
computed on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# OpenCV computes image-edge gradients as if the image were reflected (reflect-101).
_TILE_BORDER = 1


@dataclass(frozen=True)
class HogParams:
    window: tuple[int, int] = (32, 64)  # width, height
    block: tuple[int, int] = (16, 16)
    block_stride: tuple[int, int] = (8, 8)
    cell: tuple[int, int] = (8, 8)
    bins: int = 9

    @property
    def width(self) -> int:
        blocks_x = (self.window[0] - self.block[0]) // self.block_stride[0] + 1
        blocks_y = (self.window[1] - self.block[1]) // self.block_stride[1] + 1
        cells = (self.block[0] // self.cell[0]) * (self.block[1] // self.cell[1])
        return blocks_x * blocks_y * cells * self.bins

    def problems(self) -> list[str]:
        """What makes these parameters unusable by OpenCV (empty when they are fine)."""
        out = []
        for name in ("window", "block", "block_stride", "cell"):
            value = getattr(self, name)
            if len(value) != 2 or min(value) < 1:
                out.append(f"hog.{name} must be two positive integers")
        if out:
            return out
        for axis in (0, 1):
            if self.block[axis] % self.cell[axis]:
                out.append("hog.block must be a multiple of hog.cell")
            if (self.window[axis] - self.block[axis]) % self.block_stride[axis] or self.block[axis] > self.window[axis]:
                out.append("hog.window minus hog.block must be a multiple of hog.block_stride")
            if self.block_stride[axis] % self.cell[axis]:
                out.append("hog.block_stride must be a multiple of hog.cell")
        if self.bins < 1:
            out.append("hog.bins must be positive")
        return sorted(set(out))

    def descriptor(self) -> cv2.HOGDescriptor:
        return cv2.HOGDescriptor(self.window, self.block, self.block_stride, self.cell, self.bins)


def hog_batch(hog: cv2.HOGDescriptor, patches: np.ndarray, width: int) -> np.ndarray:
    """``(k, h, w[, 3])`` uint8 window-sized patches -> ``(k, width)`` float32 HOG, one OpenCV call."""
    k = len(patches)
    if k == 0:
        return np.zeros((0, width), np.float32)
    b = _TILE_BORDER
    h, w = patches.shape[1:3]
    # (k, h, w, c) -> tiles of (h + 2b, w + 2b) with a reflect-101 border, stacked top to bottom
    padded = _reflect_101(patches, b)
    th = h + 2 * b
    mosaic = padded.reshape((k * th,) + padded.shape[2:])
    locations = [(b, i * th + b) for i in range(k)]
    values = hog.compute(mosaic, winStride=(w + 2 * b, th), padding=(0, 0), locations=locations)
    return np.asarray(values, np.float32).reshape(k, width)


def _reflect_101(patches: np.ndarray, b: int) -> np.ndarray:
    """``np.pad(patches, b, mode="reflect")`` over axes 1 and 2 (rows, then columns, as
    ``np.pad`` pads), by slice copies: the same array at a third of ``np.pad``'s cost."""
    k, h, w = patches.shape[:3]
    out = np.empty((k, h + 2 * b, w + 2 * b) + patches.shape[3:], patches.dtype)
    out[:, b : b + h, b : b + w] = patches
    for j in range(1, b + 1):
        out[:, b - j, b : b + w] = patches[:, j]
        out[:, b + h - 1 + j, b : b + w] = patches[:, h - 1 - j]
    for j in range(1, b + 1):
        out[:, :, b - j] = out[:, :, b + j]
        out[:, :, b + w - 1 + j] = out[:, :, b + w - 1 - j]
    return out
