"""One control step's perception: proposals, the six descriptors and the method's score,
with exactly the code and the feature config ``peac extract`` used for the run's cache.

``open_run`` reads what a closed-loop run needs from a trained run: its feature config
(verified against the hash the models were trained on), the synthetic preset and seed of
its dataset (to rebuild the scenes), the test split and the lux mapping. ``Perception``
then turns a rendered frame into scored proposals. Methods that consume cached features
get a one-frame ``FeatureSet``; methods that read crops or frames (mCNN, the pretrained
detectors) get the frame written as lossless PNGs into a scratch folder and a one-frame
index pointing at them, so every method runs its own unchanged scoring code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from peac.baselines.base import MethodData
from peac.boxes import box_iou
from peac.cache import FeatureSet, cache_hash, iou_threshold, load_feature_config, read_meta, resolve_feature_config
from peac.dataset import Camera, read_dataset_info
from peac.errors import PeacError
from peac.experiment.data import dataset_layout
from peac.experiment.runs import read_run
from peac.features import FeatureExtractor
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
                     iou_threshold(feature_config))


def _layout(recorded) -> Layout | None:
    if not isinstance(recorded, dict):
        return None

    class _Meta:  # dataset_layout reads only .meta["layout"]
        meta = {"layout": recorded}

    return dataset_layout(_Meta())


class Perception:
    """Proposals -> features -> scores for one method, frame after frame of one run."""

    def __init__(self, inputs: RunInputs, method, scratch: Path, scenario: int, instance: int):
        self.inputs, self.method = inputs, method
        self.camera = inputs.camera
        self.proposals = ProposalGenerator(inputs.feature_config["proposals"], self.camera)  # keeps its ground fit
        self.extractor = FeatureExtractor(inputs.feature_config["descriptors"])
        # only the blocks the method reads (a single-modality baseline skips the other five;
        # each block's values are the same computed alone): all of them if it names none
        named = set(getattr(method, "modalities", ()) or ())
        self.modalities = [tuple(m) for m in inputs.info["modalities"] if not named or m[0] in named]
        self.scenario, self.instance = int(scenario), int(instance)
        self.scratch = Path(scratch)
        self.needs = method.consumes
        self.truth_box = None  # the frame's true box: read only by the oracle ("truth")

    def __call__(self, k: int, t: float, color: np.ndarray, depth: np.ndarray, lux: float) -> tuple[np.ndarray, np.ndarray]:
        """The frame's proposal boxes (k, 4) and the method's score of each."""
        boxes = np.asarray(self.proposals(color, depth), np.float64).reshape(-1, 4)
        n = len(boxes)
        if n == 0:
            return boxes, np.zeros(0)
        if self.needs == "truth":
            if self.truth_box is None:
                return boxes, np.full(n, -1.0)
            return boxes, box_iou(boxes, self.truth_box) - self.method.threshold
        lux_norm = float(normalize_lux(lux, self.inputs.layout))
        keys = pd.DataFrame({
            "scenario": np.full(n, self.scenario, np.int64), "instance": np.full(n, self.instance, np.int64),
            "frame": np.full(n, int(k), np.int64), "proposal": np.arange(n, dtype=np.int64), "timestamp_s": np.full(n, float(t)),
            "x": boxes[:, 0].astype(np.float32), "y": boxes[:, 1].astype(np.float32),
            "w": boxes[:, 2].astype(np.float32), "h": boxes[:, 3].astype(np.float32),
            "iou": np.zeros(n, np.float32), "label": np.zeros(n, np.int8), "has_person": np.zeros(n, bool),
            "lux": np.full(n, float(lux)), "lux_norm": np.full(n, lux_norm),
        })
        if self.needs == "features":
            feats = self.extractor.compute(color, depth, boxes, self.camera, [name for name, _, _ in self.modalities])
            X = np.concatenate([np.asarray(feats[name], np.float32) for name, _, _ in self.modalities], axis=1)
        else:
            X = np.zeros((n, 0), np.float32)
        fs = FeatureSet(X=X, y=np.zeros(n, np.int64), E=np.full((n, 1), lux_norm), keys=keys,
                        modalities=self.modalities if self.needs == "features" else [],
                        config_hash=self.inputs.info["feature_config_hash"], meta={"feature_config": self.inputs.feature_config, "depth_unit_m": self.camera.depth_unit_m})
        if self.needs == "features":
            data = MethodData(fs)
        else:
            data = MethodData(fs, root=self.scratch, index=self._index(k, t, color, depth, lux, lux_norm))
        return boxes, np.asarray(self.method.score(data), np.float64)

    def _index(self, k, t, color, depth, lux, lux_norm) -> pd.DataFrame:
        """The frame as PNG files (lossless: the method reads back exactly these pixels)."""
        self.scratch.mkdir(parents=True, exist_ok=True)
        cpath, dpath = self.scratch / "color.png", self.scratch / "depth.png"
        for path, img in ((cpath, color), (dpath, depth)):
            ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 0])
            if not ok:
                raise PeacError("cannot encode PNG", path=path)
            path.write_bytes(buf.tobytes())
        return pd.DataFrame({
            "scenario": [self.scenario], "instance": [self.instance], "frame": [int(k)], "timestamp_s": [float(t)],
            "color_path": [str(cpath)], "depth_path": [str(dpath)], "lux": [float(lux)], "lux_norm": [lux_norm],
            "has_box": [False], "box_x": [np.nan], "box_y": [np.nan], "box_w": [np.nan], "box_h": [np.nan],
        })
