"""Proposal rows of a fake dataset root, as a ``FeatureSet``, for the method tests.

The rows match the frames of a root written by ``tests.fakedata`` (so crops and frames
can be read), with small modality blocks whose values depend on the label, so the
linear methods have something to learn.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.baselines.base import MethodData
from peac.baselines.matching import iou_matrix
from peac.cache import FeatureSet
from peac.context import proposal_context
from peac.features import MODALITIES
from peac.frames import FileFrames
from peac.index import build_index, read_color, read_depth


def fake_layout(widths: dict[str, int], other: int) -> list[tuple[str, str, int]]:
    """A cache layout of small blocks, one per modality of the descriptor table: ``widths[name]`` wide, else ``other``."""
    return [(name, sensor, widths.get(name, other)) for name, sensor in MODALITIES]


LAYOUT = fake_layout({"HOG": 6, "LBP": 5, "GIST": 4, "HOG-D": 5, "LBP-D": 4, "GIST-D": 3}, other=4)
PROPOSALS = 4


def rows_for_index(index: pd.DataFrame, seed: int = 0, proposals: int = PROPOSALS) -> pd.DataFrame:
    """``proposals`` boxes per frame: the first on the labelled person (jittered), the rest random."""
    rng = np.random.default_rng(seed)
    recs = []
    for _, fr in index.iterrows():
        first = len(recs)
        img_w, img_h = 64.0, 48.0
        person = np.array([fr.box_x, fr.box_y, fr.box_w, fr.box_h]) if fr.has_box else None
        for p in range(proposals):
            if p == 0 and person is not None:
                box = person + rng.normal(0, 0.5, 4)
            else:
                w, h = rng.uniform(8, 20), rng.uniform(16, 30)
                box = np.array([rng.uniform(0, img_w - w), rng.uniform(0, img_h - h), w, h])
            iou = float(iou_matrix(box, person)[0, 0]) if person is not None else 0.0
            recs.append({
                "scenario": int(fr.scenario), "instance": int(fr.instance), "frame": int(fr.frame),
                "proposal": p, "x": box[0], "y": box[1], "w": box[2], "h": box[3], "iou": iou,
                "label": int(iou >= 0.5), "has_person": bool(fr.has_box), "lux": float(fr.lux),
                "lux_norm": float(fr.lux_norm), "timestamp_s": float(fr.timestamp_s),
            })
        # the context columns as peac extract measures them on the frame's images
        boxes = np.array([[r[c] for c in ("x", "y", "w", "h")] for r in recs[first:]])
        context = proposal_context(read_color(fr.color_path), read_depth(fr.depth_path), boxes)
        for k, rec in enumerate(recs[first:]):
            rec.update({name: float(v[k]) for name, v in context.items()})
    return pd.DataFrame(recs)


def features_for(keys: pd.DataFrame, seed: int = 0, config_hash: str = "feedfacecafe", layout=LAYOUT, root=None) -> FeatureSet:
    rng = np.random.default_rng(1000 + seed)
    d = sum(w for _, _, w in layout)
    shift = np.random.default_rng(7).normal(0, 1.5, d)  # the same person direction for every split
    y = keys["label"].to_numpy(np.int64)
    X = (rng.normal(size=(len(keys), d)) + y[:, None] * shift).astype(np.float32)
    E = keys[["lux_norm"]].to_numpy(np.float64)
    meta = {"dataset_source": "recorded", "dataset_root": str(root) if root else ""}
    return FeatureSet(X=X, y=y, E=E, keys=keys.reset_index(drop=True), modalities=list(layout), config_hash=config_hash, meta=meta)


def method_data(root, seed: int = 0, scenarios=None, **kw) -> MethodData:
    """MethodData of every frame of ``root`` (or of ``scenarios``), with the root and its index."""
    index = build_index(root)
    sub = index if scenarios is None else index[index["scenario"].isin(scenarios)]
    keys = rows_for_index(sub, seed=seed)
    return MethodData(features_for(keys, seed=seed, root=root, **kw), frames=FileFrames(root, index))
