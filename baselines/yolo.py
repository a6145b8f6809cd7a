"""YOLO through OpenCV's DNN module, on a YOLO ONNX file the user supplies.

The paper used the authors' pretrained weights, which cannot be downloaded here: pass
an exported model with ``--yolo-weights FILE`` (``[methods.YOLO] weights`` in the
experiment config). Two common output layouts are decoded:

- YOLOv5 style ``(1, N, 5 + C)``: cx, cy, w, h, objectness, C class scores;
  person confidence = objectness x score of class ``person_class``;
- YOLOv8 style ``(1, 4 + C, N)``: cx, cy, w, h, C class scores; confidence = class score.

Boxes are in the letterboxed ``input_size`` x ``input_size`` image (the frame resized
with its aspect kept and padded with grey, as the exporters expect) and are mapped back
to frame pixels; person boxes above ``floor`` go through NMS, and the frame's proposals
are scored by ``peac.baselines.matching``. Nothing is learned: ``fit`` records the weights
file's SHA-256, and scoring refuses a file that changed since.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from peac.baselines.matching import FrameDetector
from peac.baselines.registry import register
from peac.errors import PeacError

FLAG = "--yolo-weights FILE"


def decode_yolo(output: np.ndarray, num_classes: int = 80, person_class: int = 0, path=None) -> tuple[np.ndarray, np.ndarray]:
    """Raw network output -> (N, 4) boxes cx, cy, w, h and (N,) person confidences."""
    out = np.asarray(output, dtype=np.float32)
    if out.ndim == 3 and out.shape[0] == 1:
        out = out[0]
    if out.ndim == 2 and out.shape[1] == 5 + num_classes:          # YOLOv5: (N, 85)
        return out[:, :4], out[:, 4] * out[:, 5 + person_class]
    if out.ndim == 2 and out.shape[0] == 4 + num_classes:          # YOLOv8: (84, N)
        return out[:4].T, out[4 + person_class]
    raise PeacError(
        f"not a YOLO detector: output shape {tuple(np.shape(output))}, expected "
        f"(1, N, {5 + num_classes}) (YOLOv5) or (1, {4 + num_classes}, N) (YOLOv8)",
        path=path,
    )


def letterbox(image: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping the aspect ratio and pad to size x size; returns image, scale, (left, top)."""
    h, w = image.shape[:2]
    r = min(size / w, size / h)
    nw, nh = max(1, int(round(w * r))), max(1, int(round(h * r)))
    left, top = (size - nw) // 2, (size - nh) // 2
    canvas = np.full((size, size, 3), 114, np.uint8)
    canvas[top : top + nh, left : left + nw] = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_LINEAR)
    return canvas, r, (left, top)


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@register
class YOLOMethod(FrameDetector):
    name = "YOLO"
    defaults = {
        "weights": "", "input_size": 640, "num_classes": 80, "person_class": 0,
        "conf_threshold": 0.25, "floor": 0.01, "nms_iou": 0.45,
    }
    summary = "a user-supplied YOLOv5/YOLOv8 ONNX detector (OpenCV DNN), person class"

    @classmethod
    def availability(cls, params: dict | None = None) -> str | None:
        weights = str((params or {}).get("weights") or "")
        if not weights:
            return f"no weights supplied: pass {FLAG} (a YOLOv5 or YOLOv8 ONNX export)"
        if not Path(weights).is_file():
            return f"weights file {weights} not found ({FLAG})"
        return None

    @property
    def display_name(self) -> str:
        stem = Path(str(self.params["weights"])).stem
        return f"YOLO ({stem})" if stem else "YOLO"

    def _weights(self) -> Path:
        return Path(str(self.params["weights"]))

    def _fit(self, data) -> None:
        self.weights_sha256_ = file_sha256(self._weights())
        self._net()  # a file that is not a readable ONNX model fails at training time
        self.log_["weights_sha256"] = self.weights_sha256_

    def _net(self):
        if getattr(self, "net_", None) is None:
            path = self._weights()
            try:
                self.net_ = cv2.dnn.readNetFromONNX(str(path))
            except cv2.error as exc:
                msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else "OpenCV error"
                raise PeacError(f"not a readable ONNX model ({msg})", path=path) from None
        return self.net_

    def forward(self, image: np.ndarray) -> tuple[np.ndarray, float, tuple[int, int]]:
        size = int(self.params["input_size"])
        canvas, r, pad = letterbox(image, size)
        blob = cv2.dnn.blobFromImage(canvas, 1 / 255.0, (size, size), swapRB=True, crop=False)
        net = self._net()
        net.setInput(blob)
        try:
            out = net.forward()
        except cv2.error as exc:
            raise PeacError(f"the ONNX model failed on a {size}x{size} input ({str(exc).strip().splitlines()[-1]})", path=self._weights()) from None
        return out, r, pad

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out, r, (left, top) = self.forward(image)
        p = self.params
        cxcywh, conf = decode_yolo(out, int(p["num_classes"]), int(p["person_class"]), path=self._weights())
        keep = conf >= self.floor
        cxcywh, conf = cxcywh[keep].astype(np.float64), conf[keep].astype(np.float64)
        boxes = np.column_stack([
            (cxcywh[:, 0] - cxcywh[:, 2] / 2 - left) / r,
            (cxcywh[:, 1] - cxcywh[:, 3] / 2 - top) / r,
            cxcywh[:, 2] / r,
            cxcywh[:, 3] / r,
        ]) if len(conf) else np.zeros((0, 4))
        if len(conf) == 0:
            return boxes, conf
        idx = cv2.dnn.NMSBoxes(boxes.tolist(), conf.tolist(), self.floor, float(p["nms_iou"]))
        idx = np.asarray(idx, dtype=np.int64).reshape(-1)
        return boxes[idx], conf[idx]

    def _score(self, data) -> np.ndarray:
        if file_sha256(self._weights()) != getattr(self, "weights_sha256_", None):
            raise PeacError("weights file changed since this YOLO run was set up; rerun `peac train`", path=self._weights())
        return super()._score(data)

    def _state(self):
        return {}, {"weights_sha256": self.weights_sha256_}

    def _set_state(self, arrays, state, folder) -> None:
        self.weights_sha256_ = state.get("weights_sha256")
        self.net_ = None
