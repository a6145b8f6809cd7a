"""Training time of each method (and scoring time per proposal row) on given data.

``python -m benchmarks methods`` (part of ``make bench``). The data:

- ``PEAC_BENCH_CACHE=CACHE`` (a feature cache from ``peac extract``, root or hash
  folder): the Scenario I training split exactly as ``peac train`` selects it
  (configs/experiment.toml), and, for the crop and frame methods, the dataset root the
  cache names; scoring is timed on the first ``PEAC_BENCH_SCORE_FRAMES`` (100) frames of it.
- otherwise a stand-in of the ``small`` preset's training split: a noise dataset root
  (``tests.fakedata``) of ``PEAC_BENCH_FRAMES`` (1000) 320 x 240 frames with 30
  proposal rows each, and random label-shifted feature blocks of the default widths.
  Timings of every method depend on sizes only, not on pixel content, except HOG-SVM's
  scoring (it finds no people in noise).

``PEAC_BENCH_METHODS=ROPA,SRAL`` restricts the methods; ``PEAC_BENCH_YOLO=FILE`` supplies
YOLO weights. Each fit is run once (the machine is shared: treat the figures as noisy).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from peac.baselines.base import MethodData
from peac.baselines.registry import get_method, load_methods
from peac.cache import FeatureSet
from peac.experiment.data import MethodInputs, TrainingSet
from peac.experiment.protocol import Protocol, load_experiment_config
from peac.frames import FileFrames
from peac.index import build_index
from tests.fakedata import write_fake_dataset
from tests.methodfakes import rows_for_index

WIDTHS = [("HOG", "color", 756), ("LBP", "color", 1386), ("GIST", "color", 512),
          ("HOG-D", "depth", 756), ("LBP-D", "depth", 1386), ("GIST-D", "depth", 512)]
PROPOSALS = 30


def _from_cache(cache: str):
    protocol = Protocol.from_config(load_experiment_config())
    training = TrainingSet.open(cache, protocol)
    inputs = MethodInputs(cache_root=training.cache_dir.parent)
    return training.rows(), inputs, f"cache {training.cache_dir}"


def _stand_in(folder: Path):
    frames = int(os.environ.get("PEAC_BENCH_FRAMES", "1000"))
    root = write_fake_dataset(folder / "peac", instances={1: 4}, n_frames=frames // 4, size=(320, 240))
    index = build_index(root)
    keys = rows_for_index(index, proposals=PROPOSALS)
    rng = np.random.default_rng(0)
    y = keys["label"].to_numpy(np.int64)
    blocks = []
    for _, _, w in WIDTHS:  # unit rows per block, as the extractor writes them
        b = rng.normal(size=(len(keys), w)).astype(np.float32) + y[:, None] * rng.normal(0, 0.3, w).astype(np.float32)
        blocks.append(b / np.linalg.norm(b, axis=1, keepdims=True))
    fs = FeatureSet(X=np.hstack(blocks), y=y, E=keys[["lux_norm"]].to_numpy(), keys=keys,
                    modalities=list(WIDTHS), config_hash="stand-in", meta={"dataset_root": str(root)})

    def inputs(features, consumes):
        return MethodData(features) if consumes == "features" else MethodData(features, frames=FileFrames(root, index))

    return fs, inputs, f"stand-in: {frames} noise frames of 320x240, {len(keys)} rows, d={fs.X.shape[1]}"


def _first_frames(fs, n_frames: int):
    frames = fs.keys[["scenario", "instance", "frame"]].drop_duplicates().head(n_frames)
    mask = fs.keys.merge(frames.assign(_keep=True), how="left", on=["scenario", "instance", "frame"])["_keep"].notna().to_numpy()
    return fs.select_rows(mask)


def run() -> None:
    chosen = [m for m in os.environ.get("PEAC_BENCH_METHODS", "").split(",") if m] or list(load_methods())
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.environ.get("PEAC_BENCH_CACHE")
        fs, inputs, what = _from_cache(cache) if cache else _stand_in(Path(tmp))
        score_fs = _first_frames(fs, int(os.environ.get("PEAC_BENCH_SCORE_FRAMES", "100")))
        print(f"data: {what}; training rows {len(fs.y)} ({int(fs.y.sum())} person); cores {os.cpu_count()}")
        print(f"{'method':<22} {'fit s':>9} {'score us/row':>13}  notes")
        for name in chosen:
            cls = get_method(name)
            params = {"weights": os.environ.get("PEAC_BENCH_YOLO", "")} if "weights" in cls.defaults else {}
            reason = cls.availability({**cls.defaults, **params})
            if reason:
                print(f"{name:<22} {'-':>9} {'-':>13}  not run: {reason}")
                continue
            method = cls(**params)
            start = time.perf_counter()
            method.fit(inputs(fs, cls.consumes))
            fit_s = time.perf_counter() - start
            data = inputs(score_fs, cls.consumes)
            start = time.perf_counter()
            method.score(data)
            per_row = (time.perf_counter() - start) / max(len(score_fs.y), 1) * 1e6
            log = method.training_log()
            notes = f"iterations {log['n_iter']}" if "n_iter" in log else ""
            if "fit_rows" in log:
                notes = f"trained on {log['fit_rows']} sampled rows"
            print(f"{method.display_name:<22} {fit_s:>9.2f} {per_row:>13.1f}  {notes}", flush=True)
