"""The realism checks: do real detectors and the sensor physics behave as they do on recordings?

What the synthetic data must show, each measured from the dataset files alone:
- **people detectors**: OpenCV's built-in HOG people detector (Dalal-Triggs, trained on
  real photographs) finds a whole, lit person (at least ``WELL_LIT_LUX`` on them) in most
  frames and almost never one lit by less than ``DARK_LUX``, where the fixed-exposure
  color camera records noise; a second detector (``ssd``: SSDLite, which lives in
  ``peac.baselines``, so the caller passes it in) on the lit frames. Candidate frames hold
  a whole, unoccluded person tall enough for the 64x128 window (``MIN_HEIGHT_AT_640`` at
  640x480, scaled with the resolution; frames are upscaled so the window fits); a
  detection counts when it overlaps the labelled box with IoU >= 0.3.
- **structured light**: in direct sun (more than ``SUN_LUX`` on the person) the depth
  camera is blind in the person's box at ``DEPTH_MIN_M`` and beyond; in shade and indoors
  (less than ``SHADE_LUX``, ``DEPTH_MIN_M``-``SHADE_MAX_M``) it reads most of it.
- **darkness**: an unlit mine drift's lux sensor reads below 1 lux on a large share of its
  frames, and Scenario I holds frames of low normalized lux.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from peac.boxes import box_iou
from peac.index import build_index, read_color, read_depth
from peac.layout import Layout
from peac.synth.writer import TRUTH_FILE

WELL_LIT_LUX = 500.0  # at the person: well-lit rooms and brighter
DARK_LUX = 1.0  # at the person: the fixed-exposure camera gets a fraction of an electron per pixel
MIN_HEIGHT_AT_640 = 200  # px (100 px at 320x240)
SSD_CONFIDENCE = 0.5  # the usual operating point of these detectors
SUN_LUX = 30000.0  # on the person: only direct sun gives this much
SHADE_LUX = 10000.0  # on the person: no direct sun (shade, overcast, indoors)
DEPTH_MIN_M, SHADE_MAX_M = 1.5, 5.0
DARK_DRIFT_LUX = 1.0
LOW_LUX_NORM = 0.2


@dataclass
class RealismResult:
    well_lit_frames: int
    well_lit_found: int
    dark_frames: int
    dark_found: int
    ssd_frames: int = 0  # lit candidate frames the second detector ran on (0: not run)
    ssd_found: int = 0
    sun_depth_frames: int = 0
    sun_depth_valid: float = float("nan")  # median share of valid depth in the person box
    shade_depth_frames: int = 0
    shade_depth_valid: float = float("nan")
    unlit_dark_share: dict = field(default_factory=dict)  # unlit drift instance -> share of frames below 1 lux
    scenario1_low_share: float = float("nan")  # Scenario I frames below normalized lux 0.2

    @property
    def well_lit_rate(self) -> float:
        return self.well_lit_found / self.well_lit_frames if self.well_lit_frames else float("nan")

    @property
    def dark_rate(self) -> float:
        return self.dark_found / self.dark_frames if self.dark_frames else float("nan")

    @property
    def ssd_rate(self) -> float:
        return self.ssd_found / self.ssd_frames if self.ssd_frames else float("nan")

    def as_dict(self) -> dict:
        out = asdict(self)
        out |= {"well_lit_rate": self.well_lit_rate, "dark_rate": self.dark_rate, "ssd_rate": self.ssd_rate}
        return out


def labelled_frames(root: Path) -> pd.DataFrame:
    """Every frame of the index with its ``truth.csv`` row (distance, light on the person, ...)."""
    df = build_index(root)
    parts = []
    for (s, i), rows in df.groupby(["scenario", "instance"]):
        truth = pd.read_csv(Path(rows["color_path"].iloc[0]).parent.parent / TRUTH_FILE)
        parts.append(rows.merge(truth, on="frame"))
    return pd.concat(parts, ignore_index=True)


def candidate_frames(root: Path, frames: pd.DataFrame | None = None) -> pd.DataFrame:
    """Frames with a whole, unoccluded person tall enough for the detector, with the light on them."""
    df = labelled_frames(root) if frames is None else frames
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


def depth_valid_in_box(row) -> float:
    """Share of the labelled box's pixels with a depth reading."""
    depth = read_depth(row.depth_path)
    x, y, w, h = int(row.box_x), int(row.box_y), int(row.box_w), int(row.box_h)
    patch = depth[y : y + h, x : x + w]
    return float((patch > 0).mean()) if patch.size else float("nan")


def darkness(root: Path, frames: pd.DataFrame) -> tuple[dict, float]:
    """Per unlit drift (Scenario I, ``meta.json`` without bulbs) the share of frames whose lux
    reading is below 1 lux, and Scenario I's share of frames below normalized lux 0.2."""
    layout = Layout()
    s1 = frames[frames.scenario == 1]
    shares = {}
    for inst, rows in s1.groupby("instance"):
        meta = json.loads((layout.instance_dir(Path(root), 1, int(inst)) / layout.meta_file).read_text(encoding="utf-8"))
        if meta.get("bulbs") is False:
            shares[int(inst)] = float((rows.lux < DARK_DRIFT_LUX).mean())
    low = float((s1.lux_norm < LOW_LUX_NORM).mean()) if len(s1) else float("nan")
    return shares, low


def realism(root: Path, every: int = 1, ssd=None) -> RealismResult:
    """Every check on a dataset root; detectors run on every ``every``-th candidate frame.

    ``ssd``: an object with ``detect(image) -> (boxes (N, 4) x, y, w, h, scores (N,))`` such as
    ``peac.baselines.ssdlite.SSDLiteMethod()``; None leaves that check out."""
    root = Path(root)
    frames = labelled_frames(root)
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    counts = {"lit": [0, 0], "dark": [0, 0], "ssd": [0, 0]}
    for row in candidate_frames(root, frames).iloc[::every].itertuples():
        kind = "lit" if row.person_lux >= WELL_LIT_LUX else "dark" if row.person_lux < DARK_LUX else None
        if kind is None:
            continue
        truth = (row.box_x, row.box_y, row.box_w, row.box_h)
        color = read_color(row.color_path)
        found = any(box_iou([truth], d)[0] >= 0.3 for d in detect(color, truth, row.scale, hog))
        counts[kind][0] += 1
        counts[kind][1] += int(found)
        if kind == "lit" and ssd is not None:
            boxes, scores = ssd.detect(color)
            hits = [b for b, sc in zip(np.asarray(boxes).reshape(-1, 4), np.asarray(scores)) if sc >= SSD_CONFIDENCE]
            counts["ssd"][0] += 1
            counts["ssd"][1] += int(any(box_iou([truth], tuple(b))[0] >= 0.3 for b in hits))
    boxed = frames[frames.has_box & (frames.distance_m >= DEPTH_MIN_M)]
    sun = boxed[boxed.person_lux > SUN_LUX]
    shade = boxed[(boxed.person_lux < SHADE_LUX) & (boxed.distance_m <= SHADE_MAX_M)]
    sun_valid = [depth_valid_in_box(r) for r in sun.itertuples()]
    shade_valid = [depth_valid_in_box(r) for r in shade.itertuples()]
    shares, low = darkness(root, frames)
    return RealismResult(
        counts["lit"][0], counts["lit"][1], counts["dark"][0], counts["dark"][1], counts["ssd"][0], counts["ssd"][1],
        len(sun_valid), float(np.median(sun_valid)) if sun_valid else float("nan"),
        len(shade_valid), float(np.median(shade_valid)) if shade_valid else float("nan"),
        shares, low,
    )
