"""The frames methods read, and proposal rows grouped by the frame they belong to.

Methods that read images (mCNN's crops, the frame detectors' whole frames) get the
proposal rows of a ``FeatureSet`` (its ``keys``: scenario, instance, frame, x, y, w, h)
and a ``FrameReader``, which hands out a frame's color and depth images by its key. A
dataset root on disk is one reader (``FileFrames``, over the root's frame index,
``peac.index``); frames already in memory are another (``ArrayFrames``: the closed loop's
rendered frame, which no file needs to hold). ``frames_of`` groups the rows so each frame
is read once; ``iter_frames`` yields each frame's rows with its color image.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import pandas as pd

from peac.dataset import read_dataset_info
from peac.errors import PeacError
from peac.index import read_color, read_depth
from peac.keys import FRAME_KEYS
from peac.progress import track

FrameKey = tuple[int, int, int]  # (scenario, instance, frame)


class FrameReader:
    """The images of some frames, by (scenario, instance, frame): color as HxWx3 uint8 BGR,
    depth as HxW uint16 in the camera's ``depth_unit_m`` (0 = no reading), exactly the pixels
    ``peac.index.read_color`` / ``read_depth`` give for the dataset's files."""

    #: where the frames come from, for error messages (a dataset root, or None)
    where: Path | None = None

    def __contains__(self, key: FrameKey) -> bool:
        raise NotImplementedError

    def color(self, key: FrameKey) -> np.ndarray:
        raise NotImplementedError

    def depth(self, key: FrameKey) -> np.ndarray:
        raise NotImplementedError

    @property
    def depth_unit_m(self) -> float:
        """Metres per depth count."""
        raise NotImplementedError


class FileFrames(FrameReader):
    """The frames of a dataset root, read from its files one at a time (``index``: the root's
    frame index, ``peac.index.load_index``; its color_path, depth_path per frame)."""

    def __init__(self, root: str | Path, index: pd.DataFrame):
        self.where, self.index = Path(root), index
        k = index[FRAME_KEYS].to_numpy(np.int64)
        self._paths = dict(zip(map(tuple, k.tolist()), zip(index["color_path"], index["depth_path"])))
        self._unit: float | None = None

    def __contains__(self, key: FrameKey) -> bool:
        return tuple(key) in self._paths

    def color(self, key: FrameKey) -> np.ndarray:
        return read_color(self._paths[tuple(key)][0])

    def depth(self, key: FrameKey) -> np.ndarray:
        return read_depth(self._paths[tuple(key)][1])

    @property
    def depth_unit_m(self) -> float:
        if self._unit is None:
            self._unit = float(read_dataset_info(self.where).camera.depth_unit_m)
        return self._unit


class ArrayFrames(FrameReader):
    """Frames held in memory: ``{key: (color, depth)}``. Each read is a fresh copy, as a file's
    would be, so a method that works on its image in place cannot change what the next sees."""

    def __init__(self, frames: dict[FrameKey, tuple[np.ndarray, np.ndarray]], depth_unit_m: float):
        self._frames = {tuple(int(v) for v in k): cd for k, cd in frames.items()}
        self._unit = float(depth_unit_m)

    def __contains__(self, key: FrameKey) -> bool:
        return tuple(key) in self._frames

    def color(self, key: FrameKey) -> np.ndarray:
        return self._frames[tuple(key)][0].copy()

    def depth(self, key: FrameKey) -> np.ndarray:
        return self._frames[tuple(key)][1].copy()

    @property
    def depth_unit_m(self) -> float:
        return self._unit


@dataclass
class FrameRows:
    """The proposal rows of one frame: its key, their positions in the row table, their boxes."""

    key: FrameKey
    rows: np.ndarray          # positions into the keys table
    boxes: np.ndarray         # (k, 4) x, y, w, h in pixels


def frames_of(keys: pd.DataFrame, frames: FrameReader | None) -> list[FrameRows]:
    """Group proposal rows by frame, in key order; every frame must be one ``frames`` holds."""
    if frames is None:
        raise PeacError("this method reads images: it needs the frames (a dataset root and its frame index)")
    missing = [c for c in (*FRAME_KEYS, "x", "y", "w", "h") if c not in keys.columns]
    if missing:
        raise PeacError(f"proposal rows lack column(s) {', '.join(missing)}", path=frames.where)
    k = keys[FRAME_KEYS].to_numpy(np.int64)
    boxes = keys[["x", "y", "w", "h"]].to_numpy(np.float64)
    if not len(k):
        return []
    order = np.lexsort(k.T[::-1])  # by scenario, instance, frame; rows of a frame in table order
    sorted_keys = k[order]
    starts = np.flatnonzero(np.r_[True, np.any(sorted_keys[1:] != sorted_keys[:-1], axis=1)])
    groups = np.split(order, starts[1:])
    out = [FrameRows(tuple(int(v) for v in sorted_keys[s]), rows, boxes[rows]) for s, rows in zip(starts, groups)]
    absent = [fr for fr in out if fr.key not in frames]
    if absent:
        s, i, f = absent[0].key
        n = sum(len(fr.rows) for fr in absent)
        raise PeacError(f"scenario {s} instance {i} frame {f} is not in the dataset index ({n} rows)", path=frames.where)
    return out


def iter_frames(keys: pd.DataFrame, frames: FrameReader | None, progress: bool = True,
                desc: str = "frames") -> Iterator[tuple[FrameRows, np.ndarray]]:
    """Each frame's rows and its color image (BGR), one frame at a time."""
    for fr in track(frames_of(keys, frames), desc, enabled=progress, unit="frames"):
        yield fr, frames.color(fr.key)
