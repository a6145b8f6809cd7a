"""HOG-SVM (pretrained): OpenCV's built-in Dalal-Triggs people detector on the color frames.

The linear SVM ships with OpenCV (``cv2.HOGDescriptor_getDefaultPeopleDetector``), so
this is a real pretrained detector that runs offline with no training. Its 64 x 128
window holds a person about 96 pixels tall; frames whose people are smaller are
upscaled first: ``fit`` looks at the person boxes of the training rows and records the
factor that brings the 10th-percentile person height to ``target_height`` (at most
``max_upscale``). The detections' SVM margins are the confidences (threshold 0, the
detector's own decision); proposals are scored by ``peac.baselines.matching``.
"""

from __future__ import annotations

import cv2
import numpy as np

from peac.baselines.matching import FrameDetector
from peac.baselines.registry import register


@register
class HOGSVMMethod(FrameDetector):
    name = "HOG-SVM"
    score_cost = 40  # about 4 s an instance of small on one core
    defaults = {
        "win_stride": 8, "padding": 8, "scale": 1.1, "group_threshold": 2,
        "hit_threshold": 0.0, "target_height": 100.0, "max_upscale": 3.0, "upscale": 0.0,
    }
    summary = "OpenCV's pretrained Dalal-Triggs people detector on color frames"

    @property
    def display_name(self) -> str:
        return "HOG-SVM (pretrained)"

    @property
    def threshold(self) -> float:
        return 0.0

    @property
    def floor(self) -> float:
        return float(self.params["hit_threshold"])

    def _fit(self, data) -> None:
        p = self.params
        factor = float(p["upscale"])
        if factor <= 0:  # 0 = choose from the people in the training rows
            keys = data.features.keys
            heights = keys.loc[np.asarray(data.features.y) == 1, "h"].to_numpy(np.float64)
            factor = 1.0
            if len(heights):
                factor = float(np.clip(float(p["target_height"]) / np.percentile(heights, 10), 1.0, float(p["max_upscale"])))
        self.upscale_ = factor
        self.log_["upscale"] = factor

    def _hog(self):
        if getattr(self, "hog_", None) is None:
            self.hog_ = cv2.HOGDescriptor()
            self.hog_.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        return self.hog_

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, f = self.params, self.upscale_
        if f != 1.0:
            image = cv2.resize(image, None, fx=f, fy=f, interpolation=cv2.INTER_LINEAR)
        stride, pad = int(p["win_stride"]), int(p["padding"])
        rects, weights = self._hog().detectMultiScale(
            image, hitThreshold=float(p["hit_threshold"]), winStride=(stride, stride),
            padding=(pad, pad), scale=float(p["scale"]), groupThreshold=int(p["group_threshold"]),
        )
        rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4) / f
        return rects, np.asarray(weights, dtype=np.float64).reshape(-1)

    def _state(self):
        return {}, {"upscale": self.upscale_}

    def _set_state(self, arrays, state, folder) -> None:
        self.upscale_ = float(state["upscale"])
