"""Resample a box of a frame to a descriptor's fixed patch size.

Every descriptor sees its crop through this one rule, the fast batched path and the
per-crop reference alike, so the two differ only in how they compute the descriptor:

- The frame is kept as a Gaussian pyramid (``cv2.pyrDown``), each level built on first use.
- A box is read from the level ``L = floor(log2(s))`` where ``s`` is the geometric mean
  of the box-to-patch size ratios (``L = 0`` when the box is less than twice the patch),
  so the last resampling step shrinks by less than 2 and bilinear sampling does not alias.
- Patch pixel centres are mapped onto the box (sub-pixel, no rounding of the box) and
  sampled bilinearly; pixels outside the frame take the nearest border pixel
  (border replication), so boxes may reach outside the image, or lie wholly outside it.

``read_crops`` cuts the proposal rows of a ``FeatureSet`` out of their frames (a
``peac.frames.FrameReader``) by this same rule, for methods that learn from pixels (mCNN):
they see the pixels the descriptors see, the color frame and the descriptors' depth image
(``peac.features.depth_image``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pandas as pd

from peac.features.depth_image import DepthParams, depth_to_image
from peac.frames import FrameReader, frames_of
from peac.progress import track

# Pyramid levels stop once the smaller side would drop below this many pixels.
_MIN_LEVEL_SIDE = 8


class Pyramid:
    """The Gaussian pyramid of one image; level ``L`` has pixel ``i`` centred on level-0 ``i * 2**L``.

    A three-channel uint8 image is kept with a fourth, unused channel: ``cv2.pyrDown`` and
    ``cv2.warpAffine`` run over twice as fast on four channels as on three, and both work
    channel by channel, so the three channels come out the same.
    """

    def __init__(self, image: np.ndarray):
        self._image = np.ascontiguousarray(image)
        self._spare = self._image.ndim == 3 and self._image.shape[2] == 3 and self._image.dtype == np.uint8
        self._levels: list[np.ndarray] = []  # as kept, with the spare channel; built on first use

    @property
    def image(self) -> np.ndarray:
        return self._image

    def max_level(self) -> int:
        h, w = self._image.shape[:2]
        return max(0, int(math.floor(math.log2(max(1, min(h, w)) / _MIN_LEVEL_SIDE))))

    def level(self, index: int) -> np.ndarray:
        kept = self._kept(index)
        return kept[..., :3] if self._spare else kept

    def _kept(self, index: int) -> np.ndarray:
        if not self._levels:
            self._levels.append(cv2.cvtColor(self._image, cv2.COLOR_BGR2BGRA) if self._spare else self._image)
        while len(self._levels) <= index:
            self._levels.append(cv2.pyrDown(self._levels[-1]))
        return self._levels[index]


def level_for(box_w: float, box_h: float, patch: tuple[int, int], max_level: int) -> int:
    """The pyramid level a ``box_w x box_h`` box is read from for a ``patch = (w, h)`` patch."""
    return int(levels_for(np.array([box_w]), np.array([box_h]), patch, max_level)[0])


def levels_for(box_w: np.ndarray, box_h: np.ndarray, patch: tuple[int, int], max_level: int) -> np.ndarray:
    ratio = np.sqrt((box_w / patch[0]) * (box_h / patch[1]))
    level = np.floor(np.log2(np.maximum(ratio, 1.0))).astype(np.int64)
    return np.clip(level, 0, max_level)


def sample_patches(pyramid: Pyramid, boxes: np.ndarray, patch: tuple[int, int]) -> np.ndarray:
    """All boxes ``(k, 4)`` x, y, w, h in level-0 pixels -> ``(k, h, w[, c])`` patches of the image's dtype."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    image = pyramid.image
    pw, ph = patch
    out = np.empty((len(boxes), ph, pw) + image.shape[2:], dtype=image.dtype)
    x, y = boxes[:, 0], boxes[:, 1]
    bw, bh = np.maximum(boxes[:, 2], 1.0), np.maximum(boxes[:, 3], 1.0)
    levels = levels_for(bw, bh, patch, pyramid.max_level())
    scale = 1.0 / (1 << levels)
    sx, sy = bw / pw, bh / ph
    # patch pixel u (centre) -> level-0 x + (u + 0.5) * sx - 0.5 -> level L: that times 2**-L
    matrices = np.zeros((len(boxes), 2, 3))
    matrices[:, 0, 0] = sx * scale
    matrices[:, 0, 2] = (x + 0.5 * sx - 0.5) * scale
    matrices[:, 1, 1] = sy * scale
    matrices[:, 1, 2] = (y + 0.5 * sy - 0.5) * scale
    if not len(boxes):
        return out
    order = levels.tolist()
    kept = {level: pyramid._kept(level) for level in set(order)}
    # warped straight into the output (with the level's spare channel, if it has one)
    spare = kept[order[0]].shape[2:]
    into = out if spare == out.shape[3:] else np.empty((len(boxes), ph, pw) + spare, out.dtype)
    # positional arguments: the binding parses keywords at a cost comparable to a small warp
    warp, flags, border = cv2.warpAffine, cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, cv2.BORDER_REPLICATE
    for level, matrix, dst in zip(order, matrices, into):
        warp(kept[level], matrix, patch, dst, flags, border)
    if into is not out:
        out[...] = into[..., : out.shape[3]]
    return out


def sample_patch(pyramid: Pyramid, box, patch: tuple[int, int]) -> np.ndarray:
    """One box ``(x, y, w, h)`` in level-0 pixels -> a ``patch = (w, h)`` image."""
    return sample_patches(pyramid, np.asarray(box, np.float64)[None], patch)[0]


def read_crops(
    keys: pd.DataFrame,
    frames: FrameReader,
    size: tuple[int, int],
    depth_unit_m: float,
    depth_params: DepthParams,
    rows: np.ndarray | None = None,
    progress: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Crops of the proposal rows (all, or the positions ``rows``), in row order, ``size = (w, h)``.

    Returns ``color`` (n, h, w, 3) uint8 BGR, sampled from the color frame as HOG samples
    it, and ``depth`` (n, h, w) uint8, sampled from the depth image every depth descriptor
    reads (``depth_to_image`` with the camera's ``depth_unit_m`` and the feature config's
    ``depth_params``: near is bright, 0 is no reading left after the hole fill).
    """
    sub = keys if rows is None else keys.iloc[np.asarray(rows)]
    w, h = size
    color = np.zeros((len(sub), h, w, 3), np.uint8)
    depth = np.zeros((len(sub), h, w), np.uint8)
    for fr in track(frames_of(sub, frames), "reading crops", enabled=progress, unit="frames"):
        color[fr.rows] = sample_patches(Pyramid(frames.color(fr.key)), fr.boxes, size)
        image = depth_to_image(frames.depth(fr.key), depth_unit_m, depth_params)
        depth[fr.rows] = sample_patches(Pyramid(image), fr.boxes, size)
    return color, depth
