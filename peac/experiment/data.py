"""Finding the feature cache of a run and handing features to methods.

``--cache`` may name the cache root (``CACHE/``, which holds one folder per feature
config hash) or one hash folder directly. A root is resolved through the feature config
in use (``configs/features.toml`` or ``--features FILE``), or through the hash a run was
trained on, so a cache from another feature config is refused instead of silently used.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd

from peac.baselines.base import MethodData
from peac.cache import cache_instances, feature_cache_dir, load_features
from peac.errors import PeacError
from peac.experiment.protocol import select_training_frames
from peac.frames import FileFrames
from peac.index import load_index
from peac.layout import Layout
from ropa.statistics import GramCache


def is_feature_dir(path: Path) -> bool:
    """Whether ``path`` is one feature config's folder (it holds scenario folders of parquet files)."""
    return path.is_dir() and any(path.glob("scenario*/instance_*.parquet"))


def resolve_cache_dir(cache: str | Path, feature_config_path: str | Path | None = None, want_hash: str | None = None) -> Path:
    """The folder of one feature config under ``cache``; a missing or mismatched one is a PeacError."""
    cache = Path(cache)
    if not cache.is_dir():
        raise PeacError("no such feature cache folder (run `peac extract ROOT --cache DIR` first)", path=cache)
    if is_feature_dir(cache):
        if want_hash is not None and cache.name != want_hash:
            raise PeacError(f"holds features of config {cache.name}, but the run was trained on {want_hash}", path=cache)
        return cache
    if want_hash is None:
        target = Path(feature_cache_dir(cache, feature_config_path))
    else:
        target = cache / want_hash
    if not is_feature_dir(target):
        held = sorted(p.name for p in cache.iterdir() if is_feature_dir(p))
        what = f"it holds {', '.join(held)}" if held else "it holds none"
        hint = "retrain, or extract with the run's feature config" if want_hash else "run `peac extract` with this feature config or pass --features FILE"
        raise PeacError(f"no features for feature config {target.name} ({what}); {hint}", path=cache)
    return target


def subset(features, mask: np.ndarray):
    """The rows of a FeatureSet where ``mask`` is true (keys renumbered from 0)."""
    return dataclasses.replace(
        features,
        X=features.X[mask],
        y=features.y[mask],
        E=features.E[mask],
        keys=features.keys.loc[mask].reset_index(drop=True),
    )


def load_training_set(cache_dir: Path, instances, max_frames: int):
    """The training frames of ``instances`` (``protocol.select_training_frames``) as one FeatureSet.

    The frames are chosen from the key columns alone, then each instance's features are
    read and cut down in turn, so memory holds the selection, not every training row.
    """
    keys = load_features(cache_dir, instances=instances, modalities=[]).keys
    mask = select_training_frames(keys, max_frames)
    scen, inst_no = keys["scenario"].to_numpy(), keys["instance"].to_numpy()
    X = y = E = None
    parts, start, first, described = [], 0, None, []
    for inst in sorted({(int(s), int(i)) for s, i in instances}):
        mine = (scen == inst[0]) & (inst_no == inst[1])
        fs = load_features(cache_dir, instances=[inst])
        described += fs.meta.get("instances", [])
        part = subset(fs, mask[mine])
        if X is None:
            first = fs
            total = int(mask.sum())
            X = np.empty((total, fs.X.shape[1]), dtype=fs.X.dtype)
            y = np.empty(total, dtype=fs.y.dtype)
            E = np.empty((total, fs.E.shape[1]), dtype=fs.E.dtype)
        n = len(part.y)
        X[start:start + n], y[start:start + n], E[start:start + n] = part.X, part.y, part.E
        parts.append(part.keys)
        start += n
    meta = dict(first.meta, instances=described)
    return dataclasses.replace(first, X=X, y=y, E=E, keys=pd.concat(parts, ignore_index=True), meta=meta)


def cache_modalities(features) -> list[tuple[str, str, int]]:
    """Every modality of the cache in its order, (name, sensor, width), whatever was loaded."""
    return [(str(a), str(b), int(c)) for a, b, c in features.meta["modalities"]]


def training_keys(cache_dir: Path, instances, max_frames: int):
    """The key columns of the rows ``load_training_set`` gives (no feature is read): what a
    run records of its training set (frames, rows, the cache's config and source)."""
    keys = load_features(cache_dir, instances=instances, modalities=[])
    mask = select_training_frames(keys.keys, max_frames)
    return subset(keys, mask)


def cached_instances(cache_dir: Path) -> list[tuple[int, int]]:
    """(scenario, instance) of every cached instance, sorted."""
    table = cache_instances(cache_dir)
    return sorted(zip(table["scenario"].astype(int).tolist(), table["instance"].astype(int).tolist()))


def dataset_root(features) -> Path | None:
    """The dataset root the cache was extracted from (recorded in its metadata)."""
    root = features.meta.get("dataset_root") or features.meta.get("root")
    return Path(root) if root else None


def data_source(features) -> str:
    """"recorded" or "synthetic", from the cache's metadata ("unknown" when it does not say)."""
    return str(features.meta.get("dataset_source") or features.meta.get("source") or "unknown")


def dataset_layout(features):
    """The layout the cache was extracted with (from its metadata), else the shipped one."""
    recorded = features.meta.get("layout")
    if not isinstance(recorded, dict):
        return Layout.load()
    fields = dict(recorded)
    fields["box_columns"] = tuple(fields.get("box_columns", Layout().box_columns))
    fields["scenario_names"] = {int(k): v for k, v in fields.get("scenario_names", {}).items()}
    try:
        return Layout(**fields)
    except TypeError:  # written by another version of the layout: fall back to the shipped one
        return Layout.load()


class MethodInputs:
    """Builds ``MethodData`` for a set of methods, reading the frame index only when one
    of them consumes crops or frames (and only once)."""

    def __init__(self, cache_root: Path | None = None, statistics: GramCache | None = None):
        self.cache_root = cache_root
        self.statistics = statistics  # training: the X^T X the fits on these rows share
        self._frames = {}

    def __call__(self, features, consumes: str):
        if consumes == "features":
            return MethodData(features, statistics=self.statistics)
        root = dataset_root(features)
        if root is None or not root.is_dir():
            raise PeacError(f"the cache does not name a dataset root that exists here (needed for {consumes})", path=root)
        if root not in self._frames:
            self._frames[root] = FileFrames(root, load_index(root, dataset_layout(features), cache_dir=self.cache_root))
        return MethodData(features, frames=self._frames[root], statistics=self.statistics)
