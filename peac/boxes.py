"""Boxes as x, y, w, h in pixels: intersection over union, the one overlap measure used everywhere."""

from __future__ import annotations

import numpy as np


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` (k, 4) with every box of ``b`` (m, 4), in their own precision."""
    ix = np.minimum(a[:, None, 0] + a[:, None, 2], b[None, :, 0] + b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0])
    iy = np.minimum(a[:, None, 1] + a[:, None, 3], b[None, :, 1] + b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(ix, 0, None) * np.clip(iy, 0, None)
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def box_iou(boxes, box) -> np.ndarray:
    """IoU of each row of ``boxes`` with one ``box``, in float64."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    return iou_matrix(boxes, np.asarray(box, dtype=np.float64).reshape(1, 4))[:, 0]
