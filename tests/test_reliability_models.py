"""Saved models are files from outside: a tampered or degenerate one is one line naming it."""

from __future__ import annotations

import dataclasses
import io
import shutil
import zipfile

import numpy as np
import pytest
from typer.testing import CliRunner

from peac.baselines.base import ARRAYS_FILE, write_npz
from peac.baselines.registry import get_method, load_method
from peac.cli.main import app
from peac.errors import PeacError
from peac.experiment.train import train
from tests.fakedata import write_fake_dataset
from tests.methodfakes import fake_layout, method_data
from tests.test_experiment import small_config, write_cache

EVERY_MODALITY = fake_layout({"HOG": 6, "LBP": 4, "GIST": 5, "HOG-D": 3, "LBP-D": 2, "GIST-D": 3}, other=2)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """SRAL and ROPA fitted on fake features and saved; the test data to score."""
    base = tmp_path_factory.mktemp("models")
    root = write_fake_dataset(base / "peac", n_frames=6)
    train, test = method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2, 3])
    for name in ("SRAL", "ROPA"):
        get_method(name)().fit(train).save(base / name)
    return base, test


def _copy(saved, name, tmp_path):
    folder = tmp_path / name
    shutil.copytree(saved[0] / name, folder)
    return folder


def _arrays(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _rewrite_npz(path, arrays):
    """An npz the way a tamperer writes it (plain numpy)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())


def _sral_cases():
    def wrong_shape(a):
        return {**a, "W": np.zeros((a["W"].shape[0] + 1, a["W"].shape[1]))}

    def missing(a):
        return {"b": a["b"]}

    def strings(a):
        return {**a, "W": np.full(a["W"].shape, "x")}

    def nan(a):
        w = a["W"].copy()
        w[0, 0] = np.nan
        return {**a, "W": w}

    def complex_(a):
        return {**a, "W": a["W"] + 1j}

    return {
        "wrong shape": (wrong_shape, r"array W has shape \((\d+), 2\), expected \((?!\1)\d+, 2\)"),
        "missing key": (missing, r"missing array W"),
        "string dtype": (strings, r"array W holds <U1, not real numbers"),
        "NaN": (nan, r"array W holds NaN or infinite values"),
        "complex": (complex_, r"array W holds complex128, not real numbers"),
    }


@pytest.mark.parametrize("case", list(_sral_cases()))
def test_tampered_sral_arrays_are_one_line(saved, tmp_path, case):
    folder = _copy(saved, "SRAL", tmp_path)
    change, message = _sral_cases()[case]
    _rewrite_npz(folder / ARRAYS_FILE, change(_arrays(folder / ARRAYS_FILE)))
    with pytest.raises(PeacError, match=message) as err:
        load_method(folder)
    assert str(err.value).startswith(f"{folder / ARRAYS_FILE}: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("case,message", [
    ("zero bytes", r"ropa.npz: is empty, not a saved array file"),
    ("NaN", r"ropa.npz: array W holds NaN or infinite values"),
    ("complex", r"ropa.npz: array V holds complex128, not real numbers"),
    ("strings", r"ropa.npz: array b holds <U1, not real numbers"),
    ("not a zip", r"ropa.npz: not a readable array file"),
])
def test_tampered_ropa_model_is_one_line(saved, tmp_path, case, message):
    folder = _copy(saved, "ROPA", tmp_path)
    path = folder / "ropa.npz"
    arrays = _arrays(path)
    if case == "zero bytes":
        path.write_bytes(b"")
    elif case == "not a zip":
        path.write_bytes(b"PK\x03\x04 but nothing after")
    else:
        if case == "NaN":
            arrays["W"] = arrays["W"].copy()
            arrays["W"][1, 1] = np.nan
        elif case == "complex":
            arrays["V"] = arrays["V"].astype(np.complex128)
        else:
            arrays["b"] = np.array(["a", "b"])
        _rewrite_npz(path, arrays)
    with pytest.raises(PeacError, match=message) as err:
        load_method(folder)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_an_untampered_model_still_loads_and_scores_the_same(saved, tmp_path):
    base, test = saved
    for name in ("SRAL", "ROPA"):
        again = load_method(_copy(saved, name, tmp_path))
        np.testing.assert_array_equal(again.score(test), get_method(name).load(base / name).score(test))


def test_a_degenerate_training_set_is_a_peac_error(saved, tmp_path):
    root = write_fake_dataset(tmp_path / "peac", n_frames=4)

    data = method_data(root, seed=0, scenarios=[1])
    nobody = dataclasses.replace(data.features, y=np.zeros_like(data.features.y))  # nobody is ever a person
    data = dataclasses.replace(data, features=nobody)
    with pytest.raises(PeacError, match=r"method ROPA cannot be trained on this training set \(y: a single class"):
        get_method("ROPA")().fit(data)


def test_eval_of_a_run_with_an_empty_model_file_is_one_line(tmp_path, monkeypatch):
    cache_dir = write_cache(tmp_path / "cache", layout=EVERY_MODALITY)
    train(cache_dir, tmp_path / "run", small_config("report.weights_method='ROPA'"), methods=["ROPA"], progress=False)
    model = tmp_path / "run" / "models" / "ROPA" / "ropa.npz"
    model.write_bytes(b"")
    result = CliRunner().invoke(app, ["eval", "--run", str(tmp_path / "run"), "--cache", str(cache_dir),
                                      "--out", str(tmp_path / "report")])
    assert result.exit_code == 2
    assert result.stderr.strip().splitlines() == [f"error: {model}: is empty, not a saved array file"]
