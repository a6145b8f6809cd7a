"""``FeatureSet``: cached features of a selection of instances, ready for a method.

It selects its own rows (``select_rows``) and modality blocks (``select_modalities``), and
says where its rows come from (``provenance``: the metadata the cache records, typed).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from peac.cache.schema import CONTEXT_VARIABLES
from peac.context import CONTEXT_COLUMNS
from peac.errors import PeacError
from peac.layout import Layout

Modality = tuple[str, str, int]  # (name, sensor, width)


@dataclass(frozen=True)
class Provenance:
    """Where a FeatureSet's rows come from, as its cache records it (``FeatureSet.meta``)."""

    cache_dir: Path | None               # the feature config's folder they were loaded from
    dataset_root: Path | None            # the dataset root the cache was extracted from
    dataset_source: str                  # "recorded" or "synthetic" ("unknown" when not recorded)
    modalities: list[Modality]           # every modality the cache holds, in its order, whatever was loaded
    layout: Layout                       # the layout it was extracted with, else the shipped one

    @classmethod
    def from_meta(cls, meta: dict[str, Any], loaded: list[Modality] | None = None) -> "Provenance":
        root, where = meta.get("dataset_root"), meta.get("cache_dir")
        return cls(
            cache_dir=Path(where) if where else None,
            dataset_root=Path(root) if root else None,
            dataset_source=str(meta.get("dataset_source") or "unknown"),
            modalities=[(str(a), str(b), int(c)) for a, b, c in meta.get("modalities", loaded or [])],
            layout=_recorded_layout(meta.get("layout")),
        )


def _recorded_layout(recorded: Any) -> Layout:
    if not isinstance(recorded, dict):
        return Layout.load()
    fields = dict(recorded)
    fields["box_columns"] = tuple(fields.get("box_columns", Layout().box_columns))
    fields["scenario_names"] = {int(k): v for k, v in fields.get("scenario_names", {}).items()}
    try:
        return Layout(**fields)
    except TypeError:  # written by another version of the layout: fall back to the shipped one
        return Layout.load()


def dataset_layout(features: Any) -> Layout:
    """The layout the cache of ``features`` (anything with a ``meta`` dict) was extracted with."""
    return _recorded_layout(features.meta.get("layout"))


@dataclass
class FeatureSet:
    """Cached features of a selection of instances, ready for a method."""

    X: np.ndarray  # (n, d) float32, modality blocks in `modalities` order
    y: np.ndarray  # (n,) int64, 1 = person
    E: np.ndarray  # (n, 1) float64, normalized lux (the context e)
    keys: pd.DataFrame  # n rows: every non-feature column
    modalities: list[Modality]
    config_hash: str
    meta: dict = field(default_factory=dict)  # the cache's metadata, as recorded (``provenance`` reads it)

    @property
    def provenance(self) -> Provenance:
        return Provenance.from_meta(self.meta, self.modalities)

    def context(self) -> np.ndarray:
        """(n, 5) float64, the context of every row: ``CONTEXT_VARIABLES`` (normalized lux,
        then the cached context columns). A cache written without them is a PeacError."""
        lacking = [c for c in CONTEXT_COLUMNS if c not in self.keys.columns or self.keys[c].isna().any()]
        if lacking:
            raise PeacError(f"feature cache {self.config_hash} holds no context column(s) {', '.join(lacking)}; "
                            "extract again with this peac (`peac extract ... --force`)", path=self.meta.get("cache_dir"))
        return self.keys[list(CONTEXT_VARIABLES)].to_numpy(np.float64)

    def columns(self, name: str) -> slice:
        """The columns of X that hold modality ``name``."""
        start = 0
        for mod, _, width in self.modalities:
            if mod == name:
                return slice(start, start + width)
            start += width
        raise KeyError(name)

    def select_rows(self, mask: np.ndarray) -> "FeatureSet":
        """The rows where ``mask`` is true (keys renumbered from 0)."""
        return dataclasses.replace(self, X=self.X[mask], y=self.y[mask], E=self.E[mask],
                                   keys=self.keys.loc[mask].reset_index(drop=True))

    def select_modalities(self, names: tuple[str, ...] | list[str]) -> tuple[np.ndarray, list[Modality]]:
        """The columns of ``names`` (in that order) and their layout; a missing one is a PeacError."""
        layout = [tuple(m) for m in self.modalities]
        have = {m[0]: i for i, m in enumerate(layout)}
        missing = [n for n in names if n not in have]
        if missing:
            held = ", ".join(m[0] for m in layout) or "none"
            raise PeacError(f"feature cache {self.config_hash} holds modalities {held}; missing {', '.join(missing)}",
                            path=self.meta.get("cache_dir"))
        starts = np.cumsum([0] + [int(m[2]) for m in layout])
        if [m[0] for m in layout[: len(names)]] == list(names):  # the common case: a prefix, no copy
            return self.X[:, : starts[len(names)]], layout[: len(names)]
        cols = np.concatenate([np.arange(starts[have[n]], starts[have[n] + 1]) for n in names])
        return self.X[:, cols], [layout[have[n]] for n in names]
