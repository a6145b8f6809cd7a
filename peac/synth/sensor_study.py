"""What limits each sensor, per bin of light on the person: measured from a dataset root's files.

``python -m peac.synth.sensor_study ROOT [CACHE_DIR] [--every N]`` prints a Markdown table per lux bin
(the illuminance on the person, ``truth.csv``) over labelled frames with a whole, mostly
visible person:

- color (8-bit grey, the luminance of the BGR image): the person box's median grey level
  (exposure), its share of clipped pixels, the image noise (Immerkaer's single-image
  estimate, grey levels), the person's contrast against a ring round the box in units of
  that noise (CNR), and the person's own texture (the box's standard deviation with the
  noise taken out, in noise units);
- depth: the share of valid readings in the box and in the ring, the depth noise in the box
  (robust spread of the residual to a 3x3 median, mm), the disparity quantisation step at the
  person's distance (mm) and the person's depth contrast against the ring in noise units.

With a feature cache (``CACHE_DIR``: the folder holding ``scenarioK/instance_NN.parquet``)
it adds per bin each descriptor's separability: the AUC of a nearest-class-mean score
(person proposals against the others) fitted on one half of the instances, scored on the
other, and the reverse.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from peac.features import MODALITY_NAMES
from peac.index import read_color, read_depth
from peac.synth.camera import NATIVE_FX
from peac.synth.depth_sensor import DepthSensor
from peac.synth.realism import labelled_frames

LUX_BINS = (0.0, 1.0, 10.0, 100.0, 1000.0, 10000.0, 30000.0, np.inf)
_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def noise_sigma(grey: np.ndarray) -> float:
    """Immerkaer (1996): the noise standard deviation of an image from its response to a
    Laplacian-difference mask, which cancels smooth structure."""
    h, w = grey.shape
    r = cv2.filter2D(grey.astype(np.float32), -1, _IMMERKAER, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    return float(np.sqrt(np.pi / 2) * np.abs(r).sum() / (6.0 * (w - 2) * (h - 2)))


def _ring(shape, box, grow: float = 0.25):
    h, w = shape
    x, y, bw, bh = box
    mx, my = int(round(grow * bw)) + 2, int(round(grow * bh)) + 2
    mask = np.zeros((h, w), bool)
    mask[max(0, y - my) : min(h, y + bh + my), max(0, x - mx) : min(w, x + bw + mx)] = True
    mask[y : y + bh, x : x + bw] = False
    return mask


def frame_stats(row, fx_scale: float) -> dict:
    color = read_color(row.color_path)
    depth = read_depth(row.depth_path).astype(np.float32)
    grey = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY).astype(np.float32)
    box = (int(row.box_x), int(row.box_y), int(row.box_w), int(row.box_h))
    x, y, bw, bh = box
    inner = np.zeros(grey.shape, bool)
    inner[y : y + bh, x : x + bw] = True
    ring = _ring(grey.shape, box)
    sigma = max(noise_sigma(grey), 0.3)  # 8-bit rounding alone leaves 0.29 grey levels
    g_box, g_ring = grey[inner], grey[ring]
    texture = np.sqrt(max(float(g_box.var()) - sigma**2, 0.0)) / sigma
    z_box, z_ring = depth[inner], depth[ring]
    valid_box, valid_ring = z_box > 0, z_ring > 0
    med = cv2.medianBlur(depth, 3)
    resid = (depth - med)[inner & (depth > 0) & (med > 0)]
    z_noise = float(1.4826 * np.median(np.abs(resid - np.median(resid)))) if resid.size > 20 else np.nan
    z_person = float(np.median(z_box[valid_box])) if valid_box.sum() > 20 else np.nan
    z_bg = float(np.median(z_ring[valid_ring])) if valid_ring.sum() > 20 else np.nan
    sensor = DepthSensor()
    step = (row.distance_m * 1000.0) ** 2 / (NATIVE_FX * sensor.baseline_m * 1000.0 * sensor.subpixel)
    return {
        "grey_box": float(np.median(g_box)),
        "clipped": float((color[inner].max(axis=1) >= 254).mean()),
        "noise": sigma,
        "cnr": abs(float(g_box.mean()) - float(g_ring.mean())) / sigma if g_ring.size else np.nan,
        "texture": texture,
        "valid_box": float(valid_box.mean()),
        "valid_ring": float(valid_ring.mean()) if z_ring.size else np.nan,
        "z_noise_mm": z_noise,
        "z_step_mm": step,
        "z_cnr": abs(z_bg - z_person) / max(z_noise, step / np.sqrt(12)) if np.isfinite(z_bg) and np.isfinite(z_person) else np.nan,
    }


def image_table(root: Path, every: int = 1) -> pd.DataFrame:
    frames = labelled_frames(root)
    img = read_color(frames.color_path.iloc[0])
    min_h = max(20, img.shape[0] // 6)
    sel = frames[frames.has_box & (frames.visible_fraction >= 0.8) & (frames.box_h >= min_h)].iloc[::every]
    rows = [frame_stats(r, img.shape[1] / 640.0) | {"person_lux": r.person_lux} for r in sel.itertuples()]
    df = pd.DataFrame(rows)
    df["bin"] = pd.cut(df.person_lux, LUX_BINS, right=False, labels=_labels())
    return df


def _labels() -> list[str]:
    def fmt(v):
        return "inf" if not np.isfinite(v) else f"{v:g}"

    return [f"{fmt(a)}-{fmt(b)}" for a, b in zip(LUX_BINS[:-1], LUX_BINS[1:])]


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    g = df.groupby("bin", observed=True)
    out = g.median(numeric_only=True).drop(columns=["person_lux"])
    out.insert(0, "frames", g.size())
    return out


def _auc(score: np.ndarray, y: np.ndarray) -> float:
    pos, neg = score[y], score[~y]
    if not len(pos) or not len(neg):
        return np.nan
    ranks = pd.Series(np.concatenate([pos, neg])).rank().to_numpy()
    return float((ranks[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def _column(path: Path, name: str, stride: int) -> np.ndarray:
    table = pq.read_table(path, columns=[name])
    col = table.column(name).combine_chunks()
    values = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), -1)
    return values[::stride].astype(np.float32)


def descriptor_table(cache: Path, person_lux: pd.DataFrame, stride: int = 2) -> pd.DataFrame:
    """Per lux bin and descriptor: the two-fold (by instance) AUC of a nearest-class-mean score,
    person proposals (label 1) against the others, on every ``stride``-th proposal row."""
    paths = sorted(Path(cache).glob("scenario*/instance_*.parquet"))
    keys = pd.concat([pq.read_table(p, columns=["scenario", "instance", "frame", "label"]).to_pandas().iloc[::stride] for p in paths],
                     ignore_index=True)
    keys = keys.merge(person_lux, on=["scenario", "instance", "frame"], how="left")
    bins = pd.cut(keys.person_lux, LUX_BINS, right=False, labels=_labels())
    fold = ((keys.scenario * 100 + keys.instance) % 2).to_numpy()
    y = keys.label.to_numpy() > 0
    groups = pd.Series(np.arange(len(keys))).groupby(bins.to_numpy(), observed=True).indices
    rows = []
    for name in MODALITY_NAMES:
        x = np.concatenate([_column(p, name, stride) for p in paths])
        score = np.zeros(len(x))
        for f in (0, 1):
            train, test = fold != f, fold == f
            direction = x[train & y].mean(0) - x[train & ~y].mean(0)
            score[test] = x[test] @ direction
        for b, idx in groups.items():
            rows.append({"bin": b, "descriptor": name, "auc": _auc(score[idx], y[idx])})
        del x
    out = pd.DataFrame(rows).pivot(index="bin", columns="descriptor", values="auc")[list(MODALITY_NAMES)]
    out.insert(0, "rows", pd.Series({b: len(i) for b, i in groups.items()}))
    return out.reindex([b for b in _labels() if b in out.index])


def markdown(df: pd.DataFrame) -> str:
    cols = [df.index.name or "", *map(str, df.columns)]
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for idx, row in df.iterrows():
        cells = [f"{v:.3g}" if isinstance(v, (float, np.floating)) else str(v) for v in row]
        lines.append("| " + " | ".join([str(idx), *cells]) + " |")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    every = 1
    if "--every" in argv:
        i = argv.index("--every")
        every, argv = int(argv[i + 1]), argv[:i] + argv[i + 2 :]
    if not argv:
        print("usage: python -m peac.synth.sensor_study ROOT [CACHE_DIR] [--every N]", file=sys.stderr)
        return 2
    root = Path(argv[0])
    df = image_table(root, every)
    print(markdown(summarize(df)))
    if len(argv) > 1:
        frames = labelled_frames(root)[["scenario", "instance", "frame", "person_lux"]]
        print()
        print(markdown(descriptor_table(Path(argv[1]), frames)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
