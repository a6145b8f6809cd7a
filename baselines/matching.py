"""Scoring proposal rows with a frame detector's boxes, so detectors are judged like the rest.

Each proposal of a frame gets the confidence of the best detection that overlaps it
with IoU >= ``iou_min`` (0.5, the usual detection criterion), minus the detector's
decision threshold: > 0 exactly when a confident detection covers the proposal. A
proposal that no detection overlaps gets ``floor - threshold - 1``, strictly below any
matched score (``floor`` is the lowest confidence the detector reports), so the
scores still rank proposals for curves. Evaluation then reads these scores exactly as
it reads a classifier's margins.
"""

from __future__ import annotations

import numpy as np

from peac.baselines.base import Method, MethodData
from peac.boxes import iou_matrix as _iou_matrix
from peac.frames import iter_frames

IOU_MIN = 0.5


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in ``a`` (k, 4) with every box in ``b`` (m, 4), boxes as x, y, w, h, in float64."""
    return _iou_matrix(np.asarray(a, dtype=np.float64).reshape(-1, 4), np.asarray(b, dtype=np.float64).reshape(-1, 4))


def match_scores(
    proposals: np.ndarray,
    boxes: np.ndarray,
    confidences: np.ndarray,
    threshold: float,
    floor: float,
    iou_min: float = IOU_MIN,
) -> np.ndarray:
    """Scores of one frame's proposals (k, 4) given its detections (m, 4) and their confidences (m,)."""
    proposals = np.asarray(proposals, dtype=np.float64).reshape(-1, 4)
    unmatched = float(floor) - float(threshold) - 1.0
    out = np.full(len(proposals), unmatched)
    confidences = np.asarray(confidences, dtype=np.float64).reshape(-1)
    if len(proposals) == 0 or len(confidences) == 0:
        return out
    overlap = iou_matrix(proposals, boxes) >= iou_min
    best = np.where(overlap, confidences[None, :], -np.inf).max(axis=1)
    hit = np.isfinite(best)
    out[hit] = best[hit] - float(threshold)
    return out


class FrameDetector(Method):
    """Base of the pretrained frame detectors: detect people in each color frame, then
    score that frame's proposal rows by ``match_scores``. Subclasses implement ``detect``
    and say their decision ``threshold`` and lowest reported confidence ``floor`` (by default
    the ``conf_threshold`` and ``floor`` parameters the CNN detectors share)."""

    consumes = "frames"
    pretrained = True

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(m, 4) boxes x, y, w, h in the image's pixels and their (m,) confidences."""
        raise NotImplementedError

    @property
    def threshold(self) -> float:
        return float(self.params["conf_threshold"])

    @property
    def floor(self) -> float:
        return float(self.params["floor"])

    def _fit(self, data: MethodData) -> None:
        """Nothing to learn; subclasses may record what they need from the training frames."""

    def _score(self, data: MethodData) -> np.ndarray:
        out = np.empty(len(data.features.y))
        for fr, image in iter_frames(data.features.keys, data.frames, desc=f"{self.name} frames"):
            boxes, conf = self.detect(image)
            out[fr.rows] = match_scores(fr.boxes, boxes, conf, self.threshold, self.floor)
        return out
