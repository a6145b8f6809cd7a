"""Every registered method trains, scores and round-trips on a synthetic root run through
the real pipeline (``peac.synth`` -> ``peac.extract`` -> ``peac.cache``), at mini's
frame size with fewer frames."""

from __future__ import annotations

import numpy as np
import pytest

from peac.baselines.base import MethodData
from peac.baselines.registry import TABLE1_ORDER, get_method, load_method, load_methods
from peac.cache import load_features
from peac.extract import extract_dataset
from peac.frames import FileFrames
from peac.index import build_index
from peac.synth import PRESETS, Preset, synthesize
from peac.synth.presets import get_preset
from tests.test_yolo import constant_detector, v5_rows

# end-to-end: synthesized data through the real stages
pytestmark = pytest.mark.slow

MINI = PRESETS["mini"]
FAST = {"mCNN": {"stream_epochs": 1, "fusion_epochs": 1, "threads": 1}, "SRAL": {"max_iter": 5},
        "ROPA": {"max_iter": 5}, "Fusion": {"max_iter": 5},  # the solvers are checked elsewhere
        "ROPA (CV)": {"max_iter": 5, "alpha": 1.0, "beta": 0.01, "feature_scale": 0.03, "chosen_by": "a test"},
        "ROPA+": {"gammas": [1.0], "max_iter": 5}}


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory, request):
    tmp = tmp_path_factory.mktemp("synthm")
    tiny = Preset("tiny-methods", MINI.width, MINI.height, MINI.fps, {1: 2, 2: 1}, (8, 8))
    PRESETS[tiny.name] = tiny  # the writer looks presets up by name
    request.addfinalizer(lambda: PRESETS.pop(tiny.name, None))
    assert get_preset(tiny.name) is tiny
    root = synthesize(tmp / "root", preset=tiny.name, seed=3, jobs=1, progress=False)
    summary = extract_dataset(root, tmp / "cache", progress=False)
    train = load_features(summary.cache_dir, scenarios=[1])
    test = load_features(summary.cache_dir, scenarios=[2])
    frames = FileFrames(root, build_index(root))
    return MethodData(train, frames=frames), MethodData(test, frames=frames), tmp


@pytest.mark.parametrize("name", [n for n in TABLE1_ORDER if n in load_methods()])
def test_method_on_synthetic_pipeline(pipeline, name):
    train, test, tmp = pipeline
    params = dict(FAST.get(name, {}))
    if name == "YOLO":
        params["weights"] = constant_detector(tmp / "yolo.onnx", v5_rows()[None])
    cls = get_method(name)
    assert cls.availability({**cls.defaults, **params}) is None
    method = cls(**params).fit(train)
    scores = method.score(test)
    assert scores.shape == (len(test.features.y),) and np.all(np.isfinite(scores))
    method.save(tmp / "models" / name)
    again = load_method(tmp / "models" / name, expected_hash=test.features.config_hash)
    np.testing.assert_array_equal(again.score(test), scores)
    assert again.display_name == method.display_name
    weights = method.sensor_weights(test)  # the adaptation hook: None, or per-row shares summing to one
    if weights is not None:
        assert weights.weights.shape == (len(test.features.y), len(weights.sensors))
        np.testing.assert_allclose(weights.weights.sum(axis=1), 1.0)
        np.testing.assert_array_equal(again.sensor_weights(test).weights, weights.weights)
