"""Proposal rows grouped by the frame they belong to, and the frames read one at a time.

Methods that read images (mCNN's crops, the frame detectors' whole frames) get the
proposal rows of a ``FeatureSet`` (its ``keys``: scenario, instance, frame, x, y, w, h)
and the frame index of the root (``peac.index``). ``frames_of`` groups the rows so each
frame is read once; ``iter_frames`` yields each frame's rows with its color image.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterator

import numpy as np
import pandas as pd

from peac.errors import PeacError
from peac.index import read_color
from peac.keys import FRAME_KEYS
from peac.progress import track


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


def iter_frames(keys: pd.DataFrame, index: pd.DataFrame, progress: bool = True, desc: str = "frames", root=None) -> Iterator[tuple[FrameRows, np.ndarray]]:
    """Each frame's rows and its color image (BGR), one frame at a time."""
    for fr in track(frames_of(keys, index, root), desc, enabled=progress, unit="frames"):
        yield fr, read_color(fr.color_path)
