"""Every registered method keeps the method contract: one test per (method, check) of
``peac.baselines.contract``, on fake data in the real layout; a method whose extra or weights are
missing is skipped. Then ``check_method``, the runner: every failure at once, expected failures."""

from __future__ import annotations

import atexit
import functools
import re
import shutil
import sys
import tempfile
import unittest
from pathlib import Path

import numpy as np
import pytest

from peac.baselines.base import Method
from peac.baselines.registry import TABLE1_ORDER, load_methods, register
from peac.baselines.contract import CHECKS, MethodCase, method_checks
from peac.baselines.testing import check_method, feature_data, feature_split, parametrize_with_checks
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


def _yolo_params(folder: Path) -> dict:
    """A tiny ONNX detector (a constant YOLOv5 output) so the YOLO adapter runs without real weights."""
    pytest.importorskip("onnx")
    from tests.test_yolo import constant_detector, v5_rows

    return {"weights": constant_detector(folder / "tiny.onnx", v5_rows()[None]), "input_size": 64}


@functools.cache
def _split():
    """A fake dataset root written on first use, shared by every method's checks, removed at exit."""
    folder = Path(tempfile.mkdtemp(prefix="peac-contract-"))
    atexit.register(shutil.rmtree, folder, True)
    root = write_fake_dataset(folder / "peac", instances={1: 2, 2: 1}, n_frames=6)
    return method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2])


def _cases() -> list[MethodCase]:
    return [MethodCase(cls, params=_yolo_params if name == "YOLO" else PARAMS.get(name, {}), data=_split)
            for name, cls in load_methods().items()]


def test_every_table1_method_is_checked():
    assert [n for n in TABLE1_ORDER if n in load_methods()] == [n for n in load_methods() if n in TABLE1_ORDER]
    assert set(SLOW) | set(PARAMS) <= set(load_methods())


@parametrize_with_checks(_cases(), marks={name: pytest.mark.slow for name in SLOW})
def test_method_keeps_the_contract(case, check):
    check(case)


def test_a_features_method_is_checked_on_data_made_by_the_check():
    results = check_method(load_methods()["HOG"])  # feature_data: no dataset on disk needed
    assert [r.check for r in results] == [c.name for c in method_checks(load_methods()["HOG"])]
    assert all(r.status == "passed" for r in results)
    data = feature_data(n_frames=8, proposals=3, width=2, modalities=("HOG",))
    assert data.features.X.shape == (24, 2) and data.features.y.sum() == 6


def test_checks_apply_by_what_a_method_implements():
    names = lambda name: {c.name for c in method_checks(load_methods()[name])}
    assert {"check_sensor_weights", "check_sensor_parts"} <= names("ROPA")
    assert "check_sensor_weights" not in names("HOG")  # no adaptation: nothing to check
    assert "check_refuses_a_model_of_another_feature_config" not in names("SSDLite")  # pretrained
    assert len({c.name for c in CHECKS}) == len(CHECKS)


def test_the_doc_names_every_check():
    text = DOC.read_text()
    missing = [c.name for c in CHECKS if f"`{c.name}`" not in text]
    assert not missing, f"docs/adding-a-method.md does not name the checks {missing}"


def test_the_documented_plugin_is_one_file_registered_and_checked_as_the_doc_says(tmp_path, monkeypatch, registered):
    """The doc's method, written to the one file the doc names, found through PEAC_METHODS (nothing
    installed), passes every check through `peac methods --check` and the doc's pytest example."""
    from typer.testing import CliRunner

    from peac.baselines import registry
    from peac.cli.main import app

    text = DOC.read_text()
    files = re.findall(r"^\| `([^`]+)` \(yours", text, flags=re.M)
    spec = re.search(r"export PEAC_METHODS=(\S+)", text).group(1)
    module, name = spec.split(":")
    assert files == [f"{module}.py"], "the doc's table of files names the one module PEAC_METHODS imports"
    method_code, test_code = re.findall(r"```python\n(.*?)```", text, flags=re.S)[:2]
    (tmp_path / files[0]).write_text(method_code)
    (tmp_path / "test_plugin.py").write_text(test_code)
    monkeypatch.syspath_prepend(str(tmp_path))
    for mod in (module, "test_plugin"):
        monkeypatch.delitem(sys.modules, mod, raising=False)
    monkeypatch.setenv("PEAC_METHODS", spec)
    registered()  # undo the plug-in's registration afterwards

    result = CliRunner().invoke(app, ["methods", "--check", name])
    assert result.exit_code == 0, result.output
    checks = [c.name for c in method_checks(registry.get_method(name))]
    assert [ln.split(":")[0] for ln in result.output.splitlines()[:-1]] == checks
    assert result.output.splitlines()[-1] == f"{name}: {len(checks)} of {len(checks)} checks hold"
    # the doc's pytest example: one test per check, each of which passes
    test = __import__("test_plugin").test_nearest_centroid
    (params,) = [m for m in test.pytestmark if m.name == "parametrize"]
    assert [p.id for p in params.args[1]] == [f"{name}-{c}" for c in checks]
    for p in params.args[1]:
        test(*p.values)


def test_a_method_that_breaks_rules_fails_peac_methods_check(monkeypatch, registered):
    from typer.testing import CliRunner

    from peac.cli.main import app

    registered(_Forgetful)
    result = CliRunner().invoke(app, ["methods", "--check", _Forgetful.name])
    assert result.exit_code == 1
    assert "check_save_load_round_trip: failed: the loaded method scores otherwise than the saved one" in result.output
    assert result.output.splitlines()[-1] == f"{_Forgetful.name}: {len(list(method_checks(_Forgetful))) - 2} of {len(list(method_checks(_Forgetful)))} checks hold"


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


@pytest.fixture
def registered():
    """Register test methods (load_method finds a saved model's class in the registry), then undo it."""
    from peac.baselines import registry

    before = dict(registry.METHODS)
    yield lambda *classes: [register(cls) for cls in classes]
    registry.METHODS.clear()
    registry.METHODS.update(before)


@pytest.mark.parametrize("cls, message", [
    (_Forgetful, r"check_fit_adds_learned_or_private_attributes: fit added attributes that do not end in '_': \['mean'\]"),
    (_Unseeded, "check_fit_is_deterministic: a second fit on the same data gives other scores"),
    (_Amnesic, "check_save_load_round_trip: the loaded method scores otherwise than the saved one"),
])
def test_a_broken_method_fails_with_the_rule_it_breaks(cls, message, registered):
    registered(cls)
    with pytest.raises(AssertionError, match=message):
        check_method(cls)


def test_every_broken_rule_is_reported_at_once(registered):
    registered(_Forgetful)
    with pytest.raises(AssertionError) as info:
        check_method(_Forgetful)
    lines = str(info.value).splitlines()
    # the untracked attribute, and the loaded model that forgot it: two rules, one run
    assert lines[0] == f"check_method(Forgetful (test)): 2 of {len(list(method_checks(_Forgetful)))} checks fail:"
    assert [ln.split(":")[0].strip() for ln in lines[1:]] == [
        "check_fit_adds_learned_or_private_attributes", "check_save_load_round_trip"]


class _KnownForgetful(_Forgetful):
    """Declares what it breaks, with the reasons."""

    name = "Known forgetful (test)"
    expected_failed_checks = {
        "check_fit_adds_learned_or_private_attributes": "keeps its mean under a public name",
        "check_save_load_round_trip": "does not save its mean",
    }


def test_a_method_declares_its_expected_failures_with_reasons(registered):
    registered(_KnownForgetful)
    results = {r.check: r for r in check_method(_KnownForgetful)}
    expected = {name for name, r in results.items() if r.status == "expected failure"}
    assert expected == set(_KnownForgetful.expected_failed_checks)
    assert "does not save its mean" in results["check_save_load_round_trip"].message
    assert all(r.status == "passed" for name, r in results.items() if name not in expected)
    # a declared failure that passes is an error (the list only shrinks), so is a check that does not exist
    with pytest.raises(AssertionError, match=r"check_fit_returns_self: declared an expected failure \(habit\), but passes"):
        check_method(_KnownForgetful, expected_failed_checks={"check_fit_returns_self": "habit"})
    with pytest.raises(ValueError, match="do not apply to it: check_nonsense"):
        check_method(_KnownForgetful, expected_failed_checks={"check_nonsense": "typo"})


def test_parametrize_with_checks_gives_one_test_per_check_and_marks_expected_failures(registered):
    registered(_KnownForgetful)
    mark = parametrize_with_checks([_KnownForgetful], marks={"Known forgetful (test)": pytest.mark.slow})
    assert mark.args[0] == ("case", "check")
    params = mark.args[1]
    assert [p.id for p in params] == [f"Known forgetful (test)-{c.name}" for c in method_checks(_KnownForgetful)]
    for p in params:
        case, check = p.values
        xfail = [m for m in p.marks if m.name == "xfail"]
        assert [m.name for m in p.marks][0] == "slow"
        if check.name in _KnownForgetful.expected_failed_checks:
            assert xfail[0].kwargs["reason"] == _KnownForgetful.expected_failed_checks[check.name]
            assert xfail[0].kwargs["strict"] is True
            with pytest.raises(AssertionError):
                check(case)
        else:
            assert not xfail
            check(case)
    assert not case.pending and case._scratch is None  # the last check released the fits and their folder


def test_an_unavailable_method_is_skipped_check_by_check():
    class Unavailable(_Unseeded):
        name = "Unavailable (test)"

        @classmethod
        def availability(cls, params=None):
            return "pip install nothing-real"

    case = MethodCase(Unavailable, data=feature_split)
    with pytest.raises(unittest.SkipTest, match="not available \\(pip install nothing-real\\)"):
        CHECKS[0](case)
    with pytest.raises(RuntimeError, match="not available"):
        check_method(Unavailable)
