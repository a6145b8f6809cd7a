"""Index a dataset root: one row per frame, with paths, lux and the labelled box.

``build_index`` scans a root laid out as ``configs/layout.toml`` describes;
``load_index`` does the same but keeps the result as parquet in a cache folder and
reuses it while the root's files are unchanged. Images are read lazily, one frame
at a time, by ``read_color`` and ``read_depth``.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from peac.atomic import atomic_path
from peac.errors import PeacError
from peac.layout import Layout
from peac.lux import normalize_lux
from peac.png_decode import read_frame
from peac.validate import PNG_SIGNATURE, ImageProblem, camera_size_problem, not_a_file_problem, png_info_bytes

INDEX_COLUMNS = [
    "scenario", "instance", "frame", "timestamp_s", "color_path", "depth_path",
    "lux", "lux_norm", "has_box", "box_x", "box_y", "box_w", "box_h",
]
INDEX_VERSION = "1"


def read_lux_table(path: Path, layout: Layout) -> pd.DataFrame:
    """``lux.csv`` -> frame, timestamp_s, lux (raw). Raises PeacError naming the file.

    An instance recorded without a lux sensor leaves every lux cell empty: its lux is NaN
    (``has_lux``), never 0, which would be darkness. Some cells empty is an error.
    """
    df = _read_csv(path)
    cols = {layout.lux_frame_column: "frame", layout.lux_time_column: "timestamp_s", layout.lux_column: "lux"}
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise PeacError(f"missing column(s) {', '.join(missing)}", path=path)
    df = df[list(cols)].rename(columns=cols)
    for col in ("frame", "timestamp_s", "lux"):
        values = pd.to_numeric(df[col], errors="coerce")
        if col == "lux" and df[col].isna().all():  # recorded without lux
            df[col] = values.astype(np.float64)
            continue
        bad = values.isna() & df[col].notna() | df[col].isna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0]) + 2
            empty = " (a recording without lux leaves every lux cell empty)" if col == "lux" and df[col].isna().any() else ""
            raise PeacError(f"line {row}: {col} is missing or not a number{empty}", path=path)
        _require_finite(values, col, path)
        df[col] = values
    if (df["lux"] < 0).any():
        row = int(np.flatnonzero((df["lux"] < 0).to_numpy())[0]) + 2
        raise PeacError(f"line {row}: lux is negative", path=path)
    _require_whole(df["frame"], "frame", path)
    df["frame"] = df["frame"].astype(np.int64)
    if df["frame"].duplicated().any():
        dup = int(df.loc[df["frame"].duplicated(), "frame"].iloc[0])
        raise PeacError(f"frame {dup} appears twice", path=path)
    return df.sort_values("frame", kind="stable").reset_index(drop=True)


def has_lux(lux: pd.DataFrame) -> bool:
    """Whether a lux table (``read_lux_table``) holds readings: False for an instance recorded without lux."""
    return bool(len(lux)) and not lux["lux"].isna().all()


def read_boxes_table(path: Path, layout: Layout) -> pd.DataFrame:
    """``boxes.csv`` -> frame, x, y, w, h in pixels (converted from x1,y1,x2,y2 if so configured)."""
    df = _read_csv(path)
    cols = [layout.boxes_frame_column, *layout.box_columns]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise PeacError(f"missing column(s) {', '.join(missing)}", path=path)
    df = df[cols].copy()
    for col in cols:
        values = pd.to_numeric(df[col], errors="coerce")
        if values.isna().any():
            row = int(np.flatnonzero(values.isna().to_numpy())[0]) + 2
            raise PeacError(f"line {row}: {col} is missing or not a number", path=path)
        _require_finite(values, col, path)
        df[col] = values
    _require_whole(df[layout.boxes_frame_column], layout.boxes_frame_column, path)
    a, b, c, d = (df[col].to_numpy(np.float64) for col in layout.box_columns)
    if layout.box_format == "xyxy":
        c, d = c - a, d - b
    out = pd.DataFrame({"frame": df[layout.boxes_frame_column].astype(np.int64), "x": a, "y": b, "w": c, "h": d})
    if out["frame"].duplicated().any():
        dup = int(out.loc[out["frame"].duplicated(), "frame"].iloc[0])
        raise PeacError(f"frame {dup} has more than one box (one person per frame)", path=path)
    return out.sort_values("frame", kind="stable").reset_index(drop=True)


def instance_index(root: Path, scenario: int, instance: int, layout: Layout) -> pd.DataFrame:
    """The index rows of one instance (strict: a broken lux or box file raises)."""
    inst_dir = layout.instance_dir(root, scenario, instance)
    lux_path, box_path = inst_dir / layout.lux_file, inst_dir / layout.boxes_file
    if not lux_path.is_file():
        raise PeacError("missing lux file", path=lux_path)
    if not box_path.is_file():
        raise PeacError("missing box file", path=box_path)
    lux = read_lux_table(lux_path, layout)
    boxes = read_boxes_table(box_path, layout).rename(
        columns={"x": "box_x", "y": "box_y", "w": "box_w", "h": "box_h"}
    )
    df = lux.merge(boxes, on="frame", how="left")
    df.insert(0, "instance", instance)
    df.insert(0, "scenario", scenario)
    df["color_path"] = [str(layout.color_path(inst_dir, f)) for f in df["frame"]]
    df["depth_path"] = [str(layout.depth_path(inst_dir, f)) for f in df["frame"]]
    df["lux_norm"] = normalize_lux(df["lux"].to_numpy(), layout)
    df["has_box"] = df["box_w"].notna()
    return df[INDEX_COLUMNS]


def build_index(root: str | Path, layout: Layout | None = None) -> pd.DataFrame:
    """Scan ``root``: one row per frame of every instance, sorted by (scenario, instance, frame)."""
    root = Path(root)
    layout = layout or Layout.load()
    if not root.is_dir():
        raise PeacError("dataset root is not a folder", path=root)
    parts = [
        instance_index(root, s, i, layout)
        for s in layout.scenarios(root)
        for i in layout.instances(root, s)
    ]
    if not parts:
        raise PeacError("no scenario or instance folders found (see configs/layout.toml)", path=root)
    df = pd.concat(parts, ignore_index=True)
    df = df.astype({"scenario": np.int64, "instance": np.int64, "frame": np.int64})
    return df


def root_fingerprint(root: str | Path, layout: Layout) -> str:
    """A hash of what the index depends on: the layout and each instance's tables and image folders."""
    root = Path(root).resolve()
    h = hashlib.sha256()
    h.update(INDEX_VERSION.encode())
    h.update(repr(sorted(vars(layout).items())).encode())
    h.update(str(root).encode())
    for s in layout.scenarios(root):
        for i in layout.instances(root, s):
            inst = layout.instance_dir(root, s, i)
            for name in (layout.lux_file, layout.boxes_file):
                h.update(_stat_key(inst / name))
            for pattern in (layout.color_pattern, layout.depth_pattern):
                sub = pattern.rpartition("/")[0]
                h.update(_stat_key(inst / sub if sub else inst))
    return h.hexdigest()[:16]


def load_index(root: str | Path, layout: Layout | None = None, cache_dir: str | Path | None = None) -> pd.DataFrame:
    """``build_index``, cached as ``CACHE/index/<fingerprint>.parquet`` when ``cache_dir`` is given."""
    layout = layout or Layout.load()
    if cache_dir is None:
        return build_index(root, layout)
    target = Path(cache_dir) / "index" / f"{root_fingerprint(root, layout)}.parquet"
    if target.is_file():
        try:
            return pd.read_parquet(target)
        except Exception:  # a damaged cache file is rebuilt, never trusted
            pass
    df = build_index(root, layout)
    with atomic_path(target) as tmp:
        df.to_parquet(tmp, index=False)
    return df


def read_color(path: str | Path, camera=None) -> np.ndarray:
    """A color frame as HxWx3 uint8 BGR (OpenCV order), pixels in the order the sensor wrote them.

    ``camera`` (dataset.toml's): the size the image must have, checked before decoding.
    """
    # an EXIF orientation tag is not applied: frames are sensor data, not photographs
    # (and looking for one costs a tenth of the decode)
    return _decode(path, cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION, "color", camera)


def read_depth(path: str | Path, camera=None) -> np.ndarray:
    """A depth frame as HxW uint16 in the dataset's depth unit (millimetres); 0 = no reading."""
    img = _decode(path, cv2.IMREAD_UNCHANGED, "depth", camera)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise PeacError(f"depth image must be single-channel 16-bit, found {img.dtype} with shape {img.shape}", path=path)
    return img


def _decode(path: str | Path, flags: int, what: str, camera) -> np.ndarray:
    """Decode an image file, refusing first what would make the decoder fail or allocate
    without bound: a PNG's header is compared with the camera's size and every chunk's
    CRC is verified (``peac.validate``), so a damaged file is one PeacError rather than a
    libpng message, and a header claiming 60000 x 60000 costs nothing."""
    problem = not_a_file_problem(Path(path))
    if problem:
        raise PeacError(problem, path=path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise PeacError(f"cannot read {what} image ({exc.strerror or exc})", path=path) from None
    if data.startswith(PNG_SIGNATURE) or str(path).lower().endswith(".png"):
        try:
            info = png_info_bytes(data, full=False)
            wrong_size = camera_size_problem(info.width, info.height, camera)
            if wrong_size is not None:
                raise PeacError(wrong_size, path=path)
            png_info_bytes(data, full=True, inflate=False)
        except ImageProblem as exc:
            raise PeacError(str(exc), path=path) from None
        img = read_frame(data, what)  # OpenCV's pixels in two thirds of its time; None: OpenCV decodes
        if img is not None:
            return img
    try:
        img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    except cv2.error:  # e.g. a JPEG whose header claims more pixels than OpenCV allows
        img = None
    if img is None:
        raise PeacError(f"cannot read {what} image (truncated or not an image)", path=path)
    wrong_size = camera_size_problem(img.shape[1], img.shape[0], camera)
    if wrong_size is not None:
        raise PeacError(wrong_size, path=path)
    return img


def _require_finite(values: pd.Series, col: str, path: Path) -> None:
    bad = ~np.isfinite(values.to_numpy(np.float64))
    if bad.any():
        raise PeacError(f"line {int(np.flatnonzero(bad)[0]) + 2}: {col} is not a finite number", path=path)


def _require_whole(values: pd.Series, col: str, path: Path) -> None:
    """Frame numbers are integers: 1.7 must not quietly become frame 1."""
    v = values.to_numpy(np.float64)
    bad = (v % 1 != 0) | (np.abs(v) > 2**53)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise PeacError(f"line {k + 2}: {col} {v[k]:g} is not a whole number", path=path)


def _read_csv(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(path, dtype=str, skipinitialspace=True, keep_default_na=True)
    except FileNotFoundError:
        raise PeacError("file not found", path=path) from None
    except pd.errors.EmptyDataError:
        raise PeacError("file is empty (no header row)", path=path) from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise PeacError(f"not a readable CSV ({str(exc).splitlines()[0]})", path=path) from None


def _stat_key(path: Path) -> bytes:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return f"{path}:missing".encode()
    return f"{path}:{st.st_size}:{st.st_mtime_ns}".encode()
