"""One control step's perception: proposals, the six descriptors and the methods' scores,
with exactly the code and the feature config ``peac extract`` used for the run's cache.

``open_run`` reads what a closed-loop run needs from a trained run: its feature config
(verified against the hash the models were trained on), the synthetic preset and seed of
its dataset (to rebuild the scenes), the test split, the lux mapping and the protocol's
``metrics.max_gap_s`` (what a loss is, in the open-loop report as here). ``Perception``
then turns a rendered frame into scored proposals, for every method that sees that frame
(the runner hands one frame to all the methods whose robots stand in the same place):
the proposals once, the descriptor blocks any of them reads once (a block's values do not
depend on the blocks computed beside it), then each method's own unchanged ``score``.
Methods that consume cached features get a one-frame ``FeatureSet``; methods that read
crops or frames (mCNN, the pretrained detectors) get the frame itself through an
in-memory ``peac.frames.ArrayFrames``, the same pixels the dataset's PNG files would give.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from peac.baselines.base import MethodData
from peac.boxes import box_iou
from peac.cache import (FeatureSet, cache_hash, dataset_layout, iou_threshold, load_feature_config, read_meta,
                        resolve_feature_config)
from peac.dataset import Camera, read_dataset_info
from peac.errors import PeacError
from peac.experiment.protocol import Protocol
from peac.experiment.runs import CONFIG_FILE, read_run, read_run_config
from peac.features import FeatureExtractor
from peac.frames import ArrayFrames
from peac.layout import Layout
from peac.lux import normalize_lux
from peac.proposals import ProposalGenerator
from peac.synth.presets import get_preset


@dataclass
class RunInputs:
    run_dir: Path
    info: dict
    feature_config: dict
    layout: Layout
    root: Path
    preset: object  # peac.synth.presets.Preset
    dataset_seed: int
    camera: Camera
    iou_threshold: float
    max_gap_s: float  # metrics.max_gap_s of the run's config: a loss, as in the open-loop report

    @property
    def test(self) -> list[tuple[int, int]]:
        return [(int(s), int(i)) for s, i in self.info["split"]["test"]]

    def trained(self) -> list[str]:
        order = self.info.get("method_order") or list(self.info["methods"])
        return [n for n in order if self.info["methods"].get(n, {}).get("status") == "trained"]


def open_run(run_dir: str | Path) -> RunInputs:
    """What ``peac follow`` reads from RUN/: a PeacError names what is missing or mismatched."""
    run_dir = Path(run_dir)
    info = read_run(run_dir)
    protocol = Protocol.from_config(read_run_config(run_dir), source=str(run_dir / CONFIG_FILE))
    want = info["feature_config_hash"]
    feature_config, layout = None, None
    cache_dir = Path(info.get("cache_dir") or "")
    candidates = []
    files = sorted(cache_dir.glob("scenario*/instance_*.parquet")) if info.get("cache_dir") and cache_dir.is_dir() else []
    if files:
        meta = read_meta(files[0])
        candidates.append(meta.get("feature_config"))
        layout = _layout(meta.get("layout"))
    candidates.append(None)  # the shipped configs/features.toml
    for cand in candidates:
        raw = load_feature_config() if cand is None else cand
        fx = FeatureExtractor(raw["descriptors"])
        resolved = resolve_feature_config(raw, fx)
        if cache_hash(resolved, fx.version) == want:
            feature_config = resolved
            break
    if feature_config is None:
        raise PeacError(f"the run was trained on feature config {want}, which neither its cache nor configs/features.toml "
                        "gives with this version of the descriptors and proposals; retrain the run", path=run_dir / "run.json")
    root = Path(info.get("dataset_root") or "")
    if not info.get("dataset_root") or not (root / "dataset.toml").is_file():
        raise PeacError("the run's dataset root is not here (peac follow rebuilds its synthetic scenes from it)", path=root)
    ds = read_dataset_info(root)
    if not ds.synthetic or "preset" not in ds.extra or "seed" not in ds.extra:
        raise PeacError("peac follow needs a run trained on a synthetic dataset (it re-renders its scenes)", path=root / "dataset.toml")
    preset = get_preset(str(ds.extra["preset"]))
    return RunInputs(run_dir, info, feature_config, layout or Layout.load(), root, preset, int(ds.extra["seed"]), ds.camera,
                     iou_threshold(feature_config), protocol.max_gap_s)


def _layout(recorded) -> Layout | None:
    if not isinstance(recorded, dict):
        return None

    class _Meta:  # dataset_layout reads only .meta["layout"]
        meta = {"layout": recorded}

    return dataset_layout(_Meta())


class Perception:
    """Proposals -> features -> scores, frame after frame of one run, for the methods that
    see the same frames (their robots have stood in the same places so far)."""

    def __init__(self, inputs: RunInputs, methods: list, scenario: int, instance: int):
        self.inputs, self.methods = inputs, list(methods)
        self.camera = inputs.camera
        self.proposals = ProposalGenerator(inputs.feature_config["proposals"], self.camera)  # keeps its ground fit
        self.extractor = FeatureExtractor(inputs.feature_config["descriptors"])
        self.scenario, self.instance = int(scenario), int(instance)

    def fork(self, methods: list) -> "Perception":
        """The same perception for some of the methods, from here on on frames of their own:
        the proposals' ground fit is copied (the descriptors keep no state)."""
        other = copy.copy(self)
        other.methods = list(methods)
        other.proposals = copy.deepcopy(self.proposals)
        return other

    def blocks(self, method) -> list[tuple[str, str, int]]:
        """The feature blocks ``method`` reads: those it names (a single-modality baseline skips
        the other five), or all of them if it names none."""
        named = set(getattr(method, "modalities", ()) or ())
        return [tuple(m) for m in self.inputs.info["modalities"] if not named or m[0] in named]

    def __call__(self, k: int, t: float, color: np.ndarray, depth: np.ndarray, lux: float,
                 truth_box: np.ndarray | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
        """The frame's proposal boxes (k, 4) and each method's score of each (in ``methods`` order);
        ``truth_box``: the frame's true box, read only by the oracle (consumes ``"truth"``)."""
        boxes = np.asarray(self.proposals(color, depth), np.float64).reshape(-1, 4)
        n = len(boxes)
        if n == 0:
            return boxes, [np.zeros(0) for _ in self.methods]
        lux_norm = float(normalize_lux(lux, self.inputs.layout))
        keys = pd.DataFrame({
            "scenario": np.full(n, self.scenario, np.int64), "instance": np.full(n, self.instance, np.int64),
            "frame": np.full(n, int(k), np.int64), "proposal": np.arange(n, dtype=np.int64), "timestamp_s": np.full(n, float(t)),
            "x": boxes[:, 0].astype(np.float32), "y": boxes[:, 1].astype(np.float32),
            "w": boxes[:, 2].astype(np.float32), "h": boxes[:, 3].astype(np.float32),
            "iou": np.zeros(n, np.float32), "label": np.zeros(n, np.int8), "has_person": np.zeros(n, bool),
            "lux": np.full(n, float(lux)), "lux_norm": np.full(n, lux_norm),
        })
        wanted = {name for m in self.methods if m.consumes == "features" for name, _, _ in self.blocks(m)}
        feats = self.extractor.compute(color, depth, boxes, self.camera, sorted(wanted)) if wanted else {}
        frames = ArrayFrames({(self.scenario, self.instance, int(k)): (color, depth)}, self.camera.depth_unit_m)
        scores = []
        for method in self.methods:
            if method.consumes == "truth":
                s = np.full(n, -1.0) if truth_box is None else box_iou(boxes, truth_box) - method.threshold
                scores.append(np.asarray(s, np.float64))
                continue
            blocks = self.blocks(method) if method.consumes == "features" else []
            X = (np.concatenate([np.asarray(feats[name], np.float32) for name, _, _ in blocks], axis=1) if blocks
                 else np.zeros((n, 0), np.float32))
            fs = FeatureSet(X=X, y=np.zeros(n, np.int64), E=np.full((n, 1), lux_norm), keys=keys, modalities=blocks,
                            config_hash=self.inputs.info["feature_config_hash"],
                            meta={"feature_config": self.inputs.feature_config})
            data = MethodData(fs) if method.consumes == "features" else MethodData(fs, frames=frames)
            scores.append(np.asarray(method.score(data), np.float64))
        return boxes, scores
