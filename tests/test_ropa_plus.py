"""ROPA+: context-dependent fusion weights learned from labels."""

from __future__ import annotations

import numpy as np
import pytest

from peac.baselines.registry import TABLE1_ORDER, get_method, load_method
from peac.cache import CONTEXT_VARIABLES
from peac.baselines.ropa_plus_cv import cross_validate_plus, extrapolation_folds, frame_accuracy
from ropa import ROPA, GroupLayout, NotFittedError, ROPAPlus
from ropa.plus import ContextBasis, context_design, context_statistics, expanded_layout, fused_directions, outside_range
from tests.fakedata import write_fake_dataset
from tests.methodfakes import method_data

MODS = [("HOG", "color", 6), ("LBP", "color", 5), ("HOG-D", "depth", 5), ("LBP-D", "depth", 4)]
NAMES = ["lux", "depth_valid"]


def toy(n=3000, seed=0):
    """Each sensor is noisy where its condition is poor: color in the dark (lux low), depth
    where few depth readings are valid; both carry the person equally where they work."""
    rng = np.random.default_rng(seed)
    E = rng.random((n, 2))
    y = (rng.random(n) < 0.3).astype(np.int64)
    X = rng.normal(size=(n, 20))
    X[:, :11] *= 1 + 4 * (1 - E[:, :1])
    X[:, 11:] *= 1 + 4 * (1 - E[:, 1:2])
    X += y[:, None] * 1.0
    return X.astype(np.float32), y, E


def accuracy(S, y):
    return float(np.mean(np.argmax(S, axis=1) == y))


def test_learns_which_sensor_to_trust_and_beats_fusion_on_new_rows():
    X, y, E = toy()
    Xt, yt, Et = toy(seed=1)
    plus = ROPAPlus(alpha=0.1, gamma=0.1).fit(X, y, E, MODS, NAMES)
    fusion = ROPA(alpha=0.1, calibrate=False).fit(X, y, None, MODS)
    assert accuracy(plus.decision_function(Xt, Et), yt) > accuracy(fusion.decision_function(Xt), yt) + 0.01
    shares = plus.sensor_importance(np.array([[0.95, 0.05], [0.05, 0.95]]))
    assert plus.sensors_ == ["color", "depth"]
    assert shares[0, 0] > 0.7 and shares[1, 1] > 0.7          # color in the light, depth where it is valid
    np.testing.assert_allclose(shares.sum(axis=1), 1.0)
    cal = plus.context_calibration()
    assert cal.shape == (4, 2) and np.isclose(cal.sum(), 1.0)
    assert cal[:2, 0].sum() > cal[:2, 1].sum() and cal[2:, 1].sum() > cal[2:, 0].sum()   # lux moves color, validity depth
    np.testing.assert_allclose(plus.modality_calibration(), cal.sum(axis=1))
    assert np.isclose(plus.modality_importance().sum(), 1.0)


def test_objective_never_rises_and_two_classes_are_antisymmetric():
    X, y, E = toy()
    m = ROPAPlus(alpha=0.3, gamma=0.05).fit(X, y, E, MODS, NAMES)
    obj = m.objective_
    assert np.all(np.diff(obj) <= 1e-9 * np.abs(obj[:-1]))
    np.testing.assert_array_equal(m.W0_[:, 0], -m.W0_[:, 1])
    np.testing.assert_array_equal(m.gains_[..., 0], -m.gains_[..., 1])


def test_blockwise_statistics_equal_the_materialized_expanded_design():
    X, y, E = toy(n=900)
    layout = GroupLayout.from_modalities(MODS, 20)
    W = ROPA(calibrate=False).fit(X, y, None, MODS).W_
    U = fused_directions(W, layout)
    basis = ContextBasis.fit(E, NAMES)
    R = np.random.default_rng(2).normal(size=(len(y), 2))
    rows = np.r_[np.arange(0, 300), np.arange(450, 900)]
    B, C, ZtR, centers = context_statistics(X, E, R, U, layout, basis, rows=rows, chunk_rows=128)
    X64 = X.astype(np.float64)[rows]
    Phi = basis(E[rows])
    S = np.column_stack([X64[:, sl] @ U[sl] for sl in layout.slices()])
    np.testing.assert_allclose(centers, S.mean(axis=0), atol=1e-12)
    Z = (Phi[:, :, None] * (S - S.mean(axis=0))[:, None, :]).reshape(len(rows), -1)     # centred evidence
    np.testing.assert_allclose(B, X64.T @ Z, atol=1e-9)
    np.testing.assert_allclose(C, Z.T @ Z, atol=1e-9)
    np.testing.assert_allclose(ZtR, Z.T @ R[rows], atol=1e-9)
    np.testing.assert_allclose(context_design(X64, Phi, U, layout, centers), Z, atol=1e-12)
    big = expanded_layout(layout, basis)
    assert big.d == 20 + basis.size * 4 and big.n_modalities == 4 + basis.size * 4
    assert set(big.sensors) == {"color", "depth"} | {f"{s}@{p}" for s in ("color", "depth") for p in basis.names}


def test_basis_is_centred_and_documents_its_knots():
    E = np.column_stack([np.linspace(0, 1, 101), np.r_[np.zeros(60), np.linspace(0.1, 1, 41)]])
    b = ContextBasis.fit(E, ["a", "b"])
    assert b.names == ["a", "a>0.5", "b"]              # b's median is its minimum: no hinge
    np.testing.assert_allclose(b(E).mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(b(np.array([[0.75, 0.0]]))[0] + b.means, [0.75, 0.25, 0.0])
    # beyond the training range every basis function is its value at the range's end
    np.testing.assert_array_equal(b(np.array([[-3.0, 7.0], [2.0, -1.0]])), b(np.array([[0.0, 1.0], [1.0, 0.0]])))
    np.testing.assert_array_equal(b.ranges, [[0, 1], [0, 1]])
    out = outside_range(np.array([[-0.5, 0.5], [0.5, 0.5], [1.25, 0.5]]), b.ranges)
    np.testing.assert_allclose(out["below"], [1 / 3, 0])
    np.testing.assert_allclose(out["above"], [1 / 3, 0])
    np.testing.assert_allclose(out["max_beyond"], [0.5, 0.0])


def dark_beyond_training(n, lux, seed):
    """Non-negative features with an offset, as HOG's are; the color blocks carry the person
    only in light (nothing at lux 0.4, most at 1), the depth blocks everywhere."""
    rng = np.random.default_rng(seed)
    y = (rng.random(n) < 0.3).astype(np.int64)
    E = np.column_stack([lux(rng, n), rng.random(n)])
    s_color = np.clip((E[:, 0] - 0.4) / 0.6, 0, None) * 1.5
    X = 1.0 + 0.5 * rng.normal(size=(n, 20))
    X[:, :11] += y[:, None] * s_color[:, None]
    X[:, 11:] += y[:, None] * 0.5
    return X.astype(np.float32), y, E


def test_a_context_beyond_its_training_range_does_not_flip_decisions():
    # trained on lux 0.4-1; scored at lux 0 (darker than any training row), where the color
    # blocks carry nothing: an unclipped linear basis extrapolates the color gain past zero and
    # turns color's evidence against the label (that model, with context intercepts, changed 14 %
    # of its decisions between lux 0.4 and lux 0 here and was right on 61 % against Fusion's 68 %)
    X, y, E = dark_beyond_training(3000, lambda r, n: 0.4 + 0.6 * r.random(n), 0)
    Xt, yt, Et = dark_beyond_training(2000, lambda r, n: np.zeros(n), 1)
    plus = ROPAPlus(alpha=0.1, gamma=0.1).fit(X, y, E, MODS, NAMES)
    fusion = ROPA(alpha=0.1, calibrate=False).fit(X, y, None, MODS)
    edge = Et.copy()
    edge[:, 0] = 0.4                                  # the same rows at the darkest training lux
    np.testing.assert_array_equal(plus.predict(Xt, Et), plus.predict(Xt, edge))
    assert accuracy(plus.decision_function(Xt, Et), yt) >= accuracy(fusion.decision_function(Xt), yt) - 0.01
    # no condition, inside the range or far beyond it, turns a modality against its fused direction
    grid = np.array([[lux, valid] for lux in (-5.0, 0.0, 0.4, 0.7, 1.0, 9.0) for valid in (-1.0, 0.0, 0.5, 1.0, 3.0)])
    along = plus.along_directions()[:, 1][None]
    assert (along * (along + plus.modality_gains(grid)) >= 0).all()
    ext = plus.extrapolation(Et)
    assert ext["lux"]["below"] == 1.0 and ext["lux"]["max_beyond"] == pytest.approx(0.4 / 0.6, abs=1e-3)
    assert ext["depth_valid"]["below"] == ext["depth_valid"]["above"] == 0.0


def test_the_score_splits_into_modality_parts_of_the_effective_weights():
    X, y, E = toy(n=600)
    m = ROPAPlus(alpha=0.1, gamma=0.1).fit(X, y, E, MODS, NAMES)
    X = X.astype(np.float64)                          # float64 rows are scored in float64
    S = m.decision_function(X, E)
    parts = m.modality_scores(X, E)
    np.testing.assert_allclose(parts.sum(axis=1) + m.bias_at(E), S[:, 1], rtol=1e-9, atol=1e-9)
    W = m.weights_at(E[:3])
    for j, sl in enumerate(m.layout_.slices()):
        np.testing.assert_allclose(parts[:3, j], np.einsum("nd,nd->n", X[:3, sl].astype(np.float64), W[:, sl]), atol=1e-9)


@pytest.mark.slow
def test_batched_kernel_scoring_equals_small_batches_and_keeps_float32():
    X, y, E = toy()
    m = ROPAPlus().fit(X, y, E, MODS, NAMES)
    big = np.repeat(X, 3, axis=0)
    Eb = np.repeat(E, 3, axis=0)
    S = m.decision_function(big, Eb)                      # >= 4096 rows: the compiled kernel
    assert S.dtype == np.float32 and S.shape == (len(big), 2)
    np.testing.assert_allclose(S[:500], m.decision_function(big[:500], Eb[:500]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(m.decision_function(X.astype(np.float64), E)[:, 1], S[::3, 1], rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(m.predict(X, E), np.argmax(m.decision_function(X, E), axis=1))


def test_save_load_round_trip_and_same_bytes(tmp_path):
    X, y, E = toy()
    a = ROPAPlus(gamma=0.2).fit(X, y, E, MODS, NAMES)
    b = ROPAPlus(gamma=0.2).fit(X, y, E, MODS, NAMES)
    pa, pb = a.save(tmp_path / "a", extra_meta={"k": 1}), b.save(tmp_path / "b", extra_meta={"k": 1})
    assert pa.read_bytes() == pb.read_bytes()
    c = ROPAPlus.load(tmp_path / "a")
    assert c.meta_ == {"k": 1} and c.gamma == 0.2 and c.context_names_ == NAMES
    np.testing.assert_array_equal(c.basis_.ranges, a.basis_.ranges)
    far = E * 3 - 1                                   # mostly outside the training range: clipped alike
    np.testing.assert_array_equal(c.decision_function(X, far), a.decision_function(X, far))
    np.testing.assert_array_equal(c.decision_function(X, E), a.decision_function(X, E))
    np.testing.assert_array_equal(c.sensor_importance(E[:5]), a.sensor_importance(E[:5]))
    ROPA(calibrate=False).fit(X, y, None, MODS).save(tmp_path / "ropa")
    with pytest.raises(ValueError, match="ropa.npz: not a ropa-plus-model"):
        ROPAPlus.load(tmp_path / "ropa")
    (tmp_path / "junk.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.npz: not a readable model"):
        ROPAPlus.load(tmp_path / "junk.npz")


def test_refuses_bad_input():
    X, y, E = toy(n=200)
    flat = ROPAPlus().fit(X, y, np.column_stack([E[:, 0], np.ones(200)]), MODS, NAMES)
    assert flat.basis_.variables == [0, 0] and (flat.context_calibration()[:, 1] == 0).all()   # a constant one is left out
    with pytest.raises(ValueError, match="NaN"):
        ROPAPlus().fit(X, y, np.column_stack([E[:, 0], np.full(200, np.nan)]), MODS, NAMES)
    with pytest.raises(ValueError, match="gamma"):
        ROPAPlus(gamma=0).fit(X, y, E, MODS, NAMES)
    with pytest.raises(ValueError, match="context_names"):
        ROPAPlus().fit(X, y, E, MODS, ["one"])
    with pytest.raises(ValueError, match="not fitted"):
        ROPAPlus().decision_function(X, E)
    m = ROPAPlus().fit(X, y, E, MODS, NAMES)
    with pytest.raises(ValueError, match="context column"):
        m.decision_function(X, E[:, :1])


def test_params_follow_the_constructor_and_not_fitted_is_the_package_error():
    m = ROPAPlus(gamma=2.0)
    assert m.get_params() == {"alpha": 0.1, "gamma": 2.0, "tol": 1e-8, "max_iter": 500, "eps": 1e-12, "verbose": False}
    assert m.set_params(alpha=0.5) is m and m.alpha == 0.5
    assert repr(m).startswith("ROPAPlus(alpha=0.5, gamma=2.0")
    with pytest.raises(ValueError, match="ROPAPlus has no parameter 'beta'"):
        m.set_params(beta=1)
    with pytest.raises(NotFittedError):
        m.sensor_importance(np.zeros((1, 2)))


# --- the Table-1 method --------------------------------------------------------------------
@pytest.fixture(scope="module")
def split(tmp_path_factory):
    root = write_fake_dataset(tmp_path_factory.mktemp("plus") / "peac", instances={1: 3, 2: 1, 3: 1}, n_frames=10)
    return method_data(root, seed=0, scenarios=[1]), method_data(root, seed=1, scenarios=[2, 3])


@pytest.mark.slow
def test_method_cross_validates_on_training_instances_then_refits(split, tmp_path):
    assert TABLE1_ORDER.index("ROPA+") == TABLE1_ORDER.index("ROPA") + 2      # after ROPA and ROPA (CV)
    train, test = split
    method = get_method("ROPA+")(alphas=[0.1, 1.0], gammas=[0.1, 1.0], folds=3).fit(train)
    grid = method.log_["cv"]
    assert [(r["alpha"], r["gamma"]) for r in grid] == [(0.1, 0.1), (0.1, 1.0), (1.0, 0.1), (1.0, 1.0)]
    assert all(r["n_instances"] == 3 for r in grid)          # each training instance validated once
    folds = method.log_["cv_folds"]                          # the chosen pair per fold, and how far out it was
    assert sorted(i for f in folds for i in map(tuple, f["held_out"])) == sorted(set(map(tuple, train.features.keys[["scenario", "instance"]].to_numpy().tolist())))
    assert [f["frame_accuracy"] for f in folds] == best_fold_accuracy(grid, method.log_)
    assert set(folds[0]["outside_training_range"]) == set(CONTEXT_VARIABLES)
    assert set(method.log_["context_range"]) == set(CONTEXT_VARIABLES)
    best = max(grid, key=lambda r: r["frame_accuracy"])
    assert (method.log_["alpha"], method.log_["gamma"]) == (best["alpha"], best["gamma"])
    assert method.model_.alpha == best["alpha"] and method.model_.context_names_[0] == "lux_norm"
    scores = method.score(test)
    assert scores.shape == (len(test.features.y),) and np.isfinite(scores).all()
    method.save(tmp_path / "m")
    again = load_method(tmp_path / "m")
    np.testing.assert_array_equal(again.score(test), scores)
    assert set(method.modality_weights()) == set(method.modalities)
    assert method.context(test.features).shape == (len(test.features.y), 5)


def test_folds_hold_out_the_ends_of_the_training_conditions():
    level = {(1, i): lux for i, lux in enumerate([0.6, 0.45, 0.9, 0.7, 0.5, 0.8, 0.55], start=1)}
    folds = extrapolation_folds(level, 3)
    assert folds[0] == [(1, 2), (1, 3), (1, 5)]           # the darkest (0.45), the brightest (0.9), the next darkest
    assert folds[1] == [(1, 6), (1, 7)] and folds[2] == [(1, 1), (1, 4)]
    five = extrapolation_folds({k: v for k, v in level.items() if k not in ((1, 5), (1, 6))}, 3)
    assert five == [[(1, 2), (1, 3)], [(1, 4), (1, 7)], [(1, 1)]]
    assert sorted(i for f in folds for i in f) == sorted(level)
    assert extrapolation_folds({(1, 1): 0.2, (1, 2): 0.3, (1, 3): 0.25}, 3) == [[(1, 1)], [(1, 2)], [(1, 3)]]


def best_fold_accuracy(grid, log):
    return next(r["fold_accuracy"] for r in grid if (r["alpha"], r["gamma"]) == (log["alpha"], log["gamma"]))


def test_cross_validation_equals_fitting_on_the_other_folds(split):
    fs = split[0].features
    X, layout = fs.select_modalities(("HOG", "LBP", "GIST", "HOG-D", "LBP-D", "GIST-D"))
    E = fs.context()
    inst = list(zip(fs.keys["scenario"], fs.keys["instance"]))
    grid = cross_validate_plus(X, fs.y, E, layout, list(CONTEXT_VARIABLES), fs.keys, inst, [0.1], [0.3], 3, 1e-8, 500)
    accs = []
    for held in sorted(set(inst)):
        out = np.array([i == held for i in inst])
        m = ROPAPlus(alpha=0.1, gamma=0.3).fit(X[~out], fs.y[~out], E[~out], layout, list(CONTEXT_VARIABLES))
        S = m.decision_function(X[out], E[out])
        accs += frame_accuracy(fs.keys[out].reset_index(drop=True), S[:, 1] - S[:, 0]).tolist()
    assert grid[0]["frame_accuracy"] == pytest.approx(np.mean(accs), abs=1e-9)


def test_the_method_refits_on_the_x_t_x_that_rows_share(split, tmp_path):
    """`peac train` hands ROPA+ the rows' shared X^T X (MethodData.statistics): its refit reads it
    from there (one pass for it and ROPA), and the saved model is the bytes of a fit without it."""
    from dataclasses import replace

    from ropa.statistics import GramCache

    train = split[0]
    cache = GramCache()
    shared = get_method("ROPA+")(gammas=[100.0]).fit(replace(train, statistics=cache))
    assert cache.computed == 1
    get_method("ROPA")().fit(replace(train, statistics=cache))
    assert cache.computed == 1  # ROPA read the matrix ROPA+ computed
    alone = get_method("ROPA+")(gammas=[100.0]).fit(train)
    shared.save(tmp_path / "shared")
    alone.save(tmp_path / "alone")
    assert (tmp_path / "shared" / "ropa.npz").read_bytes() == (tmp_path / "alone" / "ropa.npz").read_bytes()
