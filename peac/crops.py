"""Color and depth crops of proposal rows, read from the dataset root one frame at a time.

Methods that learn from pixels (mCNN) or run on whole frames (YOLO, HOG-SVM) get the
proposal rows of a ``FeatureSet`` (its ``keys``: scenario, instance, frame, x, y, w, h)
and the frame index of the root (``peac.index``). Each frame is read once; its
proposals are cut out, clipped to the image and resized to a fixed size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import cv2
import numpy as np
import pandas as pd

from peac.errors import PeacError
from peac.index import read_color, read_depth
from peac.progress import track

FRAME_KEYS = ["scenario", "instance", "frame"]


@dataclass
class FrameRows:
    """The proposal rows of one frame: their positions in the row table and the frame's files."""

    key: tuple[int, int, int]
    rows: np.ndarray          # positions into the keys table
    boxes: np.ndarray         # (k, 4) x, y, w, h in pixels
    color_path: str
    depth_path: str


def frames_of(keys: pd.DataFrame, index: pd.DataFrame | None, root=None) -> list[FrameRows]:
    """Group proposal rows by frame and attach each frame's color and depth paths."""
    if index is None:
        raise PeacError("this method reads images: it needs the dataset root and its frame index", path=root)
    missing = [c for c in (*FRAME_KEYS, "x", "y", "w", "h") if c not in keys.columns]
    if missing:
        raise PeacError(f"proposal rows lack column(s) {', '.join(missing)}", path=root)
    k = keys[FRAME_KEYS].astype(np.int64).reset_index(drop=True)
    k["_row"] = np.arange(len(k))
    paths = index[[*FRAME_KEYS, "color_path", "depth_path"]].astype({c: np.int64 for c in FRAME_KEYS})
    merged = k.merge(paths, on=FRAME_KEYS, how="left", sort=False)
    absent = merged["color_path"].isna()
    if absent.any():
        s, i, f = merged.loc[absent, FRAME_KEYS].iloc[0]
        raise PeacError(f"scenario {s} instance {i} frame {f} is not in the dataset index ({int(absent.sum())} rows)", path=root)
    boxes = keys[["x", "y", "w", "h"]].to_numpy(np.float64)
    out = []
    for key, grp in merged.groupby(FRAME_KEYS, sort=True):
        rows = grp["_row"].to_numpy()
        out.append(FrameRows(tuple(int(v) for v in key), rows, boxes[rows], grp["color_path"].iloc[0], grp["depth_path"].iloc[0]))
    return out


def cut(image: np.ndarray, box: np.ndarray, size: tuple[int, int], interpolation: int) -> np.ndarray:
    """The box (x, y, w, h) of ``image``, clipped to it, resized to ``size`` = (width, height)."""
    h, w = image.shape[:2]
    x0 = int(np.clip(np.floor(box[0]), 0, w - 1))
    y0 = int(np.clip(np.floor(box[1]), 0, h - 1))
    x1 = int(np.clip(np.ceil(box[0] + box[2]), x0 + 1, w))
    y1 = int(np.clip(np.ceil(box[1] + box[3]), y0 + 1, h))
    return cv2.resize(image[y0:y1, x0:x1], size, interpolation=interpolation)


def read_crops(
    keys: pd.DataFrame,
    index: pd.DataFrame,
    size: tuple[int, int] = (32, 64),
    color: bool = True,
    depth: bool = True,
    rows: np.ndarray | None = None,
    progress: bool = True,
    root=None,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Crops of the proposal rows (all, or the positions ``rows``), in row order.

    Returns ``color`` (n, h, w, 3) uint8 BGR and ``depth`` (n, h, w) uint16 millimetres
    (0 = no reading; resized with nearest neighbour so holes are not smeared into
    fake depths), either None when not asked for.
    """
    sub = keys if rows is None else keys.iloc[np.asarray(rows)]
    n = len(sub)
    w, h = size
    col = np.zeros((n, h, w, 3), np.uint8) if color else None
    dep = np.zeros((n, h, w), np.uint16) if depth else None
    for fr in track(frames_of(sub, index, root), "reading crops", enabled=progress, unit="frames"):
        if color:
            img = read_color(fr.color_path)
            for r, box in zip(fr.rows, fr.boxes):
                col[r] = cut(img, box, size, cv2.INTER_AREA)
        if depth:
            img = read_depth(fr.depth_path)
            for r, box in zip(fr.rows, fr.boxes):
                dep[r] = cut(img, box, size, cv2.INTER_NEAREST)
    return col, dep


def iter_frames(keys: pd.DataFrame, index: pd.DataFrame, progress: bool = True, desc: str = "frames", root=None) -> Iterator[tuple[FrameRows, np.ndarray]]:
    """Each frame's rows and its color image (BGR), one frame at a time."""
    for fr in track(frames_of(keys, index, root), desc, enabled=progress, unit="frames"):
        yield fr, read_color(fr.color_path)
