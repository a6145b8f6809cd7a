"""The training rows of a run, and handing features to methods.

The route from ``--cache`` to the rows, in one place: the cache names the folder and lists
what it holds (``peac.cache.naming``, ``peac.cache.load``), ``peac.split`` splits the
instances and chooses the training frames, the cache reads those rows. ``TrainingSet`` is
that route; ``MethodInputs`` turns a FeatureSet into what a method consumes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from peac.baselines.base import MethodData
from peac.cache.feature_set import FeatureSet
from peac.cache.load import cached_instances, load_features
from peac.cache.naming import resolve_cache_dir
from peac.errors import PeacError
from peac.experiment.protocol import Protocol
from peac.split import Split, make_split, select_training_frames
from peac.frames import FileFrames
from peac.index import load_index
from peac.lux import instances_without_lux
from ropa.statistics import GramCache


def load_training_set(cache_dir: Path, instances, max_frames: int, modalities: list[str] | None = None) -> FeatureSet:
    """The training frames of ``instances`` (``peac.split.select_training_frames``) as one FeatureSet.

    The frames are chosen from the key columns alone, then each instance's features are
    read and cut down in turn, so memory holds the selection, not every training row;
    ``modalities=[]`` reads no feature at all (what a run records of its training set).
    """
    return load_features(cache_dir, instances=instances, modalities=modalities,
                         rows=lambda keys: select_training_frames(keys, max_frames))


@dataclass
class TrainingSet:
    """A run's training rows found from ``--cache``: the feature config's folder, the split of
    what it holds, and the key columns of the training frames (no feature read yet)."""

    cache_dir: Path
    split: Split
    max_frames: int
    keys: FeatureSet  # key columns only: what a run records of its training set
    chosen: dict[tuple[int, int], np.ndarray]  # per training instance, over its rows: its training frames'
    without_lux: list[tuple[int, int]]  # training instances recorded without lux (no context for ROPA)

    @classmethod
    def open(cls, cache: str | Path, protocol: Protocol, feature_config_path: str | Path | None = None) -> "TrainingSet":
        cache_dir = resolve_cache_dir(cache, feature_config_path)
        held = cached_instances(cache_dir)
        return cls.of(cache_dir, make_split(held, protocol, where=cache_dir), protocol.train_frames)

    @classmethod
    def of(cls, cache_dir: Path, split: Split, max_frames: int) -> "TrainingSet":
        """The training frames of ``split`` (a run's, as its run.json records it)."""
        every = load_features(cache_dir, instances=split.train, modalities=[])
        mask = select_training_frames(every.keys, max_frames)
        rows = every.keys.groupby(["scenario", "instance"], sort=True).indices
        chosen = {(int(s), int(i)): mask[at] for (s, i), at in rows.items()}
        keys = every.select_rows(mask)
        return cls(cache_dir, split, max_frames, keys, chosen, instances_without_lux(keys.keys))

    @property
    def frames(self) -> int:
        return int(self.keys.keys[["scenario", "instance", "frame"]].drop_duplicates().shape[0])

    def rows(self) -> FeatureSet:
        """The training rows with every feature block."""
        return load_training_set(self.cache_dir, self.split.train, self.max_frames)

    def by_instance(self) -> Iterator[FeatureSet]:
        """Each training instance's training rows with every feature block, one instance at a
        time, so memory holds one instance's, not the training set."""
        for inst, kept in self.chosen.items():
            yield load_features(self.cache_dir, instances=[inst], rows=lambda _, kept=kept: kept)


class MethodInputs:
    """Builds ``MethodData`` for a set of methods, reading the frame index only when one
    of them consumes crops or frames (and only once)."""

    def __init__(self, cache_root: Path | None = None, statistics: GramCache | None = None):
        self.cache_root = cache_root
        self.statistics = statistics  # training: the X^T X the fits on these rows share
        self._frames = {}

    def __call__(self, features: FeatureSet, consumes: str):
        if consumes == "features":
            return MethodData(features, statistics=self.statistics)
        origin = features.provenance
        root = origin.dataset_root
        if root is None or not root.is_dir():
            raise PeacError(f"the cache does not name a dataset root that exists here (needed for {consumes})", path=root)
        if root not in self._frames:
            self._frames[root] = FileFrames(root, load_index(root, origin.layout, cache_dir=self.cache_root))
        return MethodData(features, frames=self._frames[root], statistics=self.statistics)
