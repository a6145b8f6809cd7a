"""Every registered method keeps the method contract (``peac.baselines.testing.check_method``),
on fake data in the real layout; a method whose extra or weights are missing is skipped."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from peac.baselines.base import Method
from peac.baselines.registry import TABLE1_ORDER, load_methods, register
from peac.baselines.testing import check_method, feature_data
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data

DOC = Path(__file__).resolve().parents[1] / "docs" / "adding-a-method.md"

#: small settings so each method trains in seconds (the values the methods' own tests use)
PARAMS = {
    "ROPA (CV)": {"chosen_by": "a fixed choice"},
    "ROPA+": {"gammas": [1.0], "folds": 2},
    "mCNN": {"stream_epochs": 2, "fusion_epochs": 2, "width": 4, "batch_size": 16, "lr": 3e-3, "threads": 1},
}
#: trained networks and detectors that take longer than the fast lane allows
SLOW = {"mCNN", "YOLO", "SSDLite"}


def _yolo_weights(folder) -> dict:
    """A tiny ONNX detector (a constant YOLOv5 output) so the YOLO adapter runs without real weights."""
    pytest.importorskip("onnx")
    from tests.test_yolo import constant_detector, v5_rows

    return {"weights": constant_detector(folder / "tiny.onnx", v5_rows()[None]), "input_size": 64}


@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = write_fake_dataset(tmp_path_factory.mktemp("contract") / "peac", instances={1: 2, 2: 1}, n_frames=6)
    return method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2])


def _cases():
    for name in load_methods():
        marks = [pytest.mark.slow] if name in SLOW else []
        yield pytest.param(name, marks=marks, id=name)


def test_every_table1_method_is_checked():
    assert [n for n in TABLE1_ORDER if n in load_methods()] == [n for n in load_methods() if n in TABLE1_ORDER]
    assert set(SLOW) | set(PARAMS) <= set(load_methods())


@pytest.mark.parametrize("name", list(_cases()))
def test_method_keeps_the_contract(name, split, tmp_path):
    cls = load_methods()[name]
    params = dict(PARAMS.get(name, {}))
    if name == "YOLO":
        params.update(_yolo_weights(tmp_path))
    reason = cls.availability({**cls.defaults, **params})
    if reason:
        pytest.skip(f"{name}: {reason}")
    train, test = split
    check_method(cls, train, test, params=params, folder=tmp_path / "models")


def test_a_features_method_is_checked_on_data_made_by_the_check():
    check_method(load_methods()["HOG"])  # feature_data: no dataset on disk needed
    data = feature_data(n_frames=8, proposals=3, width=2, modalities=("HOG",))
    assert data.features.X.shape == (24, 2) and data.features.y.sum() == 6


def test_the_documented_plugin_keeps_the_contract(tmp_path, monkeypatch):
    from peac.baselines import registry

    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    (tmp_path / "mymethods.py").write_text(blocks[0])
    (tmp_path / "test_mine.py").write_text(blocks[1])
    monkeypatch.syspath_prepend(str(tmp_path))
    for module in ("mymethods", "test_mine"):
        monkeypatch.delitem(sys.modules, module, raising=False)
    before = dict(registry.METHODS)
    try:
        __import__("test_mine").test_meangap_keeps_the_contract()
    finally:
        registry.METHODS.clear()
        registry.METHODS.update(before)


class _Forgetful(Method):
    """Keeps its learned mean under a name without the trailing underscore, and does not save it."""

    name, consumes, modalities = "Forgetful (test)", "features", ("HOG",)

    def _fit(self, data):
        self.mean = float(data.features.X.mean())

    def _score(self, data):
        return np.full(len(data.features.y), getattr(self, "mean", 0.0))


class _Unseeded(Method):
    """Learns a random offset, so two fits on the same data disagree."""

    name, consumes, modalities = "Unseeded (test)", "features", ("HOG",)

    def _fit(self, data):
        self.offset_ = float(np.random.default_rng().normal())

    def _score(self, data):
        return data.features.X[:, 0].astype(np.float64) + self.offset_

    def _state(self):
        return {"offset": np.array([self.offset_])}, {}

    def _set_state(self, arrays, state, folder):
        self.offset_ = float(arrays["offset"][0])


class _Amnesic(_Unseeded):
    """Seeded, but forgets its state on save: the loaded method scores otherwise."""

    name = "Amnesic (test)"

    def _fit(self, data):
        self.offset_ = 0.5

    def _state(self):
        return {}, {}

    def _set_state(self, arrays, state, folder):
        self.offset_ = 0.0


@pytest.mark.parametrize("cls, message", [
    (_Forgetful, r"fit added attributes that do not end in '_': \['mean'\]"),
    (_Unseeded, "a second fit on the same data gives other scores"),
    (_Amnesic, "the loaded method scores otherwise than the saved one"),
])
def test_a_broken_method_fails_with_the_rule_it_breaks(cls, message):
    from peac.baselines import registry

    before = dict(registry.METHODS)
    register(cls)  # load_method finds a saved model's class in the registry
    try:
        with pytest.raises(AssertionError, match=message):
            check_method(cls)
    finally:
        registry.METHODS.clear()
        registry.METHODS.update(before)
