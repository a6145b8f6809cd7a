"""The shared-statistics ROPA grid gives the margins ROPA's own fit and rule (5) give."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from peac.baselines.base import MethodData
from peac.baselines.linear import ROPAMethod
from peac.cache import FeatureSet
from ropa.cv import cv_margins
from tests.methodfakes import fake_layout

LAYOUT = fake_layout({"HOG": 5, "LBP": 4, "GIST": 3, "HOG-D": 4, "LBP-D": 3, "GIST-D": 2}, other=2)


def feature_set(n, seed):
    rng = np.random.default_rng(seed)
    d = sum(w for _, _, w in LAYOUT)
    y = (rng.random(n) < 0.3).astype(np.int64)
    E = rng.random((n, 1))
    X = (rng.normal(size=(n, d)) + np.outer(y * (0.5 + E[:, 0]), np.linspace(1, -1, d))).astype(np.float32)
    keys = pd.DataFrame({"label": y, "lux_norm": E[:, 0]})
    return FeatureSet(X=X, y=y, E=E, keys=keys, modalities=LAYOUT, config_hash="feedfacecafe", meta={})


@pytest.mark.parametrize("n", [600, 27])  # primal (training rows >= d: shared blocks) and dual (n < d) forms
def test_cv_margins_match_separate_fits(n):
    fs = feature_set(n, 1)
    fold_of_row = np.arange(n) % 3
    alphas, betas = [0.01, 0.5], [0.1, 2.0]
    grid = cv_margins(fs.X, fs.y, fs.E, fold_of_row, LAYOUT, alphas, betas, tol=1e-10, max_iter=300)
    assert sorted(grid) == [0, 1, 2]
    for f in range(3):
        train, valid = fs.select_rows(fold_of_row != f), fs.select_rows(fold_of_row == f)
        for alpha in alphas:
            for beta in betas:
                method = ROPAMethod(alpha=alpha, beta=beta, tol=1e-10, max_iter=300).fit(MethodData(train))
                np.testing.assert_allclose(grid[f][(alpha, beta)], method.score(MethodData(valid)), rtol=1e-4, atol=1e-5)


def test_cv_margins_over_feature_scales_match_separate_fits():
    fs = feature_set(600, 2)
    fold_of_row = np.arange(600) % 3
    alphas, betas, scales = [0.1], [0.1, 1.0], [1.0, 0.1, 0.001]
    grid = cv_margins(fs.X, fs.y, fs.E, fold_of_row, LAYOUT, alphas, betas, tol=1e-10, max_iter=300, scales=scales)
    for f in range(3):
        train, valid = fs.select_rows(fold_of_row != f), fs.select_rows(fold_of_row == f)
        for beta in betas:
            for k in scales:
                method = ROPAMethod(alpha=0.1, beta=beta, feature_scale=k, tol=1e-10, max_iter=300).fit(MethodData(train))
                np.testing.assert_allclose(grid[f][(0.1, beta, k)], method.score(MethodData(valid)), rtol=1e-4, atol=1e-5)
        # the scale matters: at k = 0.001 the calibration moves the margins
        assert np.abs(grid[f][(0.1, 0.1, 0.001)] - grid[f][(0.1, 0.1, 1.0)]).max() > 1e-3


def test_the_sweep_takes_the_method_s_own_path_and_it_equals_refitting(tmp_path, monkeypatch):
    """`peac sweep` asks the method class for its cross-validation path
    (``Method.cross_validation_scores``), without knowing the class: ROPA's shared statistics
    give the grid that one fit per fold and grid point gives (the path of every other method)."""
    from peac.experiment.sweep import sweep
    from tests.test_experiment import EVERY_MODALITY, ropa_config, write_cache

    cache_dir = write_cache(tmp_path / "cache", instances={1: 4, 2: 1, 3: 1}, layout=EVERY_MODALITY)
    cfg = ropa_config("sweep.feature_scales=[1.0, 0.01]")
    calls = []
    own = ROPAMethod.cross_validation_scores.__func__
    monkeypatch.setattr(ROPAMethod, "cross_validation_scores",
                        classmethod(lambda cls, *a: calls.append(cls.name) or own(cls, *a)))
    shared = sweep(cache_dir, tmp_path / "shared", cfg, progress=False)
    assert calls == ["ROPA"]
    monkeypatch.setattr(ROPAMethod, "cross_validation_scores", classmethod(lambda cls, *a: None))
    refit = sweep(cache_dir, tmp_path / "refit", cfg, progress=False)
    keys = ["alpha", "beta", "feature_scale"]
    pd.testing.assert_frame_equal(shared.grid[keys], refit.grid[keys])
    np.testing.assert_allclose(shared.grid["frame_accuracy"], refit.grid["frame_accuracy"], atol=1e-12)
    assert shared.best == refit.best
