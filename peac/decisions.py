"""Per-frame decisions from scored proposals, and instance folds: the two steps that the
report's metrics, ``peac sweep`` and a method's own cross-validation (ROPA+) share, kept
below the methods so that a method can cross-validate itself without importing the layers
that run it."""

from __future__ import annotations

import numpy as np
import pandas as pd

from peac.keys import FRAME_KEYS


def frame_decisions(rows: pd.DataFrame, iou_threshold: float = 0.5) -> pd.DataFrame:
    """One row per frame: the best-scoring proposal and whether the frame is right.

    The decision is "person at the best-scoring proposal" when that score is > 0, else
    "no person". Ties go to the lowest proposal number. ``hit`` marks a labelled person
    found (IoU >= ``iou_threshold``); ``correct`` is ``hit`` on labelled frames and
    "no person" on unlabelled ones.
    """
    need = FRAME_KEYS + ["proposal", "timestamp_s", "lux_norm", "has_person", "iou", "score"]
    missing = [c for c in need if c not in rows.columns]
    if missing:
        raise ValueError(f"scored rows lack column(s) {', '.join(missing)}")
    order = rows.sort_values(FRAME_KEYS + ["score", "proposal"], ascending=[True, True, True, False, True], kind="stable")
    best = order.drop_duplicates(FRAME_KEYS, keep="first")
    out = best[FRAME_KEYS + ["timestamp_s", "lux_norm", "has_person"]].copy()
    out["has_person"] = out["has_person"].astype(bool)
    out["best_proposal"] = best["proposal"].to_numpy()
    out["best_score"] = best["score"].to_numpy(dtype=np.float64)
    out["best_iou"] = best["iou"].to_numpy(dtype=np.float64)
    decided = out["best_score"].to_numpy() > 0
    out["decision_person"] = decided
    hit = out["has_person"].to_numpy() & decided & (out["best_iou"].to_numpy() >= iou_threshold)
    out["hit"] = hit
    out["correct"] = np.where(out["has_person"].to_numpy(), hit, ~decided)
    return out.reset_index(drop=True)


def assign_folds(instances: list[tuple[int, int]], folds: int) -> list[list[tuple[int, int]]]:
    """Round-robin over the sorted instances; at most one fold per instance."""
    instances = sorted(instances)
    k = min(folds, len(instances))
    return [instances[f::k] for f in range(k)]
