"""Naming a feature cache: the feature config, its hash, the folders it names.

``CACHE/<hash>/`` holds the features of one feature config; ``<hash>`` is ``cache_hash`` of
the resolved config and of the versions of the code that computes the rows, so features of
another config or another extractor never meet under one name. ``resolve_cache_dir`` turns
what a user passes as ``--cache`` (the root or one hash folder) into that folder, refusing a
cache of another config instead of silently using it.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from peac import proposals
from peac.cache.schema import SCHEMA_VERSION
from peac.config import config_hash, load_config
from peac.errors import PeacError
from peac.features import FeatureExtractor

FEATURE_TABLES = ("descriptors", "proposals", "labels")


def load_feature_config(path: str | Path | None = None) -> dict[str, Any]:
    """The feature config (``descriptors``, ``proposals``, ``labels`` tables) of a features.toml."""
    cfg = load_config("features", path)
    origin = str(path) if path is not None else "configs/features.toml"
    missing = [t for t in FEATURE_TABLES if t not in cfg]
    if missing:
        raise PeacError(f"missing table(s) {', '.join(f'[{t}]' for t in missing)}", path=origin)
    return {t: cfg[t] for t in FEATURE_TABLES}


def iou_threshold(feature_config: dict[str, Any]) -> float:
    try:
        value = float(feature_config.get("labels", {}).get("iou_threshold", 0.5))
    except (TypeError, ValueError):
        raise PeacError("[labels] iou_threshold must be a number", path="features.toml") from None
    if not 0 < value <= 1:
        raise PeacError(f"[labels] iou_threshold must be in (0, 1], not {value}", path="features.toml")
    return value


def resolve_feature_config(feature_config: dict[str, Any], extractor: Any, source: str = "features.toml") -> dict[str, Any]:
    """The three tables with every default filled in, as the cache records and hashes them.

    Spelling a default out or leaving it away gives the same features, so the same cache.
    """
    cfg = proposals.ProposalConfig.from_dict(feature_config.get("proposals"), source=source)
    resolved = {
        "descriptors": getattr(extractor, "config", feature_config.get("descriptors", {})),
        "proposals": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()},
        "labels": {"iou_threshold": iou_threshold({"labels": feature_config.get("labels", {})})},
    }
    return json.loads(json.dumps(resolved, sort_keys=True, allow_nan=False))


def cache_hash(feature_config: dict[str, Any], extractor_version: str) -> str:
    """The name of the cache folder: the resolved config and every version that shapes the rows."""
    tables = {t: feature_config.get(t, {}) for t in FEATURE_TABLES}
    return config_hash(
        {
            "features": tables,
            "extractor": str(extractor_version),
            "proposals": proposals.VERSION,
            "cache": SCHEMA_VERSION,
        }
    )


def check_feature_config(
    recorded: str | None,
    current: str | None,
    what: str,
    fix: str,
    verb: str = "was trained on",
    against: str = "the cache is",
    path: str | Path | None = None,
) -> None:
    """Refuse ``what``, made on feature config ``recorded``, for features of config ``current``.

    The one rule every stage applies to a model, run or sweep and the cache it meets; a
    hash not recorded (a pretrained model) or not asked for (None) is not compared.
    """
    if recorded is not None and current is not None and str(recorded) != str(current):
        raise PeacError(f"{what} {verb} feature config {recorded}, {against} {current}; {fix}", path=path)


def feature_cache_dir(cache_root: str | Path, feature_config: dict[str, Any] | str | Path | None = None) -> Path:
    """``CACHE/<hash>`` for a feature config (a dict, a features.toml path, or None for the shipped one)."""
    if feature_config is None or isinstance(feature_config, (str, Path)):
        feature_config = load_feature_config(feature_config)
    # the descriptors' code version names the cache too
    fx = FeatureExtractor(feature_config["descriptors"])
    return Path(cache_root) / cache_hash(resolve_feature_config(feature_config, fx), fx.version)


def instance_path(cache_dir: str | Path, scenario: int, instance: int) -> Path:
    return Path(cache_dir) / f"scenario{int(scenario)}" / f"instance_{int(instance):02d}.parquet"


def is_feature_dir(path: Path) -> bool:
    """Whether ``path`` is one feature config's folder (it holds scenario folders of parquet files)."""
    return path.is_dir() and any(path.glob("scenario*/instance_*.parquet"))


def resolve_cache_dir(cache: str | Path, feature_config_path: str | Path | None = None, want_hash: str | None = None) -> Path:
    """The folder of one feature config under ``cache`` (``--cache``: the root, or one hash
    folder), found through the feature config in use or the hash a run was trained on; a
    missing or mismatched one is a PeacError."""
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
