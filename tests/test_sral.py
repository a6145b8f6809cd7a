"""SRAL: the reweighted solver against CVXPY, monotone descent, and the method's interface."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

import peac.baselines.sral as sral
from peac.baselines.registry import get_method, load_method
from peac.baselines.sral import one_hot_centred, solve_sral, sral_objective
from peac.features import MODALITY_NAMES
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data


def cvxpy_optimum(X, y, blocks, lam_m, lam_21, c):
    T, _ = one_hot_centred(y, c)
    W = cp.Variable((X.shape[1], c))
    obj = (0.5 * cp.sum_squares(X @ W - T)
           + lam_m * sum(cp.norm(W[sl, :], "fro") for sl in blocks)
           + lam_21 * cp.sum(cp.norm(W, 2, axis=1)))
    prob = cp.Problem(cp.Minimize(obj))
    prob.solve(solver="CLARABEL")
    return prob.value, W.value


@pytest.mark.parametrize("n,d,c,lam", [
    (80, 12, 2, 0.1),    # n > d: primal form
    (20, 30, 3, 0.1),    # n < d: dual form
    (60, 15, 2, 6.0),    # large lambda: groups driven to zero
    (40, 10, 3, 1.0),
])
def test_matches_cvxpy(n, d, c, lam):
    rng = np.random.default_rng(n + d + c)
    X = rng.normal(size=(n, d))
    y = rng.integers(0, c, n)
    y[:c] = np.arange(c)
    blocks = [slice(0, 4), slice(4, 9), slice(9, d)]
    W, b, obj = solve_sral(X, y, blocks, lam, lam, max_iter=5000, tol=1e-15, n_classes=c)
    ref, W_ref = cvxpy_optimum(X, y, blocks, lam, lam, c)
    assert abs(obj[-1] - ref) <= 1e-6 * abs(ref)
    T, b_ref = one_hot_centred(y, c)
    assert np.allclose(b, b_ref)
    assert obj[-1] == pytest.approx(sral_objective(X, T, W, blocks, lam, lam), rel=1e-9)
    # the objective of the reweighting never rises (majorize-minimize)
    assert np.all(np.diff(obj) <= 1e-12 * abs(obj[0]))
    if lam > 5:
        norms = np.array([np.linalg.norm(W[sl]) for sl in blocks])
        ref_norms = np.array([np.linalg.norm(W_ref[sl]) for sl in blocks])
        assert (ref_norms < 1e-6).any(), "the test problem should zero a group"
        assert np.all(norms[ref_norms < 1e-6] < 1e-4)


@pytest.mark.parametrize("n,d,c", [(90, 14, 2), (12, 30, 2), (70, 12, 3)])
def test_preconditioned_cg_steps_match_cvxpy(monkeypatch, n, d, c):
    """Large systems reuse an earlier step's factor as CG preconditioner: same optimum as
    factorizing every step, in the primal (n >= d) and the dual (n < d) form."""
    rng = np.random.default_rng(n + d)
    X, y = rng.normal(size=(n, d)), rng.integers(0, c, n)
    y[:c] = np.arange(c)
    blocks = [slice(0, 5), slice(5, d)]
    direct_stats, cg_stats = {}, {}
    direct = solve_sral(X, y, blocks, 0.5, 0.5, max_iter=400, tol=1e-15, n_classes=c, stats=direct_stats)[2]
    monkeypatch.setattr(sral, "DIRECT_MAX_SIZE", 5)
    W, _, obj = solve_sral(X, y, blocks, 0.5, 0.5, max_iter=400, tol=1e-15, n_classes=c, stats=cg_stats)
    assert cg_stats["form"] == direct_stats["form"] == ("primal" if n >= d else "dual")
    assert direct_stats["factorizations"] == len(direct) and direct_stats["cg_iterations"] == 0
    # most steps were CG steps on an old factor
    assert cg_stats["cg_iterations"] > 0 and cg_stats["factorizations"] < len(obj) / 2
    ref, _ = cvxpy_optimum(X, y, blocks, 0.5, 0.5, c)
    assert abs(obj[-1] - ref) <= 1e-6 * abs(ref)
    assert obj[-1] == pytest.approx(direct[-1], rel=1e-8)
    assert np.all(np.diff(obj) <= 1e-10 * abs(obj[0]))


def test_two_classes_give_opposite_columns():
    rng = np.random.default_rng(5)
    X, y = rng.normal(size=(50, 8)), rng.integers(0, 2, 50)
    W, b, _ = solve_sral(X, y, [slice(0, 3), slice(3, 8)], 0.3, 0.3, max_iter=100, tol=1e-14)
    np.testing.assert_array_equal(W[:, 1], -W[:, 0])
    assert b.sum() == pytest.approx(1.0)


def test_default_cap_of_50_iterations():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(30, 40))
    y = rng.integers(0, 2, 30)
    W, b, obj = solve_sral(X, y, [slice(0, 20), slice(20, 40)], 0.1, 0.1, max_iter=50, tol=0.0)
    assert len(obj) == 51


def test_method_fits_scores_and_round_trips(tmp_path):
    root = write_fake_dataset(tmp_path / "peac", n_frames=8)
    train, test = method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2, 3])
    method = get_method("SRAL")().fit(train)
    assert method.log_["n_iter"] <= 50
    weights = method.modality_weights()
    assert list(weights) == list(MODALITY_NAMES)  # every block, in column order
    assert sum(weights.values()) == pytest.approx(1.0)
    scores = method.score(test)
    assert scores.shape == (len(test.features.y),) and scores.dtype == np.float64
    # the fake features separate the classes: the margin ranks persons first
    y = test.features.y
    assert scores[y == 1].mean() > scores[y == 0].mean()
    method.save(tmp_path / "m")
    again = load_method(tmp_path / "m", expected_hash=test.features.config_hash)
    np.testing.assert_array_equal(again.score(test), scores)
    assert again.modality_weights() == weights
