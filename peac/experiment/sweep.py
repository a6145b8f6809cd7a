"""``peac sweep``: Fig. 7, cross-validated accuracy over a grid of alpha, beta and feature_scale.

Folds are made of whole Scenario I training instances (never of frames, so a fold never
validates on frames next to ones it trained on): instance k of the sorted training
instances goes to fold k mod folds. Each grid point trains on the training frames of the
other folds and is scored by frame accuracy on the training frames of the held-out fold,
averaged per instance, then over instances. Only the training split of the training
scenario is read: no test instance, and nothing of Scenarios II or III, enters a choice.

OUT/ receives ``fig7_sweep.csv`` (one row per grid point), ``fig7_sweep_folds.csv`` (one
row per grid point and validation instance), ``sweep.json`` (the chosen point, which
``peac train --sweep`` gives to ``ROPA (CV)``) and ``figures/fig7_sweep.png``; when OUT is
a report folder, its ``report.md`` is rendered again with Fig. 7 in it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.atomic import write_json
from peac.baselines.registry import get_method
from peac.decisions import assign_folds
from peac.errors import PeacError
from peac.lux import context_missing, instances_without_lux
from peac.report import metrics
from peac.report.figures import draw_sweep
from peac.report.names import FIGURES_DIR, RESULTS_FILE, SWEEP_CSV, SWEEP_FOLDS_CSV, SWEEP_JSON
from peac.report.page import render_report
from peac.report.tables import write_csv
from peac.cache import cached_instances, resolve_cache_dir
from peac.experiment.data import MethodInputs, load_training_set
from peac.experiment.evaluation import ROW_COLUMNS
from peac.progress import progress_bar
from peac.experiment.protocol import Protocol, method_params
from peac.split import make_split


@dataclass
class SweepResult:
    out_dir: Path
    grid: pd.DataFrame
    best: dict[str, float]


SWEEP_FORMAT = 1
GRID_KEYS = ["alpha", "beta", "feature_scale"]


@dataclass(frozen=True)
class SweepSettings:
    method: str
    alphas: list[float]
    betas: list[float]
    feature_scales: list[float]
    folds: int


def sweep_settings(cfg: dict[str, Any], where: str = "experiment config") -> SweepSettings:
    s = cfg.get("sweep", {})
    try:
        method = str(s.get("method", "ROPA"))
        alphas = [float(a) for a in s.get("alphas", [0.01, 0.1, 1.0])]
        betas = [float(b) for b in s.get("betas", [0.01, 0.1, 1.0])]
        scales = [float(k) for k in s.get("feature_scales", [1.0])]
        folds = int(s.get("folds", 3))
    except (TypeError, ValueError) as exc:
        raise PeacError(f"bad value in [sweep] ({exc})", path=where) from None
    values = alphas + betas + scales
    if not alphas or not betas or not scales or min(values) <= 0 or not all(np.isfinite(values)):
        raise PeacError("[sweep] alphas, betas and feature_scales must be non-empty lists of positive numbers", path=where)
    if folds < 2:
        raise PeacError("[sweep] folds must be at least 2", path=where)
    return SweepSettings(method, sorted(set(alphas)), sorted(set(betas)), sorted(set(scales)), folds)


def sweep(
    cache: str | Path,
    out: str | Path,
    cfg: dict[str, Any],
    feature_config_path: str | Path | None = None,
    progress: bool = True,
) -> SweepResult:
    protocol = Protocol.from_config(cfg)
    settings = sweep_settings(cfg)
    name, alphas, betas, n_folds = settings.method, settings.alphas, settings.betas, settings.folds
    cache_dir = resolve_cache_dir(cache, feature_config_path)
    split = make_split(cached_instances(cache_dir), protocol, where=cache_dir)
    if len(split.train) < 2:
        raise PeacError(f"cross-validation by instance needs at least 2 training instances, the split has {len(split.train)}",
                        path=cache_dir)
    folds = assign_folds(list(split.train), n_folds)
    cls = get_method(name)
    base = method_params(cfg, name)
    # a method without the parameter is swept over alpha x beta alone
    scales = settings.feature_scales if "feature_scale" in cls.defaults else [float(base.get("feature_scale", 1.0))]
    features = load_training_set(cache_dir, split.train, protocol.train_frames)
    dark = instances_without_lux(features.keys)
    if dark and cls.needs_lux:
        raise PeacError(f"{context_missing(dark)} (training): the sweep cross-validates {name}, which needs lux",
                        path=cache_dir)
    inst_of_row = list(zip(features.keys["scenario"].to_numpy(), features.keys["instance"].to_numpy()))
    fold_of_row = np.empty(len(inst_of_row), dtype=np.int64)
    lookup = {inst: f for f, members in enumerate(folds) for inst in members}
    fold_of_row[:] = [lookup[(int(s), int(i))] for s, i in inst_of_row]
    inputs = MethodInputs(cache_root=Path(cache_dir).parent)

    points = [(a, b, k) for a in alphas for b in betas for k in scales]
    records = []
    with progress_bar(progress, f"sweep {name}", total=len(points) * len(folds)) as bar:
        bar.describe(f"sweep {name}: {len(folds)} folds")
        shared = cls.cross_validation_scores({**cls.defaults, **base}, features, fold_of_row,
                                             dict(zip(GRID_KEYS, (alphas, betas, scales))))
        if shared is not None:
            scored = ((features.select_rows(fold_of_row == f), ((p, shared[f][p]) for p in points)) for f in range(len(folds)))
        else:
            scored = _refit_scores(cls, base, features, fold_of_row, len(folds), points, inputs, bar)
        for f, (valid_part, fold_scores) in enumerate(scored):
            rows = valid_part.keys[ROW_COLUMNS].copy()
            for (alpha, beta, k), score in fold_scores:
                rows["score"] = score
                frames = metrics.frame_decisions(rows, protocol.iou_threshold)
                for (s, i), g in frames.groupby(["scenario", "instance"], sort=True):
                    records.append({"alpha": alpha, "beta": beta, "feature_scale": k, "fold": f + 1,
                                    "scenario": int(s), "instance": int(i),
                                    "n_frames": int(len(g)), "frame_accuracy": float(g["correct"].mean())})
                bar.advance()

    per_fold = pd.DataFrame.from_records(records).sort_values(GRID_KEYS + ["scenario", "instance"], kind="stable")
    grid = (
        per_fold.groupby(GRID_KEYS, sort=True)["frame_accuracy"]
        .agg(frame_accuracy="mean", std=lambda v: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0, n_instances="count")
        .reset_index()
    )
    grid.insert(0, "method", name)
    grid["folds"] = len(folds)
    best = choose(grid)
    out = Path(out)
    write_csv(out / SWEEP_FOLDS_CSV, per_fold.reset_index(drop=True))
    write_csv(out / SWEEP_CSV, grid)
    write_json(out / SWEEP_JSON, {
        "format": SWEEP_FORMAT,
        "method": name,
        "chosen": {key: best[key] for key in GRID_KEYS},
        "frame_accuracy": best["frame_accuracy"],
        "folds": len(folds),
        "fold_instances": [[list(i) for i in members] for members in folds],
        "grid": {"alphas": alphas, "betas": betas, "feature_scales": scales},
        "feature_config_hash": features.config_hash,
        "train_frames": protocol.train_frames,
    })
    draw_sweep(out / SWEEP_CSV, out / FIGURES_DIR / "fig7_sweep.png")
    if (out / RESULTS_FILE).is_file():
        render_report(out)
    return SweepResult(out_dir=out, grid=grid, best=best)


def choose(grid: pd.DataFrame) -> dict[str, float]:
    """The grid point of highest cross-validated frame accuracy; a tie goes to the largest
    feature_scale (the closest to the paper as written), then the smallest alpha and beta."""
    order = grid.assign(_neg=-grid["frame_accuracy"], _negk=-grid["feature_scale"])
    top = order.sort_values(["_neg", "_negk", "alpha", "beta"], kind="stable").iloc[0]
    return {"alpha": float(top["alpha"]), "beta": float(top["beta"]), "feature_scale": float(top["feature_scale"]),
            "frame_accuracy": float(top["frame_accuracy"])}


# Without the method's own path (``Method.cross_validation_scores``): per fold, its validation
# rows and an iterator of (grid point, their scores).
def _refit_scores(cls, base, features, fold_of_row, n_folds, points, inputs, bar):
    """Any other method: one fit on the other folds per fold and grid point."""
    for f in range(n_folds):
        valid_part = features.select_rows(fold_of_row == f)
        yield valid_part, _refit_fold(cls, base, features.select_rows(fold_of_row != f), valid_part, f, points, inputs, bar)


def _refit_fold(cls, base, train_part, valid_part, f, points, inputs, bar):
    for alpha, beta, k in points:
        bar.describe(f"sweep fold {f + 1} alpha={alpha:g} beta={beta:g} feature_scale={k:g}")
        extra = {"feature_scale": k} if "feature_scale" in cls.defaults else {}
        method = cls(**{**base, "alpha": alpha, "beta": beta, **extra})
        method.fit(inputs(train_part, cls.consumes))
        yield (alpha, beta, k), method.score(inputs(valid_part, cls.consumes))
