"""The training rows of a run, and handing features to methods.

The cache finds and loads rows (``peac.cache``: ``resolve_cache_dir``, ``load_features``);
the protocol chooses which (``select_training_frames``). ``load_training_set`` puts the two
together, ``MethodInputs`` turns a FeatureSet into what a method consumes.
"""

from __future__ import annotations

from pathlib import Path

from peac.baselines.base import MethodData
from peac.cache import FeatureSet, load_features
from peac.errors import PeacError
from peac.experiment.protocol import select_training_frames
from peac.index import load_index
from ropa.statistics import GramCache


def load_training_set(cache_dir: Path, instances, max_frames: int, modalities: list[str] | None = None) -> FeatureSet:
    """The training frames of ``instances`` (``protocol.select_training_frames``) as one FeatureSet.

    The frames are chosen from the key columns alone, then each instance's features are
    read and cut down in turn, so memory holds the selection, not every training row;
    ``modalities=[]`` reads no feature at all (what a run records of its training set).
    """
    return load_features(cache_dir, instances=instances, modalities=modalities,
                         rows=lambda keys: select_training_frames(keys, max_frames))


class MethodInputs:
    """Builds ``MethodData`` for a set of methods, reading the frame index only when one
    of them consumes crops or frames (and only once)."""

    def __init__(self, cache_root: Path | None = None, statistics: GramCache | None = None):
        self.cache_root = cache_root
        self.statistics = statistics  # training: the X^T X the fits on these rows share
        self._index = {}

    def __call__(self, features: FeatureSet, consumes: str):
        if consumes == "features":
            return MethodData(features, statistics=self.statistics)
        origin = features.provenance
        root = origin.dataset_root
        if root is None or not root.is_dir():
            raise PeacError(f"the cache does not name a dataset root that exists here (needed for {consumes})", path=root)
        if root not in self._index:
            self._index[root] = load_index(root, origin.layout, cache_dir=self.cache_root)
        return MethodData(features, root=root, index=self._index[root], statistics=self.statistics)
