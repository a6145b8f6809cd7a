"""The realism check: does OpenCV's pedestrian detector see the synthetic person?

OpenCV's built-in HOG people detector (Dalal-Triggs, trained on real photographs) is
run on frames where a whole person stands in view and is tall enough for its 64x128
window (160 px at 640x480, scaled with the resolution; frames are upscaled so the
window fits). A detection counts when it overlaps the labelled box with IoU >= 0.3.
The synthetic data is realistic in this sense when the detector finds the person in
most well-lit frames and rarely in the dark, where the color camera sees only noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from peac.boxes import box_iou
from peac.index import build_index, read_color
from peac.synth.writer import TRUTH_FILE

WELL_LIT_LUX = 300.0  # at the person: office lighting and brighter
DARK_LUX = 10.0  # at the person: below this the fixed-exposure camera records noise
MIN_HEIGHT_AT_640 = 160


@dataclass
class RealismResult:
    well_lit_frames: int
    well_lit_found: int
    dark_frames: int
    dark_found: int

    @property
    def well_lit_rate(self) -> float:
        return self.well_lit_found / self.well_lit_frames if self.well_lit_frames else float("nan")

    @property
    def dark_rate(self) -> float:
        return self.dark_found / self.dark_frames if self.dark_frames else float("nan")


def candidate_frames(root: Path) -> pd.DataFrame:
    """Frames with a whole, unoccluded person tall enough for the detector, with the light on them."""
    df = build_index(root)
    parts = []
    for (s, i), rows in df.groupby(["scenario", "instance"]):
        truth = pd.read_csv(Path(rows["color_path"].iloc[0]).parent.parent / TRUTH_FILE)
        parts.append(rows.merge(truth, on="frame"))
    df = pd.concat(parts, ignore_index=True)
    img = cv2.imread(df["color_path"].iloc[0])
    h, w = img.shape[:2]
    scale = 640.0 / w
    whole = (df.box_x > 0) & (df.box_y > 0) & (df.box_x + df.box_w < w - 1) & (df.box_y + df.box_h < h - 1)
    tall = df.box_h * scale >= MIN_HEIGHT_AT_640
    out = df[df.has_box & whole & tall & (df.visible_fraction >= 0.95)].copy()
    out["scale"] = scale
    return out


def detect(color: np.ndarray, box, scale: float, hog: cv2.HOGDescriptor) -> list[tuple[float, float, float, float]]:
    """People boxes (x, y, w, h, frame pixels) found near ``box``: the frame is upscaled to the
    640x480 equivalent and searched in a window around the box (one box width to each side,
    a quarter of its height above and below), which keeps the check fast; what the detector
    decides inside that window is its own."""
    h, w = color.shape[:2]
    x, y, bw, bh = box
    mx, my = max(bw, 0.5 * bh), 0.25 * bh
    x0, y0 = int(max(0, x - mx)), int(max(0, y - my))
    x1, y1 = int(min(w, x + bw + mx)), int(min(h, y + bh + my))
    crop = cv2.resize(color[y0:y1, x0:x1], None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    if crop.shape[0] < 128 or crop.shape[1] < 64:
        return []
    rects, _ = hog.detectMultiScale(crop, winStride=(8, 8), padding=(16, 16), scale=1.05)
    return [(rx / scale + x0, ry / scale + y0, rw / scale, rh / scale) for rx, ry, rw, rh in np.asarray(rects, float).reshape(-1, 4)]


def realism(root: Path, every: int = 1) -> RealismResult:
    """Detection counts on well-lit and dark candidate frames (every ``every``-th of them)."""
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    frames = candidate_frames(root).iloc[::every]
    counts = {"lit": [0, 0], "dark": [0, 0]}
    for row in frames.itertuples():
        kind = "lit" if row.person_lux >= WELL_LIT_LUX else "dark" if row.person_lux < DARK_LUX else None
        if kind is None:
            continue
        truth = (row.box_x, row.box_y, row.box_w, row.box_h)
        found = any(box_iou([truth], d)[0] >= 0.3 for d in detect(read_color(row.color_path), truth, row.scale, hog))
        counts[kind][0] += 1
        counts[kind][1] += int(found)
    return RealismResult(counts["lit"][0], counts["lit"][1], counts["dark"][0], counts["dark"][1])
